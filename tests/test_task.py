"""Currents and courses (SPEC.md, "Beyond the paper"): golden data in both environments, the
paper's task unchanged with the options off, drawing, order of gates and the bonus."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from conftest import DATA
from tensordict import TensorDict

from shiprl.envs import RewardParams, ShipParams, ShipSteeringEnv, transition
from shiprl.envs.dynamics import SLALOM_GATES, CourseParams, CurrentParams
from shiprl.envs.gym_env import ShipSteeringGymEnv
from shiprl.envs.task import observation_layout, sample_courses, sample_currents

CURRENT = ShipParams(current=CurrentParams(max_speed=2.0))
SLALOM = ShipParams(course=CourseParams(name="slalom"))
FIXED = [50.0, 50.0, math.pi / 2, 0.0]


def _golden(name: str) -> np.ndarray:
    return np.genfromtxt(DATA / name, delimiter=",", names=True, dtype=np.float64)


def _angle_diff(a, b):
    return np.remainder(np.asarray(a) - np.asarray(b) + math.pi, 2 * math.pi) - math.pi


def _cols(raw, names):
    return np.stack([raw[n] for n in names], -1)


def _step_env(env: ShipSteeringEnv, td, action: float):
    td["action"] = torch.tensor([[action]], dtype=torch.float32)
    out = env.step(td)["next"]
    return out, out.exclude("reward", "done", "terminated", "truncated")


# ----------------------------------------------------------------------------- golden: currents
def test_current_step_golden_torchrl():
    raw = _golden("current_step.csv")
    n = len(raw)
    env = ShipSteeringEnv(n, params=CURRENT)
    starts = _cols(raw, ["x", "y", "theta", "theta_dot", "current_x", "current_y"])
    td = env.reset_to(torch.tensor(starts, dtype=torch.float32))
    td["action"] = torch.tensor(raw["action"], dtype=torch.float32).reshape(n, 1)
    nxt = env.step(td)["next"]
    obs = nxt["observation"].double().numpy()
    np.testing.assert_allclose(obs[:, :2], _cols(raw, ["next_x", "next_y"]), atol=1e-4, rtol=0)
    assert np.abs(_angle_diff(obs[:, 2], raw["next_theta"])).max() < 1e-6
    np.testing.assert_allclose(obs[:, 3], raw["next_theta_dot"], atol=1e-6, rtol=0)
    np.testing.assert_allclose(obs[:, 4:6], _cols(raw, ["ground_u", "ground_v"]), atol=1e-4,
                               rtol=0)
    np.testing.assert_array_equal(nxt["success"].squeeze(-1).numpy(), raw["gate_passed"] == 1)
    np.testing.assert_array_equal(nxt["out_of_bounds"].squeeze(-1).numpy(),
                                  raw["out_of_bounds"] == 1)
    assert raw["gate_passed"].sum() >= 1 and raw["out_of_bounds"].sum() >= 1  # not vacuous
    # the current stays the given one and is not in the observation
    np.testing.assert_allclose(nxt["current"].numpy(), starts[:, 4:], atol=1e-6)


def test_current_step_golden_gymnasium():
    raw = _golden("current_step.csv")
    env = ShipSteeringGymEnv(params=CURRENT)
    for row in raw[::7]:  # every 7th row: the gymnasium env steps one ship at a time
        obs, info = env.reset(seed=0, options={
            "state": [row["x"], row["y"], row["theta"], row["theta_dot"]],
            "current": [row["current_x"], row["current_y"]]})
        np.testing.assert_allclose(info["current"], [row["current_x"], row["current_y"]],
                                   atol=1e-6)
        obs, _, terminated, _, info = env.step([row["action"]])
        np.testing.assert_allclose(obs[:2], [row["next_x"], row["next_y"]], atol=1e-4, rtol=0)
        assert abs(_angle_diff(obs[2], row["next_theta"])) < 1e-6
        np.testing.assert_allclose(obs[4:6], [row["ground_u"], row["ground_v"]], atol=1e-4)
        assert info["success"] == bool(row["gate_passed"])
        assert info["out_of_bounds"] == bool(row["out_of_bounds"])


def _current_episode_start(raw):
    # the episode's current: 1.5 m/s towards 2.4 rad
    current = [1.5 * math.sin(2.4), 1.5 * math.cos(2.4)]
    return current


def test_track_reward_in_both_envs():
    """Under a current, both environments pay equation (2) on the ground track with
    ``kind="track"``: computed here from the state after the step and the current."""
    current = [1.5, -0.5]
    track = RewardParams(kind="track")
    env = ShipSteeringEnv(1, params=CURRENT, reward=track)
    td = env.reset_to(torch.tensor([FIXED + current]))
    gym_env = ShipSteeringGymEnv(params=CURRENT, reward=track)
    gym_env.reset(options={"state": FIXED, "current": current})
    for action in (0.1, -0.2, 0.05):
        nxt, td = _step_env(env, td, action)
        gym_obs, gym_reward, *_ = gym_env.step([action])
        x, y, theta = (float(v) for v in nxt["observation"][0, :3])
        gx, gy = 900.0, 900.0  # the paper's gate centre
        track_angle = math.atan2(3.0 * math.sin(theta) + current[0],
                                 3.0 * math.cos(theta) + current[1])
        angle = math.remainder(math.atan2(gx - x, gy - y) - track_angle, 2 * math.pi)
        expected = math.exp(-(angle / math.pi) ** 2)
        assert float(nxt["reward"][0, 0]) == pytest.approx(expected, abs=1e-5)
        assert gym_reward == pytest.approx(expected, abs=1e-5)
        np.testing.assert_allclose(gym_obs[:3], nxt["observation"][0, :3].numpy(), atol=1e-5)


def test_span_reward_in_both_envs_on_the_slalom():
    """On a course, ``kind="span"`` is paid towards the target gate's ends in both
    environments: computed here from the state after the step."""
    span = RewardParams(kind="span")
    start = [350.0, 100.0, -0.3, 0.0]  # right of the first gate, (300, 150)-(300, 250)
    env = ShipSteeringEnv(1, params=SLALOM, reward=span)
    td = env.reset_to(torch.tensor([start]))
    gym_env = ShipSteeringGymEnv(params=SLALOM, reward=span)
    gym_env.reset(options={"state": start})
    rewards = []
    for action in [0.0] + [-0.26] * 12:  # turning left, into the span
        nxt, td = _step_env(env, td, action)
        _, gym_reward, *_ = gym_env.step([action])
        x, y, theta = (float(v) for v in nxt["observation"][0, :3])
        to_a = math.remainder(math.atan2(300 - x, 150 - y) - theta, 2 * math.pi)
        to_b = math.remainder(math.atan2(300 - x, 250 - y) - theta, 2 * math.pi)
        inside = to_a * to_b <= 0 and abs(to_a) + abs(to_b) <= math.pi
        angle = 0.0 if inside else min(abs(to_a), abs(to_b))
        expected = math.exp(-(angle / math.pi) ** 2)
        assert float(nxt["reward"][0, 0]) == pytest.approx(expected, abs=1e-5)
        assert gym_reward == pytest.approx(expected, abs=1e-5)
        rewards.append(expected)
    assert rewards[0] < 1.0 and rewards[-1] == 1.0  # from outside the span to inside it


def test_progress_reward_in_both_envs_on_the_slalom():
    """``kind="progress"`` pays the step's gain in distance to the target gate's nearest
    point, in steps at full speed, in both environments: computed here from the states."""
    progress = RewardParams(kind="progress")
    start = [350.0, 100.0, -0.3, 0.0]  # the first gate is (300, 150)-(300, 250)
    env = ShipSteeringEnv(1, params=SLALOM, reward=progress)
    td = env.reset_to(torch.tensor([start]))
    gym_env = ShipSteeringGymEnv(params=SLALOM, reward=progress)
    gym_env.reset(options={"state": start})

    def distance(x, y):  # to (300, 150), the gate's nearest point while y < 150
        return math.hypot(x - 300.0, y - max(150.0, min(250.0, y)))

    before = distance(*start[:2])
    for action in (0.0, 0.26, -0.26):
        nxt, td = _step_env(env, td, action)
        _, gym_reward, *_ = gym_env.step([action])
        x, y = (float(v) for v in nxt["observation"][0, :2])
        expected = (before - distance(x, y)) / (3.0 * 0.2)
        assert 0.5 < expected <= 1.0  # heading roughly at the near end
        assert float(nxt["reward"][0, 0]) == pytest.approx(expected, abs=1e-3)
        assert gym_reward == pytest.approx(expected, abs=1e-3)
        before = distance(x, y)


def test_current_episode_golden_both_envs():
    raw = _golden("current_episode.csv")
    current = _current_episode_start(raw)
    # the CSV's first ground velocity is V (sin theta, cos theta) + c: the current is the one
    np.testing.assert_allclose([raw["ground_u"][0] - 3.0, raw["ground_v"][0]], current,
                               atol=1e-9)
    env = ShipSteeringEnv(1, params=CURRENT)
    td = env.reset_to(torch.tensor([FIXED + current]))
    gym_env = ShipSteeringGymEnv(params=CURRENT)
    gym_obs, _ = gym_env.reset(options={"state": FIXED, "current": current})
    np.testing.assert_allclose(td["observation"][0, 4:].numpy(),
                               [raw["ground_u"][0], raw["ground_v"][0]], atol=1e-5)
    positions, gym_positions, grounds = [], [], []
    for t, action in enumerate(raw["action"]):
        nxt, td = _step_env(env, td, float(action))
        gym_obs, _, gym_done, _, gym_info = gym_env.step([action])
        positions.append(nxt["observation"][0, :2].numpy())
        gym_positions.append(gym_obs[:2])
        grounds.append(nxt["observation"][0, 4:6].numpy())
        done = bool(nxt["done"])
        assert done == (t == len(raw) - 1) == gym_done, f"episode ended at step {t}"
        if done:
            assert bool(nxt["success"]) and gym_info["success"]
    expected = _cols(raw, ["next_x", "next_y"])
    np.testing.assert_allclose(np.array(positions), expected, atol=0.1, rtol=0)
    np.testing.assert_allclose(np.array(gym_positions), expected, atol=0.1, rtol=0)
    np.testing.assert_allclose(np.array(grounds), _cols(raw, ["next_ground_u", "next_ground_v"]),
                               atol=1e-3)
    assert len(raw) == 2398 and raw["gate_passed"][-1] == 1


# ----------------------------------------------------------------------------- golden: slalom
def test_slalom_episode_golden_both_envs():
    raw = _golden("slalom_episode.csv")
    env = ShipSteeringEnv(1, params=SLALOM)
    td = env.reset_to(torch.tensor([FIXED]))
    gym_env = ShipSteeringGymEnv(params=SLALOM)
    gym_obs, gym_info = gym_env.reset(options={"state": FIXED})
    passed_at, gym_passed_at, positions = [], [], []
    for t, action in enumerate(raw["action"]):
        target = int(raw["target_gate"][t])
        assert int(td["target_gate"]) == target == gym_info["target_gate"]
        # the observation carries the target gate's ends, then the next one's
        gates = SLALOM_GATES[target] + SLALOM_GATES[min(target + 1, 2)]
        np.testing.assert_allclose(td["observation"][0, 4:].numpy(), gates)
        np.testing.assert_allclose(gym_obs[4:], gates)
        before = int(td["gates_passed"])
        nxt, td = _step_env(env, td, float(action))
        gym_obs, _, gym_done, _, gym_info = gym_env.step([action])
        positions.append(nxt["observation"][0, :2].numpy())
        if int(nxt["gates_passed"]) > before:
            passed_at.append(t)
        if gym_info["gates_passed"] > before:
            gym_passed_at.append(t)
        assert bool(nxt["done"]) == (t == len(raw) - 1) == gym_done
    np.testing.assert_allclose(np.array(positions), _cols(raw, ["next_x", "next_y"]), atol=0.1,
                               rtol=0)
    expected = list(np.flatnonzero(raw["gate_passed"] == 1))
    assert passed_at == gym_passed_at == expected == [488, 1275, 2044]
    assert bool(nxt["success"]) and int(nxt["gates_passed"]) == 3


# ----------------------------------------------------------------------------- the paper's task
def test_options_off_is_the_paper_step_bit_for_bit(one_step):
    """With the current at 0 and the paper's course, the environment computes exactly the
    paper's transition: same observation layout, same bits."""
    off = ShipParams(current=CurrentParams(0.0), course=CourseParams("paper"))
    assert observation_layout(off) == ("x", "y", "theta", "theta_dot")
    n = len(one_step["action"])
    env = ShipSteeringEnv(n, params=off)
    state = torch.tensor(one_step["state"], dtype=torch.float32)
    td = env.reset_to(state)
    td["action"] = torch.tensor(one_step["action"], dtype=torch.float32).reshape(n, 1)
    nxt = env.step(td)["next"]
    expected = transition(state, td["action"], ShipParams())
    assert torch.equal(nxt["observation"], expected.next_state)
    assert set(nxt.keys()) == set(ShipSteeringEnv(n).step(td.clone())["next"].keys())
    assert "current" not in nxt.keys() and "course" not in nxt.keys()


# ----------------------------------------------------------------------------- drawing
def test_current_is_constant_in_an_episode_and_redrawn_at_each_reset():
    env = ShipSteeringEnv(64, init="random", params=CURRENT, seed=3)
    td = env.reset()
    first = td["current"].clone()
    speed = first.norm(dim=-1)
    assert float(speed.max()) <= 2.0 + 1e-6 and float(speed.max()) > 1.0
    td = env.rollout(30, tensordict=td, auto_reset=False, break_when_any_done=False)
    sailing = ~td["next", "done"].squeeze(-1).any(-1)  # ships whose episode went on
    assert int(sailing.sum()) > 50
    assert torch.equal(td["next", "current"][sailing],
                       first[sailing].unsqueeze(1).expand(-1, 30, 2))
    again = env.reset()["current"]
    assert not torch.allclose(again, first)
    # partial reset: only the masked ships draw a new current
    td = env.reset()
    before = td["current"].clone()
    mask = torch.zeros(64, 1, dtype=torch.bool)
    mask[::2] = True
    td["_reset"] = mask
    after = env.reset(td)["current"]
    assert torch.equal(after[1::2], before[1::2])
    assert not torch.allclose(after[::2], before[::2])


def test_same_seed_same_currents_and_courses():
    params = ShipParams(current=CurrentParams(2.0), course=CourseParams("random", num_gates=3))
    one = ShipSteeringEnv(16, init="random", params=params, seed=7).reset()
    two = ShipSteeringEnv(16, init="random", params=params, seed=7).reset()
    other = ShipSteeringEnv(16, init="random", params=params, seed=8).reset()
    for key in ("observation", "current", "course"):
        assert torch.equal(one[key], two[key])
        assert not torch.equal(one[key], other[key])


def test_current_draws_are_uniform_in_speed_and_direction():
    currents = sample_currents(20000, CURRENT, torch.Generator().manual_seed(0))
    speed = currents.norm(dim=-1)
    direction = torch.atan2(currents[:, 0], currents[:, 1])
    assert abs(float(speed.mean()) - 1.0) < 0.02  # uniform in [0, 2]
    assert abs(float((direction > 0).float().mean()) - 0.5) < 0.02
    assert abs(float((direction.abs() < math.pi / 2).float().mean()) - 0.5) < 0.02


def test_random_courses_follow_the_rules():
    params = ShipParams(course=CourseParams("random", num_gates=4))
    courses = sample_courses(2000, params, torch.Generator().manual_seed(1))
    assert courses.shape == (2000, 4, 4)
    centres = 0.5 * (courses[..., :2] + courses[..., 2:])
    assert float(centres.min()) >= 150 and float(centres.max()) <= 850
    length = (courses[..., 2:] - courses[..., :2]).norm(dim=-1)
    torch.testing.assert_close(length, torch.full_like(length, 100.0))
    spacing = (centres[:, 1:] - centres[:, :-1]).norm(dim=-1)
    assert float(spacing.min()) >= 250.0


# ----------------------------------------------------------------------------- gates in order
def _one_ship(params, state, reward=None):
    env = ShipSteeringEnv(1, params=params, reward=reward)
    return env, env.reset_to(torch.tensor([state]))


def test_crossing_a_gate_other_than_the_target_does_nothing():
    # sailing north along x = 550 crosses the slalom's second gate (500..600 at y = 600)
    # while the target is still the first one
    env, td = _one_ship(SLALOM, [550.0, 597.0, 0.0, 0.0], RewardParams(success_bonus=100.0))
    rewards = []
    for _ in range(10):  # 0.6 m a step
        nxt, td = _step_env(env, td, 0.0)
        rewards.append(float(nxt["reward"]))
    assert float(td["observation"][0, 1]) > 600  # it crossed y = 600
    assert int(td["gates_passed"]) == 0 and not bool(nxt["done"])
    assert max(rewards) <= 1.0  # no bonus


def test_gates_count_in_order_and_the_bonus_is_paid_once_per_gate():
    course = ShipParams(course=CourseParams("custom", gates=[[0, 500, 1000, 500],
                                                             [0, 520, 1000, 520]]))
    env, td = _one_ship(course, [500.0, 490.0, 0.0, 0.0], RewardParams(success_bonus=100.0))
    bonuses = []
    for _ in range(60):  # 0.6 m a step
        nxt, td = _step_env(env, td, 0.0)
        bonuses.append(float(nxt["reward"]) > 50)
        if bool(nxt["done"]):
            break
    assert sum(bonuses) == 2 and bool(nxt["success"]) and int(nxt["gates_passed"]) == 2
    # sailing back and forth over the first gate pays it once: after passing it the target
    # is the second gate
    env, td = _one_ship(course, [500.0, 499.0, 0.0, 0.0], RewardParams(success_bonus=100.0))
    nxt, td = _step_env(env, td, 0.0)
    nxt, td = _step_env(env, td, 0.0)
    assert int(td["gates_passed"]) == 1
    td["observation"][0, 1] = 500.4
    td["observation"][0, 2] = math.pi  # turn about and cross the first gate again, southwards
    nxt, td = _step_env(env, td, 0.0)
    assert float(td["observation"][0, 1]) < 500 and float(nxt["reward"]) <= 1.0
    assert int(td["gates_passed"]) == 1


def test_time_limit_scales_with_the_gates():
    env = ShipSteeringEnv(1, params=ShipParams(max_steps=7, course=CourseParams("slalom")))
    td = env.reset_to(torch.tensor([[500.0, 300.0, 0.0, 0.0]]))
    steps = 0
    while steps < 30:
        nxt, td = _step_env(env, td, 0.2)
        steps += 1
        if bool(nxt["done"]):
            break
    assert steps == 21 and bool(nxt["truncated"]) and not bool(nxt["terminated"])


@pytest.mark.parametrize("bad, match", [
    ({"current": {"max_speed": -1.0}}, "max_speed=-1.0"),
    ({"course": {"name": "custom", "gates": []}}, "gates=\\[\\]"),
    ({"course": {"name": "custom", "gates": [[0, 0, 1200, 0]]}}, "gates\\[0\\]"),
    ({"course": {"name": "custom", "gates": [[0, 0, 10, 0], [0, 0, 10, 0]]}}, "gates\\[1\\]"),
    ({"course": {"name": "custom", "gates": [[5, 5, 5, 5]]}}, "distinct ends"),
    ({"course": {"name": "zigzag"}}, "name='zigzag'"),
    ({"course": {"name": "random", "num_gates": 0}}, "num_gates=0"),
])
def test_bad_task_values_are_refused(bad, match):
    with pytest.raises(ValueError, match=match):
        ShipParams(**bad)


def test_given_current_faster_than_the_maximum_is_refused():
    env = ShipSteeringEnv(1, params=CURRENT)
    with pytest.raises(ValueError, match="at most env.current.max_speed"):
        env.reset_to(torch.tensor([FIXED + [3.0, 0.0]]))
    with pytest.raises(ValueError, match="no current"):
        ShipSteeringGymEnv().reset(options={"current": [1.0, 0.0]})


def test_tensordict_keys_of_a_course_with_current():
    params = ShipParams(current=CurrentParams(1.0), course=CourseParams("slalom"))
    env = ShipSteeringEnv(4, init="random", params=params)
    td = env.reset()
    assert td["observation"].shape == (4, 14)
    assert td["course"].shape == (4, 3, 4) and td["target_gate"].shape == (4, 1)
    assert isinstance(td, TensorDict) and td["current"].shape == (4, 2)


# ----------------------------------------------------------------------------- baselines
def test_course_over_ground_pursuit_compensates_the_current():
    """On starts of the tuning seed (no reported number uses it), steering the ground track
    passes from clearly more starts than steering the heading under currents up to 2 m/s;
    without a current the two are the same controller."""
    from shiprl.envs.ship_env import sample_starts
    from shiprl.evaluation.baselines import TUNING_SEED, make_baseline
    from shiprl.evaluation.rollout import rollout, summarize

    generator = torch.Generator().manual_seed(TUNING_SEED)
    starts = sample_starts(400, "random", CURRENT, generator)
    starts = torch.cat((starts, sample_currents(400, CURRENT, generator)), -1)
    rate = {name: summarize(rollout(make_baseline(name, CURRENT), starts, CURRENT))
            ["success_rate"] for name in ("pursuit", "cog_pursuit")}
    assert rate["cog_pursuit"] >= rate["pursuit"] + 0.015, rate
    plain = ShipParams()
    state = sample_starts(64, "random", plain, torch.Generator().manual_seed(1))
    assert torch.equal(make_baseline("cog_pursuit", plain)(state),
                       make_baseline("pursuit", plain)(state))


def test_pursuit_steers_at_the_target_gate_of_a_course():
    """From the fixed start, pursuit of the slalom's target gates passes all three in order."""
    from shiprl.evaluation.baselines import make_baseline
    from shiprl.evaluation.rollout import rollout

    result = rollout(make_baseline("pursuit", SLALOM), torch.tensor([FIXED]), SLALOM)
    assert result.outcome[0] == "passed" and int(result.gates_passed[0]) == 3


# ----------------------------------------------------------------------------- evaluation
def test_success_by_current_bins_episodes_by_current_speed():
    from shiprl.evaluation.rollout import RolloutResult, success_by_current

    speeds = np.array([0.1, 0.4, 0.6, 1.9, 1.7, 1.6])
    starts = np.zeros((6, 6))
    starts[:, 4] = speeds  # flowing east
    outcome = np.array(["passed", "out_of_bounds", "passed", "passed", "passed", "timed_out"])
    result = RolloutResult(starts, outcome, np.array([10, 5, 20, 30, 50, 99]), np.zeros(6))
    rows = success_by_current(result)
    assert [(r["speed_low"], r["episodes"], r["success_rate"]) for r in rows] == [
        (0.0, 2, 0.5), (0.5, 1, 1.0), (1.5, 3, 2 / 3)]
    assert rows[2]["mean_steps"] == 40.0


def test_evaluation_reads_starts_with_currents_and_uses_them(tmp_path):
    from shiprl.evaluation.evaluate import make_starts, write_starts_csv
    from shiprl.evaluation.rollout import rollout

    given = torch.tensor([[500.0, 500.0, 0.0, 0.0, 1.5, 0.0], [500.0, 500.0, 0.0, 0.0, 0.0, 0.0]])
    path = write_starts_csv(tmp_path / "starts.csv", given)
    starts = make_starts(str(path), params=CURRENT)
    assert starts.shape == (2, 6)
    straight = lambda obs: torch.zeros(obs.shape[0], 1)  # noqa: E731
    result = rollout(straight, starts, CURRENT, record_paths=True)
    drift = result.paths[0][10] - result.paths[1][10]
    np.testing.assert_allclose(drift, [10 * 0.2 * 1.5, 0.0], atol=1e-3)  # 10 steps of 0.3 m
    with pytest.raises(ValueError, match="starts.csv:2: current .* current_max_speed = 0.0"):
        make_starts(str(path), params=ShipParams())
    too_fast = write_starts_csv(tmp_path / "fast.csv", given * torch.tensor([1, 1, 1, 1, 2, 1]))
    with pytest.raises(ValueError, match="fast.csv:2: current"):
        make_starts(str(too_fast), params=CURRENT)


def test_exported_policy_records_its_layout_and_evaluate_refuses_another_task(tmp_path):
    from shiprl.evaluation.evaluate import evaluate_policy, load_policy
    from shiprl.models import DDPGActor
    from shiprl.training.export import export_policy

    actor = DDPGActor(CURRENT, features="gate")
    path = export_policy(actor, CURRENT.max_rate, tmp_path / "policy.pt",
                         observation_layout(CURRENT))
    policy = torch.jit.load(str(path))
    assert list(policy.observation_layout) == list(observation_layout(CURRENT))
    assert policy(torch.zeros(5, 6)).shape == (5, 1)
    load_policy(path, CURRENT)  # the task it was made for
    with pytest.raises(ValueError, match=r"observes \[x, y, theta, theta_dot, ground_u, "
                                         r"ground_v\] but the task .* gives \[x, y, theta, "
                                         r"theta_dot\]"):
        evaluate_policy(str(path), num_starts=4, current_max_speed=0.0)
    summaries = evaluate_policy(str(path), num_starts=4, current_max_speed=2.0)
    assert set(summaries) == {"policy", "pursuit", "cog_pursuit", "random"}
    assert summaries["policy"]["success_by_current"]


# ----------------------------------------------------------------------------- the CLI
def test_a_course_of_ones_own_from_a_yaml_file_trains_through_the_cli(tmp_path):
    """A task file in a config folder of the user's own (`--config-dir`), and a current:
    the run trains, reports the task and exports a policy of the task's layout."""
    import json

    from test_train_cli import TINY

    from tests.commands import run_module

    (tmp_path / "my_conf" / "task").mkdir(parents=True)
    (tmp_path / "my_conf" / "task" / "two_gates.yaml").write_text(
        "# @package _global_\nenv:\n  current:\n    max_speed: 1.0\n  course:\n"
        "    name: custom\n    gates: [[100, 500, 200, 500], [800, 500, 900, 500]]\n")
    run_dir = tmp_path / "run"
    result = run_module("shiprl", "--config-dir", str(tmp_path / "my_conf"), "task=two_gates",
                        *TINY, "trainer.figures=false", f"hydra.run.dir={run_dir}",
                        cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["task"]["course"] == "custom" and summary["task"]["gates"] == 2
    assert summary["task"]["current_max_speed"] == 1.0
    assert "success_by_current" in summary and "mean_gates_passed" in summary
    layout = list(observation_layout(ShipParams(current=CurrentParams(1.0),
                                                course=CourseParams("custom", gates=[
                                                    [100, 500, 200, 500]]))))
    assert summary["task"]["observation_layout"] == layout
    assert list(torch.jit.load(str(run_dir / "policy.pt")).observation_layout) == layout


@pytest.mark.parametrize(
    ("overrides", "mu_bound"),
    [([], None), (["task=current"], 3.0), (["task=slalom"], 3.0), (["task=random_course"], 3.0),
     (["task=random_course", "init=fixed"], 3.0), (["task=current", "algo.mu_bound=5"], 5.0)],
)
def test_naf_bounds_mu_by_default_on_the_current_and_the_courses_only(overrides, mu_bound):
    from shiprl.configs import compose_config

    assert compose_config(overrides).algo.mu_bound == mu_bound


@pytest.mark.parametrize(("overrides", "kind"),
                         [([], "progress"), (["init=fixed"], "paper"),
                          (["task=current"], "track"), (["task=slalom"], "progress"),
                          (["task=random_course"], "progress"),
                          (["task=random_course", "algo=ddpg"], "progress"),
                          (["task=random_course", "env.reward.kind=paper"], "paper"),
                          (["task=current", "env.reward.kind=paper"], "paper"),
                          (["task=current", "algo=td3"], "track")])
def test_each_task_composes_its_reward(overrides, kind):
    from shiprl.configs import compose_config

    assert compose_config(overrides).env.reward.kind == kind


def test_the_courses_train_their_whole_budget():
    from shiprl.configs import compose_config

    assert compose_config(["task=slalom"]).trainer.early_stop.target_success is None
    for algo in ("ddpg", "td3", "sac", "naf"):
        cfg = compose_config(["task=random_course", f"algo={algo}"])
        assert cfg.trainer.early_stop.target_success is None, algo
    assert compose_config(["task=gate", "algo=sac"]).trainer.early_stop.target_success == 0.97
    assert compose_config(["task=slalom", "trainer.early_stop.target_success=0.97"]
                          ).trainer.early_stop.target_success == 0.97


def test_naf_ddpg_and_td3_from_random_starts_train_their_whole_budget_and_only_they():
    from shiprl.configs import compose_config

    def target(*overrides):
        return compose_config(list(overrides)).trainer.early_stop.target_success

    assert target() is None  # NAF, random starts: conf/algo_init/naf_random.yaml
    for algo in ("ddpg", "td3"):  # on the gate: conf/algo_task_init/{ddpg,td3}_gate_random.yaml
        assert target(f"algo={algo}") is None
        assert target(f"algo={algo}", "init=fixed") == 1.0
        assert target(f"algo={algo}", "task=current") == 0.97
    assert target("init=fixed") == 1.0  # the fixed start still stops at its first pass
    assert target("algo=sac") == 0.97
    assert target("trainer.early_stop.target_success=0.97") == 0.97  # the command line wins


def test_five_step_returns_for_ddpg_td3_and_sac_on_the_gate_from_random_starts_only():
    """conf/algo_task_init/{ddpg,td3,sac}_gate_random.yaml; NAF, the fixed start and the other
    tasks keep one step, and the command line wins."""
    from shiprl.configs import compose_config

    def n_steps(*overrides):
        return compose_config(list(overrides)).collector.n_steps

    for algo in ("ddpg", "td3", "sac"):
        assert n_steps(f"algo={algo}") == 5
        assert n_steps(f"algo={algo}", "init=fixed") == 1
        assert n_steps(f"algo={algo}", "task=current") == 1
        assert n_steps(f"algo={algo}", "collector.n_steps=1") == 1
    assert n_steps() == 1  # NAF
    assert n_steps("algo=naf", "init=random") == 1


def test_sac_under_the_current_and_only_it_stops_after_three_flat_validations():
    """conf/algo_task/sac_current.yaml; the command line wins."""
    from shiprl.configs import compose_config

    def patience(*overrides):
        return compose_config(list(overrides)).trainer.early_stop.patience

    assert patience("task=current", "algo=sac") == 3
    assert compose_config(["task=current", "algo=sac"]).trainer.early_stop.target_success == 0.97
    assert patience("algo=sac") is None  # the gate
    for task in ("slalom", "random_course"):
        assert patience(f"task={task}", "algo=sac") is None
    for algo in ("naf", "ddpg", "td3"):
        assert patience("task=current", f"algo={algo}") is None
    assert patience("task=current", "algo=sac", "trainer.early_stop.patience=null") is None


def test_sac_under_the_current_and_only_it_takes_half_the_updates_per_frame():
    """conf/algo_task/sac_current.yaml (docs/tasks.md); the command line wins."""
    from shiprl.configs import compose_config

    def updates(*overrides):
        return compose_config(list(overrides)).trainer.updates_per_frame

    assert updates("task=current", "algo=sac") == 0.125
    assert updates("task=current", "algo=sac", "init=fixed") == 0.125
    assert updates("algo=sac") == 0.25  # the gate
    for task in ("slalom", "random_course"):
        assert updates(f"task={task}", "algo=sac") == 0.25
    for algo in ("naf", "ddpg", "td3"):
        assert updates("task=current", f"algo={algo}") == 0.25
    assert updates("task=current", "algo=sac", "trainer.updates_per_frame=0.5") == 0.5


def test_the_learner_task_settings_leave_the_other_learners_alone():
    from shiprl.configs import compose_config

    for task in ("current", "slalom", "random_course"):
        for algo in ("ddpg", "td3", "sac"):
            cfg = compose_config([f"task={task}", f"algo={algo}"])
            assert "mu_bound" not in cfg.algo
            assert cfg.algo.actor_bound == (3.0 if algo == "ddpg" else None)  # their own defaults


@pytest.mark.parametrize(
    ("overrides", "num_ships"),
    [(["algo=naf", "init=fixed"], 8), (["algo=naf", "init=fixed", "task=current"], 8),
     (["algo=naf", "init=fixed", "env.num_ships=16"], 16), (["algo=naf", "init=random"], 32),
     (["algo=ddpg", "init=fixed"], 16), (["algo=td3", "init=fixed"], 16),
     (["algo=sac", "init=fixed"], 16), (["algo=ddpg", "init=random"], 32)],
)
def test_naf_simulates_eight_ships_from_the_fixed_start_only(overrides, num_ships):
    """conf/algo_init/naf_fixed.yaml is loaded for that learner and start alone, and a
    command-line value still wins over it."""
    from shiprl.configs import compose_config

    assert compose_config(overrides).env.num_ships == num_ships


def test_naf_and_ddpg_on_the_gate_from_random_starts_and_only_they_take_the_progress_reward():
    """conf/algo_task_init/naf_gate_random.yaml and ddpg_gate_random.yaml: those learners,
    task and start alone; the other tasks keep their own rewards, and the command line wins."""
    from shiprl.configs import compose_config

    def reward(*overrides):
        return compose_config(list(overrides)).env.reward.kind

    assert reward() == "progress"  # the defaults: NAF, the gate, random starts
    assert reward("algo=ddpg") == "progress"
    assert reward("init=fixed") == "paper"
    assert reward("algo=ddpg", "init=fixed") == "paper"
    for algo in ("td3", "sac"):
        assert reward(f"algo={algo}") == "paper"
    assert reward("algo=ddpg", "task=current") == "track"
    assert reward("algo=ddpg", "env.reward.kind=paper") == "paper"
    assert reward("task=current") == "track"
    assert reward("task=slalom") == "progress"
    assert reward("task=random_course") == "progress"  # conf/task/random_course.yaml
    assert reward("env.reward.kind=paper") == "paper"


def test_maybe_reset_matches_torchrl_s_own_and_leaves_the_old_tensors_alone():
    """The environment's ``maybe_reset`` (the finished rows written into copies) gives what
    TorchRL's ``EnvBase.maybe_reset`` (``reset`` with its ``where`` merge) gives: every
    entry, the zero padding of a key the reset does not write, the generator's next draws;
    and the input's tensors, which a collector keeps as the step's ``"next"``, unchanged."""
    from torchrl.envs import EnvBase

    params = ShipParams(current=CurrentParams(2.0), course=CourseParams("random", num_gates=3))
    ours = ShipSteeringEnv(8, init="random", params=params, seed=11)
    theirs = ShipSteeringEnv(8, init="random", params=params, seed=11)
    td = ours.reset()
    assert torch.equal(td["observation"], theirs.reset()["observation"])
    for _ in range(3):
        td["action"] = torch.full((8, 1), 0.05)
        td = ours.step(td)["next"]
    done = torch.zeros(8, 1, dtype=torch.bool)
    done[[2, 5, 6]] = True
    td["done"], td["truncated"] = done.clone(), done.clone()
    td["extra"] = torch.arange(8.0).reshape(8, 1)  # a key no reset writes
    reference = EnvBase.maybe_reset(theirs, td.clone())
    tensors = {key: td.get(key) for key in td.keys(True, True)}  # the input's own tensors
    values = {key: value.clone() for key, value in tensors.items()}
    mine = ours.maybe_reset(td)
    assert set(mine.keys(True, True)) == set(reference.keys(True, True))
    for key in reference.keys(True, True):
        assert torch.equal(mine[key], reference[key]), key
    assert mine["extra"].squeeze(-1).tolist() == [0, 1, 0, 3, 4, 0, 0, 7]
    assert mine["step_count"].squeeze(-1).tolist() == [3, 3, 0, 3, 3, 0, 0, 3]
    assert not bool(mine["done"].any())
    new = torch.tensor([2, 5, 6])
    for key in ("observation", "current", "course"):  # the finished ships start anew
        assert not torch.equal(mine[key][new], values[key][new]), key
    for key, tensor in tensors.items():  # nothing written into the input's tensors
        assert torch.equal(tensor, values[key]), key
    # both generators advanced by the same three draws
    assert torch.equal(ours.reset()["observation"], theirs.reset()["observation"])
    running = mine.clone()
    assert ours.maybe_reset(running) is running  # nobody done: the input as it is
    assert torch.equal(running["observation"], mine["observation"])
