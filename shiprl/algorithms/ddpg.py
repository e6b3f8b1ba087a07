"""DDPG (Lillicrap et al., 2016) with the paper's sizes, on TorchRL's ``DDPGLoss``."""

from __future__ import annotations

from tensordict.nn import TensorDictModule
from torchrl.modules import ValueOperator
from torchrl.objectives import DDPGLoss

from shiprl.algorithms.base import Algorithm
from shiprl.algorithms.fused import PREACTIVATION, fused_ddpg_losses
from shiprl.models import CRITIC_NORMS, DDPGActor, DDPGCritic
from shiprl.objectives.saturation import saturation_penalty


class DDPG(Algorithm):
    """Actor 2 x 200 (tanh), critic 400 then 300 with the action at the second layer; one
    Adam with an actor (1e-4) and a critic (1e-3) group; OU exploration."""

    name = "ddpg"
    learning_rate_keys = ("actor_lr", "critic_lr")
    layer_keys = {"actor_hidden": None, "critic_hidden": 2}
    #: the loss's attribute holding the critic's (or critics') parameters
    critic_params = "value_network_params"
    #: (loss, actor, critic, gamma) -> the fused losses of this learner's loss, or None
    fuse = staticmethod(fused_ddpg_losses)

    def _make_policies(self):
        algo = self.cfg
        actor = DDPGActor(self.params, tuple(algo.actor_hidden), algo.features,
                          algo.actor_final_init)
        self.actor_net = actor
        return actor, TensorDictModule(actor, in_keys=["observation"], out_keys=["action"])

    def _critic(self) -> ValueOperator:
        algo = self.cfg
        critic = DDPGCritic(self.params, tuple(algo.critic_hidden), algo.features,
                            algo.critic_final_init, algo.critic_norm).to(self.device)
        self.critic_net = critic
        return ValueOperator(critic, in_keys=["observation", "action"])

    def _make_loss(self):
        return DDPGLoss(self.policy, self._critic(), delay_actor=True, delay_value=True)

    def _make_fused(self):
        if self.fuse is None:
            return None
        return self.fuse(self.loss, getattr(self, "actor_net", None),
                         getattr(self, "critic_net", None), self.cfg.gamma)

    def compute_losses(self, batch, applied=None):
        """The losses (:meth:`Algorithm.compute_losses`; DDPG's, TD3's and SAC's fused ones
        share the critic's work between the losses).

        With ``algo.actor_bound``, ``loss_actor_bound`` is added: the mean squared excess of
        |the actor's pre-tanh output| over the bound, times ``algo.actor_bound_coef``. A
        tanh driven far into saturation has no gradient left (1 - tanh^2), so an actor
        whose output sits at the rate bound stops learning there; the term keeps the
        pre-activation where the gradient lives (tanh(3) = 0.995). It is an actor term: TD3
        applies it on its delayed actor steps only, and leaves it out with the actor's pass
        on the others when ``applied`` says so."""
        losses = super().compute_losses(batch, applied)
        preact = losses.pop(PREACTIVATION, None)  # the fused losses' actor pass gives it
        bound = self.cfg.get("actor_bound")
        if bound is not None and (applied is None or "loss_actor_bound" in applied):
            if preact is None:
                preact = self.greedy.preactivation(batch.get("observation"))
            losses.set("loss_actor_bound",
                       saturation_penalty(preact, bound, self.cfg.actor_bound_coef))
        return losses

    @classmethod
    def check_config(cls, algo, check):
        check(algo.critic_norm in CRITIC_NORMS, "algo.critic_norm", algo.critic_norm,
              f"one of {CRITIC_NORMS}")
        bound = algo.get("actor_bound")
        check(bound is None or bound > 0, "algo.actor_bound", bound, "a number > 0 or null (off)")
        check(algo.get("actor_bound_coef", 1.0) >= 0, "algo.actor_bound_coef",
              algo.get("actor_bound_coef"), "a number >= 0")

    def param_groups(self):
        return [
            {"params": list(self.loss.actor_network_params.values(True, True)),
             "lr": self.cfg.actor_lr},
            {"params": list(getattr(self.loss, self.critic_params).values(True, True)),
             "lr": self.cfg.critic_lr},
        ]
