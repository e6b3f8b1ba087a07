"""Hyperparameter search (``hydra/sweeper=tune``): trials are training runs scored on
validation, stored in SQLite in the sweep folder, and a killed search continues."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from shiprl.training.objective import objective
from tests.commands import run_module

ROOT = Path(__file__).resolve().parents[1]
TRIAL = [
    "collector.total_frames=512",
    "collector.frames_per_batch=256",
    "collector.init_random_frames=256",
    "env.params.max_steps=200",
    "replay_buffer.storage.max_size=5000",
    "eval.every_frames=256",
    "eval.validation_starts=8",
    "eval.test_starts=16",
    "trainer.progress_bar=false",
    "trainer.figures=false",
    "eval.background=false",  # no second process per job: its imports outweigh a tiny run
]


def tune(sweep: Path, trials: int) -> subprocess.CompletedProcess:
    # From the checkout: an editable install's import hook hides hydra_plugins/shiprl_plugins
    # from Hydra's plugin scan; the checkout on sys.path (or a regular install) shows it.
    return run_module("shiprl", "-m", "hydra/sweeper=tune", f"hydra.sweeper.n_trials={trials}",
                      *TRIAL, f"hydra.sweep.dir={sweep}", cwd=ROOT, timeout=300)


def test_the_objective_ranks_reaching_the_target_sooner_above_any_success_below_it():
    reached = {"first_validation_target": {"wall_time_s": 120.0}, "best": {"success_rate": 1}}
    slower = {"first_validation_target": {"wall_time_s": 300.0}, "best": {"success_rate": 1}}
    below = {"first_validation_target": {"wall_time_s": None}, "best": {"success_rate": 0.96}}
    assert objective(reached) == pytest.approx(1 + 1 / 3)
    assert objective(slower) == pytest.approx(1 + 1 / 6)
    assert objective(below) == 0.96
    assert objective({"first_validation_target": {}, "best": None}) == 0.0


def test_two_trials_then_a_killed_search_continues_in_the_same_folder(tmp_path):
    optuna = pytest.importorskip("optuna", reason="the tune extra is not installed: pip "
                                 "install 'shiprl[tune]'")
    pytest.importorskip("hydra_plugins.hydra_optuna_sweeper", reason="the tune extra is not "
                        "installed: pip install 'shiprl[tune]'")
    sweep = tmp_path / "tune"
    first = tune(sweep, 2)
    assert first.returncode == 0, first.stderr[-3000:]
    storage = f"sqlite:///{sweep}/optuna.db"
    study = optuna.load_study(study_name="shiprl", storage=storage)
    assert [t.state.name for t in study.trials] == ["COMPLETE", "COMPLETE"]
    # A search killed during its third trial leaves that trial running in the storage.
    study.ask()
    second = tune(sweep, 3)
    assert second.returncode == 0, second.stderr[-3000:]
    study = optuna.load_study(study_name="shiprl", storage=storage)
    assert [t.state.name for t in study.trials] == ["COMPLETE", "COMPLETE", "FAIL", "COMPLETE"]
    assert sorted(p.name for p in sweep.iterdir() if p.name.isdigit()) == ["0", "1", "3"]
    for trial in study.trials:
        if trial.state.name != "COMPLETE":
            continue
        run_dir = sweep / str(trial.number)  # folder n holds trial n
        summary = json.loads((run_dir / "summary.json").read_text())
        assert trial.value == pytest.approx(objective(summary))
        config = (run_dir / "config.yaml").read_text()
        assert f"num_ships: {trial.params['env.num_ships']}" in config
        assert f"batch_size: {trial.params['replay_buffer.batch_size']}" in config
        assert 1e-4 <= trial.params["algo.lr"] <= 1e-2  # NAF's 1e-3 within 10x
        assert trial.params["trainer.updates_per_frame"] in (0.125, 0.25, 0.5, 1.0)
    assert (sweep / "optimization_results.yaml").is_file()
