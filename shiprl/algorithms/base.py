"""The learner interface: one small class per algorithm, in the manner of BenchMARL's
``benchmarl/algorithms``.

An :class:`Algorithm` builds everything that differs between learners: the greedy policy
(what is evaluated, selected and exported), the policy the collector runs (with its
exploration), the TorchRL loss module, the optimiser's parameter groups, and the schedule of
its updates (which loss terms and target updates apply at an optimisation step). The trainer,
the periodic validation and the export only use this interface, so adding a learner is one
subclass registered in :mod:`shiprl.algorithms` and one YAML file in ``conf/algo/``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar

import torch
from omegaconf import DictConfig
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import Bounded
from torchrl.modules import AdditiveGaussianModule, OrnsteinUhlenbeckProcessModule
from torchrl.objectives import LossModule

from shiprl.envs.dynamics import ShipParams

_UNSET = object()  # compute_losses: the fused losses not built yet


def rate_spec(params: ShipParams) -> Bounded:
    """The action spec of one ship: the desired turning rate in [-max_rate, max_rate]."""
    return Bounded(-params.max_rate, params.max_rate, shape=(1,), dtype=torch.float32)


class Algorithm(ABC):
    """One learner's networks, loss, parameter groups and exploration.

    Args:
        algo: the ``algo`` config section (``conf/algo/<name>.yaml``).
        exploration: the ``exploration`` config section (the OU process of the learners
            that use it).
        params: the task's constants (rate bound, field, gate).
        device: where the networks, the loss (targets included) and the exploration live.
    """

    #: the ``algo.name`` this class answers to
    name: ClassVar[str]
    #: config keys of ``algo`` holding learning rates (each must be > 0)
    learning_rate_keys: ClassVar[tuple[str, ...]]
    #: config keys of ``algo`` holding hidden layer sizes -> exact number of layers (None: any)
    layer_keys: ClassVar[dict[str, int | None]]

    def __init__(self, algo: DictConfig, exploration: DictConfig, params: ShipParams,
                 device: torch.device | str = "cpu"):
        self.cfg, self.exploration_cfg, self.params = algo, exploration, params
        self.device = torch.device(device)
        # One ship's action spec: the losses' bounds and the exploration's projection; it
        # broadcasts over any batch of ships.
        self.action_spec = rate_spec(params).to(self.device)
        self.greedy, self.policy = self._make_policies()
        # The networks move before the loss is built, so that the loss's parameters and
        # target copies are made on the device and stay shared with the policies.
        self.greedy.to(self.device)
        self.policy.to(self.device)
        self.loss = self._make_loss().to(self.device)
        self.loss.make_value_estimator(gamma=algo.gamma)
        self.exploration = self._make_exploration()
        if self.exploration is not None:
            self.exploration.to(self.device)
        self.collector_policy = (self.policy if self.exploration is None
                                 else TensorDictSequential(self.policy, self.exploration))

    # ------------------------------------------------------------------ what a learner defines
    @abstractmethod
    def _make_policies(self) -> tuple[nn.Module, TensorDictModule]:
        """(greedy state -> rate module, the collector's policy reading "observation" and
        writing "action"); both share their parameters with the loss."""

    @abstractmethod
    def _make_loss(self) -> LossModule:
        """The TorchRL loss module."""

    @abstractmethod
    def param_groups(self) -> list[dict]:
        """Optimiser parameter groups with their learning rates; together they hold every
        trainable parameter of the loss."""

    def _make_exploration(self) -> nn.Module | None:
        """The module appended to the collector's policy, chosen by ``algo.noise``: "ou" (the
        paper's Ornstein-Uhlenbeck process), "gaussian" (uncorrelated, std
        ``exploration.gaussian_std``) or "none" (a stochastic policy explores by itself).
        Both noises act on the normalised action a / max_rate, so their scales are multiplied
        by max_rate to act on rad/s, and both are annealed from ``eps_init`` to ``eps_end``
        over ``annealing_frames`` (``step(frames)``)."""
        ex, max_rate = self.exploration_cfg, self.params.max_rate
        if self.cfg.noise == "none":
            return None
        if self.cfg.noise == "gaussian":
            return AdditiveGaussianModule(
                spec=self.action_spec,
                sigma_init=float(ex.eps_init),
                sigma_end=float(ex.eps_end),
                annealing_num_steps=ex.annealing_frames,
                std=ex.gaussian_std * max_rate,
            )
        return OrnsteinUhlenbeckProcessModule(
            spec=self.action_spec,
            eps_init=ex.eps_init,
            eps_end=ex.eps_end,
            annealing_num_steps=ex.annealing_frames,
            theta=ex.theta,
            sigma=ex.sigma * max_rate,
            dt=ex.dt,
        )

    # ------------------------------------------------------------------ the update schedule
    def applied_losses(self, optim_step: int) -> tuple[str, ...] | None:
        """Loss terms back-propagated at optimisation step ``optim_step`` (counted from 1);
        None: every ``loss*`` entry. The others are logged all the same (the trainer's
        update leaves out their work where the fused losses can: their logged values are
        then those of the batch's latest step that computed them)."""
        return None

    def updates_targets(self, optim_step: int) -> bool:
        """Whether the soft target update follows optimisation step ``optim_step``."""
        return True

    def _make_fused(self):
        """The learner's fused losses (:mod:`shiprl.algorithms.fused`: a callable batch ->
        the loss module's TensorDict, the same values and gradients with less work), or None
        where its loss or networks are of a kind they do not cover. Default: None."""
        return None

    def compute_losses(self, batch: TensorDictBase,
                       applied: tuple[str, ...] | None = None) -> TensorDictBase:
        """The losses of a replay batch: the fused losses where the learner has them and
        ``algo.fused_loss`` is true (also when the key is absent), else the TorchRL loss
        module's. Built at the first call, after any checkpoint was loaded into the
        parameters they read in place.

        ``applied``: the loss terms the caller back-propagates (:meth:`applied_losses`;
        None: every term). The fused losses may then leave out the work of the others and
        their entries (TD3's actor on a critic-only step); TorchRL's loss modules compute
        every term."""
        fused = self.__dict__.get("_fused", _UNSET)
        if fused is _UNSET:
            fused = self._make_fused() if self.cfg.get("fused_loss", True) else None
            self._fused = fused
        return self.loss(batch) if fused is None else fused(batch, applied)

    @classmethod
    def check_config(cls, algo: DictConfig, check) -> None:
        """Range checks of this learner's own keys, beyond the learning rates and layers;
        ``check(ok, key, value, allowed)`` raises the config error. Default: none."""
        return None
