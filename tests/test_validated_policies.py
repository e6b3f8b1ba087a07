"""``eval.save_policies``: every validated policy kept as a file, and
``python -m shiprl.selection``, which judges selection rules on held-out starts."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest
import torch

from tests.test_train_cli import (
    SELECTION,
    assert_same_result,
    best_row,
    read_rows,
    shiprl,
    train,
    validation_results,
)

STATES = torch.rand(256, 4, generator=torch.Generator().manual_seed(3)) * torch.tensor(
    [1000.0, 1000.0, 6.28, 0.5]) - torch.tensor([0.0, 0.0, 3.14, 0.25])


@pytest.fixture(scope="module")
def saving_run(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("saving")
    return train(tmp, "run", "algo=naf", *SELECTION, "eval.save_policies=true")


def actions(path: Path) -> torch.Tensor:
    with torch.no_grad():
        return torch.jit.load(str(path))(STATES)


def test_every_validated_policy_is_exported_with_its_validation_result(saving_run):
    rows = read_rows(saving_run / "evaluations.csv")
    files = sorted((saving_run / "validated").glob("policy_*.pt"),
                   key=lambda p: int(re.findall(r"\d+", p.name)[0]))
    assert [f.name for f in files] == [f"policy_{r['frames']}.pt" for r in rows]
    for row, path in zip(rows, files, strict=True):
        assert_same_result(validation_results(saving_run, f"validated/{path.name}"), row)
    best = best_row(rows)
    assert torch.equal(actions(saving_run / "policy.pt"),
                       actions(saving_run / "validated" / f"policy_{best['frames']}.pt"))
    assert torch.equal(actions(saving_run / "policy_last.pt"), actions(files[-1]))
    # a saved policy is evaluated under its run's task, as the run's policy.pt is
    result = shiprl(f"policy={files[0]}", "num_starts=8", f"output_dir={saving_run.parent / 'ev'}",
                    cwd=saving_run.parent, module="shiprl.evaluate")
    assert result.returncode == 0, result.stderr[-2000:]
    record = json.loads((saving_run.parent / "ev" / "evaluation.json").read_text())
    assert record["max_steps"] == 400  # SELECTION's time limit, not the default's 5000


def held_out_success(run: Path, path: Path, num_starts: int, seed: int) -> float:
    """A policy's success on ``num_starts`` random starts of ``seed``, computed here."""
    from omegaconf import OmegaConf

    from shiprl.envs import sample_starts
    from shiprl.evaluation.rollout import rollout, summarize
    from shiprl.validation import reward_params, ship_params

    cfg = OmegaConf.load(run / "config.yaml")
    params = ship_params(cfg)
    starts = sample_starts(num_starts, "random", params, torch.Generator().manual_seed(seed))
    return summarize(rollout(torch.jit.load(str(path)), starts, params,
                             reward_params(cfg)))["success_rate"]


def test_selection_reports_each_rules_pick_on_the_held_out_starts(saving_run):
    result = shiprl(str(saving_run), "--validation-starts", "96", "--num-starts", "80",
                    "--start-seed", "777", cwd=saving_run.parent, module="shiprl.selection")
    assert result.returncode == 0, result.stderr[-2000:]
    rows = read_rows(saving_run / "evaluations.csv")
    held_out = {int(r["frames"]): held_out_success(
        saving_run, saving_run / "validated" / f"policy_{r['frames']}.pt", 80, 777)
        for r in rows}
    picks = {rule: (float(rate), int(frames.replace(",", "")))
             for rule, rate, frames in re.findall(
                 r"^\| (the [^|]+?) \| ([0-9.]+) \(([0-9,]+)\) \|", result.stdout, re.M)}
    assert len(picks) == 4
    summary = json.loads((saving_run / "summary.json").read_text())
    own = picks["the run's own choice (policy.pt)"]
    assert own[1] == summary["best"]["frames"]
    last = picks["the last validated policy"]
    assert last[1] == int(rows[-1]["frames"])
    bound = picks["the best on the held-out starts (a bound, not a rule)"]
    assert bound[0] == pytest.approx(max(held_out.values()), abs=1e-4)
    for rate, frames in picks.values():
        assert rate == pytest.approx(held_out[frames], abs=1e-4)
        assert rate <= bound[0]


@pytest.mark.parametrize(("args", "message"), [
    (["--start-seed", "12345"], "--start-seed 12345 is the test seed of"),
    (["--start-seed", "2024"], "--start-seed 2024 is the validation seed of"),
    (["--num-starts", "0"], "--num-starts=0 is invalid: expected an integer >= 1"),
])
def test_selection_refuses_the_test_and_validation_starts_in_one_line(saving_run, args, message):
    result = shiprl(str(saving_run), *args, "--output", str(saving_run.parent / "out.md"),
                    cwd=saving_run.parent, module="shiprl.selection")
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0 and message in result.stderr
    assert not (saving_run.parent / "out.md").exists()


def test_selection_names_the_option_a_run_without_validated_policies_lacks(tmp_path):
    run_dir = train(tmp_path, "run", "algo=naf", "eval.validation_starts=4")
    assert not (run_dir / "validated").exists()  # off by default
    result = shiprl(str(run_dir), cwd=tmp_path, module="shiprl.selection")
    assert result.returncode == 2
    assert "eval.save_policies=true" in result.stderr


def test_selection_takes_the_finished_jobs_of_a_multirun_folder(saving_run, tmp_path):
    sweep = tmp_path / "sweep"
    shutil.copytree(saving_run, sweep / "0")
    (sweep / "1").mkdir()  # a job that has not finished: no summary.json, so not taken
    (sweep / "1" / "episodes.csv").write_text("episode,frames\n")
    result = shiprl(str(sweep), "--validation-starts", "8", "--num-starts", "8",
                    cwd=tmp_path, module="shiprl.selection")
    assert result.returncode == 0, result.stderr[-2000:]
    assert re.findall(r"^### (\S+) \(", result.stdout, re.M) == [str(sweep / "0")]
    assert "over 1 run(s)" in result.stdout
