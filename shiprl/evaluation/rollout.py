"""Greedy rollouts of an observation -> action controller on many start states at once.

A controller is any callable mapping the raw observation ``[M, D]`` (float32, SI units; the
state ``[M, 4]`` in the paper's task, :func:`shiprl.envs.task.observation_layout`) to the
turning rate ``[M, 1]`` in rad/s: an exported ``policy.pt``, a baseline, a torch module. This
is what training's periodic evaluation, ``summary.json`` and ``python -m shiprl.evaluate`` use.

With a current, a start is ``x, y, theta, theta_dot, current_x, current_y`` (four columns draw
the currents); random courses are drawn by the environment from ``seed``.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import torch
from scipy import stats

from shiprl.envs.dynamics import ShipParams
from shiprl.envs.rewards import RewardParams
from shiprl.envs.ship_env import ShipSteeringEnv, ship_step
from shiprl.envs.task import observe

PASSED, OUT_OF_BOUNDS, TIMED_OUT = "passed", "out_of_bounds", "timed_out"
OUTCOMES = (PASSED, OUT_OF_BOUNDS, TIMED_OUT)


@contextmanager
def one_cpu_thread():
    """Run torch on one CPU thread inside the block, then restore the thread count.

    A batched rollout is thousands of small tensor operations; extra intra-op threads only add
    synchronisation, which on a busy machine made rollouts 5 to 20 times slower. A run's
    validations and tests roll on one thread whatever its ``threads``, in its own process or
    in the background one, so their rows do not depend on where they ran.
    """
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


@dataclass
class RolloutResult:
    """Per-episode results of a batched rollout, index-aligned with the start states."""

    starts: np.ndarray  # [M, 4] start states ([M, 6] with the episode's current)
    outcome: np.ndarray  # [M] str, one of OUTCOMES
    steps: np.ndarray  # [M] int, steps until the episode ended
    returns: np.ndarray  # [M] float, undiscounted return
    paths: list[np.ndarray] | None = None  # per episode [steps + 1, 2] positions, if recorded
    gates_passed: np.ndarray | None = None  # [M] int, with a course
    courses: np.ndarray | None = None  # [M, K, 4] the gates (ax, ay, bx, by), with a course

    def __len__(self) -> int:
        return len(self.outcome)


@torch.no_grad()
def rollout(
    controller,
    starts: torch.Tensor,
    params: ShipParams | None = None,
    reward: RewardParams | None = None,
    record_paths: bool = False,
    seed: int = 0,
    device: torch.device | str = "cpu",
) -> RolloutResult:
    """Roll ``controller`` from every start state until each ship passes (the last gate),
    leaves or times out. ``seed`` seeds what the environment draws (currents not given,
    random courses); ``device`` is where the ships are simulated and the controller is fed
    (the results come back as NumPy arrays).

    The environment draws and checks the starts (``reset_to``); the steps are then
    :func:`shiprl.envs.ship_env.ship_step`, the environment's own per-ship step, on plain
    tensors: the values ``env.step`` gives, bit for bit, without building a tensordict per
    step. Only ships still sailing ask the controller (a network's cost scales with the
    batch; finished ships would otherwise pay for the slowest one); the others sail on with
    a zero turning rate, uncounted. They stay in the batch because the vectorised kernels of
    sin, exp or atan2 may round an element differently in a batch of another size: with
    the batch fixed, every result is the environment's exactly."""
    params = params or ShipParams()
    reward = reward or RewardParams()
    device = torch.device(device)
    starts = torch.as_tensor(starts, dtype=torch.float32, device=device)
    starts = starts.reshape(-1, starts.shape[-1] if starts.dim() > 1 else 4)
    m = starts.shape[0]
    env = ShipSteeringEnv(num_ships=m, params=params, reward=reward, seed=seed, device=device)
    td = env.reset_to(starts)
    obs = td["observation"]
    state, step_count = obs[:, :4], td["step_count"]
    current, course = td.get("current", None), td.get("course", None)
    ground = obs[:, 4:6] if params.has_current else None
    target = td["gates_passed"].squeeze(-1) if params.has_course else None
    if params.has_current:
        starts = torch.cat((starts[:, :4], current), -1)
    active = torch.ones(m, dtype=torch.bool, device=device)
    steps = torch.zeros(m, dtype=torch.int64, device=device)
    returns = torch.zeros(m, dtype=torch.float64, device=device)
    outcome = np.full(m, TIMED_OUT, dtype=object)
    path_steps = [starts[:, :2].clone()] if record_paths else None
    all_active = True
    while all_active or bool(active.any()):
        if all_active:
            action = torch.as_tensor(controller(obs), dtype=torch.float32,
                                     device=device).reshape(m, 1)
        else:
            action = torch.zeros(m, 1, device=device)
            picked = torch.as_tensor(controller(obs[active]), dtype=torch.float32,
                                     device=device)
            action[active] = picked.reshape(-1, 1)
        out = ship_step(state, action, step_count, params, reward, current, course, target)
        steps += active
        returns += torch.where(active, out.reward.squeeze(-1).double(), 0.0)
        if target is not None:  # a finished ship keeps its count (it sails on, unasked)
            target = torch.where(active, out.gates_passed.squeeze(-1), target)
        done = out.done.squeeze(-1)
        if bool(done.any()):
            outcome[(out.success.squeeze(-1) & active).cpu().numpy()] = PASSED
            outcome[(out.out_of_bounds.squeeze(-1) & active).cpu().numpy()] = OUT_OF_BOUNDS
            active &= ~done
            all_active = False
        state, step_count, ground = out.next_state, out.step_count, out.ground_velocity
        if record_paths:
            path_steps.append(state[:, :2].clone())
        obs = observe(state, params, ground, course, target)
    paths = None
    if record_paths:
        stacked = torch.stack(path_steps, 1).cpu().numpy()  # [M, T + 1, 2]
        paths = [stacked[i, : int(steps[i]) + 1] for i in range(m)]
    gates = None if target is None else target.cpu().numpy()
    courses = None if course is None else course.cpu().numpy()
    return RolloutResult(starts.cpu().numpy(), outcome.astype(str), steps.cpu().numpy(),
                         returns.cpu().numpy(), paths, gates, courses)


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
        **({} if result.gates_passed is None
           else {"mean_gates_passed": float(result.gates_passed.mean())}),
    }


def steps_on_common_successes(result: RolloutResult, other: RolloutResult) -> dict:
    """Mean steps of ``result`` and of ``other`` over the start states both pass from (the
    two rollouts index-aligned on the same starts), and their ratio: a faster controller
    compared on the episodes where both succeed, so that neither is credited for the starts
    the other fails. The ratio is NaN when no start is passed by both."""
    if len(result) != len(other):
        raise ValueError(f"the rollouts differ in length ({len(result)} and {len(other)}): "
                         "expected the same start states")
    both = (result.outcome == PASSED) & (other.outcome == PASSED)
    n = int(both.sum())
    mine = float(result.steps[both].mean()) if n else float("nan")
    theirs = float(other.steps[both].mean()) if n else float("nan")
    return {"common_successes": n, "mean_steps": mine, "other_mean_steps": theirs,
            "ratio": mine / theirs if n else float("nan")}


CURRENT_BIN = 0.5  # m/s: the width of the current-speed bins of success_by_current


def success_by_current(result: RolloutResult, width: float = CURRENT_BIN) -> list[dict]:
    """Success and mean steps to finish per bin of the episode's current speed ([0, 0.5),
    [0.5, 1.0), ... m/s); empty for a task without a current."""
    if result.starts.shape[1] < 6:
        return []
    speed = np.linalg.norm(result.starts[:, 4:6], axis=1)
    index = np.floor(speed / width + 1e-9).astype(int)
    rows = []
    for b in range(int(index.max()) + 1):
        inside = index == b
        n = int(inside.sum())
        if not n:
            continue
        passed = inside & (result.outcome == PASSED)
        k = int(passed.sum())
        low, high = wilson_interval(k, n)
        rows.append({"speed_low": b * width, "speed_high": (b + 1) * width, "episodes": n,
                     "success_rate": k / n, "success_ci95": [low, high],
                     "mean_steps": float(result.steps[passed].mean()) if k else float("nan")})
    return rows


def wilson_interval(successes: int, n: int) -> tuple[float, float]:
    """95% Wilson score interval of a binomial proportion (scipy.stats.binomtest)."""
    if n == 0:
        return (float("nan"), float("nan"))
    ci = stats.binomtest(int(successes), int(n)).proportion_ci(0.95, method="wilson")
    return float(ci.low), float(ci.high)
