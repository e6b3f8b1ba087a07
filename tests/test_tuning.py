"""The tuning table reads validation results only and groups jobs by their settings."""

from __future__ import annotations

import json
from pathlib import Path

from shiprl.analysis.tuning import build_table, load_settings, main, setting_of


def _job(folder: Path, number: int, overrides: list[str], seed: int, reached: int | None,
         best: float, frames: int, wall: float, test: float = 0.5) -> None:
    job = folder / str(number)
    (job / ".hydra").mkdir(parents=True)
    (job / ".hydra" / "overrides.yaml").write_text(
        "".join(f"- {o}\n" for o in [*overrides, f"seed={seed}", "trainer.figures=false"]))
    summary = {
        "algo": "naf", "init": "random", "seed": seed,
        "success_rate": test, "success_ci95": [0, 1],  # test results: never read here
        "mean_steps_to_gate": 1, "p95_steps_to_gate": 1, "wall_time_s": wall,
        "frames": frames,
        "best": {"success_rate": best},
        "first_validation_target": {"success": 0.97, "frames": reached,
                                    "wall_time_s": None if reached is None else reached / 500},
    }
    (job / "summary.json").write_text(json.dumps(summary))
    (job / "config.yaml").write_text(
        "collector: {frames_per_batch: 1024, init_random_frames: 10240}\n"
        "trainer: {updates_per_frame: 0.25}\n")


def test_settings_are_grouped_by_overrides_and_ranked_on_validation(tmp_path):
    sweep = tmp_path / "sweep"
    # defaults: 2 of 3 seeds reach 97% (at 40960 and 81920 frames)
    _job(sweep, 0, ["algo=naf"], 0, 40960, 0.97, 40960, 100.0, test=0.99)
    _job(sweep, 1, ["algo=naf"], 1, 81920, 0.98, 81920, 200.0, test=0.99)
    _job(sweep, 2, ["algo=naf"], 2, None, 0.90, 163840, 400.0, test=0.99)
    # a second multirun inside the folder: lr 5e-4 reaches it on both seeds, later
    other = sweep / "lr"
    other.mkdir(parents=True)
    (other / "multirun.yaml").write_text("{}\n")
    _job(other, 0, ["algo=naf", "algo.lr=5e-4"], 0, 102400, 0.976, 102400, 250.0, test=0.1)
    _job(other, 1, ["algo.lr=0.0005", "algo=naf"], 1, 122880, 0.97, 122880, 300.0, test=0.1)
    settings = load_settings(sweep)
    # 5e-4 and 0.0005 are one setting, written one way
    assert [s.name for s in settings] == ["algo.lr=0.0005", "defaults"]
    lr, default = settings
    assert sorted(lr.seeds) == [0, 1] and sorted(default.seeds) == [0, 1, 2]
    assert default.reached_frames == [40960, 81920]
    table = build_table(sweep)
    assert "Every job's overrides: algo=naf; a setting adds its own." in table
    # updates: 256 per batch of 1024 frames from the 10th batch (10240 warm-up frames) on,
    # e.g. 102400 frames: batches 10 to 100, 91 x 256 = 23296; 122880: 111 x 256 = 28416
    assert ("| algo.lr=0.0005 | 0, 1 | 2/2 | 112,640 | 25,856 | 225 | 0.973 (0.970) | 112,640 "
            "| 275 |") in table
    assert ("| defaults | 0, 1, 2 | 2/3 | 61,440 | 13,056 | 123 | 0.950 (0.900) | 95,573 "
            "| 233 |") in table


def test_a_job_without_overrides_is_the_defaults_and_main_writes_the_table(tmp_path, capsys):
    _job(tmp_path, 0, [], 3, None, 0.5, 1024, 5.0)
    assert setting_of(tmp_path / "0") == "defaults"
    assert main([str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "| defaults | 3 | 0/1 | - | - | - | 0.500 (0.500) | 1,024 | 5 |" in out
    assert (tmp_path / "tuning.md").is_file()


def test_a_folder_without_finished_jobs_is_refused_in_one_line(tmp_path, capsys):
    assert main([str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a multirun folder" not in err and "no finished" in err


def test_overrides_group_by_their_parsed_value_not_their_spelling(tmp_path):
    sweep = tmp_path / "sweep"
    _job(sweep, 0, ["trainer.select_best=True"], 0, None, 0.9, 1024, 5.0)
    _job(sweep, 1, ["trainer.select_best=true"], 1, None, 0.8, 1024, 5.0)
    _job(sweep, 2, ["trainer.select_best=false", "algo.noise='ou'"], 2, None, 0.7, 1024, 5.0)
    _job(sweep, 3, ["algo.noise=ou", "trainer.select_best=False"], 3, None, 0.6, 1024, 5.0)
    settings = {s.name: sorted(s.seeds) for s in load_settings(sweep)}
    assert settings == {"trainer.select_best=true": [0, 1],
                        "algo.noise=ou trainer.select_best=false": [2, 3]}
