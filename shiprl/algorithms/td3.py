"""TD3 (Fujimoto et al., 2018) on TorchRL's ``TD3Loss``: twin critics, target policy
smoothing and a delayed actor (and target) update, with the paper's DDPG network sizes."""

from __future__ import annotations

from torchrl.objectives import TD3Loss

from shiprl.algorithms.ddpg import DDPG
from shiprl.algorithms.fused import fused_td3_losses

LOSS_FUNCTIONS = ("l2", "l1", "smooth_l1")  # the critic regression losses TorchRL offers


class TD3(DDPG):
    """DDPG's networks; ``TD3Loss`` with two critics. The noise scales of the config are on
    the normalised action a / max_rate (as in the TD3 paper, whose actions lie in [-1, 1]) and
    are scaled to rad/s here."""

    name = "td3"
    critic_params = "qvalue_network_params"
    fuse = staticmethod(fused_td3_losses)

    def _make_loss(self):
        algo, max_rate = self.cfg, self.params.max_rate
        return TD3Loss(
            self.policy,
            self._critic(),
            action_spec=self.action_spec,
            num_qvalue_nets=2,
            policy_noise=algo.policy_noise * max_rate,
            noise_clip=algo.noise_clip * max_rate,
            loss_function=algo.loss_function,
        )

    def applied_losses(self, optim_step):
        # The actor learns every policy_delay-th step only; the critics every step.
        if optim_step % self.cfg.policy_delay == 0:
            return None
        return ("loss_qvalue",)

    def updates_targets(self, optim_step):
        return optim_step % self.cfg.policy_delay == 0

    @classmethod
    def check_config(cls, algo, check):
        super().check_config(algo, check)
        check(algo.policy_delay >= 1, "algo.policy_delay", algo.policy_delay, "an integer >= 1")
        for key in ("policy_noise", "noise_clip"):
            check(algo[key] >= 0, f"algo.{key}", algo[key], "a number >= 0")
        check(algo.loss_function in LOSS_FUNCTIONS, "algo.loss_function", algo.loss_function,
              f"one of {LOSS_FUNCTIONS}")

