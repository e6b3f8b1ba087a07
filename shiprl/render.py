"""Drawing the field, the gate and ship paths with matplotlib (shared by rendering and plots)."""

from __future__ import annotations

import math

import numpy as np

from shiprl.envs.dynamics import ShipParams


def draw_field(ax, params: ShipParams) -> None:
    """Draw the field's border and the gate on a matplotlib axes, in metres."""
    size = params.field_size
    ax.plot([0, size, size, 0, 0], [0, 0, size, size, 0], color="0.3", lw=1)
    (ax_, ay), (bx, by) = params.gate_start, params.gate_end
    ax.plot([ax_, bx], [ay, by], color="tab:green", lw=4, solid_capstyle="butt", label="gate")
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
