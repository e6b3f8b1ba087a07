"""Networks of the paper's sizes: the DDPG actor and critic, and the NAF network.

Every network takes the raw observation (x, y, theta, theta_dot in SI units, then the ground
velocity and the gates when the task has a current or a course:
:func:`shiprl.envs.task.observation_layout`) and normalises it itself
(:class:`StateFeatures`), so an exported policy needs nothing but torch. Actions are
handled in normalised units inside the networks (a / max_rate in [-1, 1]); the actor's output
is scaled back to rad/s.
"""

from __future__ import annotations

import torch
from torch import nn

from shiprl.envs.dynamics import ShipParams
from shiprl.envs.task import over_ground_heading

FEATURES = ("state", "gate", "cog", "wall")

#: m: the length over which the ``"wall"`` features fall by e: a ship 25 m from a wall reads
#: 0.61, at 50 m 0.37, at 100 m 0.14, where (x, y) scaled to [-1, 1] moves by 0.05 per 25 m
WALL_SCALE = 50.0


class StateFeatures(nn.Module):
    """Raw observation -> normalised features.

    ``"state"``: (x, y) scaled to [-1, 1], sin and cos of the heading (no jump at +-pi), and
    theta_dot / max_rate: the paper's state, normalised; with a current, the ground velocity
    / V; with a course, the ends of the target gate and the next one scaled like (x, y).
    ``"gate"`` adds the heading error towards the (target) gate centre (as sin, cos) and the
    distance to it, which makes the task easier to learn from random starts; with a current
    also the error of the ground track (the direction of (u, v)) towards it. ``"cog"`` is
    ``"gate"`` and, with a current, the error of the heading the course-over-ground pursuit
    steers (:func:`shiprl.envs.task.over_ground_heading`: the current estimated
    and compensated), as sin, cos; without a current it is ``"gate"``. ``"wall"`` is
    ``"gate"`` and the nearness of each wall, ``exp(-distance / WALL_SCALE)`` for the west,
    east, south and north walls: the starts that some controller saves and the learners lose
    lie 20-30 m from a wall, heading out (docs/results.md, "How close to the attainable"), where
    whether a hard turn still clears the wall turns on a few metres that the scaled (x, y)
    barely tell apart.
    """

    def __init__(self, params: ShipParams, kind: str = "state"):
        super().__init__()
        if kind not in FEATURES:
            raise ValueError(f"features={kind!r} is invalid: expected one of {FEATURES}")
        self.kind = kind
        self.use_gate = kind in ("gate", "cog", "wall")
        self.use_wall = kind == "wall"
        self.use_current = params.has_current
        self.use_cog = kind == "cog" and params.has_current
        self.dt = params.dt
        self.use_course = params.has_course
        self.half = params.field_size / 2
        self.field = params.field_size
        self.wall_scale = WALL_SCALE
        self.max_rate = params.max_rate
        self.speed = params.speed
        self.gate_x, self.gate_y = params.gate_centre
        self.gates_at = 6 if self.use_current else 4  # where the gates start in the layout
        self.out_features = (5 + 2 * self.use_current + 8 * self.use_course
                             + (3 + 2 * self.use_current) * self.use_gate + 2 * self.use_cog
                             + 4 * self.use_wall)

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        x, y, theta, rate = state[..., 0], state[..., 1], state[..., 2], state[..., 3]
        feats = [
            x / self.half - 1.0,
            y / self.half - 1.0,
            torch.sin(theta),
            torch.cos(theta),
            rate / self.max_rate,
        ]
        if self.use_current:
            feats += [state[..., 4] / self.speed, state[..., 5] / self.speed]
        gate_x, gate_y = torch.full_like(x, self.gate_x), torch.full_like(y, self.gate_y)
        if self.use_course:
            gates = state[..., self.gates_at:self.gates_at + 8]
            feats += list((gates / self.half - 1.0).unbind(-1))
            gate_x = 0.5 * (gates[..., 0] + gates[..., 2])
            gate_y = 0.5 * (gates[..., 1] + gates[..., 3])
        if self.use_gate:
            dx, dy = gate_x - x, gate_y - y
            bearing = torch.atan2(dx, dy)
            error = bearing - theta
            distance = torch.sqrt(dx * dx + dy * dy) / (2 * self.half)
            feats += [torch.sin(error), torch.cos(error), distance]
            if self.use_current:
                track = bearing - torch.atan2(state[..., 4], state[..., 5])
                feats += [torch.sin(track), torch.cos(track)]
            if self.use_cog:
                wanted = over_ground_heading(dx, dy, state, self.speed, self.dt) - theta
                feats += [torch.sin(wanted), torch.cos(wanted)]
        if self.use_wall:
            for distance in [x, self.field - x, y, self.field - y]:
                feats.append(torch.exp(-distance / self.wall_scale))
        return torch.stack(feats, -1)


def _mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for n_in, n_out in zip(sizes[:-1], sizes[1:], strict=True):
        layers += [nn.Linear(n_in, n_out), nn.ReLU()]
    return nn.Sequential(*layers)


def _small_uniform(layer: nn.Linear, bound: float) -> nn.Linear:
    nn.init.uniform_(layer.weight, -bound, bound)
    nn.init.uniform_(layer.bias, -bound, bound)
    return layer


class DDPGActor(nn.Module):
    """mu(s): 2 x 200 ReLU, tanh output scaled to the rate bound (rad/s)."""

    def __init__(self, params: ShipParams, hidden=(200, 200), features: str = "state",
                 final_init: float = 3e-3):
        super().__init__()
        self.features = StateFeatures(params, features)
        self.body = _mlp([self.features.out_features, *hidden])
        self.head = _small_uniform(nn.Linear(hidden[-1], 1), final_init)
        self.max_rate = params.max_rate

    def preactivation(self, state: torch.Tensor) -> torch.Tensor:
        """What the tanh of the output takes, [..., 1] (``algo.actor_bound`` bounds it)."""
        return self.head(self.body(self.features(state)))

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        return self.max_rate * torch.tanh(self.preactivation(state))


class GaussianActor(nn.Module):
    """SAC's actor body: 2 x 200 ReLU with heads for the location and scale of a Gaussian in
    the pre-tanh space of the normalised action. ``TanhNormal`` with bounds +-max_rate turns
    it into a rate in rad/s; its deterministic action is ``max_rate * tanh(loc)``
    (:class:`GaussianActorMean`, the exported greedy policy)."""

    def __init__(self, params: ShipParams, hidden=(200, 200), features: str = "state",
                 final_init: float = 3e-3, min_scale: float = 1e-4):
        super().__init__()
        self.features = StateFeatures(params, features)
        self.body = _mlp([self.features.out_features, *hidden])
        self.head = _small_uniform(nn.Linear(hidden[-1], 2), final_init)
        self.max_rate = params.max_rate
        self.min_scale = min_scale

    def forward(self, state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(loc, scale), each [..., 1]; scale = softplus(.) + min_scale is positive."""
        loc, raw_scale = self.head(self.body(self.features(state))).chunk(2, -1)
        return loc, nn.functional.softplus(raw_scale) + self.min_scale


class GaussianActorMean(nn.Module):
    """The deterministic (greedy) action of a :class:`GaussianActor` in rad/s: the tanh of
    its location, scaled to the rate bound (shares the actor's parameters)."""

    def __init__(self, actor: GaussianActor):
        super().__init__()
        self.actor = actor

    def preactivation(self, state: torch.Tensor) -> torch.Tensor:
        """The Gaussian's location, which the tanh of the greedy action takes, [..., 1]."""
        return self.actor(state)[0]

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        return self.actor.max_rate * torch.tanh(self.preactivation(state))


#: the critic's normalisation of its hidden layers (``algo.critic_norm``)
CRITIC_NORMS = ("none", "layer")


class DDPGCritic(nn.Module):
    """Q(s, a): 400 then 300 ReLU; the (normalised) action enters at the second hidden layer.

    ``norm="layer"`` puts a ``LayerNorm`` (with its gain and bias) on each hidden layer's
    pre-activation, before the ReLU, as the critics of RLPD and BRO have it; ``"none"`` is
    the paper's critic, whose parameters and names are unchanged."""

    def __init__(self, params: ShipParams, hidden=(400, 300), features: str = "state",
                 final_init: float = 3e-4, norm: str = "none"):
        super().__init__()
        if norm not in CRITIC_NORMS:
            raise ValueError(f"critic norm {norm!r}: expected one of {CRITIC_NORMS}")
        self.features = StateFeatures(params, features)
        self.first = nn.Linear(self.features.out_features, hidden[0])
        self.second = nn.Linear(hidden[0] + 1, hidden[1])
        self.head = _small_uniform(nn.Linear(hidden[1], 1), final_init)
        self.max_rate = params.max_rate
        self.norm = norm
        if norm == "layer":
            self.first_norm = nn.LayerNorm(hidden[0])
            self.second_norm = nn.LayerNorm(hidden[1])

    def forward(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        h = self.first(self.features(state))
        if self.norm == "layer":
            h = self.first_norm(h)
        h = self.second(torch.cat((torch.relu(h), action / self.max_rate), -1))
        if self.norm == "layer":
            h = self.second_norm(h)
        return self.head(torch.relu(h))


MU_SQUASHES = ("tanh", "clip")


class NAFNetwork(nn.Module):
    """One Q network with heads V(s), mu(s) and the log-diagonal of L(s).

    Q(s, a) = V(s) - 1/2 (a - mu)^T P (a - mu), P = L L^T, with L lower-triangular with exp
    on its diagonal; a and mu in normalised units. The action is one-dimensional here, so
    L is 1 x 1 and P = exp(2 * log_diag); the log-diagonal is clamped to
    [-log_diag_clamp, log_diag_clamp] so P cannot blow up.

    ``mu_squash`` says how mu's head keeps the greedy action within the rate bound:

    - ``"tanh"`` (Gu et al.'s form): mu = tanh(head). Where the best action is at the bound,
      the head can grow until tanh saturates and its gradient is gone for good (a greedy
      policy stuck at one bound everywhere: docs/training.md, "Saturated tanh outputs").
    - ``"clip"``: mu = the head itself, unbounded, and the greedy action is clip(mu, -1, 1).
      With one action dimension Q is a concave parabola in a, so that clipped mu is exactly
      the best action within the bound, and the state's value, the target's V(s'), is Q at
      it: V - 1/2 P (clip(mu) - mu)^2 (at mu itself where mu is within the bound). The
      gradient of Q with respect to the head, P (a - mu), never vanishes.
    """

    def __init__(self, params: ShipParams, hidden=(200, 200), features: str = "state",
                 final_init: float = 3e-4, log_diag_clamp: float = 5.0,
                 mu_squash: str = "tanh"):
        super().__init__()
        if mu_squash not in MU_SQUASHES:
            raise ValueError(f"mu_squash={mu_squash!r} is invalid: expected one of "
                             f"{MU_SQUASHES}")
        self.features = StateFeatures(params, features)
        self.body = _mlp([self.features.out_features, *hidden])
        self.value_head = _small_uniform(nn.Linear(hidden[-1], 1), final_init)
        self.mu_head = _small_uniform(nn.Linear(hidden[-1], 1), final_init)
        self.log_diag_head = _small_uniform(nn.Linear(hidden[-1], 1), final_init)
        self.max_rate = params.max_rate
        self.log_diag_clamp = log_diag_clamp
        self.mu_squash = mu_squash

    def raw_heads(self, state: torch.Tensor):
        """(V [..., 1], mu's pre-activation [..., 1] (the head), L [..., 1, 1])."""
        h = self.body(self.features(state))
        log_diag = self.log_diag_head(h).clamp(-self.log_diag_clamp, self.log_diag_clamp)
        return self.value_head(h), self.mu_head(h), torch.exp(log_diag).unsqueeze(-1)

    def centre(self, mu_preact: torch.Tensor) -> torch.Tensor:
        """The centre of Q's parabola in a, normalised: tanh(head), or the head (clip)."""
        return torch.tanh(mu_preact) if self.mu_squash == "tanh" else mu_preact

    def heads(self, state: torch.Tensor):
        """(the state's value max_a Q(s, a) [..., 1], the greedy action [..., 1] normalised,
        L [..., 1, 1]); with ``clip``, both taken within the rate bound."""
        value, mu_preact, lower = self.raw_heads(state)
        if self.mu_squash == "tanh":
            return value, torch.tanh(mu_preact), lower
        return (value_within_bound(value, mu_preact, lower), mu_preact.clamp(-1.0, 1.0),
                lower)

    def forward(self, state: torch.Tensor, action: torch.Tensor):
        """(Q, the state's value, the greedy action in rad/s, L, mu's pre-activation) for
        state-action pairs."""
        value, mu_preact, lower = self.raw_heads(state)
        mu = self.centre(mu_preact)
        q = value - 0.5 * advantage_quadratic(action / self.max_rate - mu, lower)
        if self.mu_squash == "clip":
            value, mu = value_within_bound(value, mu, lower), mu.clamp(-1.0, 1.0)
        return q, value, mu * self.max_rate, lower, mu_preact


def advantage_quadratic(diff: torch.Tensor, lower: torch.Tensor) -> torch.Tensor:
    """(a - mu)^T P (a - mu) with P = L L^T, batched: diff [..., n], lower [..., n, n]."""
    projected = torch.matmul(lower.transpose(-1, -2), diff.unsqueeze(-1)).squeeze(-1)
    return (projected * projected).sum(-1, keepdim=True)


def value_within_bound(value: torch.Tensor, mu: torch.Tensor, lower: torch.Tensor) -> torch.Tensor:
    """Q at the best action within the bound, clip(mu, -1, 1), for ``mu_squash="clip"``:
    V - 1/2 P (clip(mu) - mu)^2 (V itself where mu lies within the bound)."""
    return value - 0.5 * advantage_quadratic(mu.clamp(-1.0, 1.0) - mu, lower)


class NAFStateValue(nn.Module):
    """V(s) of a NAF network (shares its parameters), for the value estimator's target."""

    def __init__(self, net: NAFNetwork):
        super().__init__()
        self.net = net

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        return self.net.heads(state)[0]


class NAFQValue(nn.Module):
    """Q(s, a), V(s), mu(s) and mu's pre-activation of a NAF network (shares its
    parameters); the loss bounds the pre-activation (``NAFLoss(mu_bound=...)``)."""

    def __init__(self, net: NAFNetwork):
        super().__init__()
        self.net = net

    def forward(self, state: torch.Tensor, action: torch.Tensor):
        q, value, mu, _, mu_preact = self.net(state, action)
        return q, value, mu, mu_preact


class NAFPolicy(nn.Module):
    """The greedy NAF action mu(s) in rad/s (shares the network's parameters)."""

    def __init__(self, net: NAFNetwork):
        super().__init__()
        self.net = net

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        return self.net.heads(state)[1] * self.net.max_rate


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


__all__ = [
    "DDPGActor",
    "DDPGCritic",
    "GaussianActor",
    "GaussianActorMean",
    "NAFNetwork",
    "NAFPolicy",
    "NAFQValue",
    "NAFStateValue",
    "StateFeatures",
    "advantage_quadratic",
    "count_parameters",
    "value_within_bound",
]
