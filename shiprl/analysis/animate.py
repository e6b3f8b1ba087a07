"""Animate a run's greedy policy: ``python -m shiprl.animate RUN_DIR``.

Rolls the run's ``policy.pt`` (noise-free) from a few start states at once on the run's field
and writes a GIF (or an MP4, where ffmpeg is installed): every ship's outline and heading,
its wake, the gate (a fixed course's numbered gates; with random courses, each ship's own in
its colour) and the field's border, with the simulated time in the title.

The random starts are drawn from a seed of the animation's own (``--seed``, default
:data:`ANIMATION_SEED`), not from the validation starts (``eval.validation_seed``) nor the test
starts (``eval.test_seed``): an animation illustrates a policy, it measures nothing. A run
trained from the fixed start is shown from the fixed start.

    python -m shiprl.animate outputs/2026-12-13/10-00-00                  # -> episodes.gif
    python -m shiprl.animate RUN_DIR --episodes 6 --fps 25 --stride 5 -o ships.mp4

Drawn on matplotlib's Agg canvas without pyplot; GIFs are written by Pillow (a dependency of
matplotlib), MP4s by matplotlib's ffmpeg writer.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

ANIMATION_SEED = 2718  # the starts of animations: neither validation (2024) nor test (12345)
COLOURS = ("tab:blue", "tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive",
           "tab:cyan", "tab:red", "tab:gray", "tab:green")
# Outline of the hull in units of its length, (starboard, forward) from its centre: a bow,
# straight sides and a flat stern. Drawn 4% of the field long (the real 3 m/s ship would be
# invisible at the field's scale).
HULL = np.array([(0.0, 0.5), (0.2, 0.15), (0.2, -0.5), (-0.2, -0.5), (-0.2, 0.15)])
HULL_LENGTH = 0.04  # of the field size
HOLD_S = 1.0  # seconds the last frame is shown before the animation loops


class AnimationError(RuntimeError):
    """A one-line reason why the animation cannot be made."""


@dataclass
class Episodes:
    """Greedy episodes: ``states`` [T + 1, M, 3] (x, y, theta), frozen once a ship is done;
    ``steps`` [M] until each ended, ``outcome`` [M] ("passed" | "out_of_bounds" |
    "timed_out") and, with a course, each episode's gates ``courses`` [M, K, 4]."""

    states: np.ndarray
    steps: np.ndarray
    outcome: np.ndarray
    courses: np.ndarray | None = None


@torch.no_grad()
def greedy_episodes(policy, starts: torch.Tensor, params, reward=None,
                    seed: int = ANIMATION_SEED) -> Episodes:
    """Roll ``policy`` from every start at once, keeping each step's position and heading
    (``seed``: what the environment draws, currents and random courses).

    The same loop as :func:`shiprl.evaluation.rollout.rollout`, which keeps only positions;
    the heading is drawn from the state itself (with a current, the ship does not sail where it
    points).
    """
    from shiprl.envs import ShipSteeringEnv
    from shiprl.evaluation.rollout import OUT_OF_BOUNDS, PASSED, TIMED_OUT

    m = starts.shape[0]
    env = ShipSteeringEnv(num_ships=m, params=params, reward=reward, seed=seed)
    td = env.reset_to(starts)
    courses = td["course"].numpy().copy() if "course" in td.keys() else None
    active = torch.ones(m, dtype=torch.bool)
    steps = torch.zeros(m, dtype=torch.int64)
    outcome = np.full(m, TIMED_OUT, dtype=object)
    frames = [td["observation"][:, :3].clone()]
    while bool(active.any()):
        td["action"] = torch.as_tensor(policy(td["observation"]), dtype=torch.float32).reshape(
            m, 1) * active.unsqueeze(-1)
        td = env.step(td)
        nxt = td["next"]
        steps += active
        outcome[(nxt["success"].squeeze(-1) & active).numpy()] = PASSED
        outcome[(nxt["out_of_bounds"].squeeze(-1) & active).numpy()] = OUT_OF_BOUNDS
        now = nxt["observation"][:, :3]
        frames.append(torch.where(active.unsqueeze(-1), now, frames[-1]))
        active &= ~nxt["done"].squeeze(-1)
        td = nxt.exclude("reward", "done", "terminated", "truncated")
    return Episodes(torch.stack(frames).numpy(), steps.numpy(), outcome.astype(str), courses)


def hull(x: float, y: float, theta: float, length: float) -> np.ndarray:
    """Corners [5, 2] of the hull outline at (x, y), heading ``theta`` (from north to east)."""
    forward = np.array([math.sin(theta), math.cos(theta)])
    starboard = np.array([math.cos(theta), -math.sin(theta)])
    return np.array([x, y]) + length * (HULL[:, :1] * starboard + HULL[:, 1:] * forward)


def start_states(cfg, params, episodes: int, seed: int) -> tuple[torch.Tensor, str]:
    """The animation's starts and their description: the fixed start for a fixed-start run,
    else ``episodes`` random starts drawn with ``seed``."""
    from shiprl.envs import sample_starts

    init = str(cfg.env.init) if cfg is not None and "env" in cfg else "random"
    if init == "fixed":
        return sample_starts(1, "fixed", params, None), "the fixed start"
    starts = sample_starts(episodes, "random", params, torch.Generator().manual_seed(seed))
    return starts, f"{episodes} random starts (animation seed {seed})"


def animate(run_dir: str | Path, output: str | Path | None = None, episodes: int = 4,
            fps: int = 20, stride: int = 10, seed: int = ANIMATION_SEED, size_px: int = 480,
            policy_name: str = "policy.pt") -> Path:
    """Write the animation of ``run_dir``'s ``policy_name``; returns its path. One frame
    shows every ``stride`` simulation steps."""
    from matplotlib import animation
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Polygon

    from shiprl.analysis.plots import run_info
    from shiprl.analysis.render import draw_field, draw_gates
    from shiprl.evaluation.evaluate import load_policy, load_run_config, one_cpu_thread
    from shiprl.evaluation.rollout import PASSED
    from shiprl.validation import reward_params, ship_params

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise AnimationError(f"{run_dir}: no such run folder")
    output = Path(output) if output else run_dir / f"episodes.{default_format()}"
    fmt = output.suffix.lower().lstrip(".")
    if fmt not in ("gif", "mp4"):
        raise AnimationError(f"--output={output} is invalid: expected a .gif or .mp4 file")
    if fmt == "mp4" and not animation.writers.is_available("ffmpeg"):
        raise AnimationError(f"--output={output}: ffmpeg is not installed; write a .gif")
    cfg = load_run_config(run_dir)
    params, reward = ship_params(cfg), reward_params(cfg)
    try:
        policy = load_policy(run_dir / policy_name, params)
    except (FileNotFoundError, ValueError) as err:
        raise AnimationError(str(err)) from None
    starts, described = start_states(cfg, params, episodes, seed)
    with one_cpu_thread():
        result = greedy_episodes(policy, starts, params, reward, seed)

    info = run_info(run_dir)
    total = int(result.steps.max())
    frame_steps = list(range(0, total + 1, stride))
    if frame_steps[-1] != total:
        frame_steps.append(total)
    frame_steps += [total] * math.ceil(HOLD_S * fps)

    dpi = 100
    fig = Figure(figsize=(size_px / dpi, size_px / dpi), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.14, 0.1, 0.82, 0.76))
    draw_field(ax, params)  # the border and a fixed course's gates
    if result.courses is not None and params.course.name == "random":  # each ship's own
        for i, course in enumerate(result.courses):
            draw_gates(ax, course, color=COLOURS[i % len(COLOURS)], lw=2)
    ax.xaxis.label.set_fontsize(8)
    ax.yaxis.label.set_fontsize(8)
    ax.tick_params(labelsize=7)
    length = HULL_LENGTH * params.field_size
    wakes, ships = [], []
    for i in range(result.states.shape[1]):
        colour = COLOURS[i % len(COLOURS)]
        x0, y0 = result.states[0, i, :2]
        ax.plot([x0], [y0], "o", color=colour, ms=3)
        wakes.append(ax.plot([], [], color=colour, lw=1)[0])
        ships.append(ax.add_patch(Polygon(hull(*result.states[0, i], length), closed=True,
                                          facecolor=colour, edgecolor="black", lw=0.8)))
    fig.suptitle(f"{info['algo']}, {info['init']} start, seed {info['seed']}: greedy policy\n"
                 f"from {described}", fontsize=8)
    title = ax.set_title("", fontsize=8)

    def draw(frame: int):
        t = frame_steps[frame]
        for i, (wake, ship) in enumerate(zip(wakes, ships, strict=True)):
            wake.set_data(result.states[: t + 1, i, 0], result.states[: t + 1, i, 1])
            ship.set_xy(hull(*result.states[t, i], length))
        passed = int(((result.outcome == PASSED) & (result.steps <= t)).sum())
        title.set_text(f"t = {t * params.dt:.0f} s   passed: {passed}/{len(result.steps)}")
        return [*wakes, *ships, title]

    anim = animation.FuncAnimation(fig, draw, frames=len(frame_steps), blit=False)
    writer = (animation.PillowWriter(fps=fps) if fmt == "gif"
              else animation.FFMpegWriter(fps=fps, codec="h264"))
    tmp = output.with_name(output.stem + ".tmp" + output.suffix)
    anim.save(str(tmp), writer=writer, dpi=dpi)
    tmp.replace(output)
    return output


def default_format() -> str:
    """``mp4`` where matplotlib finds ffmpeg, else ``gif``."""
    from matplotlib import animation

    return "mp4" if animation.writers.is_available("ffmpeg") else "gif"


def _positive(name: str):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = 0
        if value < 1:
            raise argparse.ArgumentTypeError(f"{name}={text} is invalid: expected an integer "
                                             ">= 1")
        return value
    return parse


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m shiprl.animate",
        description="Animate a run's greedy policy on the field (GIF, or MP4 with ffmpeg).")
    parser.add_argument("run_dir", help="a run folder holding policy.pt")
    parser.add_argument("-o", "--output", help="the .gif or .mp4 file (default: "
                        "RUN_DIR/episodes.mp4 with ffmpeg, else RUN_DIR/episodes.gif)")
    parser.add_argument("--episodes", type=_positive("--episodes"), default=4,
                        help="ships sailing at once from random starts (default 4)")
    parser.add_argument("--fps", type=_positive("--fps"), default=20,
                        help="frames per second (default 20)")
    parser.add_argument("--stride", type=_positive("--stride"), default=10,
                        help="simulation steps (0.2 s each) per frame (default 10)")
    parser.add_argument("--seed", type=int, default=ANIMATION_SEED,
                        help=f"seed of the random starts (default {ANIMATION_SEED}, the "
                        "animations' own: neither the validation nor the test starts)")
    parser.add_argument("--size", type=_positive("--size"), default=480,
                        help="width and height in pixels (default 480)")
    parser.add_argument("--policy", default="policy.pt",
                        help="the policy file in RUN_DIR (default policy.pt; or policy_last.pt)")
    args = parser.parse_args(argv)
    try:
        path = animate(args.run_dir, args.output, episodes=args.episodes, fps=args.fps,
                       stride=args.stride, seed=args.seed, size_px=args.size,
                       policy_name=args.policy)
    except AnimationError as err:
        print(f"shiprl.animate: {err}", file=sys.stderr)
        return 1
    print(path)
    return 0

