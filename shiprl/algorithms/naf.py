"""NAF (Gu et al., 2016) on shiprl's own ``NAFLoss``: one Q network with V, mu and L heads."""

from __future__ import annotations

from tensordict.nn import TensorDictModule

from shiprl.algorithms.base import Algorithm
from shiprl.algorithms.fused import fused_naf_losses
from shiprl.models import MU_SQUASHES, NAFNetwork, NAFPolicy, NAFQValue
from shiprl.objectives import NAFLoss


class NAF(Algorithm):
    """Two hidden layers of 200 shared by the heads; one Adam at 1e-3; OU exploration."""

    name = "naf"
    learning_rate_keys = ("lr",)
    layer_keys = {"hidden": None}

    def _make_policies(self):
        algo = self.cfg
        self.net = NAFNetwork(self.params, tuple(algo.hidden), algo.features, algo.final_init,
                              algo.log_diag_clamp, algo.mu_squash)
        greedy = NAFPolicy(self.net)
        return greedy, TensorDictModule(greedy, in_keys=["observation"], out_keys=["action"])

    def _make_loss(self):
        q_net = TensorDictModule(
            NAFQValue(self.net), in_keys=["observation", "action"],
            out_keys=["state_action_value", "state_value", "loc", "loc_preact"])
        return NAFLoss(q_net, mu_bound=self.cfg.mu_bound, mu_bound_coef=self.cfg.mu_bound_coef)

    def _make_fused(self):
        return fused_naf_losses(self.loss, self.net)

    def param_groups(self):
        return [{"params": list(self.loss.q_network_params.values(True, True)),
                 "lr": self.cfg.lr}]

    @classmethod
    def check_config(cls, algo, check):
        value = algo.log_diag_clamp
        check(value > 0, "algo.log_diag_clamp", value, "a finite number > 0")
        bound = algo.mu_bound
        check(bound is None or bound > 0, "algo.mu_bound", bound, "a number > 0 or null (off)")
        check(algo.mu_squash in MU_SQUASHES, "algo.mu_squash", algo.mu_squash,
              f"one of {', '.join(MU_SQUASHES)}")
        check(algo.mu_bound_coef >= 0, "algo.mu_bound_coef", algo.mu_bound_coef, "a number >= 0")
