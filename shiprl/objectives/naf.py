"""``NAFLoss``: Normalized Advantage Functions (Gu et al., 2016) as a TorchRL ``LossModule``.

TorchRL ships no NAF loss. This one has the surface of TorchRL's own losses: tensordict keys
configurable through ``set_keys``, target parameters (``target_q_network_params``) that
:class:`torchrl.objectives.SoftUpdate` updates, and a value estimator (TD(0) by default)
that builds ``y = r + gamma * (1 - terminated) * V'(s')``: terminal states do not bootstrap,
truncated ones do.

The Q network is a :class:`tensordict.nn.TensorDictModule` around
:class:`shiprl.models.NAFQValue`, reading ``observation`` and ``action`` and writing
``state_action_value``, ``state_value``, ``loc`` (mu) and ``loc_preact`` (mu before its tanh).
The loss builds the V(s) module for the target itself, from the same parameters.

Why ``mu_bound``: mu is ``tanh`` of a linear head, and where the best action is at the rate
bound (much of this task is bang-bang), the head's pre-activation can grow until tanh
saturates. Its gradient then vanishes (1 - tanh^2 is about 1e-7 at 8), and mu is stuck at
the bound for good: a greedy policy that turns one way everywhere (seen in NAF runs on the
gate and current tasks). ``mu_bound`` adds ``mu_bound_coef * mean(relu(|pre| - mu_bound)^2)``
as ``loss_mu_bound``, which keeps the pre-activation where tanh still has a gradient
(tanh(3) = 0.995) without changing Q.
"""

from __future__ import annotations

from dataclasses import dataclass

from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule
from torchrl.objectives.utils import ValueEstimators, distance_loss

from shiprl.models import NAFStateValue
from shiprl.objectives.saturation import saturation_penalty


class NAFLoss(LossModule):
    """NAF loss: ``(Q(s, a) - y)^2`` with ``y`` from the target network's V(s').

    Args:
        q_network: TensorDictModule wrapping :class:`shiprl.models.NAFQValue`.
        loss_function: "l2" (default), "l1" or "smooth_l1".
        delay_value: keep target parameters (updated by ``SoftUpdate``); default True.
        reduction: "mean" (default), "sum" or "none".
        mu_bound: bound on |mu's pre-activation| beyond which ``loss_mu_bound`` penalises it
            (None: no such term).
        mu_bound_coef: weight of that squared excess.
    """

    @dataclass
    class _AcceptedKeys:
        """Tensordict keys, settable with ``set_keys``.

        Attributes:
            action: the action taken (input).
            state_action_value: where Q(s, a) is written.
            state_value: where V(s) is written (also the estimator's value key).
            loc_preact: where the network writes mu's pre-activation (for ``mu_bound``).
            priority: where the squared TD error is written for prioritised replay.
            priority_weight: the importance-sampling weights a prioritised replay batch
                carries (input; the loss is their weighted mean, or sum).
            reward, done, terminated: read under ``"next"``.
        """

        action: NestedKey = "action"
        state_action_value: NestedKey = "state_action_value"
        state_value: NestedKey = "state_value"
        loc_preact: NestedKey = "loc_preact"
        priority: NestedKey = "td_error"
        priority_weight: NestedKey = "priority_weight"
        reward: NestedKey = "reward"
        done: NestedKey = "done"
        terminated: NestedKey = "terminated"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    default_value_estimator = ValueEstimators.TD0
    out_keys = ["loss_value", "pred_value", "target_value", "state_value", "td_error"]

    q_network: TensorDictModule
    q_network_params: TensorDictParams
    target_q_network_params: TensorDictParams

    def __init__(
        self,
        q_network: TensorDictModule,
        *,
        loss_function: str = "l2",
        delay_value: bool = True,
        reduction: str = "mean",
        mu_bound: float | None = None,
        mu_bound_coef: float = 1.0,
    ):
        super().__init__()
        if mu_bound is not None and not mu_bound > 0:
            raise ValueError(f"mu_bound={mu_bound!r}: expected a number > 0 or None")
        self.mu_bound = mu_bound
        self.mu_bound_coef = mu_bound_coef
        self.loss_function = loss_function
        self.reduction = reduction
        self.delay_value = delay_value
        self.observation_keys = [k for k in q_network.in_keys if k != self.tensor_keys.action]
        self.convert_to_functional(q_network, "q_network", create_target_params=delay_value)
        # V(s) shares the Q network's parameter layout ("module.net.*"), so the target
        # parameters can be swapped into it by the value estimator.
        self.__dict__["state_value_network"] = TensorDictModule(
            NAFStateValue(self.q_network.module.net),
            in_keys=self.observation_keys,
            out_keys=[self.tensor_keys.state_value],
        )

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        if self._value_estimator is not None:
            self._value_estimator.set_keys(
                value=self.tensor_keys.state_value,
                reward=self.tensor_keys.reward,
                done=self.tensor_keys.done,
                terminated=self.tensor_keys.terminated,
            )
        if hasattr(self, "state_value_network"):
            self.state_value_network.out_keys = [self.tensor_keys.state_value]

    def make_value_estimator(self, value_type: ValueEstimators = None, **hyperparams):
        """Only TD(0): the replay buffer holds shuffled single transitions, over which the
        multi-step returns of TD(1) or TD(lambda) would chain unrelated transitions."""
        from torchrl.objectives.utils import default_value_kwargs
        from torchrl.objectives.value import TD0Estimator

        if value_type is None:
            value_type = self.default_value_estimator
        if value_type != ValueEstimators.TD0:
            raise NotImplementedError(
                f"value_type={value_type} is not supported by NAFLoss: expected "
                f"{ValueEstimators.TD0} (single-transition replay)"
            )
        self.value_type = value_type
        kwargs = dict(default_value_kwargs(value_type))
        kwargs.update(hyperparams)
        self._value_estimator = TD0Estimator(value_network=self.state_value_network, **kwargs)
        self._forward_value_estimator_keys()
        return self

    @property
    def in_keys(self):
        keys = {*self.q_network.in_keys}
        keys |= {("next", k) for k in self.observation_keys}
        keys |= {("next", self.tensor_keys.reward), ("next", self.tensor_keys.done),
                 ("next", self.tensor_keys.terminated)}
        return sorted(keys, key=str)

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        td = tensordict.select(*self.q_network.in_keys, strict=False).detach()
        with self.q_network_params.to_module(self.q_network, preserve_module_state=False):
            td = self.q_network(td)
        pred = td.get(self.tensor_keys.state_action_value).squeeze(-1)
        target_params = (
            self.target_q_network_params if self.delay_value else self.q_network_params.detach()
        )
        target = self.value_estimator.value_estimate(
            tensordict, target_params=target_params
        ).squeeze(-1).detach()
        loss = distance_loss(pred, target, loss_function=self.loss_function)
        # prioritised replay's importance-sampling weights, reduced as TorchRL's losses do
        weights = tensordict.get(self.tensor_keys.priority_weight, None)
        if weights is not None:
            loss = loss * weights
        if self.reduction == "mean":
            loss = loss.mean() if weights is None else loss.sum() / weights.sum()
        elif self.reduction == "sum":
            loss = loss.sum()
        td_error = (pred - target).detach().pow(2)
        tensordict.set(self.tensor_keys.priority, td_error, inplace=True)
        extra = {}
        if self.mu_bound is not None:
            extra["loss_mu_bound"] = saturation_penalty(
                td.get(self.tensor_keys.loc_preact), self.mu_bound, self.mu_bound_coef)
        return TensorDict(
            **extra,
            loss_value=loss,
            pred_value=pred.detach().mean(),
            target_value=target.mean(),
            state_value=td.get(self.tensor_keys.state_value).detach().mean(),
            td_error=td_error.mean(),
            batch_size=[],
        )
