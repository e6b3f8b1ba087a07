"""Tiny training runs through the real ``python -m shiprl`` entry point."""

from __future__ import annotations

import csv
import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]

TINY = [
    "collector.total_frames=512",
    "collector.frames_per_batch=128",
    "collector.init_random_frames=128",
    "env.num_ships=4",
    "env.params.max_steps=100",
    "replay_buffer.storage.max_size=5000",
    "replay_buffer.batch_size=32",
    "eval.every_frames=256",
    "eval.validation_starts=4",
    "eval.test_starts=8",
    "trainer.checkpoint_every_frames=256",
    "trainer.progress_bar=false",
    "trainer.updates_per_frame=0.25",
]
RUN_FILES = [".hydra/config.yaml", "config.yaml", "episodes.csv", "evaluations.csv",
             "train_trajectories.npz", "policy.pt", "summary.json", "checkpoints"]


def shiprl(*args: str, cwd: Path, module: str = "shiprl") -> subprocess.CompletedProcess:
    env = {**os.environ, "RL_WARNINGS": "False", "PYTHONWARNINGS": "ignore"}
    return subprocess.run([sys.executable, "-m", module, *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)


def train(tmp_path: Path, name: str, *overrides: str, figures: bool = False) -> Path:
    run_dir = tmp_path / name
    result = shiprl(*TINY, f"trainer.figures={str(figures).lower()}",
                    f"hydra.run.dir={run_dir}", *overrides, cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    return run_dir


def read_rows(path: Path) -> list[dict]:
    with path.open() as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize("algo", ["ddpg", "naf"])
@pytest.mark.parametrize("init", ["fixed", "random"])
def test_tiny_run_leaves_a_complete_run_folder(tmp_path, algo, init):
    run_dir = train(tmp_path, f"{algo}_{init}", f"algo={algo}", f"init={init}",
                    figures=(algo, init) == ("ddpg", "random"))
    for name in RUN_FILES:
        assert (run_dir / name).exists(), name
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["algo"] == algo and summary["init"] == init and summary["seed"] == 0
    assert summary["frames"] == 512
    assert summary["evaluation_episodes"] == (1 if init == "fixed" else 8)
    assert 0.0 <= summary["success_rate"] <= 1.0
    rows = read_rows(run_dir / "episodes.csv")
    assert summary["episodes"] == len(rows)
    assert [int(r["episode"]) for r in rows] == list(range(len(rows)))
    for r in rows:  # each finished episode has exactly one outcome
        assert int(r["success"]) + int(r["out_of_bounds"]) + int(r["timed_out"]) == 1
        assert 1 <= int(r["length"]) <= 100
    evals = read_rows(run_dir / "evaluations.csv")
    assert [int(r["frames"]) for r in evals] == [256, 512]
    # The exported policy follows the contract with nothing but torch.
    policy = torch.jit.load(str(run_dir / "policy.pt"))
    action = policy(torch.tensor([[50.0, 50.0, 1.5708, 0.0], [500.0, 500.0, 0.0, 0.1]]))
    assert action.shape == (2, 1) and action.dtype == torch.float32
    assert bool((action.abs() <= torch.pi / 12 + 1e-6).all())
    assert (run_dir / "logs").is_dir()
    if (algo, init) == ("ddpg", "random"):
        assert list(run_dir.glob("*.png")), "the run's figures were not written"


def test_same_seed_gives_the_same_metrics(tmp_path):
    a = train(tmp_path, "a", "seed=3")
    b = train(tmp_path, "b", "seed=3")
    c = train(tmp_path, "c", "seed=4")
    for name in ("episodes.csv", "evaluations.csv"):
        assert (a / name).read_text() == (b / name).read_text(), name
    assert (a / "episodes.csv").read_text() != (c / "episodes.csv").read_text()


def test_resume_continues_frames_and_metrics_without_lost_or_repeated_rows(tmp_path):
    run_dir = train(tmp_path, "run")
    first = read_rows(run_dir / "episodes.csv")
    result = shiprl(str(run_dir), "collector.total_frames=1024", cwd=tmp_path,
                    module="shiprl.resume")
    assert result.returncode == 0, result.stderr[-3000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["frames"] == 1024
    rows = read_rows(run_dir / "episodes.csv")
    assert rows[: len(first)] == first
    assert [int(r["episode"]) for r in rows] == list(range(len(rows)))
    frames = [int(r["frames"]) for r in rows]
    assert frames == sorted(frames) and frames[-1] > 512
    evals = [int(r["frames"]) for r in read_rows(run_dir / "evaluations.csv")]
    assert evals == [256, 512, 768, 1024]
    assert summary["optim_steps"] == round(0.25 * 1024)  # the count carried over the resume


def test_resume_refuses_a_shorter_run_and_unsafe_overrides(tmp_path):
    run_dir = train(tmp_path, "run")
    before = (run_dir / "episodes.csv").read_text()
    bad = shiprl(str(run_dir), "algo.actor_lr=0.1", cwd=tmp_path, module="shiprl.resume")
    assert bad.returncode != 0 and "algo.actor_lr=0.1" in bad.stderr
    short = shiprl(str(run_dir), "collector.total_frames=256", cwd=tmp_path,
                   module="shiprl.resume")
    assert short.returncode != 0 and "collector.total_frames=256" in short.stderr
    assert (run_dir / "episodes.csv").read_text() == before


def test_multirun_puts_each_job_in_its_own_folder(tmp_path):
    sweep = tmp_path / "sweep"
    result = shiprl("-m", "algo=ddpg,naf", *TINY, "collector.total_frames=256",
                    "eval.every_frames=0", "trainer.figures=false",
                    f"hydra.sweep.dir={sweep}", cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    algos = sorted(json.loads((sweep / str(i) / "summary.json").read_text())["algo"]
                   for i in range(2))
    assert algos == ["ddpg", "naf"]
    assert (sweep / "multirun.yaml").exists()


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("algo=foo", "Could not find 'algo/foo'"),
        ("algo.actor_lr=-0.001", "algo.actor_lr=-0.001 is invalid"),
        ("replay_buffer.batch_size=20000", "replay_buffer.batch_size=20000 is invalid"),
        ("env.params.speed=0", "speed=0.0 is invalid"),
        ("algo.actor_lrr=0.1", "actor_lrr"),
        ("seed=abc", "seed"),
        pytest.param("logger=tensorboard", "TensorboardLogger", marks=pytest.mark.skipif(
            importlib.util.find_spec("tensorboard") is not None,
            reason="tensorboard is installed")),
    ],
)
def test_bad_overrides_fail_fast_and_leave_no_run(tmp_path, override, message):
    run_dir = tmp_path / "run"
    result = shiprl(*TINY, override, f"hydra.run.dir={run_dir}", cwd=tmp_path)
    assert result.returncode != 0
    assert message in result.stderr + result.stdout
    assert not run_dir.exists()


def test_help_lists_groups_and_cfg_job_prints_the_config(tmp_path):
    help_text = shiprl("--help", cwd=tmp_path).stdout
    assert "algo: ddpg, naf " in help_text and "init: fixed, random " in help_text
    for group in ("algo", "init"):  # the help lists exactly the shipped options
        options = sorted(p.stem for p in (ROOT / "conf" / group).glob("*.yaml"))
        assert f"{group}: {', '.join(options)} " in help_text
    job = shiprl("--cfg", "job", "algo=naf", cwd=tmp_path).stdout
    assert "name: naf" in job and "log_diag_clamp" in job


def test_config_resolves_from_a_non_editable_install_in_any_directory(tmp_path):
    target = tmp_path / "site"
    build = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target",
         str(target), str(ROOT)], capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stderr[-2000:]
    assert (target / "shiprl" / "conf" / "algo" / "naf.yaml").is_file()
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {**os.environ, "PYTHONPATH": str(target)}
    job = subprocess.run([sys.executable, "-m", "shiprl", "--cfg", "job", "algo=naf",
                          "init=fixed"], cwd=elsewhere, env=env, capture_output=True, text=True,
                         timeout=120)
    assert job.returncode == 0, job.stderr[-2000:]
    assert "name: naf" in job.stdout and "init: fixed" in job.stdout
    probe = subprocess.run([sys.executable, "-c", "import shiprl; print(shiprl.__file__)"],
                           cwd=elsewhere, env=env, capture_output=True, text=True, timeout=120)
    assert probe.stdout.startswith(str(target))


def test_resuming_a_finished_run_redoes_only_its_outputs(tmp_path):
    run_dir = train(tmp_path, "run")
    episodes = (run_dir / "episodes.csv").read_text()
    before = json.loads((run_dir / "summary.json").read_text())
    (run_dir / "policy.pt").unlink()
    (run_dir / "summary.json").unlink()
    result = shiprl(str(run_dir), cwd=tmp_path, module="shiprl.resume")
    assert result.returncode == 0, result.stderr[-3000:]
    after = json.loads((run_dir / "summary.json").read_text())
    assert (run_dir / "policy.pt").is_file()
    assert (run_dir / "episodes.csv").read_text() == episodes
    for key in ("frames", "optim_steps", "episodes", "success_rate", "mean_return"):
        assert after[key] == before[key], key


def test_warm_up_frames_go_into_the_replay_buffer(tmp_path):
    from shiprl.configs import compose_config
    from shiprl.trainer import build

    cfg = compose_config([*TINY, "collector.total_frames=384", "collector.init_random_frames=256",
                          "eval.every_frames=0", "trainer.updates_per_frame=0.5"])
    graph = build(cfg, tmp_path)
    graph.trainer.train()
    buffer = graph.trainer._modules["replay_buffer"].replay_buffer
    assert len(buffer) == 384  # all three batches, the two warm-up batches included
    assert graph.trainer._optim_count == 2 * 64  # updates start once 256 frames are in
