"""Drawing the field, the gate and ship paths with matplotlib (shared by rendering and plots)."""

from __future__ import annotations

import math

import numpy as np

from shiprl.envs.dynamics import ShipParams


def draw_gates(ax, gates, color="tab:green", numbered: bool = True, lw: float = 4) -> None:
    """Draw a course's gates ``[K, 4]`` (ax, ay, bx, by), numbered in the order they are
    passed."""
    gates = np.asarray(gates, dtype=float).reshape(-1, 4)
    for k, (ax_, ay, bx, by) in enumerate(gates):
        # above the paths (zorder 2), so that many paths through a gate do not hide it
        ax.plot([ax_, bx], [ay, by], color=color, lw=lw, solid_capstyle="butt", zorder=3,
                label="gate" if k == 0 else None)
        if numbered and len(gates) > 1:
            ax.annotate(str(k + 1), (0.5 * (ax_ + bx), 0.5 * (ay + by)), xytext=(6, 6),
                        textcoords="offset points", color=color, fontsize=10,
                        fontweight="bold", zorder=4,
                        bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none",
                              "alpha": 0.85})


def draw_field(ax, params: ShipParams, gates=None) -> None:
    """Draw the field's border and the gate (a fixed course's gates, numbered in order, or
    the given ``gates``; a random course draws none) on a matplotlib axes, in metres."""
    size = params.field_size
    ax.plot([0, size, size, 0, 0], [0, 0, size, size, 0], color="0.3", lw=1)
    if gates is None and params.course.name != "random":
        from shiprl.envs.task import fixed_course

        gates = fixed_course(params).numpy()
    if gates is not None:
        draw_gates(ax, gates)
    ax.set_xlim(-0.03 * size, 1.03 * size)
    ax.set_ylim(-0.03 * size, 1.03 * size)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, east)")
    ax.set_ylabel("y (m, north)")


def draw_ship(ax, state, params: ShipParams, color="black") -> None:
    """An arrow at the ship's position along its heading (from north towards east)."""
    x, y, theta = float(state[0]), float(state[1]), float(state[2])
    length = 0.04 * params.field_size
    ax.annotate(
        "",
        xy=(x + length * math.sin(theta), y + length * math.cos(theta)),
        xytext=(x, y),
        arrowprops={"arrowstyle": "-|>", "color": color, "lw": 1.5},
    )


CURRENT_COLOUR = "cyan"  # the water current's arrows (figures and their legends)
CURRENT_ARROW_M = 60.0  # an arrow's length in metres at the task's fastest current


def draw_current(ax, at, current, params: ShipParams, color=CURRENT_COLOUR) -> None:
    """An arrow from ``at`` (x, y) along the water current (c_x, c_y), CURRENT_ARROW_M long
    at ``params.current.max_speed`` (shorter for a slower current; nothing for none)."""
    cx, cy = float(current[0]), float(current[1])
    if cx == 0.0 and cy == 0.0:
        return
    scale = CURRENT_ARROW_M / params.current.max_speed
    x, y = float(at[0]), float(at[1])
    ax.annotate("", xy=(x + scale * cx, y + scale * cy), xytext=(x, y),
                arrowprops={"arrowstyle": "-|>", "color": color, "lw": 2})


def render_field(params: ShipParams, paths, state=None, size_px: int = 400) -> np.ndarray:
    """An RGB image ``[size_px, size_px, 3]`` uint8 of the field, gate, paths and the ship."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    dpi = 100
    fig = Figure(figsize=(size_px / dpi, size_px / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0.12, 0.1, 0.85, 0.85))
    draw_field(ax, params)
    for path in paths:
        path = np.asarray(path)
        if len(path):
            ax.plot(path[:, 0], path[:, 1], color="tab:blue", lw=1)
    if state is not None:
        draw_ship(ax, state, params)
    canvas.draw()
    image = np.asarray(canvas.buffer_rgba())[..., :3].copy()
    return image


def pursuit_path(params: ShipParams | None = None, start=None) -> np.ndarray:
    """Positions ``[steps + 1, 2]`` of the pursuit baseline (:class:`PursuitController`)
    sailing from ``start`` (default: the fixed start) until the episode ends."""
    import torch

    from shiprl.envs.ship_env import FIXED_START
    from shiprl.evaluation.baselines import PursuitController
    from shiprl.evaluation.rollout import rollout

    params = params or ShipParams()
    starts = torch.tensor([FIXED_START if start is None else start], dtype=torch.float32)
    return rollout(PursuitController(params), starts, params, record_paths=True).paths[0]


def save_field_picture(path="docs/field.png", params: ShipParams | None = None,
                       size_px: int = 600) -> np.ndarray:
    """Save a picture of the field and the gate with the pursuit path from the fixed start.

    Returns the drawn path. Command line: ``python -m shiprl.analysis.render [PATH]``.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from shiprl.envs.ship_env import FIXED_START

    params = params or ShipParams()
    track = pursuit_path(params)
    dpi = 100
    fig = Figure(figsize=(size_px / dpi, size_px / dpi), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.12, 0.1, 0.84, 0.82))
    draw_field(ax, params)
    seconds = (len(track) - 1) * params.dt
    ax.plot(track[:, 0], track[:, 1], color="tab:blue", lw=1.5,
            label=f"pursuit of the gate centre ({len(track) - 1} steps, {seconds:.0f} s)")
    draw_ship(ax, FIXED_START, params)
    ax.plot(*FIXED_START[:2], "o", color="black", ms=4, label="fixed start (50, 50), heading east")
    ax.legend(loc="lower right", fontsize=8)
    (ax_, ay), (bx, by) = params.gate_start, params.gate_end
    ax.set_title(f"Ship-steering field, gate ({ax_:g}, {ay:g})-({bx:g}, {by:g})", fontsize=10)
    fig.savefig(path, dpi=dpi)
    return track


if __name__ == "__main__":
    import sys

    save_field_picture(*sys.argv[1:2])
