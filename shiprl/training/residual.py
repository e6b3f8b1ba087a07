"""Residual policy learning: the learner's action corrects a baseline controller's.

With ``algo.prior=cog_pursuit`` (or ``pursuit``) the training environment applies
``clip(prior(observation) + a, -max_rate, max_rate)`` for the learner's action ``a``
(:class:`PriorAction`, a TorchRL transform), so every learner, its loss, its exploration and
its replay buffer see the residual ``a`` as their action and need no change. The greedy
policy that is validated, selected and exported is :class:`ResidualPolicy`: the prior plus
the learner's greedy residual, clamped to the bound, so ``policy.pt`` keeps its contract
(raw observation -> rate) and carries the prior inside. The learners' last layers start
near zero, so training starts from the prior's controller and learns where to depart from
it (residual policy learning: Silver et al., 2018; Johannink et al., 2019).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.envs import Transform

from shiprl.envs.dynamics import ShipParams
from shiprl.evaluation.baselines import make_baseline

PRIORS = ("none", "pursuit", "cog_pursuit")  # algo.prior: the deterministic baselines


def prior_name(algo_cfg) -> str:
    """The run's ``algo.prior``; "none" for the configs of runs made before the key existed
    (their run folders stay loadable for evaluation and export)."""
    return str(algo_cfg.get("prior", "none"))


def make_prior(name: str, params: ShipParams) -> nn.Module | None:
    """The baseline controller ``name`` the learner's action is added to (None for "none")."""
    if name not in PRIORS:
        raise ValueError(f"algo.prior={name!r} is invalid: expected one of {PRIORS}")
    return None if name == "none" else make_baseline(name, params)


class ResidualPolicy(nn.Module):
    """``clamp(prior(s) + residual(s), -max_rate, max_rate)``: the controller a residual
    learner stands for. Holds the residual's parameters only (the priors have none), so its
    ``state_dict`` is the residual's, under ``residual.``."""

    def __init__(self, prior: nn.Module, residual: nn.Module, max_rate: float):
        super().__init__()
        self.prior = prior
        self.residual = residual
        self.max_rate = float(max_rate)

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        rate = self.prior(state) + self.residual(state)
        return rate.clamp(-self.max_rate, self.max_rate)


class PriorAction(Transform):
    """Adds the prior's action at the step's observation to the policy's action before the
    environment steps (clipped to the rate bound). The collected ``"action"`` stays the
    policy's own (the residual): TorchRL's inverse transforms act on a copy of the step's
    input."""

    def __init__(self, prior: nn.Module, max_rate: float):
        super().__init__(in_keys_inv=["action"], out_keys_inv=["action"])
        self.prior = prior
        self.max_rate = float(max_rate)

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action")
        prior = self.prior(tensordict.get("observation")).to(action.dtype)
        tensordict.set("action", (prior + action).clamp(-self.max_rate, self.max_rate))
        return tensordict


def greedy_policy(greedy: nn.Module, prior_name: str, params: ShipParams) -> nn.Module:
    """The greedy controller a learner stands for: its own greedy policy, or with a prior the
    :class:`ResidualPolicy` of both (validated, selected and exported)."""
    prior = make_prior(prior_name, params)
    return greedy if prior is None else ResidualPolicy(prior, greedy, params.max_rate)
