"""The learner registry: every algorithm builds a greedy policy that follows the export
contract, a loss whose targets mask terminal states but bootstrap truncated ones, and its own
update schedule (TD3's delayed actor and targets); SAC exports its deterministic action."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict
from tensordict.nn import TensorDictSequential
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import AdditiveGaussianModule, OrnsteinUhlenbeckProcessModule

from shiprl.algorithms import ALGORITHMS, Algorithm
from shiprl.configs import DDPGConfig, NAFConfig, SACConfig, ShipRLConfig, TD3Config
from shiprl.envs import ShipParams
from shiprl.training.export import export_policy
from shiprl.training.hooks import GuardedOptimizationStepper
from shiprl.training.trainer import make_learner
from tests.test_naf import batch, random_states

PARAMS = ShipParams()
CONFIGS = {"ddpg": DDPGConfig, "naf": NAFConfig, "td3": TD3Config, "sac": SACConfig}
CRITIC_LOSS = {"ddpg": "loss_value", "naf": "loss_value", "td3": "loss_qvalue",
               "sac": "loss_qvalue"}


def learner(name: str, seed: int = 0, **algo) -> Algorithm:
    torch.manual_seed(seed)
    cfg = OmegaConf.merge(OmegaConf.structured(ShipRLConfig),
                          {"algo": OmegaConf.structured(CONFIGS[name])}, {"algo": algo})
    return make_learner(cfg, PARAMS)


def test_the_registry_holds_the_four_learners_each_with_a_config():
    assert sorted(ALGORITHMS) == ["ddpg", "naf", "sac", "td3"]
    for name, cls in ALGORITHMS.items():
        assert cls.name == name and OmegaConf.structured(CONFIGS[name]).name == name


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_greedy_policy_follows_the_export_contract(tmp_path, name):
    algo = learner(name)
    path = export_policy(algo.greedy, PARAMS.max_rate, tmp_path / "policy.pt")
    loaded = torch.jit.load(str(path))
    states = random_states(64)
    out = loaded(states)
    assert out.shape == (64, 1) and out.dtype == torch.float32
    assert bool((out.abs() <= PARAMS.max_rate).all())
    torch.testing.assert_close(out, algo.greedy(states).detach())
    # The collector's policy without noise is the greedy policy.
    td = TensorDict({"observation": states}, [64])
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        action = algo.policy(td)["action"]
    torch.testing.assert_close(action, out)


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_targets_mask_terminal_states_and_bootstrap_truncated_ones(name):
    """With every target critic's output raised by 1000, a terminal transition's target stays
    the reward (a small critic loss), a truncated one's takes gamma * 1000 from the next
    state (a huge one)."""
    algo = learner(name)
    for attr in dir(algo.loss):
        if attr.startswith("target_") and attr.endswith("_params"):
            params = getattr(algo.loss, attr)
            if params is None:
                continue
            for key in params.keys(True, True):
                key = key if isinstance(key, tuple) else (key,)
                if key[-2:] in (("head", "bias"), ("value_head", "bias")):
                    params.set(key, torch.full_like(params.get(key), 1000.0))
    key = CRITIC_LOSS[name]
    terminal = float(algo.loss(batch(64, terminated=True, reward=1.0))[key])
    truncated = float(algo.loss(batch(64, truncated=True, reward=1.0))[key])
    assert terminal < 2.0, terminal
    assert truncated > 1e4, truncated


@pytest.mark.parametrize("name", ["ddpg", "td3", "sac"])
def test_a_layer_normed_critic_trains_on_torchrls_own_loss(name):
    """``algo.critic_norm=layer``: every critic (TD3's and SAC's twins too) and its target
    carry the norm layers, the fused losses (written for the paper's critic) stand aside for
    TorchRL's loss, whose targets still mask terminal states, and one update moves the norm
    layers' gains."""
    algo = learner(name, critic_norm="layer")
    params = getattr(algo.loss, algo.critic_params)
    targets = getattr(algo.loss, f"target_{algo.critic_params}")
    for p in (params, targets):
        assert ("module", "first_norm", "weight") in p.keys(True, True)
    def fused(a):
        return a.fuse(a.loss, a.actor_net, a.critic_net, a.cfg.gamma)

    assert fused(algo) is None and fused(learner(name)) is not None
    gain = params.get(("module", "second_norm", "weight")).detach().clone()
    optim = torch.optim.Adam([g for group in algo.param_groups() for g in group["params"]],
                             lr=1e-3)
    losses = algo.compute_losses(batch(64, reward=1.0))
    sum(v for k, v in losses.items() if k.startswith("loss_")).backward()
    optim.step()
    assert not torch.equal(params.get(("module", "second_norm", "weight")), gain)


@pytest.mark.parametrize("name", sorted(CONFIGS))
@pytest.mark.parametrize(("noise", "kind"), [("ou", OrnsteinUhlenbeckProcessModule),
                                             ("gaussian", AdditiveGaussianModule),
                                             ("none", None)])
def test_every_learner_takes_every_exploration_noise(name, noise, kind):
    algo = learner(name, noise=noise)
    td = TensorDict({"observation": random_states(256)}, [256])
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        sampled = algo.collector_policy(td.clone())["action"]
    assert bool((sampled.abs() <= PARAMS.max_rate + 1e-6).all())
    spread = float((sampled - algo.greedy(td["observation"])).abs().mean())
    if kind is None:
        assert algo.exploration is None and algo.collector_policy is algo.policy
        # Only SAC's stochastic actor explores without added noise.
        assert (spread > 1e-3) == (name == "sac"), spread
    else:
        assert isinstance(algo.exploration, kind)
        assert isinstance(algo.collector_policy, TensorDictSequential)
        assert spread > 1e-3


def test_default_noise_of_each_learner():
    assert {n: OmegaConf.structured(c).noise for n, c in CONFIGS.items()} == {
        "ddpg": "ou", "naf": "ou", "td3": "ou", "sac": "none"}


def test_td3_noise_scales_are_on_the_normalised_action():
    algo = learner("td3")
    assert algo.loss.policy_noise == pytest.approx(0.2 * PARAMS.max_rate)
    assert algo.loss.noise_clip == pytest.approx(0.5 * PARAMS.max_rate)
    torch.testing.assert_close(algo.loss.max_action, torch.tensor([PARAMS.max_rate]))


def test_td3_updates_its_actor_and_targets_every_second_step_only():
    algo = learner("td3")
    optimizer = torch.optim.Adam(algo.param_groups())
    stepper = GuardedOptimizationStepper(algo)
    actor = list(algo.loss.actor_network_params.values(True, True))
    critic = list(algo.loss.qvalue_network_params.values(True, True))

    def snapshot(params):
        return [p.detach().clone() for p in params]

    for step, actor_moves in ((1, False), (2, True), (3, False)):
        a0, c0 = snapshot(actor), snapshot(critic)
        trainer = SimpleNamespace(optimizer=optimizer, clip_grad_norm=False, clip_norm=None,
                                  _optim_count=step, collected_frames=0)
        losses = stepper.step(trainer, batch(32))
        assert "loss_actor" in losses.keys()  # computed and logged on every step
        moved = any(not torch.equal(p.detach(), b) for p, b in zip(actor, a0, strict=True))
        assert moved == actor_moves, step
        assert any(not torch.equal(p.detach(), b) for p, b in zip(critic, c0, strict=True))
        assert algo.updates_targets(step) == actor_moves
    assert all(ALGORITHMS[n].updates_targets(ALGORITHMS[n], s) for n in ("ddpg", "naf", "sac")
               for s in (1, 2, 3))


def test_td3_critic_only_steps_leave_the_actor_out_and_log_the_latest_actor_terms():
    """A critic-only step skips the actor's pass; the trainer's per-batch means still get
    every term: the batch's latest computed value, and each new batch's first step
    computes all of them (so a resumed run, which starts at a batch, logs what an
    uninterrupted one does)."""
    algo = learner("td3", actor_bound=3.0)
    calls = []
    fused = algo.compute_losses(batch(4))  # builds the fused losses

    def spy(data, applied=None):
        calls.append(applied)
        return fused_call(data, applied)

    fused_call, algo._fused = algo._fused, spy
    del fused
    optimizer = torch.optim.Adam(algo.param_groups())
    stepper = GuardedOptimizationStepper(algo)
    logged = []
    for step, frames in ((1, 0), (2, 0), (3, 0), (5, 64)):
        trainer = SimpleNamespace(optimizer=optimizer, clip_grad_norm=False, clip_norm=None,
                                  _optim_count=step, collected_frames=frames)
        logged.append(stepper.step(trainer, batch(32)))
    # step 1 opens a batch: every term; 2 applies the actor; 3 is critic-only; 5 opens a batch
    assert calls == [None, None, ("loss_qvalue",), None]
    for losses in logged:
        assert {"loss_actor", "loss_actor_bound", "loss_qvalue"} <= set(losses.keys())
    assert torch.equal(logged[2]["loss_actor"], logged[1]["loss_actor"])  # held from step 2
    assert torch.equal(logged[2]["loss_actor_bound"], logged[1]["loss_actor_bound"])
    assert not torch.equal(logged[2]["loss_qvalue"], logged[1]["loss_qvalue"])
    assert not torch.equal(logged[3]["loss_actor"], logged[1]["loss_actor"])  # computed anew


def test_sac_learns_its_temperature_and_exports_the_tanh_of_its_mean():
    algo = learner("sac")
    groups = algo.param_groups()
    assert any(algo.loss.log_alpha is p for g in groups for p in g["params"])
    states = random_states(16)
    loc = algo.greedy.actor(states)[0]
    torch.testing.assert_close(algo.greedy(states), PARAMS.max_rate * torch.tanh(loc))


def test_sac_targets_minus_one_nat_on_the_normalised_action():
    """"auto" is -1 (the action dimension) for the rate divided by max_rate, so -1 + log(15
    deg/s) for the rate the policy's log-probabilities are taken on; a number is kept."""
    from torchrl.modules import TanhNormal

    expected = -1.0 + math.log(math.radians(15.0))
    assert float(learner("sac").loss.target_entropy) == pytest.approx(expected, rel=1e-6)
    assert float(learner("sac", target_entropy=-0.5).loss.target_entropy) == -0.5
    # the shift is the rate's: the same tanh-Gaussian on [-1, 1] and on the rate bound
    loc, scale = torch.zeros(20000, 1), torch.full((20000, 1), 0.3)
    torch.manual_seed(0)
    unit = TanhNormal(loc, scale, low=-1.0, high=1.0)
    rate = TanhNormal(loc, scale, low=-PARAMS.max_rate, high=PARAMS.max_rate)
    x = unit.rsample()
    shift = float(rate.log_prob(x * PARAMS.max_rate).mean() - unit.log_prob(x).mean())
    assert -shift == pytest.approx(math.log(PARAMS.max_rate), abs=1e-3)


def _saturate(algo: Algorithm, bias: float) -> None:
    """Zero the actor's last layer but its bias: every state's pre-tanh output is ``bias``."""
    head = algo.greedy.head if hasattr(algo.greedy, "head") else algo.greedy.actor.head
    with torch.no_grad():
        head.weight.zero_()
        head.bias.fill_(bias)


@pytest.mark.parametrize("name", ["ddpg", "td3", "sac"])
def test_actor_bound_penalises_the_pre_tanh_output_beyond_the_bound_only(name):
    algo = learner(name, actor_bound=3.0, actor_bound_coef=0.5)
    _saturate(algo, 5.0)  # 2 beyond the bound (SAC: the location; its scale head too)
    losses = algo.compute_losses(batch(16))
    assert float(losses["loss_actor_bound"]) == pytest.approx(0.5 * 2.0 ** 2, rel=1e-5)
    losses["loss_actor_bound"].backward()  # reaches the parameters the optimiser steps
    head_bias = [p for k, p in algo.loss.actor_network_params.items(True, True)
                 if k[-2:] == ("head", "bias")][0]
    assert float(head_bias.grad.abs().sum()) > 0
    _saturate(algo, -2.5)
    assert float(algo.compute_losses(batch(16))["loss_actor_bound"]) == 0.0
    assert "loss_actor_bound" not in learner(name, actor_bound=None).compute_losses(
        batch(16)).keys()


def test_td3_applies_the_actor_bound_on_its_actor_steps_only():
    algo = learner("td3", actor_bound=3.0)
    assert algo.applied_losses(1) == ("loss_qvalue",)  # a critic-only step leaves it out
    assert algo.applied_losses(2) is None  # every term, the bound included


@pytest.mark.parametrize("actor_bound", [None, 3.0])
def test_a_saturated_ddpg_actor_comes_back_only_with_the_bound(actor_bound):
    """The actor's output pinned at +max_rate (pre-tanh 10): DDPG's actor gradient through
    the tanh is about 8e-9 of the critic's and leaves it there; the bound brings the
    pre-activation back to where tanh has a gradient."""
    algo = learner("ddpg", actor_bound=actor_bound, actor_lr=1e-2)
    _saturate(algo, 10.0)
    optimizer = torch.optim.Adam(algo.param_groups())
    data = batch(64)
    for _ in range(200):
        losses = algo.compute_losses(data)
        sum(v for k, v in losses.items() if k.startswith("loss")).backward()
        optimizer.step()
        optimizer.zero_grad()
    preact = algo.greedy.preactivation(data["observation"])
    if actor_bound is None:
        assert float(preact.min()) > 9.9
    else:
        assert float(preact.max()) < 3.5
