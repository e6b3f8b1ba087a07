"""Reward definitions built on the dynamics' per-step outcome.

Two forms of the task are offered:

- ``"paper"``: equation (2), ``exp(-(angle / pi)^2)`` per step, plus a terminal
  ``success_bonus`` when the gate is passed and minus a ``failure_penalty`` on leaving the
  field. Every step pays a positive reward, so with a bonus of 0 (the literal paper reward) an
  agent gains by circling instead of passing the gate ("the reward trap"). The default bonus
  is ``1 / (1 - gamma) = 100`` for gamma 0.99: the discounted value of earning the maximum
  step reward forever, which makes passing the gate the best outcome.
- ``"track"``: as ``"paper"``, with the angle taken between the gate's bearing and the ship's
  velocity over ground instead of its heading (:func:`shiprl.envs.dynamics.track_reward`);
  the same as ``"paper"`` without a current. Under a current the paper's reward pays for
  heading pursuit, which the current carries past the gate; this one pays for holding a
  ground track at the gate.
- ``"span"``: as ``"track"``, with the angle 0 while the ground track points anywhere
  between the gate's ends, else the angle to the nearer end
  (:func:`shiprl.envs.dynamics.span_reward`). The centre's angle makes the centre pursuit
  the best policy; on a course the shorter lines past the gates' near ends earn as much.
- ``"progress"``: the step's progress towards the gate segment's nearest point, in steps at
  full speed (:func:`shiprl.envs.dynamics.progress_reward`), with the same terminal terms:
  1 when sailing straight at that point, and summing over an episode to the distance
  covered whatever the path.
- ``"time"``: -1 per step, 0 on the step that passes the gate, and minus ``failure_penalty``
  on leaving the field; the return is minus the time to the gate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from shiprl.envs.dynamics import SHAPED_REWARDS, StepResult

REWARD_KINDS = ("paper", "track", "span", "progress", "time")


@dataclass(frozen=True)
class RewardParams:
    kind: str = "paper"  # paper | track | span | progress | time (module docstring)
    success_bonus: float = 100.0  # added on the step that passes the gate
    failure_penalty: float = 0.0  # subtracted on the step that leaves the field

    @property
    def shaped(self) -> str | None:
        """The kind a step must compute besides the paper's reward (None: none)."""
        return self.kind if self.kind in SHAPED_REWARDS else None

    def __post_init__(self) -> None:
        if self.kind not in REWARD_KINDS:
            raise ValueError(
                f"reward kind={self.kind!r} is invalid: expected one of {REWARD_KINDS}"
            )
        for name in ("success_bonus", "failure_penalty"):
            value = getattr(self, name)
            if not isinstance(value, int | float) or not math.isfinite(value) or value < 0:
                raise ValueError(f"{name}={value!r} is invalid: expected a finite number >= 0")


def step_reward(result: StepResult, params: RewardParams) -> torch.Tensor:
    """The reward of one step, shape like ``result.gate_passed``, float like the state."""
    passed = result.gate_passed.to(result.paper_reward.dtype)
    failed = result.out_of_bounds.to(result.paper_reward.dtype)
    if params.kind == "paper":
        base = result.paper_reward
    elif params.kind == "track":
        base = result.paper_reward if result.track_reward is None else result.track_reward
    elif params.kind in SHAPED_REWARDS:
        if result.shaped_reward is None:
            raise ValueError(f"reward kind={params.kind!r} needs the step computed with "
                             f"shaped={params.kind!r}")
        base = result.shaped_reward
    else:
        base = passed - 1.0  # -1 a step, 0 on the step that reaches the gate
    return base + params.success_bonus * passed - params.failure_penalty * failed
