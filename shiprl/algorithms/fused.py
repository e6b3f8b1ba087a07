"""DDPG's losses as one function of the networks' tensors: TorchRL's ``DDPGLoss`` (TD(0)
target, squared error, mean reduction) without its per-call tensordict work, and with the
forward work the two losses share computed once.

``DDPGLoss`` runs the critic twice on the replay states: on (s, a) for the value loss and on
(s, mu(s)) with detached critic parameters for the actor loss. With the paper's critic
(:class:`shiprl.models.DDPGCritic`: the action enters at the second layer), both calls share
the state features, the first layer and the state part of the second layer,
``h1 @ W2[:, :-1].T``. The second layer's pre-activation at (s, a) is computed whole, as the
critic does, and the one at (s, mu(s)) from it by adding ``(mu(s) - a) / max_rate *
W2[:, -1]`` (detached). Slicing ``W2`` in the critic's own path instead costs two
zero-filled gradient buffers of its size a step: the whole layer measured 1.1-1.2x faster
DDPG updates (docs/speed.md). So the fused losses run one critic pass on the replay
states instead of two, and the actor loss back-propagates through a rank-one term instead
of the critic's 401 x 300 layer. The values and gradients are those of ``DDPGLoss`` up to
float rounding (tests/test_compile.py checks both on a fixed batch).

:class:`FusedTD3Losses` does the same for TorchRL's ``TD3Loss`` with its twin critics (their
parameters stacked, as ``TD3Loss`` keeps them, and run as batched products): ``TD3Loss`` runs
both critics on (s, mu(s)) for an actor loss that uses the first; here that is the rank-one
term on the shared state part too. The twin critics' state part is sliced out of ``W2``
(``h1 @ W2[:, :, :-1]^T``): there the whole batched layer's weight gradient comes out
transposed and is copied into ``W2``'s layout, and it measured no faster.

:class:`FusedSACLosses` does it for TorchRL's ``SACLoss`` (version 2: twin critics, no value
network): its actor loss runs both critics on (s, a~pi(s)) with detached parameters, here the
rank-one term on the critics' shared state part again; the tanh-Gaussian's sample and log
probability are ``TanhNormal``'s (the same pre-tanh value scored, the same noise drawn in the
same order), so a seeded step gives the same values.

:class:`FusedNAFLosses` does it for :class:`shiprl.objectives.NAFLoss`: the same operations on
the network's tensors, without the tensordict wrapping, the swapping of the parameters into
the module (``to_module``, twice a step) and the target pass's unused mu and L heads (V' needs
only the value head). The values and gradients are ``NAFLoss``'s exactly, not only up to
rounding (a test checks them bit for bit), so a NAF run is the run it was.

The parameters are the loss module's own tensors (the optimiser's parameters and the soft
update's targets), read once; nothing is copied.

Under prioritised replay (a batch with ``"priority_weight"``) each loss term is the weighted
mean TorchRL's losses take, and the new priorities are written into the batch under
``"td_error"`` as TorchRL's losses write them (the squared TD error, the larger of the twin
critics' for TD3; SAC: the larger absolute one); uniform batches are as before.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDict, TensorDictBase
from torch.nn import functional as F
from torchrl.modules.distributions.utils import safetanh_noeps

from shiprl.models import (
    DDPGActor,
    DDPGCritic,
    GaussianActor,
    NAFNetwork,
    NAFQValue,
    advantage_quadratic,
    value_within_bound,
)
from shiprl.objectives.saturation import saturation_penalty
from shiprl.training.n_step import discount

__all__ = ["PREACTIVATION", "FusedDDPGLosses", "FusedNAFLosses", "FusedSACLosses",
           "FusedTD3Losses", "fused_ddpg_losses", "fused_naf_losses", "fused_sac_losses",
           "fused_td3_losses"]

ACTOR_KEYS = ("body.0.weight", "body.0.bias", "body.2.weight", "body.2.bias", "head.weight",
              "head.bias")
CRITIC_KEYS = ("first.weight", "first.bias", "second.weight", "second.bias", "head.weight",
               "head.bias")


_LOG_2 = math.log(2.0)
_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


def _tensors(params, names, prefix=("module",)) -> list[torch.Tensor]:
    return [params.get((*prefix, *name.split("."))) for name in names]


#: the key of the actor's pre-tanh output in the fused losses' TensorDict (SAC: the
#: location), for the learner's actor bound; not a loss, the learner takes it out
PREACTIVATION = "actor_preactivation"


def _actor_preactivation(features: torch.Tensor, w: list[torch.Tensor]) -> torch.Tensor:
    h = torch.relu(F.linear(features, w[0], w[1]))
    h = torch.relu(F.linear(h, w[2], w[3]))
    return F.linear(h, w[4], w[5])


def _actor(features: torch.Tensor, w: list[torch.Tensor], max_rate: float) -> torch.Tensor:
    return max_rate * torch.tanh(_actor_preactivation(features, w))


def _critic_pre_second(features: torch.Tensor, action: torch.Tensor, w: list[torch.Tensor],
                       max_rate: float) -> torch.Tensor:
    """The critic's second-layer pre-activation at (s, a): the action enters there."""
    h = torch.relu(F.linear(features, w[0], w[1]))
    return F.linear(torch.cat((h, action / max_rate), -1), w[2], w[3])


def _critic(features: torch.Tensor, action: torch.Tensor, w: list[torch.Tensor],
            max_rate: float) -> torch.Tensor:
    return F.linear(torch.relu(_critic_pre_second(features, action, w, max_rate)), w[4], w[5])


def _at_action(pre_second: torch.Tensor, action: torch.Tensor, new_action: torch.Tensor,
               action_weight: torch.Tensor, max_rate: float) -> torch.Tensor:
    """The critic's second-layer pre-activation at ``new_action`` instead of ``action``, from
    the one at ``action``: the action enters that layer linearly, through its last column
    ``action_weight``. Detached from the critic's parameters (an actor's loss)."""
    return pre_second.detach() + ((new_action - action) / max_rate) * action_weight.detach()


#: what a prioritised replay batch carries (the importance-sampling weights) and what the
#: losses write back into it (the priorities), TorchRL's keys
WEIGHT_KEY, PRIORITY_KEY = "priority_weight", "td_error"


def _mean(values: torch.Tensor, weights: torch.Tensor | None) -> torch.Tensor:
    """The mean over the batch, or under prioritised replay the weighted mean TorchRL's
    losses take (``(values * weights).sum() / weights.sum()``)."""
    if weights is None:
        return values.mean()
    return (values * weights).sum() / weights.sum()


def _write_priority(batch: TensorDictBase, weights, priority: torch.Tensor) -> None:
    """Under prioritised replay, the batch's new priorities, as TorchRL's losses write them."""
    if weights is not None:
        batch.set(PRIORITY_KEY, priority.detach())


def _transitions(batch: TensorDictBase):
    """The replay batch's observation, action, reward and termination flag."""
    return (batch.get("observation"), batch.get("action"), batch.get(("next", "reward")),
            batch.get(("next", "terminated")))


class FusedDDPGLosses:
    """``losses(batch)`` -> the TensorDict ``DDPGLoss`` returns (``loss_actor``,
    ``loss_value``, ``pred_value``, ``target_value``, their maxima and ``td_error``).

    Args:
        loss: the learner's ``DDPGLoss`` (its parameters and targets are used in place).
        actor, critic: the :class:`DDPGActor` and :class:`DDPGCritic` inside it.
        gamma: the discount of the TD(0) target.
    """

    critic_name = "value_network"  # the critic's name in the TorchRL loss (its parameters)

    def __init__(self, loss, actor: DDPGActor, critic: DDPGCritic, gamma: float):
        self.gamma = float(gamma)
        self.max_rate = float(critic.max_rate)
        self.actor_features, self.critic_features = actor.features, critic.features
        self.same_features = actor.features.kind == critic.features.kind
        self.actor = _tensors(loss.actor_network_params, ACTOR_KEYS)
        self.critic = _tensors(getattr(loss, f"{self.critic_name}_params"), CRITIC_KEYS)
        self.target_actor = _tensors(loss.target_actor_network_params, ACTOR_KEYS)
        self.target_critic = _tensors(getattr(loss, f"target_{self.critic_name}_params"),
                                      CRITIC_KEYS)

    def _features(self, state: torch.Tensor):
        actor = self.actor_features(state)
        return actor, actor if self.same_features else self.critic_features(state)

    def __call__(self, batch: TensorDictBase, applied=None) -> TensorDict:
        # applied (the terms this step back-propagates) changes nothing: DDPG applies both
        m = self.max_rate
        state, action, reward, terminated = _transitions(batch)
        f_actor, f_critic = self._features(state)
        with torch.no_grad():
            next_actor, next_critic = self._features(batch.get(("next", "observation")))
            next_q = _critic(next_critic, _actor(next_actor, self.target_actor, m),
                             self.target_critic, m)
            target = (reward + discount(batch, self.gamma) * (~terminated).to(reward.dtype)
                      * next_q).squeeze(-1)
        w2, w3, b3 = self.critic[2], self.critic[4], self.critic[5]
        weights = batch.get(WEIGHT_KEY, None)
        # Q(s, a) as the critic computes it; Q(s, mu(s)) shares its second layer's state part
        pre_second = _critic_pre_second(f_critic, action, self.critic, m)
        pred = F.linear(torch.relu(pre_second), w3, b3).squeeze(-1)
        if weights is None:
            loss_value = F.mse_loss(pred, target)
        else:
            loss_value = _mean((pred - target).pow(2), weights)
        pre = _actor_preactivation(f_actor, self.actor)
        mu = m * torch.tanh(pre)
        h2_mu = torch.relu(_at_action(pre_second, action, mu, w2[:, -1], m))
        loss_actor = -_mean(F.linear(h2_mu, w3.detach(), b3.detach()).squeeze(-1), weights)
        with torch.no_grad():
            pred_d = pred.detach()
            td_error = (pred_d - target).pow(2)
        _write_priority(batch, weights, td_error)
        return TensorDict(
            {"loss_actor": loss_actor, "loss_value": loss_value, "pred_value": pred_d,
             "pred_value_max": pred_d.max(), "target_value": target,
             "target_value_max": target.max(), "td_error": td_error, PREACTIVATION: pre},
            batch_size=[],
        )


def fused_ddpg_losses(loss, actor, critic, gamma: float) -> FusedDDPGLosses | None:
    """The fused losses of a ``DDPGLoss`` with the paper's networks, or None when the loss or
    networks are of another kind (then ``DDPGLoss`` itself computes the losses)."""
    from torchrl.objectives import DDPGLoss

    if type(loss) is not DDPGLoss or not _paper_networks(loss, actor, critic):
        return None
    return FusedDDPGLosses(loss, actor, critic, gamma)


def _paper_critic(critic) -> bool:
    """The critic these losses are written for: the paper's, without norm layers."""
    return (type(critic) is DDPGCritic and critic.norm == "none"
            and critic.second.in_features == critic.first.out_features + 1)


def _paper_networks(loss, actor, critic) -> bool:
    from torchrl.objectives.value import TD0Estimator

    return (isinstance(loss.value_estimator, TD0Estimator)
            and type(actor) is DDPGActor and _paper_critic(critic)
            and loss.loss_function == "l2" and loss.reduction == "mean"
            and len(actor.body) == 4)


def _twin_critic(features: torch.Tensor, action: torch.Tensor, w: list[torch.Tensor],
                 max_rate: float) -> torch.Tensor:
    """Both critics (parameters stacked on a leading dim) at once: [critics, B, 1]."""
    x = features.expand(w[0].shape[0], *features.shape)
    h = torch.relu(torch.baddbmm(w[1].unsqueeze(1), x, w[0].transpose(1, 2)))
    xa = torch.cat((h, (action / max_rate).expand(h.shape[0], *action.shape)), -1)
    h = torch.relu(torch.baddbmm(w[3].unsqueeze(1), xa, w[2].transpose(1, 2)))
    return torch.baddbmm(w[5].unsqueeze(1), h, w[4].transpose(1, 2))


def _twin_critic_shared(features: torch.Tensor, action: torch.Tensor, w: list[torch.Tensor],
                        max_rate: float):
    """Both critics on the replay pairs (s, a): (their values [critics, B], ``q_at``), where
    ``q_at(new_action)`` gives both critics' values at (s, new_action) [critics, B] from the
    state part of this pass, with the critics' parameters detached (an actor's loss)."""
    w1, b1, w2, b2, w3, b3 = w
    x = features.expand(w1.shape[0], *features.shape)
    h1 = torch.relu(torch.baddbmm(b1.unsqueeze(1), x, w1.transpose(1, 2)))
    # The state part of the second layer, sliced out of W2: the whole batched layer's weight
    # gradient would come out transposed and be copied into W2's layout, which measured no
    # faster here (unlike F.linear's, in the one-critic case).
    state_part = torch.bmm(h1, w2[:, :, :-1].transpose(1, 2))  # [critics, B, hidden]
    action_weight = w2[:, :, -1].unsqueeze(1)  # [critics, 1, hidden]
    h2 = torch.relu(state_part + b2.unsqueeze(1) + (action / max_rate) * action_weight)
    values = torch.baddbmm(b3.unsqueeze(1), h2, w3.transpose(1, 2)).squeeze(-1)

    def q_at(new_action: torch.Tensor) -> torch.Tensor:
        h2_new = torch.relu(state_part.detach() + b2.detach().unsqueeze(1)
                            + (new_action / max_rate) * action_weight.detach())
        return torch.baddbmm(b3.detach().unsqueeze(1), h2_new,
                             w3.detach().transpose(1, 2)).squeeze(-1)

    return values, q_at


class FusedTD3Losses(FusedDDPGLosses):
    """``losses(batch)`` -> the TensorDict ``TD3Loss`` returns (``loss_actor``,
    ``loss_qvalue``, ``state_action_value_actor``, ``next_state_value``, ``pred_value``,
    ``target_value``; under prioritised replay the priority ``TD3Loss`` writes into the batch
    is written too). The target smoothing noise is drawn as ``TD3Loss`` draws
    it (one ``randn_like`` of the action), so a seeded step gives the same values."""

    critic_name = "qvalue_network"  # TD3Loss names its twin critics so

    def __init__(self, loss, actor: DDPGActor, critic: DDPGCritic, gamma: float):
        super().__init__(loss, actor, critic, gamma)
        self.policy_noise, self.noise_clip = float(loss.policy_noise), float(loss.noise_clip)
        self.min_action, self.max_action = loss.min_action, loss.max_action

    def __call__(self, batch: TensorDictBase, applied=None) -> TensorDict:
        """``applied``: the terms this step back-propagates (None: all). Without
        ``loss_actor`` among them (a critic-only step of the delayed actor) the actor's pass
        is left out, and so are its entries (``loss_actor``, ``state_action_value_actor``,
        the pre-activation); the critics' values and gradients are the same."""
        m = self.max_rate
        with_actor = applied is None or "loss_actor" in applied
        state, action, reward, terminated = _transitions(batch)
        f_actor, f_critic = self._features(state)
        if with_actor:
            pre = _actor_preactivation(f_actor, self.actor)
            mu = m * torch.tanh(pre)
        noise = (torch.randn_like(action) * self.policy_noise).clamp(-self.noise_clip,
                                                                       self.noise_clip)
        with torch.no_grad():
            next_actor, next_critic = self._features(batch.get(("next", "observation")))
            next_action = (_actor(next_actor, self.target_actor, m) + noise).clamp(
                self.min_action, self.max_action)
            next_q = _twin_critic(next_critic, next_action, self.target_critic, m)
            next_value = next_q.squeeze(-1).min(0)[0]
            gamma = discount(batch, self.gamma, flat=True)
            target = (reward.squeeze(-1)
                      + gamma * (~terminated.squeeze(-1)).to(reward.dtype) * next_value)
        weights = batch.get(WEIGHT_KEY, None)
        pred, q_at = _twin_critic_shared(f_critic, action, self.critic, m)
        squared = (pred - target).pow(2)
        loss_qvalue = _mean(squared.sum(0), weights)
        pred_d = pred.detach()
        _write_priority(batch, weights, squared.detach().max(0)[0])
        out = {"loss_qvalue": loss_qvalue, "next_state_value": next_value,
               "pred_value": pred_d, "target_value": target}
        if with_actor:
            q_mu = q_at(mu)
            out.update(loss_actor=-_mean(q_mu[0], weights),
                       state_action_value_actor=q_mu.detach(), **{PREACTIVATION: pre})
        return TensorDict(out, batch_size=[])


def fused_td3_losses(loss, actor, critic, gamma: float) -> FusedTD3Losses | None:
    """The fused losses of a ``TD3Loss`` with the paper's networks and two critics, or None
    (then ``TD3Loss`` itself computes the losses)."""
    from torchrl.objectives import TD3Loss

    if type(loss) is not TD3Loss or not _paper_networks(loss, actor, critic):
        return None
    if loss.num_qvalue_nets != 2:
        return None
    return FusedTD3Losses(loss, actor, critic, gamma)


class FusedSACLosses(FusedDDPGLosses):
    """``losses(batch)`` -> the TensorDict ``SACLoss`` returns (``loss_actor``,
    ``loss_qvalue``, ``loss_alpha``, ``alpha``, ``entropy``; under prioritised replay the
    priority is written, as for TD3). The actor is a :class:`shiprl.models.GaussianActor`
    under TanhNormal with bounds +-max_rate; the next actions come from the current actor
    (SAC has no target actor), the target is the smaller of the target critics minus alpha
    times the next action's log probability."""

    critic_name = "qvalue_network"

    def __init__(self, loss, actor: GaussianActor, critic: DDPGCritic, gamma: float):
        self.loss = loss  # alpha (log_alpha, its clamp) and the target entropy are read live
        self.gamma = float(gamma)
        self.max_rate = float(critic.max_rate)
        self.min_scale = float(actor.min_scale)
        self.actor_features, self.critic_features = actor.features, critic.features
        self.same_features = actor.features.kind == critic.features.kind
        self.actor = _tensors(loss.actor_network_params, ACTOR_KEYS, ("module", "0", "module"))
        self.critic = _tensors(loss.qvalue_network_params, CRITIC_KEYS)
        self.target_critic = _tensors(loss.target_qvalue_network_params, CRITIC_KEYS)

    def _sample(self, features: torch.Tensor):
        """(action in rad/s, its log probability [B], the location): TanhNormal's
        ``rsample_and_log_prob`` with loc, softplus(.) + min_scale from the actor."""
        loc, raw_scale = _actor_preactivation(features, self.actor).chunk(2, -1)
        scale = F.softplus(raw_scale) + self.min_scale
        noise = torch.empty_like(loc).normal_()  # what Normal.rsample draws
        pre = loc + scale * noise
        action = self.max_rate * safetanh_noeps(pre)
        # log N(pre; loc, scale) - log |d action / d pre|, the tanh's and the scaling's
        log_prob = (-0.5 * noise.pow(2) - scale.log() - _HALF_LOG_2PI
                    - 2.0 * (_LOG_2 - pre - F.softplus(-2.0 * pre)) - math.log(self.max_rate))
        return action, log_prob.sum(-1), loc

    def __call__(self, batch: TensorDictBase, applied=None) -> TensorDict:
        # applied changes nothing: SAC applies every term at every step
        m = self.max_rate
        state, action, reward, terminated = _transitions(batch)
        alpha = self.loss._alpha  # exp(log_alpha), detached (and clamped as SACLoss does)
        with torch.no_grad():  # SACLoss draws the next actions' noise first
            next_actor, next_critic = self._features(batch.get(("next", "observation")))
            next_action, next_log_prob, _ = self._sample(next_actor)
            next_q = _twin_critic(next_critic, next_action, self.target_critic, m).squeeze(-1)
            next_value = (next_q - alpha * next_log_prob).min(0)[0]
            gamma = discount(batch, self.gamma, flat=True)
            target = (reward.squeeze(-1)
                      + gamma * (~terminated.squeeze(-1)).to(reward.dtype) * next_value)
        f_actor, f_critic = self._features(state)
        weights = batch.get(WEIGHT_KEY, None)
        pred, q_at = _twin_critic_shared(f_critic, action, self.critic, m)
        loss_qvalue = _mean((pred - target).pow(2).sum(0), weights)
        policy_action, log_prob, loc = self._sample(f_actor)
        loss_actor = _mean(alpha * log_prob - q_at(policy_action).min(0)[0], weights)
        log_prob = log_prob.detach()
        loss_alpha = _mean(-self.loss.log_alpha * (log_prob + self.loss.target_entropy),
                           weights)
        _write_priority(batch, weights, (pred - target).detach().abs().max(0)[0])
        return TensorDict(
            {"loss_actor": loss_actor, "loss_qvalue": loss_qvalue, "loss_alpha": loss_alpha,
             "alpha": alpha, "entropy": -log_prob.mean(), PREACTIVATION: loc},
            batch_size=[],
        )


def fused_sac_losses(loss, actor, critic, gamma: float) -> FusedSACLosses | None:
    """The fused losses of a ``SACLoss`` (version 2, two critics, squared error, mean
    reduction) with the paper's critics and a :class:`GaussianActor` under TanhNormal, or
    None (then ``SACLoss`` itself computes the losses)."""
    from torchrl.modules import TanhNormal
    from torchrl.objectives import SACLoss
    from torchrl.objectives.value import TD0Estimator

    if type(loss) is not SACLoss or type(actor) is not GaussianActor:
        return None
    if not _paper_critic(critic):
        return None
    if (loss._version != 2 or loss.num_qvalue_nets != 2 or loss.loss_function != "l2"
            or loss.reduction != "mean" or loss.skip_done_states
            or not isinstance(loss.value_estimator, TD0Estimator) or len(actor.body) != 4):
        return None
    head = loss.actor_network.module[-1]  # the probabilistic module: its distribution
    kwargs = head.distribution_kwargs
    if (head.distribution_class is not TanhNormal or kwargs.get("tanh_loc", False)
            or not kwargs.get("safe_tanh", True)
            or (kwargs.get("low"), kwargs.get("high")) != (-actor.max_rate, actor.max_rate)):
        return None
    return FusedSACLosses(loss, actor, critic, gamma)


class FusedNAFLosses:
    """``losses(batch)`` -> the TensorDict ``NAFLoss`` returns (``loss_value``, with
    ``mu_bound`` also ``loss_mu_bound``, and the means ``pred_value``, ``target_value``,
    ``state_value``, ``td_error``; under prioritised replay the priority ``NAFLoss`` writes
    into the batch is written too).

    Args:
        loss: the learner's ``NAFLoss`` (its parameters and targets are used in place).
        net: the :class:`shiprl.models.NAFNetwork` inside it.
    """

    HEADS = ("value_head", "mu_head", "log_diag_head")

    def __init__(self, loss, net: NAFNetwork):
        self.features = net.features
        self.max_rate, self.log_diag_clamp = float(net.max_rate), float(net.log_diag_clamp)
        self.net = net  # its mu_squash: the parabola's centre and the state's value
        self.gamma = loss.value_estimator.gamma  # the estimator's own (a float32 tensor)
        self.mu_bound, self.mu_bound_coef = loss.mu_bound, loss.mu_bound_coef
        body = [i for i, layer in enumerate(net.body) if isinstance(layer, torch.nn.Linear)]
        self.layers = len(body)  # the body's linear layers, then the heads, in self.params
        names = [f"body.{i}.{kind}" for i in body for kind in ("weight", "bias")]
        names += [f"{head}.{kind}" for head in self.HEADS for kind in ("weight", "bias")]
        prefix = ("module", "net")
        self.params = _tensors(loss.q_network_params, names, prefix)
        self.target = _tensors(loss.target_q_network_params, names, prefix)

    def _body(self, state: torch.Tensor, w: list[torch.Tensor]) -> torch.Tensor:
        h = self.features(state)
        for i in range(self.layers):
            h = torch.relu(F.linear(h, w[2 * i], w[2 * i + 1]))
        return h

    def _head(self, h: torch.Tensor, w: list[torch.Tensor], head: int) -> torch.Tensor:
        at = 2 * (self.layers + head)
        return F.linear(h, w[at], w[at + 1])

    def _clipped_value(self, h: torch.Tensor, w: list[torch.Tensor],
                       value: torch.Tensor) -> torch.Tensor:
        """NAFNetwork.heads' value with ``clip``: V - 1/2 P (clip(mu) - mu)^2, in its order."""
        log_diag = self._head(h, w, 2).clamp(-self.log_diag_clamp, self.log_diag_clamp)
        mu_preact = self._head(h, w, 1)
        return value_within_bound(value, mu_preact, torch.exp(log_diag).unsqueeze(-1))

    def __call__(self, batch: TensorDictBase, applied=None) -> TensorDict:
        # applied changes nothing: NAF's one loss applies at every step
        state, action, reward, terminated = _transitions(batch)
        with torch.no_grad():  # y = r + gamma (1 - terminated) V'(s'), TorchRL's TD(0) form
            next_h = self._body(batch.get(("next", "observation")), self.target)
            next_value = self._head(next_h, self.target, 0)
            if self.net.mu_squash == "clip":  # V' at the best action within the bound
                next_value = self._clipped_value(next_h, self.target, next_value)
            not_terminated = (~terminated).int()
            gamma = discount(batch, self.gamma)
            target = (reward + gamma * not_terminated * next_value).squeeze(-1)
        h = self._body(state, self.params)
        # the heads in NAFNetwork.raw_heads' order: the gradients reaching h are summed in
        # the same order, so they match bit for bit
        log_diag = self._head(h, self.params, 2).clamp(-self.log_diag_clamp,
                                                       self.log_diag_clamp)
        value, mu_preact = self._head(h, self.params, 0), self._head(h, self.params, 1)
        lower = torch.exp(log_diag).unsqueeze(-1)
        q = value - 0.5 * advantage_quadratic(action / self.max_rate
                                              - self.net.centre(mu_preact), lower)
        if self.net.mu_squash == "clip":
            value = value_within_bound(value, mu_preact, lower)
        pred = q.squeeze(-1)
        weights = batch.get(WEIGHT_KEY, None)
        loss = _mean(F.mse_loss(pred, target, reduction="none"), weights)
        td_error = (pred - target).detach().pow(2)
        _write_priority(batch, weights, td_error)
        extra = {}
        if self.mu_bound is not None:
            extra["loss_mu_bound"] = saturation_penalty(mu_preact, self.mu_bound,
                                                        self.mu_bound_coef)
        return TensorDict(
            {**extra, "loss_value": loss, "pred_value": pred.detach().mean(),
             "target_value": target.mean(), "state_value": value.detach().mean(),
             "td_error": td_error.mean()},
            batch_size=[],
        )


def fused_naf_losses(loss, net) -> FusedNAFLosses | None:
    """The fused losses of a :class:`shiprl.objectives.NAFLoss` (squared error, mean
    reduction, target parameters, TD(0)) on a :class:`shiprl.models.NAFNetwork`, or None
    (then ``NAFLoss`` itself computes the losses)."""
    from torchrl.objectives.value import TD0Estimator

    from shiprl.objectives import NAFLoss

    if type(loss) is not NAFLoss or type(net) is not NAFNetwork:
        return None
    module = loss.q_network.module
    if type(module) is not NAFQValue or module.net is not net:
        return None
    if (loss.loss_function != "l2" or loss.reduction != "mean" or not loss.delay_value
            or type(loss.value_estimator) is not TD0Estimator):
        return None
    return FusedNAFLosses(loss, net)
