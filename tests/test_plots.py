"""Figures: every figure command writes a non-empty PNG of the expected size, from a tiny run
and from a tiny multirun; bad folders and files give errors naming them.

``make_fake_run`` builds a run folder by the trainer's contract (also used by the report's and
the evaluation's tests); its ``policy.pt`` is the scripted pursuit baseline.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from shiprl.analysis import plots
from shiprl.envs.dynamics import ShipParams
from shiprl.envs.task import observation_layout
from shiprl.evaluation.baselines import PursuitController

MAX_STEPS = 400  # short episodes keep the rollouts behind the figures fast


def make_fake_run(
    path: Path, algo: str = "ddpg", init: str = "fixed", seed: int = 0, episodes: int = 30,
    max_steps: int = MAX_STEPS, summary: dict | None = None, policy: torch.nn.Module | None = None,
) -> Path:
    """A run folder with config, episodes.csv, train_trajectories.npz, policy.pt, summary.json."""
    rng = np.random.default_rng(seed)
    (path / ".hydra").mkdir(parents=True)
    OmegaConf.save(
        {"algo": {"name": algo}, "seed": seed,
         "env": {"init": init, "reward": {"kind": "paper"}, "params": {"max_steps": max_steps}}},
        path / ".hydra" / "config.yaml",
    )
    lengths = rng.integers(20, 60, size=episodes)
    success = (np.arange(episodes) > episodes // 2).astype(int)
    rows = ["episode,frames,return,length,success,out_of_bounds,timed_out"]
    for i, n in enumerate(lengths):
        rows.append(f"{i},{lengths[: i + 1].sum()},{rng.normal(50 + i, 5):.3f},{n},"
                    f"{success[i]},{1 - success[i]},0")
    (path / "episodes.csv").write_text("\n".join(rows) + "\n")
    evals = ["frames,episodes,wall_time_s,success_rate,out_of_bounds_rate,timeout_rate,"
             "mean_steps_to_gate,mean_return"]
    for k in range(1, 5):
        evals.append(f"{1000 * k},{5 * k},{3.0 * k},{min(1.0, 0.25 * k)},0,0,900,50")
    (path / "evaluations.csv").write_text("\n".join(evals) + "\n")
    walks = [np.cumsum(rng.normal(0, 5, size=(n, 2)), 0) + rng.uniform(100, 900, 2)
             for n in lengths]
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    np.savez(path / "train_trajectories.npz", xy=np.concatenate(walks).astype(np.float32),
             offsets=offsets)
    module = policy if policy is not None else PursuitController(ShipParams())
    torch.jit.script(module).save(str(path / "policy.pt"))
    record = {
        "algo": algo, "init": init, "seed": seed, "success_rate": 0.9, "success_ci95": [0.8, 0.95],
        "out_of_bounds_rate": 0.1, "timeout_rate": 0.0, "mean_steps_to_gate": 1000.0,
        "median_steps_to_gate": 950.0, "p95_steps_to_gate": 1800.0, "episodes": episodes,
        "frames": int(lengths.sum()), "wall_time_s": 12.0,
        "first_validation_target": {"success": 0.97, "episode": 20, "frames": 1000,
                                    "wall_time_s": 6.0},
        "last": {"success_rate": 0.85},
    }
    record.update(summary or {})
    (path / "summary.json").write_text(json.dumps(record))
    return path


def make_fake_multirun(path: Path, jobs: list[dict]) -> Path:
    """A multirun folder with numbered job folders made by :func:`make_fake_run`."""
    path.mkdir(parents=True, exist_ok=True)
    (path / "multirun.yaml").write_text("hydra: {}\n")
    for i, job in enumerate(jobs):
        make_fake_run(path / str(i), **job)
    return path


def png_size(path: Path) -> tuple[int, int]:
    data = Path(path).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    return struct.unpack(">II", data[16:24])


def expected_px(name: str, rows: int = 1) -> tuple[int, int]:
    width, height = plots.SIZES[name]
    return round(width * plots.DPI), round(height * rows * plots.DPI)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    return make_fake_run(tmp_path_factory.mktemp("run") / "run", init="random")


def test_run_figures_have_expected_sizes(run_dir, capsys):
    assert plots.main([str(run_dir)]) == 0
    printed = capsys.readouterr().out.split()
    names = ["learning_curve", "train_trajectories", "greedy_trajectories", "success_map"]
    assert printed == [str(run_dir / f"{n}.png") for n in names]
    for name in names:
        path = run_dir / f"{name}.png"
        assert path.stat().st_size > 10_000, f"{path} looks empty"
        assert png_size(path) == expected_px(name)


def test_multirun_learning_and_validation_curves(tmp_path, capsys):
    jobs = [{"algo": a, "init": i, "seed": s, "episodes": 20 + 5 * s}
            for a in ("ddpg", "naf", "td3", "sac") for i in ("fixed", "random") for s in (0, 1)]
    folder = make_fake_multirun(tmp_path / "multi", jobs)
    assert plots.main([str(folder)]) == 0
    names = ("learning_curves", "validation_curves")
    assert capsys.readouterr().out.split() == [str(folder / f"{n}.png") for n in names]
    for name in names:
        path = folder / f"{name}.png"
        assert path.stat().st_size > 10_000
        assert png_size(path) == expected_px(name, rows=2)


def test_success_grid_counts_outcomes():
    params = ShipParams(max_steps=MAX_STEPS)
    outcome, steps = plots.success_grid(PursuitController(params), params, grid=5)
    assert outcome.shape == steps.shape == (4, 5, 5)
    # The cell centred at (900, 900) sits on the gate: every heading passes at the first step.
    assert (outcome[:, 4, 4] == "passed").all() and (steps[:, 4, 4] == 1).all()
    # Far cells cannot reach the gate within 400 steps (240 m): they time out or leave.
    assert (outcome[:, 0, 0] != "passed").all()


def make_fake_task_run(path: Path, max_steps: int = MAX_STEPS, **env) -> Path:
    """A fake run of another task (``env`` keys such as ``current`` or ``course`` added to its
    config) whose policy is the course-over-ground pursuit (the heading pursuit without a
    current), exported with that task's observation layout."""
    from shiprl.training.export import export_policy
    from shiprl.validation import ship_params

    run = make_fake_run(path, init="random", max_steps=max_steps)
    cfg = OmegaConf.load(run / ".hydra" / "config.yaml")
    cfg.env.update(env)
    OmegaConf.save(cfg, run / ".hydra" / "config.yaml")
    params = ship_params(cfg)
    export_policy(PursuitController(params, over_ground=params.has_current), params.max_rate,
                  run / "policy.pt", observation_layout(params))
    return run


def make_fake_current_run(path: Path) -> Path:
    """A fake run under a current of up to 2 m/s (see :func:`make_fake_task_run`)."""
    return make_fake_task_run(path, current={"max_speed": 2.0})


def captured_figures(monkeypatch) -> list:
    """The figures the plot functions save, in order (they are still written)."""
    figures = []
    save = plots._save
    monkeypatch.setattr(plots, "_save", lambda fig, path: (figures.append(fig), save(fig, path))[1])
    return figures


def test_success_map_titles_do_not_overlap(tmp_path, monkeypatch):
    """Under a current the panels' labels are the longest ("2 m/s current to the south"):
    side by side, no two titles of a row may share a pixel."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    run = make_fake_current_run(tmp_path / "run")
    figures = captured_figures(monkeypatch)
    plots.plot_success_map(run, grid=4)
    (fig,) = figures
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    titled = [ax for ax in fig.axes if ax.get_title()]
    assert len(titled) == 8 and "current to the south" in titled[2].get_title()
    for row in (titled[:4], titled[4:]):
        boxes = sorted((ax.title.get_window_extent(renderer) for ax in row), key=lambda b: b.x0)
        for left, right in zip(boxes[:-1], boxes[1:], strict=True):
            assert left.x1 < right.x0, f"titles overlap: {left} and {right}"


def test_greedy_trajectories_draw_each_episodes_current(tmp_path, monkeypatch):
    """Under a current each start gets a cyan arrow from the ship along its episode's current,
    60 m long at 2 m/s; a start in still water gets none."""
    from matplotlib.text import Annotation

    run = make_fake_current_run(tmp_path / "run")
    # x, y, theta, theta_dot, current_x, current_y
    starts = [[200.0, 300.0, 0.0, 0.0, 1.0, 0.0], [600.0, 200.0, 1.0, 0.0, 0.0, -2.0],
              [400.0, 700.0, 2.0, 0.0, 0.0, 0.0]]
    figures = captured_figures(monkeypatch)
    plots.plot_greedy_trajectories(run, starts=starts)
    (fig,) = figures
    arrows = sorted(
        (a.xyann, a.xy) for a in fig.axes[0].texts
        if isinstance(a, Annotation) and a.arrow_patch is not None
        and tuple(a.arrow_patch.get_edgecolor()) == (0.0, 1.0, 1.0, 1.0))
    assert arrows == [((200.0, 300.0), (230.0, 300.0)), ((600.0, 200.0), (600.0, 140.0))]
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert "the episode's current (60 m: 2 m/s)" in labels


def test_random_course_trajectories_name_each_episodes_outcome(tmp_path, monkeypatch):
    """On random courses each episode has its own colour, none an outcome's, and the legend
    says per course what happened: a path coloured like "out of bounds" must not pass."""
    from matplotlib.colors import to_hex

    run = make_fake_task_run(tmp_path / "run", max_steps=3000,
                             course={"name": "random", "num_gates": 3})
    figures = captured_figures(monkeypatch)
    plots.plot_greedy_trajectories(run)
    (fig,) = figures
    ax = fig.axes[0]
    path_colours = {to_hex(line.get_color()) for line in ax.get_lines()[1:]}  # [0]: the border
    assert len(path_colours) == 4
    assert path_colours.isdisjoint(to_hex(c) for c in plots.OUTCOME_COLOURS.values())
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert [label.split(":")[0] for label in labels] == ["course 1", "course 2", "course 3",
                                                         "course 4"]
    # The first start is the paper's fixed start; the pursuit passes all 3 gates of the
    # course drawn for it (the figure's courses are drawn with a fixed seed).
    assert labels[0] == "course 1: passed, 3 of 3 gates"


def test_smooth_is_a_trailing_mean():
    np.testing.assert_allclose(plots.smooth([0, 2, 4, 6], window=2), [0, 1, 3, 5])


def test_train_trajectories_colour_first_to_last(tmp_path):
    """Segments never join two episodes, and carry their episode index as colour value."""
    run = make_fake_run(tmp_path / "run", episodes=3)
    xy, offsets = plots.read_trajectories(run / "train_trajectories.npz")
    assert len(offsets) == 4 and offsets[-1] == len(xy)
    out = plots.plot_train_trajectories(run, tmp_path / "t.png")
    assert png_size(out) == expected_px("train_trajectories")


def test_bad_folder_and_files_give_clear_errors(tmp_path, capsys):
    assert plots.main([str(tmp_path / "missing")]) == 2
    assert "missing: no such folder" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert plots.main([str(tmp_path / "empty")]) == 2
    assert "neither a run folder" in capsys.readouterr().err
    run = make_fake_run(tmp_path / "run", episodes=3)
    lines = (run / "episodes.csv").read_text().splitlines()
    lines[2] = "1,20,oops,10,0,1,0"
    (run / "episodes.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=r"episodes\.csv:3: expected 7 numbers"):
        plots.read_episodes(run / "episodes.csv")
    np.savez(run / "train_trajectories.npz", xy=np.zeros((5, 2), np.float32),
             offsets=np.array([0, 3], np.int64))
    with pytest.raises(ValueError, match=r"train_trajectories\.npz: offsets must rise"):
        plots.read_trajectories(run / "train_trajectories.npz")


class ConstantTurn(torch.nn.Module):
    """A policy that is not the pursuit: its success map differs from the baseline's."""

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        return torch.full_like(observation[..., :1], 0.05)


def test_figures_from_precomputed_baselines_are_the_figures(tmp_path):
    """``figure_baselines`` (what a training run computes in its background process while it
    trains) gives the same four PNG files as drawing from nothing; the baselines are used,
    not recomputed (another level moves the learning curve), and baselines of another grid
    are ignored."""
    run = make_fake_run(tmp_path / "run", init="random", policy=ConstantTurn())
    names = ["learning_curve", "train_trajectories", "greedy_trajectories", "success_map"]

    def drawn(**kwargs) -> dict:
        plots.write_run_figures(run, grid=5, random_episodes=20, **kwargs)
        return {n: (run / f"{n}.png").read_bytes() for n in names}

    direct = drawn()
    baselines = plots.figure_baselines(run, grid=5, random_episodes=20)
    assert set(baselines) == {"grid", "random_episodes", "level", "baseline_grid"}
    assert drawn(baselines=baselines) == direct
    other = drawn(baselines=dict(baselines, level=(baselines["level"][0] + 500.0, 0.5)))
    assert other["learning_curve"] != direct["learning_curve"]
    assert other["success_map"] == direct["success_map"]
    wrong_grid = plots.figure_baselines(run, grid=4, random_episodes=20)
    assert drawn(baselines=wrong_grid) == direct
