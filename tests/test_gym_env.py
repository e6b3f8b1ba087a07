"""The gymnasium front end: registration, the env checker, golden data, info, reset options,
validation and rendering."""

from __future__ import annotations

import math

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import shiprl  # noqa: F401  (registers shiprl/ShipSteering-v0)
from shiprl.envs.dynamics import ShipParams
from shiprl.envs.gym_env import ShipSteeringGymEnv
from shiprl.envs.rewards import RewardParams
from shiprl.envs.ship_env import FIXED_START

ENV_ID = "shiprl/ShipSteering-v0"
P = ShipParams()


def test_make_after_import():
    env = gymnasium.make(ENV_ID, init="random")
    obs, info = env.reset(seed=3)
    assert obs.shape == (4,) and obs.dtype == np.float32
    assert env.observation_space.contains(obs)
    assert isinstance(env.unwrapped, ShipSteeringGymEnv) and env.unwrapped.init == "random"
    obs2, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs2)
    assert isinstance(reward, float) and math.exp(-1) - 1e-6 <= reward <= 1 + 1e-6
    assert terminated is False and truncated is False
    env.close()


def test_make_forwards_parameters():
    env = gymnasium.make(ENV_ID, max_steps=3, reward=RewardParams(kind="time"))
    env.reset(seed=0)
    out = [env.step(np.zeros(1, np.float32)) for _ in range(3)]
    assert [o[1] for o in out] == [-1.0, -1.0, -1.0]
    assert [o[3] for o in out] == [False, False, True]


@pytest.mark.parametrize("init", ["fixed", "random"])
@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
def test_passes_gymnasium_env_checker(init, render_mode):
    env = gymnasium.make(ENV_ID, init=init, render_mode=render_mode)
    check_env(env.unwrapped, skip_render_check=render_mode is None)


def test_seeded_random_resets_are_reproducible():
    env = ShipSteeringGymEnv(init="random")
    a, _ = env.reset(seed=5)
    b, _ = env.reset(seed=5)
    c, _ = env.reset(seed=6)
    d, _ = env.reset()
    assert np.array_equal(a, b) and not np.array_equal(a, c) and not np.array_equal(c, d)
    fixed, _ = ShipSteeringGymEnv().reset(seed=1)
    np.testing.assert_allclose(fixed, FIXED_START, atol=1e-6)


def test_info_flags_are_booleans():
    env = ShipSteeringGymEnv()
    _, info = env.reset(options={"state": [900.0, 899.7, 0.0, 0.0]})
    assert info == {"success": False, "out_of_bounds": False}
    _, reward, terminated, truncated, info = env.step(np.zeros(1, np.float32))
    assert type(info["success"]) is bool and type(info["out_of_bounds"]) is bool
    assert info["success"] and not info["out_of_bounds"]
    assert terminated and not truncated and reward > 100  # bonus 100 by default
    env.reset(options={"state": [999.7, 500.0, math.pi / 2, 0.0]})
    _, _, terminated, truncated, info = env.step(np.zeros(1, np.float32))
    assert type(info["out_of_bounds"]) is bool and info["out_of_bounds"]
    assert not info["success"] and terminated and not truncated


def test_reset_options_state_starts_there():
    env = ShipSteeringGymEnv(init="random")
    obs, _ = env.reset(seed=0, options={"state": [123.0, 456.0, 0.5, -0.1]})
    np.testing.assert_allclose(obs, [123.0, 456.0, 0.5, -0.1], rtol=0, atol=1e-5)
    obs, *_ = env.step(np.zeros(1, np.float32))
    np.testing.assert_allclose(obs[:2], [123.0 + 0.6 * math.sin(0.5), 456.0 + 0.6 * math.cos(0.5)],
                               atol=1e-4)
    obs, _ = env.reset(options={"state": np.array([10.0, 20.0, 3 * math.pi / 2, 0.0])})
    assert obs[2] == pytest.approx(-math.pi / 2, abs=1e-6)  # wrapped into [-pi, pi)
    assert env.observation_space.contains(obs)


@pytest.mark.parametrize(
    "state",
    [[1.0, 2.0, 3.0], [float("nan"), 0.0, 0.0, 0.0], [1200.0, 5.0, 0.0, 0.0],
     [5.0, -1.0, 0.0, 0.0], [5.0, 5.0, 0.0, 1.0]],
)
def test_reset_refuses_bad_states(state):
    with pytest.raises(ValueError, match="state"):
        ShipSteeringGymEnv().reset(options={"state": state})


def test_edge_starts_near_a_wall_heading_out_and_refused_when_bad():
    env = ShipSteeringGymEnv(init="random", edge_fraction=1.0, edge_width=30.0)
    size = env.params.field_size
    for episode in range(200):
        obs, _ = env.reset(seed=episode)
        x, y, theta = (float(v) for v in obs[:3])
        walls = [(x, (-1, 0)), (size - x, (1, 0)), (y, (0, -1)), (size - y, (0, 1))]
        depth, (nx, ny) = min(walls)
        assert depth <= 30.0 + 1e-3, obs
        if sorted(w[0] for w in walls)[1] > 30.0:  # away from a corner: heading out
            assert math.sin(theta) * nx + math.cos(theta) * ny >= -1e-6, obs
    plain = ShipSteeringGymEnv(init="random").reset(seed=7)[0]
    none = ShipSteeringGymEnv(init="random", edge_fraction=0.0).reset(seed=7)[0]
    np.testing.assert_array_equal(plain, none)
    with pytest.raises(ValueError, match="edge_fraction"):
        ShipSteeringGymEnv(init="fixed", edge_fraction=0.5)
    with pytest.raises(ValueError, match="edge_width"):
        ShipSteeringGymEnv(init="random", edge_width=-1.0)


def test_invalid_arguments_are_refused():
    with pytest.raises(ValueError, match="init='foo'"):
        ShipSteeringGymEnv(init="foo")
    with pytest.raises(ValueError, match="render_mode='human'"):
        ShipSteeringGymEnv(render_mode="human")
    with pytest.raises(ValueError, match="speed=0"):
        gymnasium.make(ENV_ID, speed=0.0)
    with pytest.raises(ValueError, match="max_steps=0"):
        ShipSteeringGymEnv(max_steps=0)


def test_nan_action_raises():
    env = ShipSteeringGymEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="non-finite"):
        env.step(np.array([np.nan], np.float32))


def test_out_of_range_action_is_clipped():
    results = []
    for action in (4.0, P.max_rate, -4.0, -P.max_rate):
        env = ShipSteeringGymEnv()
        env.reset(options={"state": [400.0, 400.0, 0.3, 0.05]})
        results.append(env.step(np.array([action], np.float32)))
    assert np.array_equal(results[0][0], results[1][0]) and results[0][1] == results[1][1]
    assert np.array_equal(results[2][0], results[3][0]) and results[2][1] == results[3][1]
    assert not np.array_equal(results[0][0], results[2][0])


def test_one_step_golden(one_step, assert_states_close):
    env = ShipSteeringGymEnv(reward=RewardParams(success_bonus=0.0))
    for i in range(len(one_step["action"])):
        env.reset(options={"state": one_step["state"][i].tolist()})
        obs, reward, terminated, truncated, info = env.step(
            np.array([one_step["action"][i]], np.float32)
        )
        assert_states_close(obs, one_step["next_state"][i])
        assert info["success"] == one_step["gate_passed"][i], i
        assert info["out_of_bounds"] == one_step["out_of_bounds"][i], i
        assert terminated == (one_step["gate_passed"][i] or one_step["out_of_bounds"][i])
        assert not truncated
        assert reward == pytest.approx(one_step["paper_reward"][i], abs=1e-5)


def test_fixed_start_episode_golden(fixed_episode):
    env = ShipSteeringGymEnv(init="fixed")
    obs, _ = env.reset(seed=0)
    actions = fixed_episode["action"]
    for t, action in enumerate(actions):
        obs, _, terminated, truncated, info = env.step(np.array([action], np.float32))
        err = np.abs(obs[:2].astype(np.float64) - fixed_episode["next_state"][t, :2]).max()
        assert err < 0.1, f"step {t + 1}: position off by {err} m"
        last = t == len(actions) - 1
        assert (terminated, truncated, info["success"], info["out_of_bounds"]) == (
            last, False, last, False), f"step {t + 1}"
    assert len(actions) == 2009


def test_truncation():
    env = ShipSteeringGymEnv(max_steps=10)
    env.reset(options={"state": [500.0, 500.0, 0.0, 0.0]})
    flags = [env.step(np.array([P.max_rate], np.float32))[2:4] for _ in range(10)]
    assert flags == [(False, False)] * 9 + [(False, True)]


def test_render_rgb_array():
    env = gymnasium.make(ENV_ID, render_mode="rgb_array")
    env.reset(options={"state": [500.0, 300.0, 0.3, 0.0]})
    first = env.render()
    assert isinstance(first, np.ndarray) and first.dtype == np.uint8
    assert first.ndim == 3 and first.shape[2] == 3 and first.shape[0] >= 100
    assert len(np.unique(first.reshape(-1, 3), axis=0)) > 5  # not blank
    for _ in range(300):
        env.step(np.array([0.05], np.float32))
    second = env.render()
    assert second.shape == first.shape
    assert (np.abs(second.astype(int) - first.astype(int)).sum(-1) > 0).sum() > 50
    assert ShipSteeringGymEnv().render() is None  # no render mode, no picture


def test_save_field_picture(tmp_path):
    from shiprl.analysis.render import save_field_picture

    track = save_field_picture(tmp_path / "field.png", size_px=300)
    assert (tmp_path / "field.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    np.testing.assert_allclose(track[0], FIXED_START[:2])
    assert track[-1, 1] >= 900 - 1e-9 and track[-2, 1] < 900 and 850 <= track[-1, 0] <= 950
