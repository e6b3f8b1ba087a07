"""The reachable set: starts that some hard turn, then the pursuit, steers through the gate."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from shiprl.analysis.reachability import family, reachability
from shiprl.envs.dynamics import ShipParams
from shiprl.envs.gym_env import ShipSteeringGymEnv
from shiprl.evaluation.baselines import PursuitController
from shiprl.training.export import export_policy
from tests.commands import run_module

PARAMS = ShipParams()
# One of the 1000 test starts (seed 12345, index 200): 9 m from the north wall, heading
# north-west and already turning left. The gate lies to the south-east, so the pursuit
# turns right, through north, and leaves the field; turning left first saves it.
NEAR_THE_NORTH_WALL = [252.7002716064453, 990.820556640625, -0.8527603149414062,
                       -0.2407439798116684]


def _episode(start, turn: float, turn_steps: int) -> str:
    """Sail one ship in the gymnasium environment: ``turn`` (rad/s) for ``turn_steps``
    steps, then the pursuit; how the episode ended."""
    env = ShipSteeringGymEnv(init="random")
    obs, _ = env.reset(seed=0, options={"state": start})
    pursuit = PursuitController(PARAMS)
    for step in range(PARAMS.max_steps):
        if step < turn_steps:
            action = np.array([turn], dtype=np.float32)
        else:
            action = pursuit(torch.as_tensor(obs).unsqueeze(0))[0].numpy()
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return "passed" if info["success"] else "out" if info["out_of_bounds"] else "late"
    return "late"


def test_the_family_is_the_pursuit_then_hard_turns_to_either_side():
    assert family(10, 5) == [(0, 0), (-1, 5), (-1, 10), (1, 5), (1, 10)]
    for bad, name in (((0, 5), "max_turn_steps=0"), ((10, 0), "turn_step=0"),
                      ((5, 10), "turn_step=10"), ((5.5, 5), "max_turn_steps=5.5")):
        with pytest.raises(ValueError, match=name):
            family(*bad)


def test_a_ship_heading_out_at_the_wall_is_lost_and_one_before_the_gate_passes():
    # 2 m from the west wall heading west (theta = -pi/2) at 0.6 m a step: out at the 4th
    # step, while a turn from rest changes the heading by under 0.01 rad in that time.
    # 10 m south of the gate's centre heading north: through it at the 4th step whatever
    # the rate does.
    starts = torch.tensor([[2.0, 500.0, -math.pi / 2, 0.0], [900.0, 890.0, 0.0, 0.0]])
    result = reachability(starts, PARAMS, max_turn_steps=20, turn_step=5)
    assert result.reachable.tolist() == [False, True]
    assert result.pursuit.tolist() == [False, True]
    assert result.turn.tolist() == [0, 0]
    alone = reachability(starts[1:], PARAMS)  # the pursuit passes them all: no turn is sailed
    assert alone.reachable.tolist() == [True] and alone.turn_steps.tolist() == [0]


def test_a_start_the_pursuit_loses_is_saved_by_turning_left_first():
    result = reachability(torch.tensor([NEAR_THE_NORTH_WALL]), PARAMS)
    assert not result.pursuit[0] and result.reachable[0]
    turn, steps = int(result.turn[0]), int(result.turn_steps[0])
    assert turn == -1 and steps > 0  # left, as the geometry says
    # replayed through the gymnasium environment, one ship, step by step
    assert _episode(NEAR_THE_NORTH_WALL, 0.0, 0) == "out"
    assert _episode(NEAR_THE_NORTH_WALL, -PARAMS.max_rate, steps) == "passed"


def test_the_pursuit_row_is_the_pursuit_baseline_rolled_in_the_environment():
    from shiprl.envs.ship_env import sample_starts
    from shiprl.evaluation.rollout import PASSED, rollout

    starts = sample_starts(60, "random", PARAMS, torch.Generator().manual_seed(7))
    result = reachability(starts, PARAMS, max_turn_steps=40, turn_step=20)
    episodes = rollout(PursuitController(PARAMS), starts, PARAMS)
    assert result.pursuit.tolist() == (episodes.outcome == PASSED).tolist()
    assert (result.reachable | ~result.pursuit).all()  # whatever the pursuit passes is reachable


CURRENT = ShipParams(current={"max_speed": 2.0})


def test_under_a_current_the_drift_decides_and_a_still_current_is_the_paper_task():
    # 5 m from the west wall heading north, carried west at 2 m/s: out within 13 steps,
    # while a hard turn from rest brings the heading to about 0.13 rad by then, whose
    # 3 sin(0.13) = 0.4 m/s eastwards is far from undoing the drift. 10 m south of the gate
    # heading north with 1 m/s eastwards: 17 steps north, 3.4 m east, through the gate.
    starts = torch.tensor([[5.0, 500.0, 0.0, 0.0, -2.0, 0.0],
                           [900.0, 890.0, 0.0, 0.0, 1.0, 0.0]])
    result = reachability(starts, CURRENT, max_turn_steps=40, turn_step=10)
    assert result.reachable.tolist() == [False, True]
    assert result.pursuit.tolist() == [False, True]
    # with the current at rest the course-over-ground pursuit is the pursuit: the same
    # starts passed and saved as in the paper's task
    from shiprl.envs.ship_env import sample_starts

    plain = sample_starts(60, "random", PARAMS, torch.Generator().manual_seed(7))
    still = torch.cat((plain, torch.zeros(60, 2)), -1)
    a = reachability(plain, PARAMS, max_turn_steps=40, turn_step=20)
    b = reachability(still, CURRENT, max_turn_steps=40, turn_step=20)
    assert a.pursuit.tolist() == b.pursuit.tolist() and not a.pursuit.all()
    assert a.reachable.tolist() == b.reachable.tolist()


def test_the_cog_pursuit_row_is_the_baseline_rolled_in_the_environment_under_a_current():
    from shiprl.evaluation.baselines import make_baseline
    from shiprl.evaluation.evaluate import make_starts
    from shiprl.evaluation.rollout import PASSED, rollout

    short = ShipParams(current={"max_speed": 2.0}, max_steps=1500)  # timeouts count too
    starts = make_starts("random", 80, 7, short)
    assert starts.shape == (80, 6)
    result = reachability(starts, short, max_turn_steps=20, turn_step=20)
    episodes = rollout(make_baseline("cog_pursuit", short), starts, short)
    assert result.pursuit.tolist() == (episodes.outcome == PASSED).tolist()
    assert not result.pursuit.all()


def test_other_tasks_and_mismatched_starts_are_refused():
    with pytest.raises(ValueError, match="course slalom"):
        reachability(torch.zeros(1, 4), ShipParams(course={"name": "slalom"}))
    with pytest.raises(ValueError, match=r"expected \(M, 6\) rows"):
        reachability(torch.zeros(1, 4), CURRENT)
    with pytest.raises(ValueError, match=r"expected \(M, 4\) rows"):
        reachability(torch.zeros(1, 6), PARAMS)


def test_the_command_compares_a_policy_with_the_pursuit_and_refuses_bad_input(tmp_path):
    policy = tmp_path / "pursuit.pt"
    torch.jit.script(PursuitController(PARAMS)).save(str(policy))
    out = run_module("shiprl.reachability", "--num-starts", "40", "--max-turn-steps", "20",
                     str(policy), "--output", str(tmp_path / "r.md"), cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    rows = {line.split(" | ")[0].strip("| "): line.split(" | ")[1:]
            for line in out.stdout.splitlines() if line.startswith("| ")}
    # the same controller rolled by the TorchRL environment: the pursuit's row, to the start
    assert rows[str(policy)][:3] == rows["pursuit baseline"][:3]
    assert rows[str(policy)][1:3] == ["0", "0"]
    assert (tmp_path / "r.md").read_text().splitlines()[0].startswith("## Reachability")

    bad = run_module("shiprl.reachability", "--num-starts", "0", cwd=tmp_path)
    assert bad.returncode == 2 and "num_starts=0 is invalid" in bad.stderr
    current = tmp_path / "current.pt"
    export_policy(torch.nn.Linear(6, 1), PARAMS.max_rate, current,
                  ("x", "y", "theta", "theta_dot", "ground_u", "ground_v"))
    refused = run_module("shiprl.reachability", str(current), cwd=tmp_path)
    assert refused.returncode == 2 and "the policy observes" in refused.stderr
    assert len(refused.stderr.strip().splitlines()) == 1
    run = tmp_path / "current_run"  # a run folder of the current's task: refused by name
    (run / ".hydra").mkdir(parents=True)
    (run / ".hydra" / "config.yaml").write_text("env:\n  current:\n    max_speed: 1.0\n")
    current.rename(run / "policy.pt")
    other = run_module("shiprl.reachability", str(run), cwd=tmp_path)
    assert other.returncode == 2 and str(run) in other.stderr
    assert "pass --current-max-speed 1.0" in other.stderr
    # given the run's current, the command rolls its policy under that current
    same = run_module("shiprl.reachability", str(run), "--current-max-speed", "1.0",
                      "--num-starts", "20", "--max-turn-steps", "10", cwd=tmp_path)
    assert same.returncode == 0, same.stderr
    assert "current of up to 1.0 m/s" in same.stdout and "cog_pursuit baseline" in same.stdout
