"""The paper's networks and the exported-policy contract."""

from __future__ import annotations

import math

import pytest
import torch
from omegaconf import OmegaConf

from shiprl.configs import DDPGConfig, NAFConfig, SACConfig, ShipRLConfig, TD3Config
from shiprl.envs import ShipParams
from shiprl.envs.dynamics import CurrentParams
from shiprl.models import DDPGActor, DDPGCritic, NAFNetwork, NAFPolicy, StateFeatures
from shiprl.training.export import export_policy
from shiprl.training.trainer import make_learner

PARAMS = ShipParams()


def states(n: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(0)
    return torch.rand(n, 4, generator=g) * torch.tensor([1000, 1000, 6.28, 0.5]) - torch.tensor(
        [0, 0, 3.14, 0.25])


def test_actor_has_the_papers_shape_and_stays_in_bounds():
    actor = DDPGActor(PARAMS)
    linears = [m for m in actor.modules() if isinstance(m, torch.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linears] == [(5, 200), (200, 200), (200, 1)]
    assert float(actor.head.weight.abs().max()) <= 3e-3
    with torch.no_grad():
        actor.head.bias.fill_(100.0)  # saturate the tanh
        out = actor(states(64))
    assert out.shape == (64, 1)
    torch.testing.assert_close(out, torch.full((64, 1), PARAMS.max_rate))


def test_critic_takes_the_action_at_its_second_hidden_layer():
    critic = DDPGCritic(PARAMS)
    assert (critic.first.in_features, critic.first.out_features) == (5, 400)
    assert (critic.second.in_features, critic.second.out_features) == (401, 300)
    assert float(critic.head.weight.abs().max()) <= 3e-4
    s = states(8)
    a0, a1 = torch.zeros(8, 1), torch.full((8, 1), PARAMS.max_rate)
    assert critic(s, a0).shape == (8, 1)
    assert not torch.allclose(critic(s, a0), critic(s, a1))


def test_a_layer_normed_critic_standardises_each_hidden_pre_activation_before_its_relu():
    """With ``norm="layer"`` each hidden layer's pre-activation is standardised over its units
    (mean 0, variance 1, eps 1e-5), then scaled and shifted by its gain and bias, then ReLU'd:
    computed here by hand from the critic's own linear layers."""
    critic = DDPGCritic(PARAMS, features="gate", norm="layer")
    with torch.no_grad():
        for norm in (critic.first_norm, critic.second_norm):  # gains and biases not 1 and 0
            norm.weight.uniform_(0.5, 1.5)
            norm.bias.uniform_(-0.5, 0.5)
    s = states(16)
    a = torch.linspace(-PARAMS.max_rate, PARAMS.max_rate, 16).unsqueeze(-1)

    def standardised(z, norm):
        mean = z.mean(-1, keepdim=True)
        var = ((z - mean) ** 2).mean(-1, keepdim=True)
        return (z - mean) / torch.sqrt(var + 1e-5) * norm.weight + norm.bias

    with torch.no_grad():
        z1 = critic.features(s) @ critic.first.weight.T + critic.first.bias
        h1 = torch.relu(standardised(z1, critic.first_norm))
        z2 = torch.cat((h1, a / PARAMS.max_rate), -1) @ critic.second.weight.T + critic.second.bias
        h2 = torch.relu(standardised(z2, critic.second_norm))
        expected = h2 @ critic.head.weight.T + critic.head.bias
        torch.testing.assert_close(critic(s, a), expected, atol=1e-6, rtol=1e-5)
    # The paper's critic has no norm layers, and its parameter names are unchanged.
    plain = DDPGCritic(PARAMS)
    assert not any(isinstance(m, torch.nn.LayerNorm) for m in plain.modules())
    assert sorted(dict(plain.named_parameters())) == [
        "first.bias", "first.weight", "head.bias", "head.weight", "second.bias", "second.weight"]
    with pytest.raises(ValueError, match="batch"):
        DDPGCritic(PARAMS, norm="batch")


def test_naf_heads_are_initialised_small():
    net = NAFNetwork(PARAMS)
    for head in (net.value_head, net.mu_head, net.log_diag_head):
        assert float(head.weight.abs().max()) <= 3e-4


@pytest.mark.parametrize("kind", ["state", "gate"])
def test_features_are_normalised_and_continuous_across_the_heading_wrap(kind):
    feats = StateFeatures(PARAMS, kind)
    f = feats(states(256))
    assert f.shape == (256, feats.out_features)
    assert float(f.abs().max()) <= 1.5
    a = feats(torch.tensor([[500.0, 500.0, math.pi - 1e-6, 0.0]]))
    b = feats(torch.tensor([[500.0, 500.0, -math.pi, 0.0]]))
    torch.testing.assert_close(a, b, atol=1e-5, rtol=0)


def test_cog_features_add_the_compensated_heading_error_under_a_current():
    """Gate due north of the ship, a 1 m/s current from the west, heading north: to track
    north the ship must head west of north by asin(1 / V) (V = 3 m/s), so the new columns are
    sin and cos of -asin(1/3); without a current "cog" is "gate" exactly."""
    current = ShipParams(current=CurrentParams(max_speed=2.0))
    state = torch.tensor([[900.0, 500.0, 0.0, 0.0, 1.0, 3.0]])  # ground velocity (1, 3)
    cog, gate = StateFeatures(current, "cog"), StateFeatures(current, "gate")
    out = cog(state)
    assert out.shape[-1] == cog.out_features == gate.out_features + 2
    torch.testing.assert_close(out[:, :-2], gate(state))
    angle = -math.asin(1.0 / 3.0)
    torch.testing.assert_close(out[0, -2:], torch.tensor([math.sin(angle), math.cos(angle)]))
    paper = ShipParams()
    torch.testing.assert_close(StateFeatures(paper, "cog")(state[:, :4]),
                               StateFeatures(paper, "gate")(state[:, :4]))
    scripted = torch.jit.script(NAFPolicy(NAFNetwork(current, features="cog")))
    assert scripted(state).shape == (1, 1)


def test_bad_feature_kind_is_refused():
    with pytest.raises(ValueError, match="features='polar' is invalid"):
        StateFeatures(PARAMS, "polar")


@pytest.mark.parametrize("policy", [DDPGActor(PARAMS), NAFPolicy(NAFNetwork(PARAMS))])
def test_exported_policy_follows_the_contract(tmp_path, policy):
    path = export_policy(policy, PARAMS.max_rate, tmp_path / "policy.pt")
    loaded = torch.jit.load(str(path))
    for shape in [(4,), (7, 4), (2, 3, 4)]:
        x = states(math.prod(shape[:-1])).reshape(shape)
        out = loaded(x)
        assert out.shape == (*shape[:-1], 1) and out.dtype == torch.float32
        torch.testing.assert_close(out, policy(x).clamp(-PARAMS.max_rate, PARAMS.max_rate))
    assert bool((loaded(states(100) * 10).abs() <= PARAMS.max_rate).all())
    with pytest.raises(Exception, match="expected an observation"):
        loaded(torch.zeros(3, 5))
    assert not (tmp_path / "policy.pt.tmp").exists()


@pytest.mark.parametrize(("algo", "lrs"), [
    (DDPGConfig, [1e-4, 1e-3]), (NAFConfig, [1e-3]), (TD3Config, [1e-4, 1e-3]),
    (SACConfig, [3e-4, 3e-4, 3e-4]),
])
def test_optimiser_groups_hold_every_trainable_parameter_with_its_learning_rate(algo, lrs):
    cfg = OmegaConf.merge(OmegaConf.structured(ShipRLConfig), {"algo": OmegaConf.structured(algo)})
    learner = make_learner(cfg, PARAMS)
    groups = learner.param_groups()
    grouped = [id(p) for g in groups for p in g["params"]]
    trainable = {id(p) for p in learner.loss.parameters() if p.requires_grad}
    assert len(grouped) == len(set(grouped)) and set(grouped) == trainable
    assert [g["lr"] for g in groups] == lrs
    # One optimiser step on the loss changes the greedy policy the collector and export use.
    optimizer = torch.optim.Adam(groups)
    from tests.test_naf import batch

    before = learner.greedy(states(16)).detach().clone()
    for _ in range(3):
        out = learner.loss(batch(64))
        sum(v for k, v in out.items() if k.startswith("loss")).backward()
        optimizer.step()
        optimizer.zero_grad()
    assert not torch.allclose(learner.greedy(states(16)), before)


def test_ddpg_targets_mask_terminal_states_and_bootstrap_truncated_ones():
    from tests.test_naf import batch

    cfg = OmegaConf.merge(OmegaConf.structured(ShipRLConfig),
                          {"algo": OmegaConf.structured(DDPGConfig)})
    loss = make_learner(cfg, PARAMS).loss
    terminal = loss.value_estimator.value_estimate(
        batch(16, terminated=True), target_params=loss._cached_target_params)
    torch.testing.assert_close(terminal, torch.ones(16, 1))
    data = batch(16, truncated=True)
    truncated = loss.value_estimator.value_estimate(data, target_params=loss._cached_target_params)
    assert not torch.allclose(truncated, torch.ones(16, 1))  # 1 + gamma * Q'(s', mu'(s'))


def test_wall_features_add_the_nearness_of_each_wall():
    """A ship 25 m from the west wall and 100 m from the south one (field 1000 m): the four
    new columns are exp(-d / 50) of its distances to the west, east, south and north walls,
    after the "gate" features unchanged; the scripted policy takes them too."""
    state = torch.tensor([[25.0, 100.0, 0.3, 0.01]])
    wall, gate = StateFeatures(PARAMS, "wall"), StateFeatures(PARAMS, "gate")
    out = wall(state)
    assert out.shape[-1] == wall.out_features == gate.out_features + 4
    torch.testing.assert_close(out[:, :-4], gate(state))
    expected = [math.exp(-d / 50.0) for d in (25.0, 975.0, 100.0, 900.0)]
    torch.testing.assert_close(out[0, -4:], torch.tensor(expected))
    scripted = torch.jit.script(NAFPolicy(NAFNetwork(PARAMS, features="wall")))
    assert scripted(state).shape == (1, 1)
