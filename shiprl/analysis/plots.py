"""Figures of a run or a sweep as PNG files: ``python -m shiprl.plots <run or multirun folder>``.

For a run folder (see :func:`write_run_figures`, also called at the end of training):

- ``learning_curve.png``: return and success per training episode, smoothed, with the random
  controller's level (the paper's figures 5 and 7);
- ``train_trajectories.png``: every training episode's path on the field, coloured from purple
  (first) to red (last) (figures 5 b, d, f and 7);
- ``greedy_trajectories.png``: the greedy policy from a spread of starts (figures 6 and 8);
- ``success_map.png``: outcome and steps to the gate over a grid of start positions for four
  headings, the learned policy above the pursuit baseline.

For a multirun folder, ``learning_curves.png``: per init, the mean over seeds of each
algorithm's smoothed curves with a 95% band, and the random controller's level; and
``validation_curves.png``: per init, each algorithm's periodic validation success against
frames and against wall time, one line per seed (what model selection chose from).

Figures have fixed pixel sizes (:data:`SIZES` at :data:`DPI`) and are drawn on the Agg canvas
without pyplot, so they work headless and leave matplotlib's global state alone.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from matplotlib.cm import ScalarMappable
from matplotlib.collections import LineCollection
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.patches import Patch
from scipy import stats

from shiprl.analysis.render import (
    CURRENT_ARROW_M,
    CURRENT_COLOUR,
    draw_current,
    draw_field,
    draw_gates,
    draw_ship,
)
from shiprl.analysis.report import is_multirun, job_dirs
from shiprl.envs.dynamics import ShipParams
from shiprl.envs.rewards import RewardParams
from shiprl.envs.ship_env import FIXED_START, sample_starts
from shiprl.envs.task import fixed_course
from shiprl.evaluation.baselines import PursuitController, RandomController
from shiprl.evaluation.evaluate import load_policy, load_run_config, one_cpu_thread
from shiprl.evaluation.rollout import OUT_OF_BOUNDS, PASSED, TIMED_OUT, rollout
from shiprl.validation import reward_params, ship_params

DPI = 100
SIZES = {  # inches at DPI; the multirun figure is 4 inches tall per init
    "learning_curve": (10.0, 7.0),
    "train_trajectories": (8.0, 7.0),
    "greedy_trajectories": (8.0, 7.0),
    "success_map": (16.0, 8.5),
    "learning_curves": (12.0, 4.0),
    "validation_curves": (12.0, 4.0),
}
EPISODE_COLUMNS = ("episode", "frames", "return", "length", "success", "out_of_bounds",
                   "timed_out")
OUTCOME_COLOURS = {PASSED: "tab:blue", OUT_OF_BOUNDS: "tab:red", TIMED_OUT: "tab:orange"}
# Random courses: one colour per episode (its path and its gates), none of them an outcome's
COURSE_COLOURS = ("tab:purple", "tab:green", "tab:brown", "tab:pink")
HEADINGS = (("N", 0.0), ("E", math.pi / 2), ("S", -math.pi), ("W", -math.pi / 2))
ALGO_COLOURS = {"ddpg": "tab:blue", "naf": "tab:orange", "td3": "tab:green", "sac": "tab:purple"}
# The success map rolls out 4 x MAP_GRID^2 ships through a 2 x 200 x 200 policy network: its
# cost is set by the slowest ship. Every start can reach the gate in about 2300 steps (the
# pursuit baseline's slowest from rest needs about 2100), so the map stops at MAP_MAX_STEPS
# and a circling policy costs at most that, well under 10 s on two cores.
MAP_GRID = 20
MAP_MAX_STEPS = 2500


# ----------------------------------------------------------------------------- run files
def read_episodes(path: str | Path) -> dict[str, np.ndarray]:
    """``episodes.csv`` as columns; a bad header or row raises ``ValueError`` with the line."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such episodes file")
    with path.open(newline="") as handle:
        rows = list(csv.reader(handle))
    if not rows or tuple(c.strip() for c in rows[0]) != EPISODE_COLUMNS:
        raise ValueError(f"{path}:1: expected the header {','.join(EPISODE_COLUMNS)}")
    values = []
    for line_no, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        try:
            if len(row) != len(EPISODE_COLUMNS):
                raise ValueError
            values.append([float(c) for c in row])
        except ValueError:
            raise ValueError(
                f"{path}:{line_no}: expected {len(EPISODE_COLUMNS)} numbers, got {row}"
            ) from None
    table = np.asarray(values, dtype=float).reshape(-1, len(EPISODE_COLUMNS))
    return {name: table[:, i] for i, name in enumerate(EPISODE_COLUMNS)}


def read_trajectories(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """``train_trajectories.npz``: positions ``xy`` [M, 2] and episode ``offsets`` [E + 1]."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such trajectories file")
    with np.load(path) as data:
        if "xy" not in data or "offsets" not in data:
            raise ValueError(f"{path}: expected arrays 'xy' and 'offsets', got {data.files}")
        xy, offsets = np.asarray(data["xy"], float), np.asarray(data["offsets"], np.int64)
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise ValueError(f"{path}: xy has shape {xy.shape}: expected [M, 2]")
    if (offsets.ndim != 1 or len(offsets) < 1 or offsets[0] != 0 or offsets[-1] != len(xy)
            or np.any(np.diff(offsets) < 0)):
        raise ValueError(
            f"{path}: offsets must rise from 0 to len(xy) = {len(xy)}, got {offsets[:5]}..."
        )
    return xy, offsets


def run_info(run_dir: str | Path) -> dict:
    """Algorithm, init and seed of a run, from its config (or its summary)."""
    from omegaconf import OmegaConf

    cfg = load_run_config(run_dir)
    info = {"algo": "?", "init": "?", "seed": "?"}
    for key, dotted in (("algo", "algo.name"), ("init", "env.init"), ("seed", "seed")):
        value = OmegaConf.select(cfg, dotted) if cfg is not None else None
        if value is not None:
            info[key] = value
    summary = Path(run_dir) / "summary.json"
    if "?" in info.values() and summary.is_file():
        import json

        data = json.loads(summary.read_text())
        info.update({k: data[k] for k in info if info[k] == "?" and k in data})
    return info


def _title(info: dict) -> str:
    return f"{info['algo']}, {info['init']} start, seed {info['seed']}"


def _figure(name: str, rows: int = 1) -> Figure:
    width, height = SIZES[name]
    return Figure(figsize=(width, height * rows), dpi=DPI, layout="constrained")


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=DPI, format="png")
    return path


# ----------------------------------------------------------------------------- statistics
def smooth(values, window: int | None = None) -> np.ndarray:
    """Trailing moving average (the first points average what there is so far)."""
    v = np.asarray(values, dtype=float)
    if len(v) == 0:
        return v
    window = window or default_window(len(v))
    csum = np.cumsum(np.insert(v, 0, 0.0))
    idx = np.arange(1, len(v) + 1)
    start = np.maximum(0, idx - window)
    return (csum[idx] - csum[start]) / (idx - start)


def default_window(n: int) -> int:
    """About a twentieth of the episodes, between 1 and 50."""
    return int(min(50, max(1, round(n / 20))))


def random_level(
    params: ShipParams, reward: RewardParams, init: str, episodes: int = 200, seed: int = 0
) -> tuple[float, float]:
    """Mean return and success rate of the random controller from ``init`` starts."""
    gen = torch.Generator().manual_seed(seed)
    starts = sample_starts(episodes, init if init in ("fixed", "random") else "random",
                           params, gen)
    with one_cpu_thread():
        result = rollout(RandomController(params, seed=seed), starts, params, reward)
    return float(result.returns.mean()), float((result.outcome == PASSED).mean())


# ----------------------------------------------------------------------------- run figures
def plot_learning_curve(run_dir, out=None, random_episodes: int = 200,
                        level: tuple[float, float] | None = None) -> Path:
    """Return and success/out-of-bounds rate per training episode, smoothed; ``level``: the
    random controller's (:func:`random_level` of the run's task), computed when not given."""
    run_dir = Path(run_dir)
    ep = read_episodes(run_dir / "episodes.csv")
    info, cfg = run_info(run_dir), load_run_config(run_dir)
    if level is None:
        level = random_level(ship_params(cfg), reward_params(cfg), str(info["init"]),
                             random_episodes)
    fig = _figure("learning_curve")
    ax_ret, ax_ok = fig.subplots(2, 1, sharex=True)
    x = ep["episode"]
    window = default_window(len(x))
    ax_ret.plot(x, ep["return"], color="tab:blue", alpha=0.25, lw=0.8, label="per episode")
    ax_ret.plot(x, smooth(ep["return"], window), color="tab:blue", lw=2,
                label=f"moving mean of {window}")
    ax_ret.axhline(level[0], color="0.3", ls="--", label="random controller")
    ax_ret.set_ylabel("return per episode")
    ax_ret.legend(loc="best")
    ax_ret.set_title(f"{_title(info)}: learning curve")
    ax_ok.plot(x, smooth(ep["success"], window), color="tab:green", lw=2, label="passed the gate")
    ax_ok.plot(x, smooth(ep["out_of_bounds"], window), color="tab:red", lw=1.5,
               label="left the field")
    ax_ok.plot(x, smooth(ep["timed_out"], window), color="tab:orange", lw=1.5, label="timed out")
    ax_ok.axhline(level[1], color="0.3", ls="--", label="random controller (passed)")
    ax_ok.set_ylim(-0.03, 1.03)
    ax_ok.set_ylabel(f"fraction of the last {window} episodes")
    ax_ok.set_xlabel("training episode")
    ax_ok.legend(loc="best")
    return _save(fig, Path(out) if out else run_dir / "learning_curve.png")


def plot_train_trajectories(run_dir, out=None) -> Path:
    """All training paths on the field, purple (first episode) to red (last)."""
    run_dir = Path(run_dir)
    xy, offsets = read_trajectories(run_dir / "train_trajectories.npz")
    params, info = ship_params(load_run_config(run_dir)), run_info(run_dir)
    n_episodes = max(1, len(offsets) - 1)
    episode = np.searchsorted(offsets, np.arange(len(xy)), side="right") - 1
    same = episode[:-1] == episode[1:]
    segments = np.stack((xy[:-1], xy[1:]), axis=1)[same]
    norm = Normalize(0, max(1, n_episodes - 1))
    fig = _figure("train_trajectories")
    ax = fig.subplots()
    draw_field(ax, params)
    cmap = "rainbow"  # purple -> blue -> green -> red
    lines = LineCollection(segments, cmap=cmap, norm=norm, linewidths=0.8)
    lines.set_array(episode[:-1][same])
    ax.add_collection(lines)
    starts = offsets[:-1][offsets[:-1] < len(xy)]
    ax.scatter(xy[starts, 0], xy[starts, 1], c=episode[starts], cmap=cmap, norm=norm, s=8)
    fig.colorbar(lines, ax=ax, label="training episode")
    ax.set_title(f"{_title(info)}: {len(offsets) - 1} training episodes")
    ax.legend(loc="lower right")
    return _save(fig, Path(out) if out else run_dir / "train_trajectories.png")


def greedy_starts(params: ShipParams) -> torch.Tensor:
    """The fixed start and 12 starts spread over the field with headings all around."""
    size = params.field_size
    states = [FIXED_START]
    for k, (fx, fy) in enumerate((fx, fy) for fy in (0.15, 0.5, 0.8) for fx in
                                 (0.12, 0.38, 0.62, 0.88)):
        heading = ((3 * k) % 8) * math.pi / 4 - math.pi
        states.append((fx * size, fy * size, heading, 0.0))
    return torch.tensor(states, dtype=torch.float32)


def plot_greedy_trajectories(run_dir, out=None, starts=None) -> Path:
    """The run's greedy policy from :func:`greedy_starts` (or given starts), by outcome."""
    run_dir = Path(run_dir)
    cfg = load_run_config(run_dir)
    params, reward, info = ship_params(cfg), reward_params(cfg), run_info(run_dir)
    policy = load_policy(run_dir / "policy.pt", params)
    if starts is None:
        starts = greedy_starts(params)
    starts = torch.as_tensor(starts, dtype=torch.float32)
    starts = starts.reshape(-1, starts.shape[-1] if starts.dim() > 1 else 4)
    random_course = params.course.name == "random"
    if random_course:  # each episode has its own gates: a few keep the figure readable
        starts = starts[:len(COURSE_COLOURS)]
    with one_cpu_thread():
        result = rollout(policy, starts, params, reward, record_paths=True)
    fig = _figure("greedy_trajectories")
    ax = fig.subplots()
    draw_field(ax, params)
    for i, (start, outcome, path) in enumerate(zip(result.starts, result.outcome, result.paths,
                                                   strict=True)):
        colour = COURSE_COLOURS[i] if random_course else OUTCOME_COLOURS[str(outcome)]
        ax.plot(path[:, 0], path[:, 1], color=colour, lw=1.5)
        draw_ship(ax, start, params, color=colour)
        if random_course:
            draw_gates(ax, result.courses[i], color=colour, lw=3)
        if params.has_current:  # the episode's current (start columns 5-6)
            draw_current(ax, start[:2], start[4:6], params)
    if random_course:  # the legend names each episode's outcome: its colour is not one
        handles = [Patch(color=COURSE_COLOURS[i], label=f"course {i + 1}: "
                         f"{str(o).replace('_', ' ')}, {n} of {len(course)} gates")
                   for i, (o, n, course) in enumerate(zip(result.outcome, result.gates_passed,
                                                          result.courses, strict=True))]
    else:
        handles = [Patch(color=c, label=f"{o.replace('_', ' ')}: "
                         f"{int((result.outcome == o).sum())}")
                   for o, c in OUTCOME_COLOURS.items()]
    if params.has_current:
        handles.append(Patch(color=CURRENT_COLOUR, label="the episode's current "
                             f"({CURRENT_ARROW_M:g} m: {params.current.max_speed:g} m/s)"))
    ax.legend(handles=handles, loc="lower right")
    ax.set_title(f"{_title(info)}: greedy policy from {len(result)} starts")
    return _save(fig, Path(out) if out else run_dir / "greedy_trajectories.png")


def map_cases(params: ShipParams) -> list[tuple[str, float, tuple[float, float]]]:
    """The panels of a success map: (label, start heading, current (c_x, c_y)). Without a
    current, the four headings of :data:`HEADINGS`; with one, starts heading north under no
    current and under the fastest current flowing east, south and west."""
    if not params.has_current:
        return [(f"heading {name}", heading, (0.0, 0.0)) for name, heading in HEADINGS]
    c = params.current.max_speed
    return [("no current", 0.0, (0.0, 0.0)), (f"{c:g} m/s current to the east", 0.0, (c, 0.0)),
            (f"{c:g} m/s current to the south", 0.0, (0.0, -c)),
            (f"{c:g} m/s current to the west", 0.0, (-c, 0.0))]


def success_grid(controller, params: ShipParams, grid: int = MAP_GRID,
                 max_steps: int = MAP_MAX_STEPS):
    """Outcomes and steps ``[len(map_cases), grid (y), grid (x)]`` from a grid of starts at
    rest (theta_dot 0), one batched rollout of at most ``max_steps`` per gate (or the task's
    limit)."""
    params = replace(params, max_steps=min(params.max_steps, max_steps))
    centres = (np.arange(grid) + 0.5) * params.field_size / grid
    ys, xs = np.meshgrid(centres, centres, indexing="ij")
    cases = map_cases(params)
    starts = np.concatenate([
        np.stack((xs.ravel(), ys.ravel(), np.full(xs.size, h), np.zeros(xs.size))
                 + ((np.full(xs.size, c[0]), np.full(xs.size, c[1])) if params.has_current
                    else ()), -1)
        for _, h, c in cases
    ])
    with one_cpu_thread():
        result = rollout(controller, torch.tensor(starts, dtype=torch.float32), params)
    shape = (len(cases), grid, grid)
    return result.outcome.reshape(shape), result.steps.reshape(shape)


def plot_success_map(run_dir, out=None, grid: int = MAP_GRID,
                     baseline_grid: tuple | None = None) -> Path | None:
    """Outcome and steps to the gate (the course's end) over a grid of starts, learned policy
    vs pursuit (course-over-ground pursuit under a current). None for random courses: each
    episode has other gates, so a start has no outcome of its own. ``baseline_grid``: the
    pursuit's :func:`success_grid` on the same grid, computed when not given."""
    run_dir = Path(run_dir)
    params, info = ship_params(load_run_config(run_dir)), run_info(run_dir)
    if params.course.name == "random":
        return None
    horizon = min(params.max_steps, MAP_MAX_STEPS) * params.num_gates
    baseline = "course-over-ground pursuit" if params.has_current else "pursuit baseline"
    if baseline_grid is None:
        baseline_grid = pursuit_success_grid(params, grid)
    maps = {
        "learned policy": success_grid(load_policy(run_dir / "policy.pt", params), params, grid),
        baseline: baseline_grid,
    }
    cases = map_cases(params)
    passed_steps = [s[o == PASSED] for o, s in maps.values()]
    top = max([1] + [int(s.max()) for s in passed_steps if s.size])
    norm, size = Normalize(0, top), params.field_size
    fig = _figure("success_map")
    axes = fig.subplots(2, len(cases), sharex=True, sharey=True)
    for row, (label, (outcome, steps)) in enumerate(maps.items()):
        for col, (name, heading, current) in enumerate(cases):
            ax = axes[row, col]
            rgba = image_rgba(outcome[col], steps[col], norm)
            ax.imshow(rgba, origin="lower", extent=(0, size, 0, size), interpolation="nearest")
            draw_gates(ax, fixed_course(params).numpy(), color="white", lw=3)
            draw_ship(ax, (0.1 * size, 0.1 * size, heading), params, color="white")
            draw_current(ax, (0.9 * size, 0.12 * size), current, params)
            rate = float((outcome[col] == PASSED).mean())
            # two lines: four panels side by side leave no room for one long title each
            ax.set_title(f"{label}: {rate:.0%} passed\n{name}", fontsize=9)
            ax.set_xlim(0, size)
            ax.set_ylim(0, size)
            ax.set_aspect("equal")
            if row == 1:
                ax.set_xlabel("start x (m)")
            if col == 0:
                ax.set_ylabel("start y (m)")
    fig.colorbar(ScalarMappable(norm, "viridis"), ax=axes, shrink=0.8,
                 label="steps to the gate (0.2 s each)")
    fig.legend(handles=[Patch(color=_OOB_RGBA, label="left the field"),
                        Patch(color=_TIMEOUT_RGBA, label=f"not at the gate in {horizon} steps")],
               loc="outside lower center", ncols=2)
    fig.suptitle(f"{_title(info)}: outcome from a {grid} x {grid} grid of starts at rest")
    return _save(fig, Path(out) if out else run_dir / "success_map.png")


_OOB_RGBA = (0.8, 0.15, 0.15, 1.0)
_TIMEOUT_RGBA = (0.6, 0.6, 0.6, 1.0)


def image_rgba(outcome: np.ndarray, steps: np.ndarray, norm: Normalize) -> np.ndarray:
    """Colour per cell: steps to the gate on viridis, red out of bounds, grey timed out."""
    from matplotlib import colormaps

    rgba = colormaps["viridis"](norm(steps.astype(float)))
    rgba[outcome == OUT_OF_BOUNDS] = _OOB_RGBA
    rgba[outcome == TIMED_OUT] = _TIMEOUT_RGBA
    return rgba


def figure_baselines(run_dir, grid: int = MAP_GRID, random_episodes: int = 200) -> dict:
    """What a run's figures draw that its policy does not decide: the random controller's
    level of the learning curve and the pursuit's success grid of the success map (none for
    random courses), for :func:`write_run_figures`'s ``baselines``. A training run computes
    them in its background process while it trains (``GreedyEvaluator.when_idle``), so
    that the figures at its end roll the policy alone. Needs only the run's config."""
    run_dir = Path(run_dir)
    cfg, info = load_run_config(run_dir), run_info(run_dir)
    params = ship_params(cfg)
    baselines = {"grid": grid, "random_episodes": random_episodes,
                 "level": random_level(params, reward_params(cfg), str(info["init"]),
                                       random_episodes)}
    if params.course.name != "random":
        baselines["baseline_grid"] = pursuit_success_grid(params, grid)
    return baselines


def pursuit_success_grid(params: ShipParams, grid: int = MAP_GRID):
    """The success map's lower row: :func:`success_grid` of the pursuit (the course-over-ground
    pursuit under a current)."""
    return success_grid(PursuitController(params, over_ground=True), params, grid)


def write_run_figures(run_dir, grid: int = MAP_GRID, random_episodes: int = 200,
                      worker=None, baselines: dict | None = None) -> list[Path]:
    """Write all four figures of a run folder into it; their paths.

    Needs ``episodes.csv``, ``train_trajectories.npz``, ``policy.pt`` (and reads
    ``.hydra/config.yaml`` for the task); a missing or malformed file raises an error naming it.
    With a ``worker`` (:class:`shiprl.training.background.RolloutWorker`, idle) the success
    map, the slowest figure, is drawn there while this process draws the other three.
    ``baselines`` (:func:`figure_baselines` of this folder, for the same ``grid`` and
    ``random_episodes``) spares the rollouts that do not depend on the policy.
    """
    run_dir = Path(run_dir)
    if baselines is None or (baselines["grid"], baselines["random_episodes"]) != (grid,
                                                                                 random_episodes):
        baselines = {}  # none, or computed for other figures
    level, baseline_grid = baselines.get("level"), baselines.get("baseline_grid")
    if worker is not None:
        worker.submit_call(plot_success_map, run_dir, grid=grid, baseline_grid=baseline_grid)
    figures = [
        plot_learning_curve(run_dir, random_episodes=random_episodes, level=level),
        plot_train_trajectories(run_dir),
        plot_greedy_trajectories(run_dir),
        worker.result() if worker is not None
        else plot_success_map(run_dir, grid=grid, baseline_grid=baseline_grid),
    ]
    return [f for f in figures if f is not None]


# ----------------------------------------------------------------------------- multirun
def plot_multirun_learning_curves(folder, out=None, random_episodes: int = 200) -> Path:
    """Per init (rows): mean over seeds of each algorithm's smoothed return and success, with a
    Student-t 95% band, up to the episode count of its shortest seed."""
    folder = Path(folder)
    groups: dict[str, dict[str, list[dict]]] = {}
    tasks: dict[str, Path] = {}
    for job in job_dirs(folder):
        info = run_info(job)
        init, algo = str(info["init"]), str(info["algo"])
        groups.setdefault(init, {}).setdefault(algo, []).append(read_episodes(job /
                                                                              "episodes.csv"))
        tasks.setdefault(init, job)
    if not groups:
        raise ValueError(f"{folder}: not a multirun folder: no numbered job folders")
    fig = _figure("learning_curves", rows=len(groups))
    axes = np.atleast_2d(fig.subplots(len(groups), 2, squeeze=False))
    for row, init in enumerate(sorted(groups)):
        cfg = load_run_config(tasks[init])
        level = random_level(ship_params(cfg), reward_params(cfg), init, random_episodes)
        for col, (column, label) in enumerate((("return", "return per episode"),
                                               ("success", "success rate"))):
            ax = axes[row, col]
            for k, (algo, runs) in enumerate(sorted(groups[init].items())):
                _band(ax, runs, column, ALGO_COLOURS.get(algo, f"C{k + 2}"),
                      f"{algo} ({len(runs)} seeds)")
            ax.axhline(level[col], color="0.3", ls="--", label="random controller")
            ax.set_title(f"{init} start: {label}")
            ax.set_xlabel("training episode")
            ax.set_ylabel(label + (" (smoothed)" if col == 0 else ", moving mean"))
            if col == 1:
                ax.set_ylim(-0.03, 1.03)
            ax.legend(loc="best")
    return _save(fig, Path(out) if out else folder / "learning_curves.png")


def _band(ax, runs: list[dict], column: str, colour: str, label: str) -> None:
    length = min(len(r[column]) for r in runs)
    if length == 0:
        return
    window = default_window(length)
    curves = np.stack([smooth(r[column][:length], window) for r in runs])
    x = np.arange(length)
    mean = curves.mean(0)
    ax.plot(x, mean, color=colour, lw=2, label=label)
    if len(runs) > 1:
        half = stats.t.ppf(0.975, len(runs) - 1) * curves.std(0, ddof=1) / math.sqrt(len(runs))
        low, high = mean - half, mean + half
        if column == "success":
            low, high = np.clip(low, 0, 1), np.clip(high, 0, 1)
        ax.fill_between(x, low, high, color=colour, alpha=0.25, lw=0)


def read_evaluations(path: str | Path) -> dict[str, np.ndarray]:
    """``evaluations.csv`` as float columns (frames, wall_time_s, success_rate, ...)."""
    with Path(path).open() as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in (rows[0] if rows else {})}


def plot_multirun_validation_curves(folder, out=None) -> Path:
    """Per init (rows): validation success against frames (left) and wall time (right), one
    thin line per seed in the algorithm's colour."""
    folder = Path(folder)
    groups: dict[str, list[tuple[str, dict]]] = {}
    for job in job_dirs(folder):
        if not (job / "evaluations.csv").is_file():
            continue
        info = run_info(job)
        evals = read_evaluations(job / "evaluations.csv")
        if evals:
            groups.setdefault(str(info["init"]), []).append((str(info["algo"]), evals))
    if not groups:
        raise ValueError(f"{folder}: no job with evaluations.csv")
    fig = _figure("validation_curves", rows=len(groups))
    axes = np.atleast_2d(fig.subplots(len(groups), 2, squeeze=False))
    for row, init in enumerate(sorted(groups)):
        labelled = set()
        for algo, evals in groups[init]:
            colour = ALGO_COLOURS.get(algo, "0.5")
            label = None if algo in labelled else algo
            labelled.add(algo)
            for col, x in enumerate(("frames", "wall_time_s")):
                axes[row, col].plot(evals[x], evals["success_rate"], color=colour, lw=1,
                                    alpha=0.8, label=label)
        for col, xlabel in enumerate(("frames", "wall time (s)")):
            ax = axes[row, col]
            ax.set_title(f"{init} start: validation success")
            ax.set_xlabel(xlabel)
            ax.set_ylabel("success rate")
            ax.set_ylim(-0.03, 1.03)
            ax.legend(loc="lower right")
    return _save(fig, Path(out) if out else folder / "validation_curves.png")


# ----------------------------------------------------------------------------- CLI
def write_figures(folder, jobs: bool = False) -> list[Path]:
    """Figures for a run folder, or the sweep's learning curves for a multirun folder (and,
    with ``jobs``, every job's run figures)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such folder")
    if is_multirun(folder):
        paths = [plot_multirun_learning_curves(folder), plot_multirun_validation_curves(folder)]
        if jobs:
            for job in job_dirs(folder):
                paths += write_run_figures(job)
        return paths
    if (folder / "episodes.csv").is_file() or (folder / "policy.pt").is_file():
        return write_run_figures(folder)
    raise ValueError(
        f"{folder}: neither a run folder (episodes.csv, train_trajectories.npz, policy.pt) nor "
        "a multirun folder (numbered job folders 0/, 1/, ... holding run folders)"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m shiprl.plots", description="PNG figures of a run or multirun folder."
    )
    parser.add_argument("folder", help="a run folder or a multirun folder")
    parser.add_argument("--jobs", action="store_true",
                        help="for a multirun folder, also write every job's run figures")
    args = parser.parse_args(argv)
    try:
        paths = write_figures(args.folder, jobs=args.jobs)
    except (ValueError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    for path in paths:
        print(path)
    return 0

