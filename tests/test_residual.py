"""Residual learning on a baseline prior (``algo.prior``): the environment steps the prior's
action plus the learner's, and the exported policy is the prior plus the learned residual."""

from __future__ import annotations

import json
import math

import pytest
import torch
from omegaconf import OmegaConf
from torch import nn

from shiprl.configs import compose_config
from shiprl.evaluation.baselines import make_baseline
from shiprl.training.residual import ResidualPolicy, greedy_policy, make_prior
from shiprl.training.trainer import make_env, make_learner
from shiprl.validation import reward_params, ship_params
from tests.test_train_cli import shiprl, train, without_wall_time


def _envs(n: int = 64):
    with_prior = compose_config(["task=current", "algo.prior=cog_pursuit", f"env.num_ships={n}"])
    plain = compose_config(["task=current", f"env.num_ships={n}"])
    params, reward = ship_params(plain), reward_params(plain)
    return make_env(with_prior, params, reward), make_env(plain, params, reward), params


def test_the_env_steps_prior_plus_residual_clipped_and_the_batch_keeps_the_residual():
    residual_env, plain_env, params = _envs()
    td, td_plain = residual_env.reset(), plain_env.reset()
    assert torch.equal(td["observation"], td_plain["observation"])  # same seed, same starts
    residual = (torch.rand(64, 1, generator=torch.Generator().manual_seed(1)) * 2 - 1)
    residual = residual * params.max_rate
    prior = make_baseline("cog_pursuit", params)(td["observation"])
    td["action"] = residual
    out = residual_env.step(td)
    # the plain environment, stepped with the sum clipped by hand
    td_plain["action"] = (prior + residual).clamp(-params.max_rate, params.max_rate)
    plain_out = plain_env.step(td_plain)
    assert torch.equal(out["next", "observation"], plain_out["next", "observation"])
    assert torch.equal(out["next", "reward"], plain_out["next", "reward"])
    assert torch.equal(out["action"], residual)  # what the replay buffer stores
    assert (prior + residual).abs().max() > params.max_rate  # the clip was exercised


def test_a_residual_of_zero_is_the_prior_and_the_sum_is_clamped():
    params = ship_params(compose_config(["task=current"]))
    prior = make_baseline("cog_pursuit", params)

    class Constant(nn.Module):
        def __init__(self, value: float):
            super().__init__()
            self.value = value

        def forward(self, state: torch.Tensor) -> torch.Tensor:
            return torch.full(state.shape[:-1] + (1,), self.value)

    states = torch.tensor([[500.0, 500.0, 0.3, 0.01, 1.0, -0.5],
                           [100.0, 900.0, -2.0, -0.1, 0.0, 2.5]])
    zero = torch.jit.script(ResidualPolicy(prior, Constant(0.0), params.max_rate))
    assert torch.equal(zero(states), prior(states))
    full = ResidualPolicy(prior, Constant(math.pi), params.max_rate)(states)
    assert torch.allclose(full, torch.full((2, 1), params.max_rate))


def test_no_prior_keeps_the_learners_greedy_policy_and_a_bad_prior_is_refused():
    params = ship_params(compose_config([]))
    greedy = nn.Identity()
    assert greedy_policy(greedy, "none", params) is greedy
    with pytest.raises(ValueError, match=r"algo.prior='random' is invalid: expected one of"):
        make_prior("random", params)


def test_a_residual_run_exports_the_prior_plus_its_learned_correction(tmp_path):
    run_dir = train(tmp_path, "run", "task=current", "algo=ddpg", "algo.prior=cog_pursuit")
    cfg = OmegaConf.load(run_dir / "config.yaml")
    assert cfg.algo.prior == "cog_pursuit"
    assert json.loads((run_dir / "summary.json").read_text())["prior"] == "cog_pursuit"
    params = ship_params(cfg)
    exported = torch.jit.load(str(run_dir / "policy_last.pt"))
    # the learned residual, rebuilt from the file's weights
    residual = make_learner(cfg, params).greedy
    prefix = "policy.residual."
    weights = {k[len(prefix):]: v for k, v in exported.state_dict().items()}
    assert all(k.startswith(prefix) for k in exported.state_dict())
    residual.load_state_dict(weights)
    states = torch.tensor([[500.0, 500.0, 0.3, 0.01, 1.0, -0.5],
                           [100.0, 900.0, -2.0, -0.1, 0.0, 2.5],
                           [850.0, 600.0, 1.0, 0.2, -1.5, 1.0]])
    prior = make_baseline("cog_pursuit", params)(states)
    with torch.no_grad():
        expected = (prior + residual(states)).clamp(-params.max_rate, params.max_rate)
    assert torch.allclose(exported(states), expected, atol=1e-6)
    assert not torch.allclose(expected, prior)  # the residual is not zero after training


def test_a_residual_run_resumed_midway_is_the_uninterrupted_run(tmp_path):
    """The prior lives in the environment's transform and the exported policy, not in the
    checkpoint: a run extended by ``shiprl.resume`` goes on as the same run left alone."""
    prior = ("task=current", "algo=ddpg", "algo.prior=cog_pursuit")
    whole = train(tmp_path, "whole", *prior, "collector.total_frames=1024")
    resumed = train(tmp_path, "resumed", *prior)  # TINY's 512 frames
    result = shiprl(str(resumed), "collector.total_frames=1024", cwd=tmp_path,
                    module="shiprl.resume")
    assert result.returncode == 0, result.stderr[-3000:]
    assert OmegaConf.load(resumed / "config.yaml").algo.prior == "cog_pursuit"
    assert (resumed / "episodes.csv").read_text() == (whole / "episodes.csv").read_text()
    assert without_wall_time(resumed) == without_wall_time(whole)
    for name in ("policy.pt", "policy_last.pt"):
        a = torch.jit.load(str(resumed / name)).state_dict()
        b = torch.jit.load(str(whole / name)).state_dict()
        assert a.keys() == b.keys() and all(k.startswith("policy.residual.") for k in a)
        assert all(torch.equal(a[k], b[k]) for k in a), name
