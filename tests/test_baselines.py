"""Baselines: the pursuit law as documented, scriptable, good enough to anchor the tables; the
random controller within the bound and reproducible."""

from __future__ import annotations

import math

import pytest
import torch

from shiprl.envs.dynamics import ShipParams, gate_bearing_error
from shiprl.envs.ship_env import FIXED_START, sample_starts
from shiprl.evaluation.baselines import (
    PURSUIT_KD,
    PURSUIT_KP,
    PursuitController,
    RandomController,
    make_baseline,
)
from shiprl.evaluation.evaluate import evaluate

PARAMS = ShipParams()


def _random_states(n: int, seed: int = 0) -> torch.Tensor:
    return sample_starts(n, "random", PARAMS, torch.Generator().manual_seed(seed))


def test_pursuit_is_the_documented_pd_law():
    states = _random_states(500)
    expected = (PURSUIT_KP * gate_bearing_error(states, PARAMS) - PURSUIT_KD * states[:, 3])
    expected = expected.clamp(-PARAMS.max_rate, PARAMS.max_rate).unsqueeze(-1)
    torch.testing.assert_close(PursuitController(PARAMS)(states), expected)
    # Facing away from the gate saturates the command; heading at it with no turn gives zero.
    away = torch.tensor([[900.0, 500.0, math.pi - 0.1, 0.0]])
    assert PursuitController(PARAMS)(away).abs().item() == pytest.approx(PARAMS.max_rate)
    at_gate = torch.tensor([[900.0, 500.0, 0.0, 0.0]])
    assert PursuitController(PARAMS)(at_gate).item() == pytest.approx(0.0, abs=1e-7)


def test_pursuit_scripts_like_a_policy():
    module = PursuitController(PARAMS)
    scripted = torch.jit.script(module)
    states = _random_states(64, seed=1)
    torch.testing.assert_close(scripted(states), module(states))
    assert scripted(states[0]).shape == (1,)  # [..., 4] -> [..., 1]


def test_pursuit_passes_from_the_fixed_start():
    result, summary = evaluate(PursuitController(PARAMS), torch.tensor([FIXED_START]), PARAMS)
    assert result.outcome.tolist() == ["passed"]
    assert summary["success_rate"] == 1.0


def test_pursuit_passes_95_percent_of_random_starts():
    _, summary = evaluate(PursuitController(PARAMS), _random_states(1000, seed=12345), PARAMS)
    assert summary["success_rate"] >= 0.95, summary
    assert summary["timeout_rate"] == 0.0


def test_random_controller_bounded_reproducible_and_poor():
    states = _random_states(1000)
    a = RandomController(PARAMS, seed=3)(states)
    assert a.shape == (1000, 1) and a.dtype == torch.float32
    assert a.abs().max() <= PARAMS.max_rate
    assert a.min() < -0.8 * PARAMS.max_rate and a.max() > 0.8 * PARAMS.max_rate
    assert abs(a.mean().item()) < 0.05 * PARAMS.max_rate
    torch.testing.assert_close(RandomController(PARAMS, seed=3)(states), a)
    assert not torch.equal(RandomController(PARAMS, seed=4)(states), a)
    short = ShipParams(max_steps=1000)
    _, summary = evaluate(RandomController(short, seed=0), _random_states(300, 12345), short)
    assert summary["success_rate"] < 0.1


def test_make_baseline_and_bad_gains():
    assert isinstance(make_baseline("pursuit"), PursuitController)
    assert isinstance(make_baseline("random", seed=1), RandomController)
    with pytest.raises(ValueError, match=r"baseline 'greedy' is invalid.*pursuit.*random"):
        make_baseline("greedy")
    with pytest.raises(ValueError, match="k_p=-1"):
        PursuitController(PARAMS, k_p=-1)


def test_pursuit_tuning_ranks_the_grid_best_first():
    from shiprl.evaluation.baselines import TUNING_SEED, tune_pursuit

    rows = tune_pursuit(ShipParams(max_steps=600), num_starts=64, k_p_grid=(0.0, 2.0),
                        k_d_grid=(5.0,))
    # k_p = 0 never turns towards the gate: it only passes from starts already aimed at it.
    assert [r["k_p"] for r in rows] == [2.0, 0.0]
    assert rows[0]["success_rate"] > rows[1]["success_rate"]
    assert TUNING_SEED not in (2024, 12345)  # neither the validation nor the test seed
