"""The ship-steering domain as pure, batched torch functions: the single source of truth.

Every part of shiprl that simulates the ship (the TorchRL environment, the gymnasium
environment, the baselines, evaluation) calls :func:`transition`. Units are SI throughout:
metres, radians, rad/s. Heading is measured from north (+y) towards east (+x).

The equations are the paper's equation (1), one Euler step per call, no sub-steps::

    x'         = x + D V sin(theta)
    y'         = y + D V cos(theta)
    theta'     = wrap(theta + D theta_dot)
    theta_dot' = theta_dot + D (r - theta_dot) / T

and the reward is equation (2), ``exp(-(angle / pi)^2)`` with ``angle`` the heading error
towards the gate centre, evaluated on the state after the step.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import NamedTuple

import torch

__all__ = [
    "ShipParams",
    "StepResult",
    "wrap_angle",
    "clip_action",
    "euler_step",
    "crosses_segment",
    "outside_field",
    "gate_bearing_error",
    "paper_reward",
    "transition",
]


@dataclass(frozen=True)
class ShipParams:
    """Physical and task constants, with the paper's values (Table I) as defaults.

    All values are validated on construction; a bad one raises ``ValueError`` naming the
    parameter, its value and what is allowed.
    """

    time_constant: float = 5.0  # T, s: first-order lag of the turning rate
    speed: float = 3.0  # V, m/s: constant forward speed
    dt: float = 0.2  # D, s: sampling interval (one env step)
    field_size: float = 1000.0  # the field is [0, field_size]^2 metres
    gate_start: tuple[float, float] = (850.0, 900.0)  # one end of the gate segment, m
    gate_end: tuple[float, float] = (950.0, 900.0)  # the other end, m
    max_rate: float = math.pi / 12  # bound on the desired turning rate |r|, rad/s
    max_steps: int = 5000  # time limit in steps (5000 x 0.2 s = 1000 s); a truncation

    def __post_init__(self) -> None:
        object.__setattr__(self, "gate_start", tuple(float(v) for v in self.gate_start))
        object.__setattr__(self, "gate_end", tuple(float(v) for v in self.gate_end))
        _require_positive("time_constant", self.time_constant, "seconds")
        _require_positive("speed", self.speed, "m/s")
        _require_positive("dt", self.dt, "seconds")
        _require_positive("field_size", self.field_size, "metres")
        _require_positive("max_rate", self.max_rate, "rad/s")
        if isinstance(self.max_steps, bool) or int(self.max_steps) != self.max_steps:
            raise ValueError(
                f"max_steps={self.max_steps!r} is invalid: expected a positive integer"
            )
        if self.max_steps < 1:
            raise ValueError(f"max_steps={self.max_steps} is invalid: expected an integer >= 1")
        for name in ("gate_start", "gate_end"):
            point = getattr(self, name)
            if len(point) != 2 or not all(0.0 <= v <= self.field_size for v in point):
                raise ValueError(
                    f"{name}={point} is invalid: expected a point (x, y) inside the field "
                    f"[0, {self.field_size}]^2"
                )
        if self.gate_start == self.gate_end:
            raise ValueError(
                f"gate_start={self.gate_start} and gate_end={self.gate_end} are invalid: "
                "the gate must have two distinct ends"
            )

    @property
    def gate_centre(self) -> tuple[float, float]:
        (ax, ay), (bx, by) = self.gate_start, self.gate_end
        return (0.5 * (ax + bx), 0.5 * (ay + by))

    def to_dict(self) -> dict:
        return asdict(self)


def _require_positive(name: str, value: float, unit: str) -> None:
    if not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name}={value!r} is invalid: expected a finite number > 0 ({unit})")


class StepResult(NamedTuple):
    """What one step of the domain produces, all batched like the input state."""

    next_state: torch.Tensor  # [..., 4] (x, y, theta, theta_dot) after the step
    gate_passed: torch.Tensor  # [...] bool: the step's path segment met the gate
    out_of_bounds: torch.Tensor  # [...] bool: left the field (and did not pass the gate)
    paper_reward: torch.Tensor  # [...] equation (2) on the state after the step


def wrap_angle(angle: torch.Tensor) -> torch.Tensor:
    """Wrap angles to [-pi, pi)."""
    return torch.remainder(angle + math.pi, 2.0 * math.pi) - math.pi


def clip_action(action: torch.Tensor, params: ShipParams) -> torch.Tensor:
    """Clip the desired turning rate to the bound; a non-finite action is an error."""
    if not bool(torch.isfinite(action).all()):
        bad = action[~torch.isfinite(action)].flatten()[:5].tolist()
        raise ValueError(
            f"action contains non-finite values {bad}: expected finite turning rates in rad/s "
            f"(out-of-range values are clipped to +-{params.max_rate:.6f})"
        )
    return action.clamp(-params.max_rate, params.max_rate)


def euler_step(state: torch.Tensor, rate: torch.Tensor, params: ShipParams) -> torch.Tensor:
    """One Euler step of equation (1). ``rate`` must already be clipped, shape [...]."""
    x, y, theta, theta_dot = state.unbind(-1)
    travel = params.dt * params.speed
    return torch.stack(
        (
            x + travel * torch.sin(theta),
            y + travel * torch.cos(theta),
            wrap_angle(theta + params.dt * theta_dot),
            theta_dot + params.dt * (rate - theta_dot) / params.time_constant,
        ),
        dim=-1,
    )


def _cross(ax, ay, bx, by):
    return ax * by - ay * bx


def crosses_segment(
    start: torch.Tensor, end: torch.Tensor, seg_a: tuple[float, float], seg_b: tuple[float, float]
) -> torch.Tensor:
    """Whether the segments start->end (batched, [..., 2]) and seg_a->seg_b meet, ends included.

    Coordinates are taken relative to ``seg_a`` so float32 keeps its precision near the gate.
    """
    ax, ay = seg_a
    ux, uy = seg_b[0] - ax, seg_b[1] - ay  # gate direction
    px, py = start[..., 0] - ax, start[..., 1] - ay
    qx, qy = end[..., 0] - ax, end[..., 1] - ay
    dx, dy = qx - px, qy - py  # the ship's displacement
    side_p = _cross(ux, uy, px, py)
    side_q = _cross(ux, uy, qx, qy)
    side_a = _cross(dx, dy, -px, -py)  # gate start seen from the path
    side_b = _cross(dx, dy, ux - px, uy - py)  # gate end seen from the path
    proper = (side_p * side_q <= 0) & (side_a * side_b <= 0)
    # Collinear paths: both cross products vanish; then the segments meet iff their
    # projections on the gate direction overlap.
    collinear = (side_p == 0) & (side_q == 0)
    length2 = ux * ux + uy * uy
    tp, tq = (px * ux + py * uy) / length2, (qx * ux + qy * uy) / length2
    overlap = (torch.minimum(tp, tq) <= 1) & (torch.maximum(tp, tq) >= 0)
    return torch.where(collinear, overlap, proper)


def outside_field(position: torch.Tensor, params: ShipParams) -> torch.Tensor:
    """Whether positions [..., 2] lie outside [0, field_size]^2."""
    return ((position < 0) | (position > params.field_size)).any(-1)


def gate_bearing_error(state: torch.Tensor, params: ShipParams) -> torch.Tensor:
    """Heading error towards the gate centre, wrap(bearing - theta), in [-pi, pi)."""
    gx, gy = params.gate_centre
    bearing = torch.atan2(gx - state[..., 0], gy - state[..., 1])
    return wrap_angle(bearing - state[..., 2])


def paper_reward(state: torch.Tensor, params: ShipParams) -> torch.Tensor:
    """Equation (2): exp(-(angle / pi)^2) on the given (post-step) state; in [e^-1, 1]."""
    return torch.exp(-((gate_bearing_error(state, params) / math.pi) ** 2))


def transition(state: torch.Tensor, action: torch.Tensor, params: ShipParams) -> StepResult:
    """Advance ships one step: clip the action, integrate, detect the gate and the walls.

    Args:
        state: [..., 4] (x, y, theta, theta_dot).
        action: [..., 1] or [...] desired turning rate in rad/s (clipped to the bound).
    """
    rate = clip_action(action, params)
    if rate.shape == state.shape[:-1] + (1,):
        rate = rate.squeeze(-1)
    next_state = euler_step(state, rate, params)
    gate_passed = crosses_segment(
        state[..., :2], next_state[..., :2], params.gate_start, params.gate_end
    )
    out_of_bounds = outside_field(next_state[..., :2], params) & ~gate_passed
    return StepResult(next_state, gate_passed, out_of_bounds, paper_reward(next_state, params))
