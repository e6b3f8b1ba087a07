"""Reference controllers that anchor every results table: random and pursuit.

Both are ``torch.nn.Module``s with the policy contract (raw state ``[..., 4]`` float32 in SI
units -> turning rate ``[..., 1]`` in rad/s within the bound), so they can be rolled out,
evaluated and plotted wherever a learned ``policy.pt`` can. The pursuit controller is also
``torch.jit.script``-able and can be saved as a ``policy.pt`` itself.

- ``random``: a uniform random turning rate in [-max_rate, max_rate] each step, drawn from its
  own seeded ``torch.Generator`` (the random controller of the paper's figures 5 and 7).
- ``pursuit``: steers at the gate centre with a PD law on the bearing error ``e``
  (:func:`shiprl.envs.dynamics.gate_bearing_error`) saturated at the rate bound::

      r = clip(k_p * e - k_d * theta_dot, -max_rate, max_rate)

  The damping term compensates the first-order lag of the turning rate (T = 5 s): turning
  about from (500, 500), k_d = 0 overshoots the bearing by 0.42 rad, k_d = 5 by 1e-4 rad. The
  default gains ``k_p = 2 /s``, ``k_d = 5`` are among the best of :func:`tune_pursuit`'s grid
  on 1000 uniform random starts of their own seed (:data:`TUNING_SEED`, which no reported
  number uses: validation uses 2024, tests 12345), ``python -m shiprl.baselines``: 14 of its 20
  gain pairs pass 96.9% of those starts, and these gains are among the eight that also take
  the fewest steps (1116 on average); k_p = 0.5 with k_d >= 5 turns too lazily (95.6% and
  less). The failures start close to a wall,
  heading out: the turning rate needs seconds to build up, so the ship leaves the field before
  it has turned.
- ``cog_pursuit`` (course-over-ground pursuit, for a current): the same PD law on the error
  of the heading whose *ground track* points at the gate centre. The current is estimated
  from the observed ground velocity (u, v) of the last step and the heading it was sailed
  with, ``theta - D theta_dot``: ``c = (u, v) - V (sin, cos)(theta - D theta_dot)``. The
  heading h then solves ``V h + c`` parallel to the unit bearing d: h = sqrt(1 - s^2) d - c_perp
  / V with s = |c_perp| / V (capped at 1: a cross current faster than the ship is met
  head-on). Without a current it is ``pursuit``.

With a course both steer at the target gate's centre, read from the observation.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from shiprl.envs.dynamics import ShipParams
from shiprl.envs.task import over_ground_heading

BASELINES = ("pursuit", "cog_pursuit", "random")
TUNING_SEED = 777  # start states the pursuit gains are tuned on (not validation, not test)
PURSUIT_KP = 2.0  # 1/s: turning rate per radian of bearing error
PURSUIT_KD = 5.0  # dimensionless: damping on the current turning rate


class PursuitController(nn.Module):
    """PD pursuit of the (target) gate centre on the bearing error, saturated at the rate
    bound; ``over_ground=True`` steers the ground track instead of the heading (the current
    compensated, see the module's docstring)."""

    def __init__(
        self, params: ShipParams | None = None, k_p: float = PURSUIT_KP, k_d: float = PURSUIT_KD,
        over_ground: bool = False,
    ):
        super().__init__()
        params = params or ShipParams()
        for name, value in (("k_p", k_p), ("k_d", k_d)):
            if not isinstance(value, int | float) or not math.isfinite(value) or value < 0:
                raise ValueError(f"{name}={value!r} is invalid: expected a finite number >= 0")
        self.k_p = float(k_p)
        self.k_d = float(k_d)
        self.max_rate = float(params.max_rate)
        self.gate_x = float(params.gate_centre[0])
        self.gate_y = float(params.gate_centre[1])
        self.use_course = params.has_course
        self.gates_at = 6 if params.has_current else 4  # where the target gate starts
        self.over_ground = bool(over_ground) and params.has_current
        self.speed = float(params.speed)
        self.dt = float(params.dt)

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        x, y, theta = state[..., 0], state[..., 1], state[..., 2]
        gate_x, gate_y = torch.full_like(x, self.gate_x), torch.full_like(y, self.gate_y)
        if self.use_course:
            at = self.gates_at
            gate_x = 0.5 * (state[..., at] + state[..., at + 2])
            gate_y = 0.5 * (state[..., at + 1] + state[..., at + 3])
        # Same as gate_bearing_error, written out so that the module is scriptable.
        dx, dy = gate_x - x, gate_y - y
        bearing = torch.atan2(dx, dy)
        wanted = bearing
        if self.over_ground:
            wanted = over_ground_heading(dx, dy, state, self.speed, self.dt)
        error = torch.remainder(wanted - theta + math.pi, 2.0 * math.pi) - math.pi
        rate = self.k_p * error - self.k_d * state[..., 3]
        return rate.clamp(-self.max_rate, self.max_rate).unsqueeze(-1)


class RandomController(nn.Module):
    """A uniform random turning rate within the bound each step, reproducible from ``seed``."""

    stochastic = True  # evaluation repeats a single start state for this controller

    def __init__(self, params: ShipParams | None = None, seed: int = 0):
        super().__init__()
        self.max_rate = float((params or ShipParams()).max_rate)
        self.generator = torch.Generator().manual_seed(int(seed))

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        u = torch.rand(state.shape[:-1] + (1,), generator=self.generator, dtype=torch.float32)
        return ((2.0 * u - 1.0) * self.max_rate).to(state.device)


def make_baseline(name: str, params: ShipParams | None = None, seed: int = 0) -> nn.Module:
    """The baseline controller called ``name`` (one of :data:`BASELINES`)."""
    if name == "pursuit":
        return PursuitController(params)
    if name == "cog_pursuit":
        return PursuitController(params, over_ground=True)
    if name == "random":
        return RandomController(params, seed=seed)
    raise ValueError(f"baseline {name!r} is invalid: expected one of {BASELINES}")


def tune_pursuit(
    params: ShipParams | None = None, num_starts: int = 1000, seed: int = TUNING_SEED,
    k_p_grid=(0.5, 1.0, 2.0, 4.0, 8.0), k_d_grid=(0.0, 2.5, 5.0, 7.5),
) -> list[dict]:
    """Success and mean steps to the gate of the pursuit law for every (k_p, k_d) of the grid
    on ``num_starts`` random starts drawn with ``seed``, best first (success, then steps)."""
    from shiprl.envs.ship_env import sample_starts
    from shiprl.evaluation.rollout import rollout, summarize

    params = params or ShipParams()
    starts = sample_starts(num_starts, "random", params, torch.Generator().manual_seed(seed))
    rows = []
    for k_p in k_p_grid:
        for k_d in k_d_grid:
            result = summarize(rollout(PursuitController(params, k_p, k_d), starts, params))
            rows.append({"k_p": k_p, "k_d": k_d, "success_rate": result["success_rate"],
                         "mean_steps_to_gate": result["mean_steps_to_gate"]})
    return sorted(rows, key=lambda r: (-r["success_rate"], r["mean_steps_to_gate"]))


def main(argv: list[str] | None = None) -> None:
    import argparse

    parser = argparse.ArgumentParser(
        prog="python -m shiprl.baselines",
        description="Tune the pursuit gains on random starts of the tuning seed.")
    parser.add_argument("--num-starts", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=TUNING_SEED)
    args = parser.parse_args(argv)
    print("| k_p | k_d | success | mean steps to gate |\n|---:|---:|---:|---:|")
    for r in tune_pursuit(num_starts=args.num_starts, seed=args.seed):
        print(f"| {r['k_p']} | {r['k_d']} | {r['success_rate']:.3f} | "
              f"{r['mean_steps_to_gate']:.0f} |")

