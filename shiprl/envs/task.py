"""Currents and courses (SPEC.md, "Beyond the paper"): what an episode draws at its start,
what the policy observes, and how a course's target gate advances.

Both environments (TorchRL and gymnasium) and the batched evaluation go through these
functions, with :func:`shiprl.envs.dynamics.transition` as the one step of the physics. With
the current off and the paper's course, every function here reduces to the paper's task: the
observation is the state ``[..., 4]`` and :func:`course_step` is ``transition`` unchanged.

The observation (float32, SI units) is laid out as :func:`observation_layout` names it:
``x, y, theta, theta_dot``; then ``ground_u, ground_v`` (m/s) with a current; then the ends of
the target gate and of the one after it (the target repeated at the last gate),
``gate_ax, gate_ay, gate_bx, gate_by, next_ax, next_ay, next_bx, next_by`` (m), with a course.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch

from shiprl.envs.dynamics import ShipParams, StepResult, ground_velocity, outside_field, transition

STATE_LAYOUT = ("x", "y", "theta", "theta_dot")
GROUND_LAYOUT = ("ground_u", "ground_v")
GATES_LAYOUT = ("gate_ax", "gate_ay", "gate_bx", "gate_by",
                "next_ax", "next_ay", "next_bx", "next_by")
CURRENT_COLUMNS = ("current_x", "current_y")  # a start's drawn current (not observed)


def observation_layout(params: ShipParams) -> tuple[str, ...]:
    """The names of the observation's entries, in order."""
    layout = STATE_LAYOUT
    if params.has_current:
        layout += GROUND_LAYOUT
    if params.has_course:
        layout += GATES_LAYOUT
    return layout


def start_layout(params: ShipParams) -> tuple[str, ...]:
    """The columns of a start: the state, then the current when one is drawn."""
    return STATE_LAYOUT + (CURRENT_COLUMNS if params.has_current else ())


# ----------------------------------------------------------------------------- drawing
def sample_currents(n: int, params: ShipParams, generator: torch.Generator | None,
                    device=None, dtype=torch.float32) -> torch.Tensor:
    """Currents ``[n, 2]`` (c_x, c_y) in m/s: speed uniform in [0, max_speed], direction (where
    the water flows to, from north towards east) uniform in [-pi, pi)."""
    u = torch.rand(n, 2, generator=generator, device=device, dtype=dtype)
    speed = u[:, 0] * params.current.max_speed
    direction = u[:, 1] * (2 * math.pi) - math.pi
    return torch.stack((speed * torch.sin(direction), speed * torch.cos(direction)), -1)


def fixed_course(params: ShipParams, device=None, dtype=torch.float32) -> torch.Tensor:
    """The gates ``[K, 4]`` of a course that does not change between episodes."""
    if params.course.name == "paper" or not params.course.gates:
        gates = [(*params.gate_start, *params.gate_end)]
    else:
        gates = params.course.gates
    return torch.tensor(gates, dtype=dtype, device=device)


def sample_courses(n: int, params: ShipParams, generator: torch.Generator | None,
                   device=None, dtype=torch.float32) -> torch.Tensor:
    """Courses ``[n, K, 4]``: the fixed course repeated, or for ``random`` K gates of
    ``gate_length`` with centres uniform in [centre_low, centre_high]^2, each at least
    ``min_spacing`` from the previous centre (redrawn until it is), orientation uniform."""
    course = params.course
    if course.name != "random":
        gates = fixed_course(params, device, dtype)
        return gates.expand(n, *gates.shape).clone()
    low, span = course.centre_low, course.centre_high - course.centre_low
    centres = []
    for k in range(course.num_gates):
        centre = low + span * torch.rand(n, 2, generator=generator, device=device, dtype=dtype)
        if k:
            for _ in range(1000):
                close = (centre - centres[-1]).norm(dim=-1) < course.min_spacing
                if not bool(close.any()):
                    break
                redraw = low + span * torch.rand(n, 2, generator=generator, device=device,
                                                 dtype=dtype)
                centre = torch.where(close.unsqueeze(-1), redraw, centre)
            else:
                raise RuntimeError("could not place gates min_spacing apart in 1000 draws")
        centres.append(centre)
    centre = torch.stack(centres, 1)  # [n, K, 2]
    angle = (torch.rand(n, course.num_gates, generator=generator, device=device, dtype=dtype)
             * (2 * math.pi) - math.pi)
    half = 0.5 * course.gate_length * torch.stack((torch.sin(angle), torch.cos(angle)), -1)
    return torch.cat((centre - half, centre + half), -1)


# ----------------------------------------------------------------------------- observing
def target_gates(course: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The target gate and the one after it (the target at the last gate), each ``[n, 4]``;
    ``course`` [n, K, 4], ``target`` [n] int64 (clamped to the last gate)."""
    last = course.shape[1] - 1
    index = target.clamp(max=last)
    rows = torch.arange(course.shape[0], device=course.device)
    return course[rows, index], course[rows, (index + 1).clamp(max=last)]


def observe(state: torch.Tensor, params: ShipParams, ground: torch.Tensor | None = None,
            course: torch.Tensor | None = None, target: torch.Tensor | None = None
            ) -> torch.Tensor:
    """The observation ``[n, D]`` in :func:`observation_layout` order."""
    parts = [state]
    if params.has_current:
        parts.append(ground)
    if params.has_course:
        parts.extend(target_gates(course, target))
    return parts[0] if len(parts) == 1 else torch.cat(parts, -1)


def start_ground_velocity(state: torch.Tensor, current: torch.Tensor, params: ShipParams):
    """The ground velocity observed at an episode's start: V (sin theta, cos theta) + c."""
    return ground_velocity(state[..., 2], current, params)


def over_ground_heading(dx: torch.Tensor, dy: torch.Tensor, state: torch.Tensor, speed: float,
                        dt: float) -> torch.Tensor:
    """The heading whose ground track points along (dx, dy), the current compensated: the
    current is estimated from the observed ground velocity (``state[..., 4:6]``) and the
    heading of the last step (theta - dt * theta_dot), and the heading cancels its
    cross-track part (as far as the ship's speed allows). Used by ``cog_pursuit``
    (:mod:`shiprl.evaluation.baselines`) and by the networks' ``cog`` features."""
    sailed = state[..., 2] - dt * state[..., 3]  # the heading of the last step
    cx = state[..., 4] - speed * torch.sin(sailed)
    cy = state[..., 5] - speed * torch.cos(sailed)
    norm = torch.sqrt(dx * dx + dy * dy).clamp(min=1e-6)
    ux, uy = dx / norm, dy / norm
    along = cx * ux + cy * uy
    px, py = cx - along * ux, cy - along * uy  # the cross-track part of the current
    s = (torch.sqrt(px * px + py * py) / speed).clamp(max=1.0)
    keep = torch.sqrt(1.0 - s * s)
    scale = torch.where(s > 0, s / (torch.sqrt(px * px + py * py) + 1e-12),
                        torch.zeros_like(s))
    hx, hy = keep * ux - scale * px, keep * uy - scale * py
    return torch.atan2(hx, hy)


# ----------------------------------------------------------------------------- stepping
class CourseStep(NamedTuple):
    """One step of the task: the physics' result and the course's bookkeeping, batched [n]."""

    result: StepResult  # gate_passed: the target gate was crossed (the bonus is paid)
    target: torch.Tensor  # int64: the target gate after the step
    success: torch.Tensor  # bool: the last gate was passed (the episode ends)
    out_of_bounds: torch.Tensor  # bool: left the field, the course unfinished


def course_step(state: torch.Tensor, action: torch.Tensor, params: ShipParams,
                current: torch.Tensor | None = None, course: torch.Tensor | None = None,
                target: torch.Tensor | None = None, check_action: bool = True,
                shaped: str | None = None) -> CourseStep:
    """Advance ships one step of the task. Only the target gate counts: crossing it advances
    the target (and pays the success bonus); crossing any other gate does nothing.
    ``check_action``, ``shaped``: as in :func:`shiprl.envs.dynamics.transition`."""
    if not params.has_course:
        result = transition(state, action, params, current, check_action=check_action,
                            shaped=shaped)
        return CourseStep(result, None, result.gate_passed, result.out_of_bounds)
    gate, _ = target_gates(course, target)
    result = transition(state, action, params, current, gate, check_action=check_action,
                        shaped=shaped)
    success = result.gate_passed & (target >= course.shape[1] - 1)
    out = outside_field(result.next_state[..., :2], params) & ~success
    result = result._replace(out_of_bounds=out)
    return CourseStep(result, target + result.gate_passed.long(), success, out)
