"""Demonstrations: the search controller's episodes, stored as the collector's transitions."""

from __future__ import annotations

import math

import torch

from shiprl.configs import compose_config
from shiprl.envs.dynamics import ShipParams
from shiprl.envs.rewards import RewardParams
from shiprl.evaluation.baselines import PursuitController
from shiprl.evaluation.rollout import OUT_OF_BOUNDS, PASSED, rollout
from shiprl.training.demonstrations import demonstration_starts, demonstrations
from shiprl.training.trainer import prepare

P = ShipParams()
REWARD = RewardParams(kind="progress")


def test_a_start_the_pursuit_loses_is_demonstrated_with_a_hard_turn_then_the_pursuit():
    # 25 m from the west wall, heading north-west, turning left: the pursuit (the gate lies
    # to the north-east) turns right through west; from here that leaves the field
    lost = torch.tensor([[25.0, 500.0, -math.pi / 4, -P.max_rate]])
    easy = torch.tensor([[500.0, 500.0, 0.5, 0.0]])
    pursuit = PursuitController(P)
    assert list(rollout(pursuit, torch.cat([lost, easy]), P).outcome) == [OUT_OF_BOUNDS, PASSED]

    saved = demonstrations(lost, P, REWARD)  # one episode, its steps in order
    steps = saved["step_count"].squeeze(-1)
    assert torch.equal(steps, torch.arange(len(saved)))
    assert torch.allclose(saved["observation"][0], lost[0])
    done = saved["next", "done"].squeeze(-1)
    assert bool(done[-1]) and not bool(done[:-1].any()) and bool(saved["next", "success"][-1])
    actions = saved["action"]
    hard = actions.abs().squeeze(-1) > P.max_rate - 1e-6
    turn = int(hard.int().argmin())  # the steps of the first hard turn
    assert turn >= 5 and actions[:turn].sign().unique().numel() == 1
    # then the pursuit steers, from the states the turn reached
    assert torch.allclose(actions[turn:], pursuit(saved["observation"][turn:]), atol=1e-5)

    plain = demonstrations(easy, P, REWARD)  # the pursuit passes: its own episode
    assert torch.allclose(plain["action"], pursuit(plain["observation"]), atol=1e-5)
    assert bool(plain["next", "success"][-1])
    # together: both episodes, every transition of each
    both = demonstrations(torch.cat([lost, easy]), P, REWARD)
    assert len(both) == len(saved) + len(plain)
    assert int(both["next", "done"].sum()) == 2


def test_edge_demonstration_starts_are_seeded_and_near_a_wall():
    one = demonstration_starts(50, "edge", P, 40.0, 99)
    two = demonstration_starts(50, "edge", P, 40.0, 99)
    assert torch.equal(one, two)
    x, y = one[:, 0], one[:, 1]
    wall = torch.stack([x, P.field_size - x, y, P.field_size - y], -1).min(-1).values
    assert bool((wall <= 40.0).all())
    assert demonstration_starts(50, "random", P, 40.0, 99).shape == (50, 4)


def test_prepare_fills_the_replay_buffer_with_the_demonstrations_before_training(tmp_path):
    cfg = compose_config(["env.num_ships=4", "collector.frames_per_batch=64",
                          "collector.total_frames=128", "demonstrations.episodes=6",
                          "eval.background=false", "trainer.progress_bar=false"])
    graph = prepare(cfg, tmp_path / "run")
    buffer = graph.trainer._modules["replay_buffer"].replay_buffer  # the hook's buffer
    expected = demonstrations(demonstration_starts(6, "edge", P, 40.0, 99), P, REWARD)
    assert buffer is not None and len(buffer) == len(expected) > 0
    stored = buffer[:].exclude("index")
    assert set(stored.keys(include_nested=True, leaves_only=True)) == {
        "observation", "action", ("next", "observation"), ("next", "reward"),
        ("next", "done"), ("next", "terminated")}
    assert torch.equal(stored["action"], expected["action"])
    assert torch.equal(stored["next", "reward"], expected["next", "reward"])


def test_under_a_current_the_starts_carry_their_currents_and_the_episodes_the_ground_velocity():
    from shiprl.envs.dynamics import CurrentParams

    params = ShipParams(current=CurrentParams(2.0))
    starts = demonstration_starts(4, "edge", params, 40.0, 5)
    assert starts.shape == (4, 6) and float(starts[:, 4:].norm(dim=-1).max()) <= 2.0 + 1e-6
    td = demonstrations(starts, params, RewardParams(kind="track"))
    first = td["step_count"].squeeze(-1) == 0
    assert td["observation"].shape[-1] == 6  # x, y, theta, theta_dot, ground_u, ground_v
    # each stored episode sails under its own start's current, unchanged
    kept = [i for i in range(4) if bool((td["current"][first] == starts[i, 4:]).all(-1).any())]
    assert len(kept) == int(td["next", "done"].sum()) >= 1
    assert bool(td["next", "success"][td["next", "done"].squeeze(-1)].all())


def test_a_demonstrated_run_resumed_midway_is_the_uninterrupted_run(tmp_path):
    """The demonstrations are in the checkpointed replay buffer: a run extended by
    ``shiprl.resume`` goes on as the same run left alone (it loads the buffer it had and
    does not demonstrate again)."""
    from tests.test_train_cli import shiprl, train, without_wall_time

    # long enough episodes for the pursuit to pass; one validation start, two validations and
    # one test start, since every untrained episode lasts the 3000 steps
    demo = ("demonstrations.episodes=1", "env.params.max_steps=3000", "eval.every_frames=512",
            "eval.validation_starts=1", "eval.test_starts=1")
    whole = train(tmp_path, "whole", *demo, "collector.total_frames=1024")
    resumed = train(tmp_path, "resumed", *demo)  # TINY's 512 frames
    result = shiprl(str(resumed), "collector.total_frames=1024", cwd=tmp_path,
                    module="shiprl.resume")
    assert result.returncode == 0, result.stderr[-3000:]
    assert "demonstrated transitions" in (whole / "__main__.log").read_text()
    assert "demonstrated transitions" not in result.stderr  # the buffer came from the checkpoint
    assert (resumed / "episodes.csv").read_text() == (whole / "episodes.csv").read_text()
    assert without_wall_time(resumed) == without_wall_time(whole)
    a = torch.jit.load(str(resumed / "policy_last.pt")).state_dict()
    b = torch.jit.load(str(whole / "policy_last.pt")).state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
