"""SAC (Haarnoja et al., 2018) on TorchRL's ``SACLoss``: a tanh-Gaussian actor, twin
critics and an automatically tuned entropy temperature, with the paper's network sizes."""

from __future__ import annotations

import math

from tensordict.nn import TensorDictModule
from torchrl.modules import ProbabilisticActor, TanhNormal
from torchrl.objectives import SACLoss

from shiprl.algorithms.ddpg import DDPG
from shiprl.algorithms.fused import fused_sac_losses
from shiprl.algorithms.td3 import LOSS_FUNCTIONS
from shiprl.models import GaussianActor, GaussianActorMean


class SAC(DDPG):
    """Actor 2 x 200 giving a Gaussian's location and scale, squashed by tanh to the rate
    bound; the collector samples from it (``noise: none`` adds nothing) and the exported
    policy is its deterministic mean ``max_rate * tanh(loc)``. Critics as DDPG's."""

    name = "sac"
    learning_rate_keys = ("actor_lr", "critic_lr", "alpha_lr")
    critic_params = "qvalue_network_params"
    fuse = staticmethod(fused_sac_losses)

    def _make_policies(self):
        algo = self.cfg
        actor = GaussianActor(self.params, tuple(algo.actor_hidden), algo.features,
                              algo.actor_final_init)
        self.actor_net = actor
        policy = ProbabilisticActor(
            TensorDictModule(actor, in_keys=["observation"], out_keys=["loc", "scale"]),
            in_keys=["loc", "scale"],
            spec=self.action_spec,
            distribution_class=TanhNormal,
            distribution_kwargs={"low": -self.params.max_rate, "high": self.params.max_rate},
            return_log_prob=False,
        )
        return GaussianActorMean(actor), policy

    def _make_loss(self):
        algo = self.cfg
        return SACLoss(
            self.policy,
            self._critic(),
            num_qvalue_nets=2,
            loss_function=algo.loss_function,
            alpha_init=algo.alpha_init,
            fixed_alpha=not algo.learn_alpha,
            target_entropy=self.target_entropy(),
            action_spec=self.action_spec,
        )

    def target_entropy(self) -> float:
        """The temperature's target, ``algo.target_entropy`` as a number.

        ``"auto"`` is the SAC paper's heuristic, minus the action dimension, on the action
        normalised to [-1, 1], as Stable-Baselines3 and CleanRL apply it. The policy's
        log-probabilities are those of the rate itself, in [-max_rate, max_rate], whose
        entropy is that of the normalised action plus log(max_rate) per dimension, so the
        target moves by the same amount (-1 - 1.340 = -2.340 for 15 deg/s). TorchRL's
        ``"auto"`` takes minus the dimension in the action's own units: here a policy kept
        about four times as wide (docs/results.md, "Choosing the defaults")."""
        target = self.cfg.target_entropy
        if target != "auto":
            return float(target)
        low, high = self.action_spec.space.low, self.action_spec.space.high
        half_widths = ((high - low) / 2).flatten().tolist()
        return sum(math.log(w) - 1.0 for w in half_widths)

    def param_groups(self):
        groups = super().param_groups()  # the actor's and the critics'
        if self.loss.log_alpha.requires_grad:
            groups.append({"params": [self.loss.log_alpha], "lr": self.cfg.alpha_lr})
        return groups

    @classmethod
    def check_config(cls, algo, check):
        super().check_config(algo, check)
        check(algo.alpha_init > 0, "algo.alpha_init", algo.alpha_init, "a number > 0")
        check(algo.loss_function in LOSS_FUNCTIONS, "algo.loss_function", algo.loss_function,
              f"one of {LOSS_FUNCTIONS}")
        target = algo.target_entropy
        check(target == "auto" or isinstance(target, int | float), "algo.target_entropy",
              target, '"auto" (minus the action dimension) or a number')
