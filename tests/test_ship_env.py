"""The TorchRL environment: golden data, specs, episode ends, rewards, the reward trap, resets,
seeding, validation, and parity with the gymnasium environment."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from shiprl.envs.dynamics import ShipParams, gate_bearing_error
from shiprl.envs.gym_env import ShipSteeringGymEnv
from shiprl.envs.rewards import RewardParams
from shiprl.envs.ship_env import FIXED_START, ShipSteeringEnv, sample_edge_starts

P = ShipParams()
E_INV = math.exp(-1)


def _step(env, td, action):
    """One env.step with the given actions [N] or [N, 1]; returns the "next" tensordict."""
    n = env.batch_size[0]
    td["action"] = torch.as_tensor(action, dtype=torch.float32).reshape(n, 1)
    return env.step(td)["next"]


def _flags(nxt, i=None):
    keys = ("success", "out_of_bounds", "terminated", "truncated", "done")
    if i is None:
        return {k: nxt[k].squeeze(-1).tolist() for k in keys}
    return {k: bool(nxt[k][i]) for k in keys}


# ----------------------------------------------------------------------------- golden data
def test_one_step_golden_batch(one_step, assert_states_close):
    env = ShipSteeringEnv(num_ships=400, reward=RewardParams(success_bonus=0.0))
    td = env.reset_to(torch.tensor(one_step["state"], dtype=torch.float32))
    assert torch.equal(td["step_count"], torch.zeros(400, 1, dtype=torch.int64))
    nxt = _step(env, td, one_step["action"])
    assert nxt["observation"].dtype == torch.float32
    assert_states_close(nxt["observation"].numpy(), one_step["next_state"])
    np.testing.assert_array_equal(nxt["success"].squeeze(-1).numpy(), one_step["gate_passed"])
    np.testing.assert_array_equal(
        nxt["out_of_bounds"].squeeze(-1).numpy(), one_step["out_of_bounds"]
    )
    np.testing.assert_allclose(nxt["reward"].squeeze(-1).numpy(), one_step["paper_reward"],
                               atol=1e-5)
    terminated = one_step["gate_passed"] | one_step["out_of_bounds"]
    np.testing.assert_array_equal(nxt["terminated"].squeeze(-1).numpy(), terminated)
    np.testing.assert_array_equal(nxt["done"].squeeze(-1).numpy(), terminated)
    assert not bool(nxt["truncated"].any())
    assert torch.equal(nxt["step_count"], torch.ones(400, 1, dtype=torch.int64))


def test_one_step_golden_default_reward_adds_bonus(one_step):
    env = ShipSteeringEnv(num_ships=400)  # bonus 100
    nxt = _step(env, env.reset_to(torch.tensor(one_step["state"])), one_step["action"])
    expected = one_step["paper_reward"] + 100.0 * one_step["gate_passed"]
    np.testing.assert_allclose(nxt["reward"].squeeze(-1).numpy(), expected, atol=1e-4)


def test_fixed_start_episode_golden(fixed_episode):
    env = ShipSteeringEnv(num_ships=1, init="fixed")
    td = env.reset()
    np.testing.assert_allclose(td["observation"][0].numpy(), FIXED_START, atol=1e-6)
    actions = fixed_episode["action"]
    for t, action in enumerate(actions):
        nxt = _step(env, td, action)  # the env's own state, not the CSV's
        err = np.abs(nxt["observation"][0, :2].double().numpy()
                     - fixed_episode["next_state"][t, :2]).max()
        assert err < 0.1, f"step {t + 1}: position off by {err} m"
        last = t == len(actions) - 1
        assert _flags(nxt, 0) == {"success": last, "out_of_bounds": False, "terminated": last,
                                  "truncated": False, "done": last}, f"step {t + 1}"
        assert int(nxt["step_count"][0]) == t + 1
        td = nxt
    assert int(td["step_count"][0]) == 2009


# ----------------------------------------------------------------------------- specs
@pytest.mark.parametrize("n", [1, 16, 1024])
@pytest.mark.parametrize("init", ["random", "fixed"])
def test_check_env_specs(n, init):
    env = ShipSteeringEnv(num_ships=n, init=init, seed=1)
    check_env_specs(env, seed=None)
    assert env.batch_size == (n,)
    td = env.reset()
    assert td["observation"].shape == (n, 4) and td["step_count"].shape == (n, 1)
    assert env.observation_spec.is_in(td.select(*env.observation_spec.keys()))


def test_rollout_auto_resets_and_truncates():
    env = ShipSteeringEnv(num_ships=8, init="random", params=ShipParams(max_steps=10), seed=0)
    data = env.rollout(35, break_when_any_done=False)
    assert data.batch_size == (8, 35)
    steps = data["next", "step_count"].squeeze(-1)
    assert int(steps.max()) <= 10
    done = data["next", "done"].squeeze(-1)
    truncated = data["next", "truncated"].squeeze(-1)
    terminated = data["next", "terminated"].squeeze(-1)
    assert torch.equal(done, truncated | terminated)
    assert torch.equal(truncated, (steps == 10) & ~terminated)
    assert int(truncated.sum()) >= 8  # most random ships are still sailing after 10 steps
    # after a done step the ship is reset: the next step starts from step_count 0
    after = data["step_count"].squeeze(-1)[:, 1:][done[:, :-1]]
    assert after.numel() > 0 and bool((after == 0).all())


# ----------------------------------------------------------------------------- episode ends
def test_gate_crossings_through_env():
    starts = torch.tensor([
        [900.0, 899.7, 0.0, 0.0],  # from below
        [900.0, 900.3, -math.pi, 0.0],  # from above
        [850.0, 899.7, 0.0, 0.0],  # through the western end
        [950.0, 899.7, 0.0, 0.0],  # through the eastern end
        [849.99, 899.7, 0.0, 0.0],  # just west: miss
        [950.01, 900.3, -math.pi, 0.0],  # just east, southbound: miss
        [800.0, 899.7, 0.0, 0.0],  # crosses the gate's line outside the gate
        [900.0, 899.0, 0.0, 0.0],  # stops short
    ])
    env = ShipSteeringEnv(num_ships=8)
    nxt = _step(env, env.reset_to(starts), torch.zeros(8))
    expected = [True, True, True, True, False, False, False, False]
    assert _flags(nxt)["success"] == expected
    assert _flags(nxt)["terminated"] == expected
    assert _flags(nxt)["done"] == expected
    assert not bool(nxt["out_of_bounds"].any()) and not bool(nxt["truncated"].any())


def test_each_wall_ends_the_episode_as_out_of_bounds():
    starts = torch.tensor([
        [0.3, 500.0, -math.pi / 2, 0.0],  # west
        [999.7, 500.0, math.pi / 2, 0.0],  # east
        [500.0, 0.3, -math.pi, 0.0],  # south
        [500.0, 999.7, 0.0, 0.0],  # north
        [500.0, 500.0, 0.0, 0.0],  # in the middle: still sailing
    ])
    env = ShipSteeringEnv(num_ships=5, reward=RewardParams(failure_penalty=5.0))
    nxt = _step(env, env.reset_to(starts), torch.zeros(5))
    assert _flags(nxt) == {
        "success": [False] * 5,
        "out_of_bounds": [True] * 4 + [False],
        "terminated": [True] * 4 + [False],
        "truncated": [False] * 5,
        "done": [True] * 4 + [False],
    }
    reward = nxt["reward"].squeeze(-1)
    assert bool((reward[:4] <= 1 - 5.0).all()) and bool((reward[:4] >= E_INV - 5.0).all())
    assert E_INV <= float(reward[4]) <= 1


def test_truncation_at_the_time_limit():
    params = ShipParams(max_steps=10)
    starts = torch.tensor([
        [500.0, 500.0, 0.0, 0.0],  # circles in the middle of the field
        [900.0, 899.7 - 0.6 * 9, 0.0, 0.0],  # reaches the gate on step 10 exactly
    ])
    env = ShipSteeringEnv(num_ships=2, params=params)
    td = env.reset_to(starts)
    for t in range(1, 11):
        nxt = _step(env, td, torch.tensor([P.max_rate, 0.0]))
        if t < 10:
            assert not bool(nxt["done"].any()), t
        td = nxt
    assert _flags(nxt, 0) == {"success": False, "out_of_bounds": False, "terminated": False,
                              "truncated": True, "done": True}
    # termination on the last step wins over truncation
    assert _flags(nxt, 1) == {"success": True, "out_of_bounds": False, "terminated": True,
                              "truncated": False, "done": True}
    assert nxt["step_count"].squeeze(-1).tolist() == [10, 10]


def test_paper_reward_in_range_on_random_states():
    env = ShipSteeringEnv(num_ships=4096, init="random", reward=RewardParams(success_bonus=0.0),
                          seed=7)
    td = env.reset()
    g = torch.Generator().manual_seed(0)
    for _ in range(20):
        td = _step(env, td, (torch.rand(4096, generator=g) - 0.5) * 1.0)
        reward = td["reward"]
        assert bool((reward >= E_INV - 1e-6).all()) and bool((reward <= 1 + 1e-6).all())


def test_success_bonus_and_failure_penalty_on_the_right_step():
    starts = torch.tensor([
        [900.0, 899.7 - 0.6 * 4, 0.0, 0.0],  # passes the gate on step 5
        [500.0, 999.7 - 0.6 * 2, 0.0, 0.0],  # leaves through the north wall on step 3
    ])
    env = ShipSteeringEnv(num_ships=2, reward=RewardParams(success_bonus=100.0,
                                                           failure_penalty=30.0))
    plain = ShipSteeringEnv(num_ships=2, reward=RewardParams(success_bonus=0.0))
    td, td_plain = env.reset_to(starts), plain.reset_to(starts)
    rewards, paper = [], []
    for _ in range(5):
        td = _step(env, td, torch.zeros(2))
        td_plain = _step(plain, td_plain, torch.zeros(2))
        rewards.append(td["reward"].squeeze(-1))
        paper.append(td_plain["reward"].squeeze(-1))
    rewards, paper = torch.stack(rewards), torch.stack(paper)  # [T, ship]
    bonus = torch.zeros(5, 2)
    bonus[4, 0] = 100.0  # gate on step 5
    bonus[2, 1] = -30.0  # out of bounds on step 3
    torch.testing.assert_close(rewards[:, 0], paper[:, 0] + bonus[:, 0])
    torch.testing.assert_close(rewards[:3, 1], paper[:3, 1] + bonus[:3, 1])
    assert bool((paper >= E_INV - 1e-6).all()) and bool((paper <= 1 + 1e-6).all())


def test_time_reward():
    starts = torch.tensor([
        [900.0, 899.7 - 0.6 * 4, 0.0, 0.0],  # gate on step 5
        [500.0, 999.7 - 0.6 * 2, 0.0, 0.0],  # north wall on step 3
        [500.0, 500.0, 0.0, 0.0],  # circles
    ])
    env = ShipSteeringEnv(num_ships=3, reward=RewardParams(kind="time", success_bonus=10.0,
                                                           failure_penalty=20.0))
    td = env.reset_to(starts)
    rewards = []
    for _ in range(5):
        td = _step(env, td, torch.tensor([0.0, 0.0, P.max_rate]))
        rewards.append(td["reward"].squeeze(-1).tolist())
    rewards = np.array(rewards)
    np.testing.assert_array_equal(rewards[:, 0], [-1, -1, -1, -1, 0 + 10])
    np.testing.assert_array_equal(rewards[:3, 1], [-1, -1, -1 - 20])
    np.testing.assert_array_equal(rewards[:, 2], [-1] * 5)
    zero_bonus = ShipSteeringEnv(num_ships=3, reward=RewardParams(kind="time", success_bonus=0.0))
    td = zero_bonus.reset_to(starts)
    for _ in range(5):
        td = _step(zero_bonus, td, torch.zeros(3))
    assert float(td["reward"][0]) == 0.0


# ----------------------------------------------------------------------------- the reward trap
def _discounted_returns(reward: RewardParams, start, gamma=0.99):
    """Ship 0 pursues the gate centre, ship 1 turns at the maximum rate, from the same start.

    Returns the discounted returns, the outcome flags of each ship's last step and its length.
    """
    env = ShipSteeringEnv(num_ships=2, reward=reward)
    td = env.reset_to(torch.tensor([start, start]))
    returns, length, last = [0.0, 0.0], [0, 0], [None, None]
    alive = [True, True]
    discount = 1.0
    while any(alive):
        heading_error = gate_bearing_error(td["observation"][:1], P)
        pursuit = (1.0 * heading_error).clamp(-P.max_rate, P.max_rate)
        td = _step(env, td, torch.cat((pursuit, torch.tensor([P.max_rate]))))
        for i in range(2):
            if alive[i]:
                returns[i] += discount * float(td["reward"][i])
                length[i] += 1
                if bool(td["done"][i]):
                    alive[i] = False
                    last[i] = _flags(td, i)
        discount *= gamma
    return returns, last, length


@pytest.fixture(scope="module")
def trap_runs():
    start = (900.0, 840.0, -math.pi / 2, 0.0)  # 60 m south of the gate centre, heading west
    return {
        "default": _discounted_returns(RewardParams(), start),
        "literal": _discounted_returns(RewardParams(success_bonus=0.0), start),
    }


def test_reward_trap_trajectories_are_what_they_claim(trap_runs):
    for _returns, last, length in trap_runs.values():
        assert last[0]["success"] and length[0] < 300  # the pursuit reaches the gate
        assert last[1] == {"success": False, "out_of_bounds": False, "terminated": False,
                           "truncated": True, "done": True}
        assert length[1] == P.max_steps  # circled for the whole time limit


def test_default_reward_makes_passing_the_gate_pay(trap_runs):
    (passing, circling), _, _ = trap_runs["default"]
    assert passing > circling + 5.0, (passing, circling)


def test_literal_paper_reward_has_the_trap(trap_runs):
    (passing, circling), _, _ = trap_runs["literal"]
    assert circling > passing + 5.0, (passing, circling)


# ----------------------------------------------------------------------------- resets
def test_partial_reset_with_mask_changes_only_finished_ships():
    env = ShipSteeringEnv(num_ships=6, init="random", seed=3)
    td = env.reset()
    for _ in range(3):
        td = _step(env, td, torch.full((6,), 0.1))
    before = td.clone()
    mask = torch.tensor([True, False, False, True, False, True]).reshape(6, 1)
    td["_reset"] = mask
    out = env.reset(td)
    keep = ~mask.squeeze(-1)
    assert torch.equal(out["observation"][keep], before["observation"][keep])
    assert torch.equal(out["step_count"][keep], before["step_count"][keep])
    assert bool((out["observation"][~keep] != before["observation"][~keep]).any(-1).all())
    assert bool((out["step_count"][~keep] == 0).all())
    assert bool((before["step_count"] == 3).all())
    # the private _reset honours the mask on its own too
    td2 = before.clone()
    td2["_reset"] = mask
    raw = env._reset(td2)
    assert torch.equal(raw["observation"][keep], before["observation"][keep])
    assert torch.equal(raw["step_count"][keep], before["step_count"][keep])
    assert bool((raw["step_count"][~keep] == 0).all())


def test_partial_reset_draws_starts_for_the_masked_ships_only():
    """The auto-reset path (TorchRL passes only the mask to ``_reset``): the k masked ships
    take the next k starts of the generator, uniform in the field as the paper draws them,
    and the generator advances by those k draws, not by one per ship."""
    p = ShipParams()
    env = ShipSteeringEnv(num_ships=8, init="random", seed=21)
    generator = torch.Generator().manual_seed(21)
    first = env.reset()
    u = torch.rand(8, 4, generator=generator)
    assert torch.allclose(first["observation"][:, :2], u[:, :2] * p.field_size)
    td = first.clone()
    mask = torch.zeros(8, 1, dtype=torch.bool)
    mask[[1, 6]] = True
    td["done"], td["terminated"] = mask.clone(), mask.clone()  # ships 1 and 6 finished
    out = env.maybe_reset(td)
    u = torch.rand(2, 4, generator=generator)  # the next two draws, one per masked ship
    low = torch.tensor([0.0, 0.0, -math.pi, -p.max_rate])
    span = torch.tensor([p.field_size, p.field_size, 2 * math.pi, 2 * p.max_rate])
    assert torch.allclose(out["observation"][[1, 6]], low + u * span, atol=1e-5)
    assert torch.equal(out["observation"][[0, 2, 3, 4, 5, 7]],
                       first["observation"][[0, 2, 3, 4, 5, 7]])
    assert not bool(out["done"].any())
    # the next full reset continues the same stream
    u = torch.rand(8, 4, generator=generator)
    assert torch.allclose(env.reset()["observation"][:, :2], u[:, :2] * p.field_size)


def test_step_and_maybe_reset_resets_only_done_ships():
    starts = torch.tensor([
        [0.3, 500.0, -math.pi / 2, 0.0],  # leaves the field now
        [500.0, 500.0, 0.0, 0.0],
        [900.0, 899.7, 0.0, 0.0],  # passes the gate now
        [300.0, 200.0, 1.0, 0.1],
    ])
    env = ShipSteeringEnv(num_ships=4, init="random", seed=5)
    td = env.reset_to(starts)
    td["action"] = torch.zeros(4, 1)
    td, root = env.step_and_maybe_reset(td)
    nxt = td["next"]
    assert nxt["done"].squeeze(-1).tolist() == [True, False, True, False]
    done = nxt["done"].squeeze(-1)
    assert torch.equal(root["observation"][~done], nxt["observation"][~done])
    assert root["step_count"].squeeze(-1).tolist() == [0, 1, 0, 1]
    assert not bool((root["observation"][done] == nxt["observation"][done]).all(-1).any())
    assert not bool(root["done"].any())
    for i in (0, 2):  # fresh random starts inside the field
        x, y = root["observation"][i, :2].tolist()
        assert 0 <= x <= 1000 and 0 <= y <= 1000


def test_same_seed_same_random_starts():
    a = ShipSteeringEnv(num_ships=32, init="random", seed=11)
    b = ShipSteeringEnv(num_ships=32, init="random", seed=11)
    c = ShipSteeringEnv(num_ships=32, init="random", seed=12)
    sa, sb, sc = (e.reset()["observation"] for e in (a, b, c))
    assert torch.equal(sa, sb)
    assert not torch.equal(sa, sc)
    again = a.reset()["observation"]
    assert not torch.equal(again, sa)  # the generator moves on
    a.set_seed(11)
    assert torch.equal(a.reset()["observation"], sa)


def test_random_starts_cover_the_documented_ranges():
    env = ShipSteeringEnv(num_ships=20000, init="random", seed=0)
    s = env.reset()["observation"]
    x, y, theta, rate = s.unbind(-1)
    assert float(x.min()) >= 0 and float(x.max()) <= 1000 and float(x.min()) < 5
    assert float(y.min()) >= 0 and float(y.max()) <= 1000 and float(y.max()) > 995
    assert float(theta.min()) >= -math.pi and float(theta.max()) < math.pi
    assert float(theta.min()) < -3.1 and float(theta.max()) > 3.1
    assert float(rate.abs().max()) <= P.max_rate and float(rate.abs().max()) > 0.99 * P.max_rate


def _nearest_wall(x: torch.Tensor, y: torch.Tensor, size: float):
    """Distance to the nearest wall and that wall's outward normal (east, north components)."""
    distances = torch.stack((x, size - x, y, size - y), -1)
    normals = torch.tensor([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])
    depth, wall = distances.min(-1)
    return depth, normals[wall]


def test_edge_starts_lie_near_a_wall_heading_out_of_the_field():
    starts = sample_edge_starts(20000, P, 40.0, torch.Generator().manual_seed(3))
    x, y, theta, rate = starts.double().unbind(-1)
    depth, normal = _nearest_wall(x, y, P.field_size)
    assert float(depth.max()) <= 40.0 + 1e-3 and float(depth.min()) >= 0
    # away from the corners (every other wall more than 40 m off) the nearest wall is the
    # drawn one: depth uniform in [0, 40], heading within 90 degrees of its outward normal
    distances = torch.stack((x, P.field_size - x, y, P.field_size - y), -1)
    clear = distances.sort(-1).values[:, 1] > 40.0
    assert float(clear.double().mean()) > 0.9
    assert float(depth[clear].mean()) == pytest.approx(20.0, abs=0.5)
    outward = torch.sin(theta) * normal[:, 0] + torch.cos(theta) * normal[:, 1]
    assert float(outward[clear].min()) >= -1e-6
    assert float(outward[clear].mean()) == pytest.approx(2 / math.pi, abs=0.02)  # E[cos U]
    assert float(theta.min()) >= -math.pi and float(theta.max()) < math.pi
    assert float(rate.abs().max()) <= P.max_rate and float(rate.abs().max()) > 0.99 * P.max_rate
    counts = torch.bincount(distances[clear].argmin(-1), minlength=4).double() / int(clear.sum())
    torch.testing.assert_close(counts, torch.full((4,), 0.25, dtype=torch.float64), atol=0.02,
                               rtol=0)  # every wall about equally often


def test_edge_fraction_replaces_that_share_of_the_random_starts():
    plain = ShipSteeringEnv(num_ships=20000, init="random", seed=5).reset()["observation"]
    none = ShipSteeringEnv(num_ships=20000, init="random", seed=5,
                           edge_fraction=0.0).reset()["observation"]
    assert torch.equal(none, plain)  # 0 draws nothing more: the paper's starts exactly
    mixed = ShipSteeringEnv(num_ships=20000, init="random", seed=5,
                            edge_fraction=0.3).reset()["observation"]
    replaced = (mixed != plain).any(-1)
    assert float(replaced.double().mean()) == pytest.approx(0.3, abs=0.015)  # 4.6 sigma
    x, y = mixed[replaced, 0].double(), mixed[replaced, 1].double()
    depth, _ = _nearest_wall(x, y, P.field_size)
    assert float(depth.max()) <= 40.0 + 1e-3
    every = ShipSteeringEnv(num_ships=500, init="random", seed=5, edge_fraction=1.0)
    depth, _ = _nearest_wall(*every.reset()["observation"][:, :2].double().unbind(-1),
                             P.field_size)
    assert float(depth.max()) <= 40.0 + 1e-3


def test_fixed_starts():
    env = ShipSteeringEnv(num_ships=3, init="fixed")
    s = env.reset()["observation"]
    torch.testing.assert_close(s, torch.tensor([FIXED_START] * 3))


def test_reset_to_wraps_theta_and_refuses_bad_states():
    env = ShipSteeringEnv(num_ships=2)
    td = env.reset_to(torch.tensor([[10.0, 20.0, 3 * math.pi / 2, 0.0], [5.0, 5.0, 0.0, 0.0]]))
    assert float(td["observation"][0, 2]) == pytest.approx(-math.pi / 2, abs=1e-6)
    with pytest.raises(ValueError, match="start_state"):
        env.reset_to(torch.zeros(3, 4))
    with pytest.raises(ValueError, match="start_state row 1"):
        env.reset_to(torch.tensor([[10.0, 20.0, 0.0, 0.0], [1200.0, 5.0, 0.0, 0.0]]))
    with pytest.raises(ValueError, match="start_state row 0"):
        env.reset_to(torch.tensor([[10.0, 20.0, 0.0, 1.0], [12.0, 5.0, 0.0, 0.0]]))


# ----------------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    ("kwargs", "name", "value"),
    [
        ({"num_ships": 0}, "num_ships", "0"),
        ({"num_ships": -4}, "num_ships", "-4"),
        ({"num_ships": 2.0}, "num_ships", "2.0"),
        ({"init": "foo"}, "init", "foo"),
        ({"dtype": torch.float16}, "dtype", "float16"),
        ({"init": "random", "edge_fraction": 1.5}, "edge_fraction", "1.5"),
        ({"init": "fixed", "edge_fraction": 0.2}, "edge_fraction", "init='fixed'"),
        ({"init": "random", "edge_width": 0.0}, "edge_width", "0.0"),
        ({"init": "random", "edge_width": 600.0}, "edge_width", "600.0"),
    ],
)
def test_invalid_env_arguments_are_refused(kwargs, name, value):
    with pytest.raises(ValueError) as info:
        ShipSteeringEnv(**kwargs)
    message = str(info.value)
    assert name in message and value in message, message


def test_nan_action_raises():
    env = ShipSteeringEnv(num_ships=3)
    td = env.reset()
    td["action"] = torch.tensor([[0.0], [float("nan")], [0.1]])
    with pytest.raises(ValueError, match="non-finite"):
        env.step(td)


def test_out_of_range_action_is_clipped():
    env = ShipSteeringEnv(num_ships=4)
    start = torch.tensor([[400.0, 400.0, 0.3, 0.05]] * 4)
    nxt = _step(env, env.reset_to(start), torch.tensor([3.0, P.max_rate, -3.0, -P.max_rate]))
    obs, reward = nxt["observation"], nxt["reward"]
    assert torch.equal(obs[0], obs[1]) and torch.equal(obs[2], obs[3])
    assert torch.equal(reward[0], reward[1]) and torch.equal(reward[2], reward[3])
    assert not torch.equal(obs[0], obs[2])


def test_float64_action_keeps_the_env_dtype():
    env = ShipSteeringEnv(num_ships=2)
    td = env.reset()
    td["action"] = torch.zeros(2, 1, dtype=torch.float64)
    nxt = env.step(td)["next"]
    assert nxt["observation"].dtype == torch.float32 and nxt["reward"].dtype == torch.float32


def test_float64_env():
    env = ShipSteeringEnv(num_ships=4, init="random", dtype=torch.float64, seed=0)
    check_env_specs(env, seed=None)
    nxt = _step(env, env.reset(), torch.zeros(4))
    assert nxt["observation"].dtype == torch.float64 and nxt["reward"].dtype == torch.float64


# ----------------------------------------------------------------------------- parity with gym
def test_parity_with_gym_env_over_a_long_random_sequence():
    params = ShipParams(max_steps=700)  # so truncations happen too
    reward = RewardParams(failure_penalty=10.0)
    env = ShipSteeringEnv(num_ships=1, params=params, reward=reward)
    genv = ShipSteeringGymEnv(params=params, reward=reward)
    g = torch.Generator().manual_seed(2024)

    def new_start():
        u = torch.rand(4, generator=g)
        return (torch.tensor([1000.0, 1000.0, 2 * math.pi, 2 * P.max_rate]) * u
                - torch.tensor([0.0, 0.0, math.pi, P.max_rate]))

    start = new_start()
    td = env.reset_to(start.reshape(1, 4))
    obs, _ = genv.reset(seed=0, options={"state": start.tolist()})
    assert np.array_equal(obs, td["observation"][0].numpy())
    actions = (torch.rand(3000, generator=g) - 0.5) * 3 * P.max_rate  # a third clipped
    ends = {"success": 0, "out_of_bounds": 0, "truncated": 0}
    for action in actions:
        nxt = _step(env, td, action)
        obs, r, terminated, truncated, info = genv.step(np.array([float(action)], np.float32))
        assert np.array_equal(obs, nxt["observation"][0].numpy())
        assert r == float(nxt["reward"][0])
        assert terminated == bool(nxt["terminated"][0])
        assert truncated == bool(nxt["truncated"][0])
        assert info["success"] == bool(nxt["success"][0])
        assert info["out_of_bounds"] == bool(nxt["out_of_bounds"][0])
        if terminated or truncated:
            ends["truncated"] += truncated
            ends["success"] += info["success"]
            ends["out_of_bounds"] += info["out_of_bounds"]
            start = new_start()
            td = env.reset_to(start.reshape(1, 4))
            obs, _ = genv.reset(options={"state": start.tolist()})
            assert np.array_equal(obs, td["observation"][0].numpy())
        else:
            td = nxt
    assert ends["truncated"] + ends["out_of_bounds"] >= 1


def test_reset_tensordict_keys():
    env = ShipSteeringEnv(num_ships=2)
    td = env.reset(TensorDict(batch_size=[2]))
    for key in ("observation", "step_count", "success", "out_of_bounds", "done", "terminated",
                "truncated"):
        assert key in td.keys()
    assert not bool(td["done"].any())
