"""Evaluation: outcomes counted right on hand-built cases, start-state CSVs round-trip, the
Hydra CLI writes its files, and bad inputs fail early with errors naming the file and line."""

from __future__ import annotations

import csv
import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch
from test_plots import make_fake_run
from torch import nn

from shiprl.envs.dynamics import ShipParams
from shiprl.evaluation import evaluate as ev
from tests.commands import run_module

ROOT = Path(__file__).resolve().parents[1]
PARAMS = ShipParams(max_steps=300)
PASS_START = (900.0, 880.0, 0.0, 0.0)  # 20 m south of the gate centre, heading north
WALL_START = (995.0, 500.0, math.pi / 2, 0.0)  # 5 m from the east wall, heading east
CIRCLE_START = (500.0, 500.0, 0.0, 0.0)  # mid-field


class GateOrCircle(nn.Module):
    """Sails straight when under the gate, otherwise turns hard to the right."""

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        under_gate = (state[..., 0] > 850) & (state[..., 0] < 950) & (state[..., 1] < 900)
        hard = torch.full_like(state[..., 0], math.pi / 12)
        return torch.where(under_gate, torch.zeros_like(hard), hard).unsqueeze(-1)


def test_outcomes_on_hand_built_cases():
    starts = torch.tensor([PASS_START, WALL_START, CIRCLE_START])
    result, summary = ev.evaluate(GateOrCircle(), starts, PARAMS)
    assert result.outcome.tolist() == ["passed", "out_of_bounds", "timed_out"]
    # 20 m at 0.6 m per step: the 34th step crosses the gate line.
    assert result.steps[0] == 34
    assert 9 <= result.steps[1] <= 12  # 5 m to the wall, barely turned
    assert result.steps[2] == PARAMS.max_steps  # circles of radius ~11.5 m until the limit
    assert result.returns[0] > 100  # the success bonus
    assert summary["success_rate"] == pytest.approx(1 / 3)
    assert summary["out_of_bounds_rate"] == pytest.approx(1 / 3)
    assert summary["timeout_rate"] == pytest.approx(1 / 3)
    assert summary["mean_steps_to_gate"] == summary["p95_steps_to_gate"] == 34


def _env_step_episodes(controller, starts, params, reward, seed):
    """Per-ship outcome, steps, return, final gate count and path of the same episodes,
    stepped through ``ShipSteeringEnv.step`` one step at a time, each ship asked while it
    sails (the loop the rollout replaces)."""
    from shiprl.envs.ship_env import ShipSteeringEnv

    m = len(starts)
    env = ShipSteeringEnv(num_ships=m, params=params, reward=reward, seed=seed)
    td = env.reset_to(starts)
    active = torch.ones(m, dtype=torch.bool)
    outcome, steps = ["timed_out"] * m, [0] * m
    returns = [0.0] * m
    gates = [0] * m
    paths = [[td["observation"][i, :2].tolist()] for i in range(m)]
    while bool(active.any()):
        action = torch.zeros(m, 1)
        action[active] = controller(td["observation"][active]).reshape(-1, 1)
        td["action"] = action
        nxt = env.step(td)["next"]
        for i in torch.nonzero(active).flatten().tolist():
            steps[i] += 1
            returns[i] += float(nxt["reward"][i])
            paths[i].append(nxt["observation"][i, :2].tolist())
            if params.has_course:
                gates[i] = int(nxt["gates_passed"][i])
            if bool(nxt["success"][i]):
                outcome[i] = "passed"
            elif bool(nxt["out_of_bounds"][i]):
                outcome[i] = "out_of_bounds"
        active &= ~nxt["done"].squeeze(-1)
        td = nxt.exclude("reward", "done", "terminated", "truncated")
    return outcome, steps, returns, gates, paths


@pytest.mark.parametrize("task", ["gate", "current", "slalom"])
def test_rollout_gives_the_episodes_of_env_step(task):
    """The rollout's ship_step loop gives what stepping the TorchRL environment gives, ship
    by ship: the outcome, the steps, the return (to float64 rounding of its sum), the path
    point for point and the gates passed, with ships finishing at different steps."""
    from shiprl.configs import compose_config
    from shiprl.envs.ship_env import sample_starts
    from shiprl.evaluation.baselines import make_baseline
    from shiprl.evaluation.rollout import rollout
    from shiprl.validation import reward_params, ship_params

    cfg = compose_config([f"task={task}", "env.params.max_steps=700"])
    params, reward = ship_params(cfg), reward_params(cfg)
    starts = sample_starts(24, "random", params, torch.Generator().manual_seed(5))
    # within 400 m of the (first) gate's centre, so that most finish within the time limit
    centre = torch.tensor([300.0, 200.0] if task == "slalom" else [900.0, 900.0])
    starts[:, :2] = (centre - 200.0 + 0.4 * starts[:, :2]).clamp(0.0, 1000.0)
    controller = make_baseline("cog_pursuit" if task == "current" else "pursuit", params)
    result = rollout(controller, starts, params, reward, record_paths=True, seed=3)
    outcome, steps, returns, gates, paths = _env_step_episodes(controller, starts, params,
                                                               reward, seed=3)
    assert result.outcome.tolist() == outcome
    assert "passed" in outcome and len(set(steps)) > 10  # ships finish at different steps
    assert result.steps.tolist() == steps
    np.testing.assert_allclose(result.returns, returns, rtol=1e-12)
    for mine, theirs in zip(result.paths, paths, strict=True):
        np.testing.assert_array_equal(mine, np.array(theirs, dtype=np.float32))
    if params.has_course:
        assert result.gates_passed.tolist() == gates


def test_steps_compared_on_the_starts_both_pass_only():
    from shiprl.evaluation.rollout import RolloutResult, steps_on_common_successes

    def result(outcomes, steps):
        n = len(steps)
        return RolloutResult(np.zeros((n, 4)), np.array(outcomes), np.array(steps),
                             np.zeros(n))

    mine = result(["passed", "passed", "timed_out", "passed"], [100, 200, 5000, 10])
    other = result(["passed", "passed", "passed", "out_of_bounds"], [150, 250, 300, 40])
    # Starts 0 and 1 only: (100 + 200) / 2 = 150 against (150 + 250) / 2 = 200.
    assert steps_on_common_successes(mine, other) == {
        "common_successes": 2, "mean_steps": 150.0, "other_mean_steps": 200.0, "ratio": 0.75}
    none = steps_on_common_successes(result(["timed_out"], [9]), result(["passed"], [9]))
    assert none["common_successes"] == 0 and math.isnan(none["ratio"])
    with pytest.raises(ValueError, match="differ in length"):
        steps_on_common_successes(mine, result(["passed"], [1]))


def test_starts_csv_round_trips(tmp_path):
    starts = ev.make_starts("random", 50, 7, PARAMS)
    path = ev.write_starts_csv(tmp_path / "starts.csv", starts)
    assert path.read_text().splitlines()[0] == "x,y,theta,theta_dot"
    torch.testing.assert_close(ev.read_starts_csv(path), starts, rtol=0, atol=0)
    # An evaluation's per-episode CSV is itself a starts file.
    result, _ = ev.evaluate(GateOrCircle(), starts, PARAMS)
    episodes = ev.write_episodes_csv(tmp_path / "episodes.csv", result)
    rows = list(csv.DictReader(episodes.open()))
    assert list(rows[0]) == list(ev.EPISODE_COLUMNS)
    assert [r["outcome"] for r in rows] == result.outcome.tolist()
    torch.testing.assert_close(ev.read_starts_csv(episodes), starts, rtol=0, atol=0)
    # Without a header, with comments and blank lines.
    (tmp_path / "bare.csv").write_text("# two ships\n10,20,0.5,0\n\n30, 40, -1, 0.1\n")
    torch.testing.assert_close(ev.read_starts_csv(tmp_path / "bare.csv"),
                               torch.tensor([[10.0, 20, 0.5, 0], [30, 40, -1, 0.1]]))


@pytest.mark.parametrize(
    "text, message",
    [
        ("x,y,theta,theta_dot\n1,2,3,0\n1,2,three,0\n", r"bad\.csv:3: .* not four numbers"),
        ("x,y,theta,theta_dot\n1,2,3,0\n1,2,3\n", r"bad\.csv:3: expected 4 values, got 3"),
        ("1,2,3,0\n1,2,3,0,5\n", r"bad\.csv:2: expected 4 values, got 5"),
        ("x,y,heading,theta_dot\n1,2,3,0\n", r"bad\.csv:1: header .* lacks .*'theta'"),
        ("5,1200,0,0\n", r"bad\.csv:1: position \(5\.0, 1200\.0\) is outside the field"),
        ("5,5,0,0.5\n", r"bad\.csv:1: theta_dot=0\.5 is outside"),
        ("5,5,nan,0\n", r"bad\.csv:1: non-finite"),
        ("x,y,theta,theta_dot\n", r"bad\.csv: no start states"),
    ],
)
def test_malformed_starts_csv_names_file_and_line(tmp_path, text, message):
    (tmp_path / "bad.csv").write_text(text)
    with pytest.raises(ValueError, match=message):
        ev.make_starts(str(tmp_path / "bad.csv"))


class WrongOutput(nn.Module):
    def forward(self, state: torch.Tensor) -> torch.Tensor:
        return state[..., :2]


def test_policy_contract_is_checked(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"nope\.pt: no such policy file"):
        ev.load_policy(tmp_path / "nope.pt")
    (tmp_path / "text.pt").write_text("not a model")
    with pytest.raises(ValueError, match=r"text\.pt: not a TorchScript policy file"):
        ev.load_policy(tmp_path / "text.pt")
    torch.jit.script(WrongOutput()).save(str(tmp_path / "two.pt"))
    with pytest.raises(ValueError, match=r"two\.pt: .* to \(3, 2\): expected .* \[3, 1\]"):
        ev.load_policy(tmp_path / "two.pt")
    torch.jit.script(nn.Linear(3, 1)).save(str(tmp_path / "three.pt"))
    with pytest.raises(ValueError, match=r"three\.pt: the policy fails on an observation batch"):
        ev.load_policy(tmp_path / "three.pt")


@pytest.mark.parametrize(
    "kwargs, error, message",
    [
        ({"policy": "baseline:greedy"}, ValueError,
         r"policy='baseline:greedy' is invalid: expected .*baseline:pursuit, "
         r"baseline:cog_pursuit, baseline:random"),
        ({"policy": "no/such/run"}, FileNotFoundError, r"policy='no/such/run': no such file"),
        ({"starts": "sideways"}, ValueError, r"starts='sideways' is invalid: expected one of"),
        ({"starts": "gone.csv"}, FileNotFoundError, r"gone\.csv: no such starts file"),
        ({"num_starts": 0}, ValueError, r"num_starts=0 is invalid: expected an integer >= 1"),
        ({"max_steps": 2.5}, ValueError, r"max_steps=2\.5 is invalid"),
        ({"compare_baselines": "yes"}, ValueError, r"compare_baselines='yes' is invalid"),
    ],
)
def test_bad_values_fail_before_any_work(tmp_path, kwargs, error, message):
    args = {"policy": "baseline:pursuit", "output_dir": tmp_path / "out", **kwargs}
    with pytest.raises(error, match=message):
        ev.evaluate_policy(**args)
    assert not (tmp_path / "out").exists()


def test_run_folder_is_reported_next_to_the_baselines(tmp_path):
    run = make_fake_run(tmp_path / "run", max_steps=600)  # policy.pt = the scripted pursuit
    out = tmp_path / "out"
    summaries = ev.evaluate_policy(str(run), starts="random", num_starts=200, output_dir=out)
    assert list(summaries) == ["policy", "pursuit", "random"]
    same = {k: v for k, v in summaries["policy"].items() if k not in ("source", "steps_vs")}
    assert same == {k: v for k, v in summaries["pursuit"].items() if k != "source"}
    # The policy is the pursuit itself: on the starts both pass, the same steps (1.0x).
    vs_pursuit = summaries["policy"]["steps_vs"]["pursuit"]
    assert vs_pursuit["common_successes"] == round(200 * summaries["pursuit"]["success_rate"])
    assert vs_pursuit["ratio"] == 1.0
    assert vs_pursuit["mean_steps"] == summaries["pursuit"]["mean_steps_to_gate"]
    assert summaries["random"]["success_rate"] < summaries["policy"]["success_rate"]
    record = json.loads((out / "evaluation.json").read_text())
    assert record["results"]["policy"]["source"] == str(run / "policy.pt")
    for label in summaries:
        lines = (out / f"evaluation_{label}.csv").read_text().splitlines()
        assert len(lines) == 201 and lines[0] == ",".join(ev.EPISODE_COLUMNS)
    # The fixed start is one episode, except for the stochastic random controller.
    fixed = ev.evaluate_policy(str(run), starts="fixed", num_starts=20, max_steps=50)
    assert fixed["policy"]["episodes"] == 1 and fixed["random"]["episodes"] == 20


def test_run_task_comes_from_its_config(tmp_path):
    run = make_fake_run(tmp_path / "run", max_steps=123)
    controller = ev.load_controller(str(run / "policy.pt"))
    assert controller.label == "policy" and controller.params.max_steps == 123
    assert ev.load_controller(str(run), max_steps=50).params.max_steps == 50
    assert ev.load_controller("baseline:random").params == ShipParams()


def test_hydra_config_resolves_from_the_package():
    from hydra import compose, initialize_config_module

    with initialize_config_module(config_module="shiprl.conf", version_base="1.3"):
        cfg = compose(config_name="evaluate", overrides=["policy=baseline:random"])
    assert cfg.starts == "random" and cfg.num_starts == 1000 and cfg.start_seed == 12345
    assert cfg.compare_baselines is True and cfg.max_steps is None


def _cli(*args: str) -> subprocess.CompletedProcess:
    return run_module("shiprl.evaluate", *args, cwd=ROOT, timeout=600)


def test_cli_writes_files_and_prints_a_table(tmp_path):
    run = make_fake_run(tmp_path / "run", max_steps=400)
    starts = ev.write_starts_csv(tmp_path / "starts.csv", ev.make_starts("random", 30, 1))
    out = tmp_path / "out"
    done = _cli(f"policy={run}", f"starts={starts}", f"output_dir={out}",
                f"hydra.run.dir={tmp_path / 'hydra'}")
    assert done.returncode == 0, done.stderr
    table = done.stdout.splitlines()
    assert table[0].split()[:3] == ["controller", "episodes", "success"]
    assert [line.split()[0] for line in table[2:5]] == ["policy", "pursuit", "random"]
    assert "policy vs pursuit on the" in done.stdout and "(1.000x)" in done.stdout
    assert {p.name for p in out.iterdir()} >= {"evaluation.json", "evaluation_policy.csv"}


def test_cli_bad_value_exits_with_a_message(tmp_path, capsys):
    from hydra import compose, initialize_config_module

    with initialize_config_module(config_module="shiprl.conf", version_base="1.3"):
        cfg = compose(config_name="evaluate", overrides=[
            "policy=baseline:pursuit", "num_starts=-3", f"output_dir={tmp_path}/bad"])
    with pytest.raises(SystemExit) as exit_:
        ev._run(cfg)
    assert exit_.value.code == 2
    assert "num_starts=-3 is invalid" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()


def test_cli_help_shows_the_evaluation_keys_with_the_overrides():
    done = _cli("--help", "num_starts=500", "start_seed=2024")
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("shiprl.evaluate: ")
    assert "\nnum_starts: 500\nstart_seed: 2024\n" in done.stdout
    assert "policy: ???" in done.stdout and "algo:" not in done.stdout  # not the training's
