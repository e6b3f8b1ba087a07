"""The pure dynamics: golden transitions, gate and wall geometry, rewards, parameter validation."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from shiprl.envs import dynamics
from shiprl.envs.dynamics import (
    ShipParams,
    StepResult,
    clip_action,
    crosses_segment,
    distance_to_gate,
    euler_step,
    gate_bearing_error,
    outside_field,
    paper_reward,
    progress_reward,
    span_reward,
    track_reward,
    transition,
    wrap_angle,
    wrap_turn,
)
from shiprl.envs.rewards import RewardParams, step_reward

P = ShipParams()
GATE = (P.gate_start, P.gate_end)


# ----------------------------------------------------------------------------- golden data
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_one_step_golden(one_step, assert_states_close, dtype):
    state = torch.tensor(one_step["state"], dtype=dtype)
    action = torch.tensor(one_step["action"], dtype=dtype).unsqueeze(-1)
    result = transition(state, action, P)
    assert result.next_state.dtype == dtype and result.next_state.shape == (400, 4)
    assert_states_close(result.next_state.numpy(), one_step["next_state"])
    np.testing.assert_array_equal(result.gate_passed.numpy(), one_step["gate_passed"])
    np.testing.assert_array_equal(result.out_of_bounds.numpy(), one_step["out_of_bounds"])
    np.testing.assert_allclose(result.paper_reward.numpy(), one_step["paper_reward"], atol=1e-5)
    # The golden set exercises the interesting cases, so the checks above are not vacuous.
    assert one_step["gate_passed"].sum() >= 3 and one_step["out_of_bounds"].sum() >= 3
    assert (np.abs(one_step["action"]) > P.max_rate).sum() >= 10


def test_one_step_golden_float64_is_exact(one_step, assert_states_close):
    state = torch.tensor(one_step["state"], dtype=torch.float64)
    action = torch.tensor(one_step["action"], dtype=torch.float64)  # [M], no trailing dim
    result = transition(state, action, P)
    # The CSV has 12 significant digits; float64 must match them.
    assert_states_close(result.next_state.numpy(), one_step["next_state"], pos_tol=1e-8,
                        angle_tol=1e-10)
    np.testing.assert_allclose(result.paper_reward.numpy(), one_step["paper_reward"], atol=1e-10)


def test_fixed_start_episode_golden(fixed_episode):
    """Chain transition's own state through the recorded actions (not the CSV's states)."""
    state = torch.tensor([[50.0, 50.0, math.pi / 2, 0.0]])
    actions = torch.tensor(fixed_episode["action"], dtype=torch.float32)
    for t, action in enumerate(actions):
        result = transition(state, action.reshape(1, 1), P)
        state = result.next_state
        err = np.abs(state[0, :2].double().numpy() - fixed_episode["next_state"][t, :2]).max()
        assert err < 0.1, f"step {t + 1}: position off by {err} m"
        assert not bool(result.out_of_bounds[0])
        assert bool(result.gate_passed[0]) == (t == len(actions) - 1), f"gate at step {t + 1}"
    assert len(actions) == 2009


# ----------------------------------------------------------------------------- equations
def test_euler_step_equations():
    state = torch.tensor([[100.0, 200.0, 0.3, 0.1]], dtype=torch.float64)
    nxt = euler_step(state, torch.tensor([0.2], dtype=torch.float64), P)[0]
    d, v, tc = P.dt, P.speed, P.time_constant
    expected = [100 + d * v * math.sin(0.3), 200 + d * v * math.cos(0.3), 0.3 + d * 0.1,
                0.1 + d * (0.2 - 0.1) / tc]
    np.testing.assert_allclose(nxt.numpy(), expected, atol=1e-12)


def test_heading_convention_north_is_plus_y_east_is_plus_x():
    north = transition(torch.tensor([[500.0, 500.0, 0.0, 0.0]]), torch.zeros(1, 1), P)
    east = transition(torch.tensor([[500.0, 500.0, math.pi / 2, 0.0]]), torch.zeros(1, 1), P)
    np.testing.assert_allclose(north.next_state[0, :2].numpy(), [500.0, 500.6], atol=1e-4)
    np.testing.assert_allclose(east.next_state[0, :2].numpy(), [500.6, 500.0], atol=1e-4)


def test_wrap_angle_range():
    angles = torch.linspace(-20.0, 20.0, 10001, dtype=torch.float64)
    wrapped = wrap_angle(angles)
    assert bool((wrapped >= -math.pi).all()) and bool((wrapped < math.pi).all())
    np.testing.assert_allclose(torch.sin(wrapped).numpy(), torch.sin(angles).numpy(), atol=1e-9)
    np.testing.assert_allclose(torch.cos(wrapped).numpy(), torch.cos(angles).numpy(), atol=1e-9)
    assert float(wrap_angle(torch.tensor(math.pi, dtype=torch.float64))) == -math.pi


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("compiled", [False, True])
def test_wrap_angle_keeps_the_remainder_values_bit_for_bit(dtype, compiled):
    # The seeded runs of the README were computed with torch.remainder(a + pi, 2 pi) - pi;
    # the wrap must give exactly those values, within one turn and far beyond it, eager and
    # under torch.compile (whose own remainder lowering rounds otherwise beyond one turn).
    generator = torch.Generator().manual_seed(7)
    parts = [(torch.rand(4096, generator=generator, dtype=dtype) * 2 - 1) * scale
             for scale in (math.pi, 3 * math.pi, 30.0, 1e4, 1e20)]
    special = torch.tensor([0.0, -0.0, math.pi, -math.pi, 2 * math.pi, -2 * math.pi,
                            3 * math.pi, -3 * math.pi], dtype=dtype)
    angles = torch.cat(parts + [special])
    expected = torch.remainder(angles + math.pi, 2.0 * math.pi) - math.pi
    wrap = torch.compile(wrap_angle, dynamic=False) if compiled else wrap_angle
    got = wrap(angles)
    assert torch.equal(got, expected)
    assert torch.equal(torch.signbit(got), torch.signbit(expected))


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("how", ["one turn, eager", "wrap_turn, eager", "wrap_turn, compiled"])
def test_the_one_turn_wrap_gives_the_remainder_values_bit_for_bit(dtype, how):
    # Within one turn of [-pi, pi), the step's wrap must give exactly what the seeded runs
    # were computed with, torch.remainder(a + pi, 2 pi) - pi: the 64 floats on each side of
    # every boundary where it adds or subtracts a turn, and a dense sweep of the whole range.
    turn = 2.0 * math.pi
    generator = torch.Generator().manual_seed(11)
    dense = (torch.rand(200_000, generator=generator, dtype=dtype) * 2 - 1) * 3 * math.pi
    edges = []
    for edge in (-3 * math.pi, -math.pi, math.pi, 3 * math.pi, 0.0):
        values = [torch.tensor(edge, dtype=dtype)]
        for direction in (-10.0, 10.0):
            value = values[0]
            for _ in range(64):
                value = torch.nextafter(value, torch.tensor(direction, dtype=dtype))
                values.append(value)
        edges.append(torch.stack(values))
    special = torch.tensor([0.0, -0.0, math.pi, -math.pi, -turn, turn], dtype=dtype)
    angles = torch.cat([dense, *edges, special])
    angles = angles[(angles >= -3 * math.pi) & (angles < 3 * math.pi)]
    expected = torch.remainder(angles + math.pi, turn) - math.pi
    wrap = {"one turn, eager": dynamics._wrap_one_turn, "wrap_turn, eager": wrap_turn,
            "wrap_turn, compiled": torch.compile(wrap_turn, dynamic=False)}[how]
    got = wrap(angles)
    assert torch.equal(got, expected)
    assert torch.equal(torch.signbit(got), torch.signbit(expected))


def test_the_one_turn_wrap_brings_a_farther_angle_only_one_turn_closer():
    far = torch.tensor([5.5 * math.pi], dtype=torch.float64)  # compiled: documented
    assert float(dynamics._wrap_one_turn(far)) == pytest.approx(3.5 * math.pi)
    assert float(wrap_turn(far)) == pytest.approx(-0.5 * math.pi)  # eager: wrap_angle


def test_theta_is_wrapped_after_a_step():
    state = torch.tensor([[500.0, 500.0, math.pi - 0.01, P.max_rate]])
    result = transition(state, torch.full((1, 1), P.max_rate), P)
    theta = float(result.next_state[0, 2])
    assert -math.pi <= theta < -math.pi + 0.05


def test_turn_rate_stays_within_bound():
    state = torch.tensor([[500.0, 500.0, 0.0, 0.0]]).repeat(2, 1)
    action = torch.tensor([[10.0], [-10.0]])
    for _ in range(2000):
        state = transition(state, action, P).next_state
    assert bool((state[:, 3].abs() <= P.max_rate).all())
    np.testing.assert_allclose(state[:, 3].numpy(), [P.max_rate, -P.max_rate], atol=1e-6)


# ----------------------------------------------------------------------------- actions
def test_out_of_range_action_is_clipped_to_the_bound():
    state = torch.tensor([[500.0, 500.0, 0.2, 0.05]]).repeat(4, 1)
    action = torch.tensor([[5.0], [P.max_rate], [-7.0], [-P.max_rate]])
    nxt = transition(state, action, P).next_state
    assert torch.equal(nxt[0], nxt[1]) and torch.equal(nxt[2], nxt[3])
    assert not torch.equal(nxt[0], nxt[2])
    clipped = clip_action(action, P)
    assert torch.equal(clipped.squeeze(-1), torch.tensor([1, 1, -1, -1.0]) * P.max_rate)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_action_raises(bad):
    state = torch.tensor([[500.0, 500.0, 0.0, 0.0]]).repeat(3, 1)
    action = torch.tensor([[0.0], [bad], [0.1]])
    with pytest.raises(ValueError, match="non-finite"):
        transition(state, action, P)


# ----------------------------------------------------------------------------- the gate
def _crosses(start, end):
    s = torch.tensor([start], dtype=torch.float64)
    e = torch.tensor([end], dtype=torch.float64)
    return bool(crosses_segment(s, e, *GATE)[0])


@pytest.mark.parametrize(
    ("start", "end", "expected"),
    [
        # straight through the middle, from below and from above
        ((900.0, 899.5), (900.0, 900.5), True),
        ((900.0, 900.5), (900.0, 899.5), True),
        # diagonal crossings in both directions
        ((899.7, 899.7), (900.3, 900.3), True),
        ((920.3, 900.3), (919.7, 899.7), True),
        # through the exact ends of the gate
        ((850.0, 899.5), (850.0, 900.5), True),
        ((950.0, 900.5), (950.0, 899.5), True),
        ((849.5, 899.5), (850.5, 900.5), True),  # diagonal through (850, 900)
        ((950.5, 899.5), (949.5, 900.5), True),  # diagonal through (950, 900)
        # ending or starting exactly on the gate (ends included)
        ((900.0, 899.4), (900.0, 900.0), True),
        ((950.0, 899.4), (950.0, 900.0), True),
        ((850.0, 900.0), (850.0, 900.6), True),
        # near misses just outside the ends
        ((849.999, 899.5), (849.999, 900.5), False),
        ((950.001, 900.5), (950.001, 899.5), False),
        # touching the gate's line only outside the segment
        ((800.0, 899.4), (800.0, 900.0), False),
        ((960.0, 900.0), (960.0, 900.6), False),
        ((700.0, 899.0), (999.0, 901.0), False),  # meets y = 900 at x = 849.5
        # parallel and below / above
        ((800.0, 899.0), (1000.0, 899.0), False),
        ((800.0, 901.0), (1000.0, 901.0), False),
        # collinear with the gate: overlapping or not
        ((840.0, 900.0), (850.0, 900.0), True),
        ((940.0, 900.0), (960.0, 900.0), True),
        ((800.0, 900.0), (849.9, 900.0), False),
        ((950.1, 900.0), (960.0, 900.0), False),
        # far away
        ((100.0, 100.0), (100.6, 100.0), False),
    ],
)
def test_crosses_segment_cases(start, end, expected):
    assert _crosses(start, end) is expected
    assert _crosses(end, start) is expected  # either direction


def test_crosses_segment_meets_line_just_outside_the_end():
    # A path crossing y = 900 at x = 850 - delta: outside the gate for any delta > 0.
    for delta, expected in ((1e-3, False), (0.0, True), (-1e-3, True)):
        xc = 850.0 - delta
        assert _crosses((xc - 0.3, 899.7), (xc + 0.3, 900.3)) is expected, delta
    for delta, expected in ((1e-3, False), (0.0, True), (-1e-3, True)):
        xc = 950.0 + delta
        assert _crosses((xc + 0.3, 900.3), (xc - 0.3, 899.7)) is expected, delta


def test_crosses_segment_batched_and_float32():
    starts = torch.tensor([[900.0, 899.5], [849.99, 899.5], [950.0, 899.5], [700.0, 899.5]])
    ends = starts + torch.tensor([0.0, 1.0])
    got = crosses_segment(starts, ends, *GATE)
    assert got.dtype == torch.bool and got.tolist() == [True, False, True, False]
    # [2, 2, 2] batch shape is preserved
    got2 = crosses_segment(starts.reshape(2, 2, 2), ends.reshape(2, 2, 2), *GATE)
    assert got2.shape == (2, 2) and got2.flatten().tolist() == [True, False, True, False]


def _step_from(x, y, theta):
    state = torch.tensor([[x, y, theta, 0.0]], dtype=torch.float64)
    return transition(state, torch.zeros(1, 1, dtype=torch.float64), P)


@pytest.mark.parametrize(
    ("x", "y", "theta", "passed"),
    [
        (900.0, 899.7, 0.0, True),  # from below, sailing north
        (900.0, 900.3, -math.pi, True),  # from above, sailing south
        (850.0, 899.7, 0.0, True),  # through the western end
        (950.0, 900.3, -math.pi, True),  # through the eastern end, southbound
        (849.99, 899.7, 0.0, False),  # just west of the gate
        (950.01, 899.7, 0.0, False),  # just east of the gate
        (900.0, 899.0, 0.0, False),  # stops 0.4 m short
        (820.0, 899.7, 0.0, False),  # crosses the gate's line far outside
    ],
)
def test_transition_gate_flag(x, y, theta, passed):
    result = _step_from(x, y, theta)
    assert bool(result.gate_passed[0]) is passed
    assert not bool(result.out_of_bounds[0])


# ----------------------------------------------------------------------------- the walls
@pytest.mark.parametrize(
    ("x", "y", "theta"),
    [
        (0.3, 500.0, -math.pi / 2),  # west
        (999.7, 500.0, math.pi / 2),  # east
        (500.0, 0.3, -math.pi),  # south
        (500.0, 999.7, 0.0),  # north
    ],
)
def test_each_wall_is_out_of_bounds(x, y, theta):
    result = _step_from(x, y, theta)
    assert bool(result.out_of_bounds[0]) and not bool(result.gate_passed[0])
    inside = _step_from(x - 0.6 * math.sin(theta), y - 0.6 * math.cos(theta), theta)
    assert not bool(inside.out_of_bounds[0])  # one step earlier it was still inside


def test_outside_field_edges_are_inside():
    pos = torch.tensor([[0.0, 0.0], [1000.0, 1000.0], [-1e-3, 5.0], [5.0, 1000.001]],
                       dtype=torch.float64)
    assert outside_field(pos, P).tolist() == [False, False, True, True]


def test_gate_pass_wins_over_out_of_bounds():
    # A gate on the northern wall: the step that passes it also leaves the field.
    params = ShipParams(gate_start=(400.0, 1000.0), gate_end=(600.0, 1000.0))
    state = torch.tensor([[500.0, 999.7, 0.0, 0.0]], dtype=torch.float64)
    result = transition(state, torch.zeros(1, 1, dtype=torch.float64), params)
    assert bool(result.gate_passed[0]) and not bool(result.out_of_bounds[0])


# ----------------------------------------------------------------------------- rewards
def test_paper_reward_range_on_random_states():
    g = torch.Generator().manual_seed(1)
    u = torch.rand(100_000, 4, generator=g, dtype=torch.float64)
    states = torch.stack(
        (u[:, 0] * 1000, u[:, 1] * 1000, u[:, 2] * 2 * math.pi - math.pi, u[:, 3] * 0.5 - 0.25),
        -1,
    )
    r = paper_reward(states, P)
    assert bool((r >= math.exp(-1) - 1e-12).all()) and bool((r <= 1).all())
    assert float(r.min()) < math.exp(-1) + 1e-3 and float(r.max()) > 1 - 1e-3  # range is used
    # and through a full transition in float32, without bonus
    actions = (torch.rand(100_000, 1, generator=g) - 0.5) * 2
    res = transition(states.float(), actions, P)
    rewards = step_reward(res, RewardParams(success_bonus=0.0))
    assert bool((rewards >= math.exp(-1) - 1e-6).all()) and bool((rewards <= 1 + 1e-6).all())


def test_paper_reward_values():
    towards = torch.tensor([[900.0, 500.0, 0.0, 0.0]], dtype=torch.float64)  # gate due north
    away = torch.tensor([[900.0, 500.0, -math.pi, 0.0]], dtype=torch.float64)
    east = torch.tensor([[900.0, 500.0, math.pi / 2, 0.0]], dtype=torch.float64)
    assert float(paper_reward(towards, P)[0]) == pytest.approx(1.0)
    assert float(paper_reward(away, P)[0]) == pytest.approx(math.exp(-1))
    assert float(paper_reward(east, P)[0]) == pytest.approx(math.exp(-0.25))
    # bearing error sign: gate to the north-east of a ship heading north is positive
    ne = torch.tensor([[500.0, 500.0, 0.0, 0.0]], dtype=torch.float64)
    assert float(gate_bearing_error(ne, P)[0]) == pytest.approx(math.atan2(400, 400))


def _result(passed, out, paper=0.5):
    n = len(passed)
    return StepResult(
        torch.zeros(n, 4),
        torch.tensor(passed),
        torch.tensor(out),
        torch.full((n,), paper),
    )


def test_step_reward_paper_terms():
    res = _result([False, True, False], [False, False, True])
    r = step_reward(res, RewardParams(kind="paper", success_bonus=100.0, failure_penalty=7.0))
    np.testing.assert_allclose(r.numpy(), [0.5, 100.5, 0.5 - 7.0])
    r0 = step_reward(res, RewardParams(kind="paper", success_bonus=0.0))
    np.testing.assert_allclose(r0.numpy(), [0.5, 0.5, 0.5])


def test_step_reward_time_terms():
    res = _result([False, True, False], [False, False, True])
    r = step_reward(res, RewardParams(kind="time", success_bonus=3.0, failure_penalty=50.0))
    np.testing.assert_allclose(r.numpy(), [-1.0, 3.0, -51.0])
    r0 = step_reward(res, RewardParams(kind="time", success_bonus=0.0))
    np.testing.assert_allclose(r0.numpy(), [-1.0, 0.0, -1.0])


def test_track_reward_takes_the_ground_track():
    # At (500, 500) the gate centre (900, 900) bears 45 degrees. Heading north (theta = 0)
    # with the current (3, 0) m/s, the ground velocity is (3, 3): its track bears 45 degrees
    # too, so the track reward is 1 while the paper's (heading 45 degrees off) is exp(-1/16).
    state = torch.tensor([[500.0, 500.0, 0.0, 0.0]], dtype=torch.float64)
    current = torch.tensor([[3.0, 0.0]], dtype=torch.float64)
    assert float(track_reward(state, current, P)[0]) == pytest.approx(1.0)
    assert float(paper_reward(state, P)[0]) == pytest.approx(math.exp(-1 / 16))
    # With the current (1, 0) the ground velocity is (1, 3): the track bears atan2(1, 3).
    track = float(track_reward(state, torch.tensor([[1.0, 0.0]], dtype=torch.float64), P)[0])
    assert track == pytest.approx(math.exp(-((math.pi / 4 - math.atan2(1.0, 3.0)) / math.pi) ** 2))
    # Towards a course's target gate (given per ship): centre (500, 900) straight north.
    gate = torch.tensor([[450.0, 900.0, 550.0, 900.0]], dtype=torch.float64)
    angle = -math.atan2(3.0, 3.0)
    assert float(track_reward(state, current, P, gate)[0]) == pytest.approx(
        math.exp(-(angle / math.pi) ** 2))


def test_step_reward_track_kind():
    state = torch.tensor([[500.0, 500.0, 0.0, 0.0]])
    action = torch.zeros(1, 1)
    current = torch.tensor([[3.0, 0.0]])
    with_current = transition(state, action, P, current)
    track = step_reward(with_current, RewardParams(kind="track"))
    expected = track_reward(with_current.next_state, current, P)
    torch.testing.assert_close(track, expected)
    assert float(track[0]) > float(step_reward(with_current, RewardParams(kind="paper"))[0])
    # Without a current the ground track is the heading: the paper's reward exactly.
    plain = transition(state, action, P)
    torch.testing.assert_close(step_reward(plain, RewardParams(kind="track")),
                               step_reward(plain, RewardParams(kind="paper")), rtol=0, atol=0)


def test_span_reward_is_one_anywhere_between_the_gate_ends():
    # The paper's gate runs from (850, 900) to (950, 900).
    states = torch.tensor([
        [900.0, 800.0, 0.0, 0.0],  # below the centre, heading north: through the gate
        [860.0, 800.0, 0.5, 0.0],  # bears atan2(-10, 100) and atan2(90, 100): 0.5 is between
        [700.0, 800.0, 0.0, 0.0],  # north, left of the gate: the near end bears atan2(150, 100)
        [700.0, 800.0, math.pi / 2, 0.0],  # east: past the far end, atan2(250, 100)
        [900.0, 1000.0, 0.0, 0.0],  # north of the gate, heading away: ends at +-atan2(50, -100)
    ], dtype=torch.float64)
    angles = [0.0, 0.0, math.atan2(150, 100), math.pi / 2 - math.atan2(250, 100),
              math.atan2(50, -100)]
    expected = torch.tensor([math.exp(-(a / math.pi) ** 2) for a in angles], dtype=torch.float64)
    torch.testing.assert_close(span_reward(states, P), expected)
    # It never pays less than the paper's centre angle (the centre lies inside the span).
    assert bool((span_reward(states, P) >= paper_reward(states, P) - 1e-12).all())
    # Under the current (3, 0) m/s, heading north from (700, 800), the ground track bears
    # 45 degrees: between the ends' bearings atan2(150, 100) and atan2(250, 100)? No, below
    # both, so the angle is to the near end, atan2(150, 100) - pi / 4.
    current = torch.tensor([[3.0, 0.0]], dtype=torch.float64)
    got = float(span_reward(states[2:3], P, current)[0])
    assert got == pytest.approx(math.exp(-((math.atan2(150, 100) - math.pi / 4) / math.pi) ** 2))
    # A course's target gate, given per ship: (500, 600)-(600, 600) from (550, 500), north.
    gate = torch.tensor([[500.0, 600.0, 600.0, 600.0]], dtype=torch.float64)
    below = torch.tensor([[550.0, 500.0, 0.0, 0.0]], dtype=torch.float64)
    assert float(span_reward(below, P, None, gate)[0]) == 1.0


def test_step_reward_span_kind_needs_the_span_computed():
    state = torch.tensor([[860.0, 800.0, 0.5, 0.0]])
    stepped = transition(state, torch.zeros(1, 1), P, shaped="span")
    torch.testing.assert_close(step_reward(stepped, RewardParams(kind="span")),
                               span_reward(stepped.next_state, P))
    assert transition(state, torch.zeros(1, 1), P).shaped_reward is None  # not paid for
    with pytest.raises(ValueError, match="shaped='span'"):
        step_reward(transition(state, torch.zeros(1, 1), P), RewardParams(kind="span"))


def test_progress_reward_is_the_distance_gained_to_the_gate_segment():
    # The paper's gate (850, 900)-(950, 900): from (900, 800) the nearest point is (900, 900),
    # 100 m; from (700, 800) it is the end (850, 900), hypot(150, 100) m; from (1000, 1000),
    # the end (950, 900).
    points = torch.tensor([[900.0, 800.0], [700.0, 800.0], [1000.0, 1000.0]], dtype=torch.float64)
    torch.testing.assert_close(distance_to_gate(points, P), torch.tensor(
        [100.0, math.hypot(150.0, 100.0), math.hypot(50.0, 100.0)], dtype=torch.float64))
    # Straight north under the centre: one step at full speed, 0.6 m closer, reward 1.
    state = torch.tensor([[900.0, 800.0, 0.0, 0.0]], dtype=torch.float64)
    stepped = transition(state, torch.zeros(1, 1, dtype=torch.float64), P, shaped="progress")
    assert float(stepped.shaped_reward[0]) == pytest.approx(1.0)
    torch.testing.assert_close(stepped.shaped_reward,
                               progress_reward(state, stepped.next_state, P))
    torch.testing.assert_close(step_reward(stepped, RewardParams(kind="progress")),
                               stepped.shaped_reward)
    # Heading east there, along the gate: the distance barely changes (second order).
    east = torch.tensor([[900.0, 800.0, math.pi / 2, 0.0]], dtype=torch.float64)
    moved = transition(east, torch.zeros(1, 1, dtype=torch.float64), P, shaped="progress")
    assert abs(float(moved.shaped_reward[0])) < 1e-2
    # Heading south, away: -1. A course's gate is given per ship.
    south = torch.tensor([[900.0, 800.0, math.pi, 0.0]], dtype=torch.float64)
    gate = torch.tensor([[850.0, 900.0, 950.0, 900.0]], dtype=torch.float64)
    away = transition(south, torch.zeros(1, 1, dtype=torch.float64), P, None, gate,
                      shaped="progress")
    assert float(away.shaped_reward[0]) == pytest.approx(-1.0)
    with pytest.raises(ValueError, match="shaped='bogus'"):
        transition(state, torch.zeros(1, 1, dtype=torch.float64), P, shaped="bogus")


def test_default_reward_is_paper_with_bonus_100():
    params = RewardParams()
    assert params.kind == "paper" and params.success_bonus == 100.0
    assert params.failure_penalty == 0.0


# ----------------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    ("kwargs", "name", "value"),
    [
        ({"time_constant": -5.0}, "time_constant", "-5.0"),
        ({"time_constant": 0.0}, "time_constant", "0.0"),
        ({"speed": 0.0}, "speed", "0.0"),
        ({"speed": float("nan")}, "speed", "nan"),
        ({"dt": 0.0}, "dt", "0.0"),
        ({"dt": -0.2}, "dt", "-0.2"),
        ({"field_size": -1.0}, "field_size", "-1.0"),
        ({"max_rate": 0.0}, "max_rate", "0.0"),
        ({"max_rate": -0.1}, "max_rate", "-0.1"),
        ({"max_steps": 0}, "max_steps", "0"),
        ({"max_steps": -3}, "max_steps", "-3"),
        ({"max_steps": 2.5}, "max_steps", "2.5"),
        ({"gate_start": (1100.0, 900.0)}, "gate_start", "1100.0"),
        ({"gate_end": (950.0, -1.0)}, "gate_end", "-1.0"),
        ({"gate_start": (900.0, 900.0), "gate_end": (900.0, 900.0)}, "gate_start", "900.0"),
    ],
)
def test_invalid_ship_params_are_refused(kwargs, name, value):
    with pytest.raises(ValueError) as info:
        ShipParams(**kwargs)
    message = str(info.value)
    assert name in message and value in message, message


@pytest.mark.parametrize(
    ("kwargs", "name", "value"),
    [
        ({"kind": "foo"}, "kind", "foo"),
        ({"success_bonus": -1.0}, "success_bonus", "-1.0"),
        ({"failure_penalty": -2.0}, "failure_penalty", "-2.0"),
        ({"success_bonus": float("inf")}, "success_bonus", "inf"),
    ],
)
def test_invalid_reward_params_are_refused(kwargs, name, value):
    with pytest.raises(ValueError) as info:
        RewardParams(**kwargs)
    message = str(info.value)
    assert name in message and value in message, message


def test_identical_gate_ends_message_names_both():
    with pytest.raises(ValueError, match="gate_end") as info:
        ShipParams(gate_start=(900.0, 900.0), gate_end=(900, 900))
    assert "distinct" in str(info.value)


def test_valid_params_and_gate_centre():
    params = ShipParams(max_steps=10, dt=0.1, gate_start=(0, 0), gate_end=(1000, 1000))
    assert params.gate_centre == (500.0, 500.0)
    assert params.to_dict()["max_steps"] == 10
    assert P.gate_centre == (900.0, 900.0)
    assert P.max_rate == pytest.approx(math.radians(15))


def test_the_next_state_is_stored_column_by_column():
    """Each of x, y, theta, theta_dot is contiguous (what a compiled step vectorises over);
    the values are those of the step whatever the input's layout."""
    g = torch.Generator().manual_seed(0)
    rows = torch.rand(64, 4, generator=g) * torch.tensor([1000.0, 1000.0, 6.0, 0.4])
    action = torch.rand(64, 1, generator=g) * 0.5 - 0.25
    out = transition(rows, action, ShipParams()).next_state
    assert out.shape == (64, 4) and out[:, 0].is_contiguous()
    columns = rows.t().contiguous().t()
    torch.testing.assert_close(transition(columns, action, ShipParams()).next_state, out,
                               rtol=0, atol=0)
