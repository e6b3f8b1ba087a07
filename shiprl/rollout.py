"""Greedy rollouts of a state -> action controller on many start states at once.

A controller is any callable mapping the raw state ``[M, 4]`` (float32, SI units) to the
turning rate ``[M, 1]`` in rad/s: an exported ``policy.pt``, a baseline, a torch module. This
is what training's periodic evaluation, ``summary.json`` and ``python -m shiprl.evaluate`` use.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy import stats

from shiprl.envs.dynamics import ShipParams
from shiprl.envs.rewards import RewardParams
from shiprl.envs.ship_env import ShipSteeringEnv

PASSED, OUT_OF_BOUNDS, TIMED_OUT = "passed", "out_of_bounds", "timed_out"
OUTCOMES = (PASSED, OUT_OF_BOUNDS, TIMED_OUT)


@dataclass
class RolloutResult:
    """Per-episode results of a batched rollout, index-aligned with the start states."""

    starts: np.ndarray  # [M, 4] start states
    outcome: np.ndarray  # [M] str, one of OUTCOMES
    steps: np.ndarray  # [M] int, steps until the episode ended
    returns: np.ndarray  # [M] float, undiscounted return
    paths: list[np.ndarray] | None = None  # per episode [steps + 1, 2] positions, if recorded

    def __len__(self) -> int:
        return len(self.outcome)


@torch.no_grad()
def rollout(
    controller,
    starts: torch.Tensor,
    params: ShipParams | None = None,
    reward: RewardParams | None = None,
    record_paths: bool = False,
) -> RolloutResult:
    """Roll ``controller`` from every start state until each ship passes, leaves or times out."""
    params = params or ShipParams()
    starts = torch.as_tensor(starts, dtype=torch.float32).reshape(-1, 4)
    m = starts.shape[0]
    env = ShipSteeringEnv(num_ships=m, params=params, reward=reward)
    td = env.reset_to(starts)
    active = torch.ones(m, dtype=torch.bool)
    steps = torch.zeros(m, dtype=torch.int64)
    returns = torch.zeros(m, dtype=torch.float64)
    outcome = np.full(m, TIMED_OUT, dtype=object)
    path_steps = [starts[:, :2].clone()] if record_paths else None
    while bool(active.any()):
        # Only ships still sailing ask the controller (a network's cost scales with the batch;
        # finished ships would otherwise pay for the slowest one); the others get 0.
        obs = td["observation"]
        if bool(active.all()):
            action = torch.as_tensor(controller(obs), dtype=torch.float32).reshape(m, 1)
        else:
            action = torch.zeros(m, 1)
            picked = torch.as_tensor(controller(obs[active]), dtype=torch.float32)
            action[active] = picked.reshape(-1, 1)
        td["action"] = action
        td = env.step(td)
        nxt = td["next"]
        steps += active
        returns += torch.where(active, nxt["reward"].squeeze(-1).double(), 0.0)
        passed = nxt["success"].squeeze(-1) & active
        left = nxt["out_of_bounds"].squeeze(-1) & active
        outcome[passed.numpy()] = PASSED
        outcome[left.numpy()] = OUT_OF_BOUNDS
        if record_paths:
            path_steps.append(nxt["observation"][:, :2].clone())
        active &= ~nxt["done"].squeeze(-1)
        td = nxt.exclude("reward", "done", "terminated", "truncated")
    paths = None
    if record_paths:
        stacked = torch.stack(path_steps, 1).numpy()  # [M, T + 1, 2]
        paths = [stacked[i, : int(steps[i]) + 1] for i in range(m)]
    return RolloutResult(starts.numpy(), outcome.astype(str), steps.numpy(), returns.numpy(),
                         paths)


def summarize(result: RolloutResult) -> dict:
    """Success, out-of-bounds and time-out rates (with a 95% Wilson interval for success) and
    mean, median and 95th-percentile steps to the gate over the successful episodes."""
    n = len(result)
    passed = result.outcome == PASSED
    k = int(passed.sum())
    low, high = wilson_interval(k, n)
    to_gate = result.steps[passed]
    stat = (lambda f: float(f(to_gate))) if k else (lambda f: float("nan"))
    return {
        "episodes": n,
        "success_rate": k / n,
        "success_ci95": [low, high],
        "out_of_bounds_rate": float((result.outcome == OUT_OF_BOUNDS).mean()),
        "timeout_rate": float((result.outcome == TIMED_OUT).mean()),
        "mean_steps_to_gate": stat(np.mean),
        "median_steps_to_gate": stat(np.median),
        "p95_steps_to_gate": stat(lambda s: np.percentile(s, 95)),
        "mean_return": float(result.returns.mean()),
    }


def wilson_interval(successes: int, n: int) -> tuple[float, float]:
    """95% Wilson score interval of a binomial proportion (scipy.stats.binomtest)."""
    if n == 0:
        return (float("nan"), float("nan"))
    ci = stats.binomtest(int(successes), int(n)).proportion_ci(0.95, method="wilson")
    return float(ci.low), float(ci.high)
