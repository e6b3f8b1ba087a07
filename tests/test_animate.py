"""Animations (``python -m shiprl.animate``): a GIF of greedy episodes of a run's policy."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf
from PIL import Image

from shiprl.analysis.animate import (
    ANIMATION_SEED,
    HOLD_S,
    animate,
    greedy_episodes,
    hull,
    start_states,
)
from tests.commands import run_module

ROOT = Path(__file__).resolve().parents[1]


def run_folder(tmp_path: Path, *overrides: str) -> Path:
    """A run folder: the composed config (episodes of at most 100 steps) and an untrained
    greedy NAF policy as policy.pt."""
    from shiprl.configs import compose_config
    from shiprl.envs.task import observation_layout
    from shiprl.training.export import export_policy
    from shiprl.training.trainer import make_learner
    from shiprl.validation import ship_params

    torch.manual_seed(0)
    cfg = compose_config(["env.params.max_steps=100", *overrides])
    params = ship_params(cfg)
    run_dir = tmp_path / "run"
    (run_dir / ".hydra").mkdir(parents=True)
    OmegaConf.save(cfg, run_dir / ".hydra" / "config.yaml")
    export_policy(make_learner(cfg, params).greedy, params.max_rate, run_dir / "policy.pt",
                  observation_layout(params))
    return run_dir


def frames(path: Path) -> tuple[list[np.ndarray], list[int]]:
    """A GIF's distinct frames and their durations in ms (Pillow merges repeated frames)."""
    images, durations = [], []
    with Image.open(path) as gif:
        for i in range(gif.n_frames):
            gif.seek(i)
            images.append(np.asarray(gif.convert("RGB")))
            durations.append(gif.info["duration"])
    return images, durations


def test_a_gif_shows_the_greedy_episodes_frame_by_frame(tmp_path):
    run_dir = run_folder(tmp_path)
    path = animate(run_dir, episodes=3, fps=10, stride=10, size_px=240)
    assert path == run_dir / ("episodes.gif" if shutil.which("ffmpeg") is None
                              else "episodes.mp4")
    if path.suffix != ".gif":
        path = animate(run_dir, run_dir / "episodes.gif", episodes=3, fps=10, stride=10,
                       size_px=240)
    images, durations = frames(path)
    # the episodes time out at 100 steps: frames at steps 0, 10, ..., 100 at 10 fps, the last
    # one held for HOLD_S more
    assert len(images) == 11
    assert durations == [100] * 10 + [100 * (1 + math.ceil(HOLD_S * 10))]
    assert images[0].shape == (240, 240, 3)
    assert not any(np.array_equal(a, b) for a, b in zip(images[:-1], images[1:], strict=True))
    assert not list(run_dir.glob("*.tmp*"))


@pytest.mark.parametrize("task", ["current", "slalom", "random_course"])
def test_the_other_tasks_animate_with_their_gates(tmp_path, task):
    run_dir = run_folder(tmp_path, f"task={task}")
    path = animate(run_dir, run_dir / "episodes.gif", episodes=2, fps=10, stride=40,
                   size_px=160)
    images, _ = frames(path)
    assert len(images) >= 2 and images[0].shape == (160, 160, 3)
    assert not np.array_equal(images[0], images[-1])


def test_episodes_keep_each_ships_state_until_it_is_done_and_start_from_their_own_seed():
    from shiprl.configs import compose_config
    from shiprl.training.trainer import evaluation_starts
    from shiprl.validation import ship_params

    cfg = compose_config(["env.params.max_steps=50"])
    params = ship_params(cfg)
    starts, described = start_states(cfg, params, 5, ANIMATION_SEED)
    assert described == f"5 random starts (animation seed {ANIMATION_SEED})"
    for split in ("validation", "test"):  # neither the validation nor the test starts
        other = evaluation_starts(cfg, params, split)
        assert not bool((starts[:, None, :] == other[None, :, :]).all(-1).any())
    turn = lambda obs: torch.full((obs.shape[0], 1), 0.1)  # noqa: E731
    episodes = greedy_episodes(turn, starts, params)
    assert episodes.states.shape[1:] == (5, 3)
    assert episodes.states.shape[0] == int(episodes.steps.max()) + 1
    torch.testing.assert_close(torch.from_numpy(episodes.states[0]), starts[:, :3])
    for i, steps in enumerate(episodes.steps):  # frozen after its last step
        assert (episodes.states[steps:, i] == episodes.states[steps, i]).all()
    fixed, described = start_states(compose_config(["init=fixed"]), params, 5, 0)
    assert described == "the fixed start" and fixed.shape == (1, 4)


def test_the_hull_points_along_the_heading():
    bow = hull(100.0, 200.0, math.pi / 2, 40.0)[0]  # heading east
    np.testing.assert_allclose(bow, [120.0, 200.0], atol=1e-9)
    bow = hull(100.0, 200.0, 0.0, 40.0)[0]  # heading north
    np.testing.assert_allclose(bow, [100.0, 220.0], atol=1e-9)


def test_the_command_writes_the_file_and_refuses_bad_options_in_one_line(tmp_path, capsys):
    run_dir = run_folder(tmp_path)
    out = tmp_path / "ships.gif"
    ok = run_module("shiprl.animate", str(run_dir), "-o", str(out), "--episodes", "2", "--fps",
                    "10", "--stride", "25", "--size", "200", "--seed", "7", cwd=ROOT,
                    timeout=300)
    assert ok.returncode == 0, ok.stderr[-2000:]
    assert ok.stdout.strip() == str(out) and out.is_file()
    with Image.open(out) as gif:
        assert gif.size == (200, 200) and gif.n_frames == 5  # steps 0, 25, 50, 75, 100
    from shiprl.analysis.animate import main  # the refusals, in-process (no torch start-up each)

    for args, message in [
        ([str(tmp_path / "nowhere")], f"shiprl.animate: {tmp_path / 'nowhere'}: no such run "
                                      "folder"),
        ([str(run_dir), "-o", str(tmp_path / "a.avi")],
         f"shiprl.animate: --output={tmp_path / 'a.avi'} is invalid: expected a .gif or .mp4 "
         "file"),
    ]:
        assert main(args) == 1
        assert capsys.readouterr().err.strip() == message
    with pytest.raises(SystemExit):
        main([str(run_dir), "--episodes", "0"])
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert last.endswith("--episodes=0 is invalid: expected an integer >= 1")


@pytest.mark.skipif(shutil.which("ffmpeg") is None, reason="ffmpeg is not installed (MP4)")
def test_an_mp4_is_written_where_ffmpeg_is_installed(tmp_path):
    run_dir = run_folder(tmp_path)
    path = animate(run_dir, run_dir / "episodes.mp4", episodes=2, fps=10, stride=25,
                   size_px=200)
    assert path.stat().st_size > 1000
