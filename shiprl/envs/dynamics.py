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

Beyond the paper (SPEC.md, "currents and courses"), :func:`transition` also takes a water
current ``c`` per ship, which adds to the ground velocity (``x' = x + D (V sin(theta) + c_x)``,
likewise y), and a target gate per ship (a course's gate being steered for). With neither
given, it computes exactly the paper's step. Drawing currents and courses, and advancing a
course's target, live in :mod:`shiprl.envs.task`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import NamedTuple

import torch

__all__ = [
    "ShipParams",
    "StepResult",
    "CurrentParams",
    "CourseParams",
    "wrap_angle",
    "wrap_turn",
    "check_action",
    "clip_action",
    "euler_step",
    "crosses_segment",
    "outside_field",
    "ground_velocity",
    "gate_bearing_error",
    "paper_reward",
    "track_reward",
    "span_reward",
    "progress_reward",
    "SHAPED_REWARDS",
    "transition",
]


COURSE_NAMES = ("paper", "slalom", "random", "custom")
# The slalom of SPEC.md: three gates (ax, ay, bx, by) in metres, passed in this order.
SLALOM_GATES = ((300.0, 150.0, 300.0, 250.0), (500.0, 600.0, 600.0, 600.0),
                (850.0, 900.0, 950.0, 900.0))


@dataclass(frozen=True)
class CurrentParams:
    """A water current drawn per episode: speed uniform in [0, max_speed] m/s, direction (where
    the water flows to, measured like the heading) uniform in [-pi, pi). 0 = off."""

    max_speed: float = 0.0  # m/s

    def __post_init__(self) -> None:
        value = self.max_speed
        if isinstance(value, bool) or not isinstance(value, int | float) or not (
            math.isfinite(value) and value >= 0
        ):
            raise ValueError(f"max_speed={value!r} is invalid: expected a finite number >= 0 "
                             "(m/s; 0 = no current)")


@dataclass(frozen=True)
class CourseParams:
    """The gates to pass, in order.

    ``name``: ``paper`` (the single gate of ShipParams, not observed: the paper's task),
    ``slalom`` (:data:`SLALOM_GATES`), ``random`` (``num_gates`` gates of ``gate_length``
    drawn per episode by :func:`shiprl.envs.task.sample_courses`) or ``custom`` (``gates``,
    a list of (ax, ay, bx, by) in metres).
    """

    name: str = "paper"
    gates: tuple = ()  # custom: ((ax, ay, bx, by), ...) in metres
    num_gates: int = 3  # random: gates per course
    gate_length: float = 100.0  # random: length of each gate, m
    min_spacing: float = 250.0  # random: least distance between consecutive gate centres, m
    centre_low: float = 150.0  # random: gate centres uniform in [centre_low, centre_high]^2
    centre_high: float = 850.0

    def __post_init__(self) -> None:
        if self.name not in COURSE_NAMES:
            raise ValueError(f"name={self.name!r} is invalid: expected one of {COURSE_NAMES}")
        if self.name == "slalom":
            object.__setattr__(self, "gates", SLALOM_GATES)
        try:
            gates = tuple(tuple(float(v) for v in gate) for gate in (self.gates or ()))
        except (TypeError, ValueError):
            raise ValueError(f"gates={self.gates!r} is invalid: expected a list of gates "
                             "[ax, ay, bx, by], four numbers each (m)") from None
        object.__setattr__(self, "gates", gates)
        if self.name == "custom":
            if not gates:
                raise ValueError("gates=[] is invalid: a course needs at least one gate "
                                 "(ax, ay, bx, by)")
            for i, gate in enumerate(gates):
                if len(gate) != 4 or not all(math.isfinite(v) for v in gate):
                    raise ValueError(f"gates[{i}]={list(gate)} is invalid: expected four finite "
                                     "numbers ax, ay, bx, by (m)")
                if gate[:2] == gate[2:]:
                    raise ValueError(f"gates[{i}]={list(gate)} is invalid: a gate needs two "
                                     "distinct ends")
                if i and gate == gates[i - 1]:
                    raise ValueError(f"gates[{i}]={list(gate)} is invalid: the same gate as "
                                     f"gates[{i - 1}]; consecutive gates must differ")
        n = self.num_gates
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f"num_gates={n!r} is invalid: expected an integer >= 1")
        for name in ("gate_length", "min_spacing"):
            _require_positive(name, getattr(self, name), "metres")
        if not self.centre_low < self.centre_high:
            raise ValueError(f"centre_low={self.centre_low!r} is invalid: expected a number "
                             f"< centre_high={self.centre_high!r}")

    @property
    def gate_count(self) -> int:
        """Gates per course (the paper's course: its one gate)."""
        return self.num_gates if self.name == "random" else max(1, len(self.gates))

    def check_inside(self, field_size: float) -> None:
        for i, gate in enumerate(self.gates):
            if not all(0.0 <= v <= field_size for v in gate):
                raise ValueError(f"gates[{i}]={list(gate)} is invalid: expected both ends inside "
                                 f"the field [0, {field_size}]^2")
        reach = 0.5 * self.gate_length
        if self.name == "random" and (self.centre_low - reach < 0
                                      or self.centre_high + reach > field_size):
            raise ValueError(f"centre_low={self.centre_low}, centre_high={self.centre_high} are "
                             f"invalid: gates of {self.gate_length} m must fit in the field "
                             f"[0, {field_size}]^2")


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
    max_steps: int = 5000  # time limit in steps per gate (5000 x 0.2 s = 1000 s); a truncation
    current: CurrentParams = field(default_factory=lambda: CurrentParams())  # off by default
    course: CourseParams = field(default_factory=lambda: CourseParams())  # the paper's one gate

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
        if isinstance(self.current, dict):
            object.__setattr__(self, "current", CurrentParams(**self.current))
        if isinstance(self.course, dict):
            object.__setattr__(self, "course", CourseParams(**self.course))
        self.course.check_inside(self.field_size)

    @property
    def has_current(self) -> bool:
        """Whether a water current is drawn (and the ground velocity observed)."""
        return self.current.max_speed > 0

    @property
    def has_course(self) -> bool:
        """Whether the task is a course of gates (observed), not the paper's single gate."""
        return self.course.name != "paper"

    @property
    def num_gates(self) -> int:
        return self.course.gate_count if self.has_course else 1

    @property
    def episode_steps(self) -> int:
        """The episode's time limit: ``max_steps`` per gate of the course."""
        return self.max_steps * self.num_gates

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
    gate_passed: torch.Tensor  # [...] bool: the step's path segment met the (target) gate
    out_of_bounds: torch.Tensor  # [...] bool: left the field (and did not pass the gate)
    paper_reward: torch.Tensor  # [...] equation (2) on the state after the step
    ground_velocity: torch.Tensor | None = None  # [..., 2] displacement / D, with a current
    track_reward: torch.Tensor | None = None  # [...] equation (2) on the ground track (current)
    shaped_reward: torch.Tensor | None = None  # [...] the reward of ``shaped`` (span, progress)


def wrap_angle(angle: torch.Tensor) -> torch.Tensor:
    """Wrap angles to [-pi, pi).

    ``torch.remainder(angle + pi, 2 pi) - pi``, written as eager torch computes that
    remainder (``fmod``, then ``+ 2 pi`` where negative): bit for bit the same values, eager
    or compiled. torch.compile's own CPU lowering of ``remainder`` (a floor division) is about
    3x slower and rounds otherwise beyond one turn (docs/speed.md)."""
    turn = 2.0 * math.pi
    shifted = torch.fmod(angle + math.pi, turn)
    return torch.where(shifted < 0, shifted + turn, shifted) - math.pi


def wrap_turn(angle: torch.Tensor) -> torch.Tensor:
    """Wrap angles within one turn of [-pi, pi) (so in [-3 pi, 3 pi)) to [-pi, pi): the values
    of :func:`wrap_angle` bit for bit, and under ``torch.compile`` without its ``fmod``.

    Every angle the step wraps lies there: the new heading theta + D theta_dot of a heading in
    [-pi, pi) (each start is wrapped, :func:`shiprl.envs.ship_env.validated_starts`), and the
    difference of two angles in [-pi, pi]. Compiled, ``fmod`` is the costliest operation of
    the step (one vectorised ``fmod`` of a million floats takes about as long as a sine and a
    cosine together), and :func:`_wrap_one_turn` runs env.compile 1.2x faster
    (docs/speed.md); eager, one ``fmod`` kernel is cheaper than its selects, so eager torch runs
    :func:`wrap_angle` itself. Compiled, an angle beyond that range is brought only one turn
    closer."""
    if not torch.compiler.is_compiling():
        return wrap_angle(angle)
    return _wrap_one_turn(angle)


def _wrap_one_turn(angle: torch.Tensor) -> torch.Tensor:
    """:func:`wrap_angle` by adding or subtracting one turn. For s = angle + pi in
    [-2 pi, 4 pi), where s is at least one turn from [0, 2 pi), adding or subtracting 2 pi
    once is exact (Sterbenz: |s| and 2 pi within a factor 2), as ``fmod``'s result is, so the
    two agree exactly (a test compares them on both float types, eager and compiled)."""
    turn = 2.0 * math.pi
    shifted = angle + math.pi
    shifted = torch.where(shifted >= turn, shifted - turn,
                          torch.where(shifted <= -turn, shifted + turn, shifted))
    return torch.where(shifted < 0, shifted + turn, shifted) - math.pi


def check_action(action: torch.Tensor, params: ShipParams) -> None:
    """Raise a ValueError naming the non-finite values of ``action`` (one host check)."""
    if not bool(torch.isfinite(action).all()):
        bad = action[~torch.isfinite(action)].flatten()[:5].tolist()
        raise ValueError(
            f"action contains non-finite values {bad}: expected finite turning rates in rad/s "
            f"(out-of-range values are clipped to +-{params.max_rate:.6f})"
        )


def clip_action(action: torch.Tensor, params: ShipParams, check: bool = True) -> torch.Tensor:
    """Clip the desired turning rate to the bound; a non-finite action is an error
    (``check=False`` leaves that check to the caller, e.g. once per collected batch)."""
    if check:
        check_action(action, params)
    return action.clamp(-params.max_rate, params.max_rate)


def euler_step(state: torch.Tensor, rate: torch.Tensor, params: ShipParams,
               current: torch.Tensor | None = None) -> torch.Tensor:
    """One Euler step of equation (1). ``rate`` must already be clipped, shape [...];
    ``current`` [..., 2] (c_x, c_y) in m/s adds to the ground velocity."""
    x, y, theta, theta_dot = state.unbind(-1)
    travel = params.dt * params.speed
    if current is None:
        dx, dy = travel * torch.sin(theta), travel * torch.cos(theta)
    else:
        dx = params.dt * (params.speed * torch.sin(theta) + current[..., 0])
        dy = params.dt * (params.speed * torch.cos(theta) + current[..., 1])
    # Built column by column ([4, ...] then moved last): the same values as stacking on the
    # last dim, but each column is contiguous, so a compiled step (env.compile) reads and
    # writes whole vectors; interleaved (x, y, theta, theta_dot) rows keep torch.compile's
    # CPU code scalar, about 3x slower at a million ships (docs/speed.md).
    return torch.stack(
        (
            x + dx,
            y + dy,
            wrap_turn(theta + params.dt * theta_dot),
            theta_dot + params.dt * (rate - theta_dot) / params.time_constant,
        ),
        dim=0,
    ).movedim(0, -1)


def ground_velocity(theta: torch.Tensor, current: torch.Tensor, params: ShipParams):
    """The velocity over ground [..., 2], V (sin theta, cos theta) + c, in m/s."""
    return torch.stack((params.speed * torch.sin(theta) + current[..., 0],
                        params.speed * torch.cos(theta) + current[..., 1]), -1)


def _cross(ax, ay, bx, by):
    return ax * by - ay * bx


def crosses_segment(start: torch.Tensor, end: torch.Tensor, seg_a, seg_b) -> torch.Tensor:
    """Whether the segments start->end (batched, [..., 2]) and seg_a->seg_b meet, ends included.

    ``seg_a`` and ``seg_b`` are points (x, y), one for all ships, or tensors [..., 2], one per
    ship. Coordinates are taken relative to ``seg_a`` so float32 keeps its precision near the
    gate.
    """
    ax, ay = (seg_a[..., 0], seg_a[..., 1]) if isinstance(seg_a, torch.Tensor) else seg_a
    bx, by = (seg_b[..., 0], seg_b[..., 1]) if isinstance(seg_b, torch.Tensor) else seg_b
    ux, uy = bx - ax, by - ay  # gate direction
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


def _gate_bearing(state: torch.Tensor, params: ShipParams,
                  gate: torch.Tensor | None = None) -> torch.Tensor:
    """The bearing from each ship to the (target) gate's centre, measured like the heading."""
    if gate is None:
        gx, gy = params.gate_centre
    else:
        gx, gy = 0.5 * (gate[..., 0] + gate[..., 2]), 0.5 * (gate[..., 1] + gate[..., 3])
    return torch.atan2(gx - state[..., 0], gy - state[..., 1])


def gate_bearing_error(state: torch.Tensor, params: ShipParams,
                       gate: torch.Tensor | None = None) -> torch.Tensor:
    """Heading error towards the gate centre, wrap(bearing - theta), in [-pi, pi); ``gate``
    [..., 4] (ax, ay, bx, by) per ship, or the paper's gate of ``params``."""
    return wrap_turn(_gate_bearing(state, params, gate) - state[..., 2])


def track_reward(state: torch.Tensor, current: torch.Tensor, params: ShipParams,
                 gate: torch.Tensor | None = None) -> torch.Tensor:
    """Equation (2) on the ground track: exp(-(angle / pi)^2), where the angle is between the
    bearing to the gate centre and the velocity over ground at the (post-step) heading,
    V (sin theta, cos theta) + c. Under a current, pointing the heading at the gate (what
    the paper's reward pays for) lets the water carry the ship past it; pointing the ground
    track at it is the course-over-ground pursuit. Without a current it is the paper's."""
    angle = wrap_turn(_gate_bearing(state, params, gate) - _track_angle(state, current, params))
    return torch.exp(-((angle / math.pi) ** 2))


def _track_angle(state: torch.Tensor, current: torch.Tensor | None,
                 params: ShipParams) -> torch.Tensor:
    """The direction of the velocity over ground at the state's heading, measured like the
    heading; the heading itself without a current."""
    if current is None:
        return state[..., 2]
    ground = ground_velocity(state[..., 2], current, params)
    return torch.atan2(ground[..., 0], ground[..., 1])


def span_reward(state: torch.Tensor, params: ShipParams, current: torch.Tensor | None = None,
                gate: torch.Tensor | None = None) -> torch.Tensor:
    """Equation (2) towards the gate's span: exp(-(angle / pi)^2), where the angle is 0 while
    the ground track (the heading without a current; see :func:`track_reward`) points between
    the gate's two ends, and otherwise the angle to the nearer end. The paper's angle is to
    the gate centre, so its best policy is the centre pursuit; this one pays as much for any
    line through the gate, so the shorter lines past a gate's near end (and on to the next
    gate of a course) are not penalised."""
    ax, ay, bx, by = _gate_ends(params, gate)
    x, y = state[..., 0], state[..., 1]
    track = _track_angle(state, current, params)
    to_a = wrap_turn(torch.atan2(ax - x, ay - y) - track)
    to_b = wrap_turn(torch.atan2(bx - x, by - y) - track)
    # The segment subtends less than pi from any point off it: the track is inside its span
    # when the two ends lie on either side of it, less than pi apart.
    inside = (to_a * to_b <= 0) & (to_a.abs() + to_b.abs() <= math.pi)
    angle = torch.where(inside, torch.zeros_like(to_a), torch.minimum(to_a.abs(), to_b.abs()))
    return torch.exp(-((angle / math.pi) ** 2))


def _gate_ends(params: ShipParams, gate: torch.Tensor | None):
    if gate is None:
        (ax, ay), (bx, by) = params.gate_start, params.gate_end
        return ax, ay, bx, by
    return gate[..., 0], gate[..., 1], gate[..., 2], gate[..., 3]


def distance_to_gate(position: torch.Tensor, params: ShipParams,
                     gate: torch.Tensor | None = None) -> torch.Tensor:
    """Distance in m from each position [..., 2] to the nearest point of the (target) gate
    segment."""
    ax, ay, bx, by = _gate_ends(params, gate)
    ex, ey = bx - ax, by - ay
    px, py = position[..., 0] - ax, position[..., 1] - ay
    along = ((px * ex + py * ey) / (ex * ex + ey * ey)).clamp(0.0, 1.0)
    return torch.hypot(px - along * ex, py - along * ey)


def progress_reward(state: torch.Tensor, next_state: torch.Tensor, params: ShipParams,
                    gate: torch.Tensor | None = None) -> torch.Tensor:
    """The step's progress towards the (target) gate, in units of a step at full speed:
    (d before - d after) / (V D), with d the distance to the gate segment's nearest point.
    It is 1 when sailing straight at that point and sums over an episode to the distance
    covered, whatever the path (no reward for circling); discounting makes early progress
    worth more, so the best policy heads for the nearest point of the gate, a shorter line
    than the centre's."""
    before = distance_to_gate(state[..., :2], params, gate)
    after = distance_to_gate(next_state[..., :2], params, gate)
    return (before - after) / (params.speed * params.dt)


SHAPED_REWARDS = ("span", "progress")  # rewards computed only when a step asks for them


def paper_reward(state: torch.Tensor, params: ShipParams,
                 gate: torch.Tensor | None = None) -> torch.Tensor:
    """Equation (2): exp(-(angle / pi)^2) on the given (post-step) state; in [e^-1, 1]."""
    return torch.exp(-((gate_bearing_error(state, params, gate) / math.pi) ** 2))


def transition(
    state: torch.Tensor,
    action: torch.Tensor,
    params: ShipParams,
    current: torch.Tensor | None = None,
    gate: torch.Tensor | None = None,
    check_action: bool = True,
    shaped: str | None = None,
) -> StepResult:
    """Advance ships one step: clip the action, integrate, detect the gate and the walls.

    Args:
        state: [..., 4] (x, y, theta, theta_dot).
        action: [..., 1] or [...] desired turning rate in rad/s (clipped to the bound).
        current: [..., 2] water current (c_x, c_y) in m/s, or None (no current). With one,
            the result carries the ground velocity of the step (displacement / D).
        gate: [..., 4] (ax, ay, bx, by) the gate each ship steers for, or None (the paper's
            gate of ``params``); the reward is taken towards its centre.
        check_action: refuse a non-finite action (a host synchronisation on every step; a
            caller may check whole batches instead and pass False).
        shaped: also compute the reward of this kind, "span" (:func:`span_reward`) or
            "progress" (:func:`progress_reward`), as ``StepResult.shaped_reward`` (None
            otherwise: the step does not pay for a reward nobody asked for).
    """
    rate = clip_action(action, params, check_action)
    if rate.shape == state.shape[:-1] + (1,):
        rate = rate.squeeze(-1)
    next_state = euler_step(state, rate, params, current)
    if gate is None:
        seg_a, seg_b = params.gate_start, params.gate_end
    else:
        seg_a, seg_b = gate[..., :2], gate[..., 2:]
    gate_passed = crosses_segment(state[..., :2], next_state[..., :2], seg_a, seg_b)
    out_of_bounds = outside_field(next_state[..., :2], params) & ~gate_passed
    ground = track = None
    if current is not None:  # displacement / D, written as the velocity it integrates
        ground = ground_velocity(state[..., 2], current, params)
        track = track_reward(next_state, current, params, gate)
    if shaped is None:
        extra = None
    elif shaped == "span":
        extra = span_reward(next_state, params, current, gate)
    elif shaped == "progress":
        extra = progress_reward(state, next_state, params, gate)
    else:
        raise ValueError(f"shaped={shaped!r} is invalid: expected None or one of "
                         f"{SHAPED_REWARDS}")
    return StepResult(next_state, gate_passed, out_of_bounds,
                      paper_reward(next_state, params, gate), ground, track, extra)
