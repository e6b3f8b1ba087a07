"""The NAF network's algebra and NAFLoss's targets, gradients and target parameters."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.objectives import SoftUpdate

from shiprl.envs import ShipParams
from shiprl.models import NAFNetwork, NAFQValue, advantage_quadratic
from shiprl.objectives import NAFLoss
from shiprl.training.hooks import GuardedOptimizationStepper, NonFiniteLossError

PARAMS = ShipParams()
GAMMA = 0.99


def make_loss(seed: int = 0, mu_squash: str = "tanh", **kwargs) -> tuple[NAFNetwork, NAFLoss]:
    torch.manual_seed(seed)
    # larger heads than the paper's, to be visible
    net = NAFNetwork(PARAMS, final_init=0.3, mu_squash=mu_squash)
    q = TensorDictModule(NAFQValue(net), in_keys=["observation", "action"],
                         out_keys=["state_action_value", "state_value", "loc", "loc_preact"])
    loss = NAFLoss(q, **kwargs)
    loss.make_value_estimator(gamma=GAMMA)
    return net, loss


def random_states(n: int, seed: int = 1) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    u = torch.rand(n, 4, generator=g)
    return u * torch.tensor([1000, 1000, 2 * math.pi, 2 * PARAMS.max_rate]) - torch.tensor(
        [0, 0, math.pi, PARAMS.max_rate])


def batch(n: int, terminated=False, truncated=False, reward=1.0) -> TensorDict:
    term = torch.full((n, 1), terminated)
    trunc = torch.full((n, 1), truncated)
    return TensorDict({
        "observation": random_states(n, 1),
        "action": (torch.rand(n, 1) * 2 - 1) * PARAMS.max_rate,
        ("next", "observation"): random_states(n, 2),
        ("next", "reward"): torch.full((n, 1), reward),
        ("next", "terminated"): term,
        ("next", "truncated"): trunc,
        ("next", "done"): term | trunc,
    }, [n])


def test_precision_matrix_is_positive_definite():
    torch.manual_seed(0)
    n = 3
    raw = torch.randn(64, n, n)
    lower = torch.tril(raw, -1) + torch.diag_embed(torch.exp(raw.diagonal(dim1=-2, dim2=-1)))
    precision = lower @ lower.transpose(-1, -2)
    assert bool((torch.linalg.eigvalsh(precision) > 0).all())
    diff = torch.randn(64, n)
    expected = torch.einsum("bi,bij,bj->b", diff, precision, diff).unsqueeze(-1)
    torch.testing.assert_close(advantage_quadratic(diff, lower), expected)
    assert bool((advantage_quadratic(diff, lower) >= 0).all())


def test_q_is_maximised_at_mu_and_equals_v_there():
    net, _ = make_loss()
    states = random_states(128)
    value, mu, _ = net.heads(states)
    q_at_mu, v, _, _, _ = net(states, mu * PARAMS.max_rate)
    torch.testing.assert_close(q_at_mu, value)
    for scale in (0.1, 0.5, 1.0):
        other = (mu + scale * (torch.rand_like(mu) * 2 - 1)).clamp(-1, 1) * PARAMS.max_rate
        q_other = net(states, other)[0]
        assert bool((q_other <= v + 1e-6).all())


def test_gradient_reaches_every_head():
    net, loss = make_loss()
    loss(batch(32))["loss_value"].backward()
    for name, p in loss.q_network_params.items(True, True):
        assert p.grad is not None and float(p.grad.abs().sum()) > 0, name


def test_target_masks_terminal_states_and_bootstraps_truncated_ones():
    net, loss = make_loss()
    data = batch(16, terminated=True)
    loss(data)
    target_terminal = loss.value_estimator.value_estimate(
        data, target_params=loss.target_q_network_params)
    torch.testing.assert_close(target_terminal, torch.ones(16, 1))
    data = batch(16, truncated=True)
    target_truncated = loss.value_estimator.value_estimate(
        data, target_params=loss.target_q_network_params)
    with torch.no_grad():
        v_next = net.heads(data["next", "observation"])[0]
    torch.testing.assert_close(target_truncated, 1.0 + GAMMA * v_next)


def test_hand_computed_case_matches():
    net, loss = make_loss()
    with torch.no_grad():
        for head, bias in ((net.value_head, 2.0), (net.mu_head, 0.5), (net.log_diag_head, 0.3)):
            head.weight.zero_()
            head.bias.fill_(bias)
    # Targets are copies taken at construction: make them equal to the edited network.
    loss.target_q_network_params.update_(loss.q_network_params.detach())
    data = batch(4, reward=0.25)
    out = loss(data)
    a = data["action"].squeeze(-1).double() / PARAMS.max_rate
    mu, precision = math.tanh(0.5), math.exp(2 * 0.3)
    q = 2.0 - 0.5 * precision * (a - mu) ** 2
    target = 0.25 + GAMMA * 2.0
    expected = ((q - target) ** 2).mean()
    assert float(out["loss_value"]) == pytest.approx(float(expected), rel=1e-6, abs=1e-6)
    assert float(out["target_value"]) == pytest.approx(target, rel=1e-6)


def test_mu_bound_penalises_the_pre_activation_beyond_the_bound_only():
    net, loss = make_loss(mu_bound=3.0, mu_bound_coef=2.0)
    with torch.no_grad():
        net.mu_head.weight.zero_()
        net.mu_head.bias.fill_(4.5)  # every state: pre-activation 4.5, 1.5 beyond the bound
    out = loss(batch(8))
    assert float(out["loss_mu_bound"]) == pytest.approx(2.0 * 1.5 ** 2, rel=1e-6)
    with torch.no_grad():
        net.mu_head.bias.fill_(-2.9)  # inside the bound: no penalty
    assert float(loss(batch(8))["loss_mu_bound"]) == 0.0
    assert "loss_mu_bound" not in make_loss()[1](batch(8)).keys()  # off by default


@pytest.mark.parametrize("mu_bound", [None, 3.0])
def test_a_saturated_mu_recovers_only_with_the_bound(mu_bound):
    """mu stuck at +1 (pre-activation 10) while every replayed action is -1: without the
    bound tanh's gradient (about 8e-9) leaves it there; with it, the pre-activation comes
    back to where tanh has a gradient again."""
    net, loss = make_loss(mu_bound=mu_bound)
    with torch.no_grad():
        net.mu_head.weight.zero_()
        net.mu_head.bias.fill_(10.0)
    optimizer = torch.optim.Adam(loss.q_network_params.values(True, True), lr=1e-2)
    data = batch(64, reward=0.0)
    data["action"] = torch.full((64, 1), -PARAMS.max_rate)
    for _ in range(300):
        out = loss(data)
        sum(v for k, v in out.items() if k.startswith("loss")).backward()
        optimizer.step()
        optimizer.zero_grad()
    preact = net.raw_heads(data["observation"])[1]
    if mu_bound is None:
        assert float(preact.min()) > 9.9
    else:
        assert float(preact.max()) < 3.5


def _clip_net_with_mu_beyond_the_bound() -> NAFNetwork:
    """A ``clip`` network whose mu head lies beyond the rate bound in many states."""
    net, _ = make_loss(mu_squash="clip")
    with torch.no_grad():
        net.mu_head.weight.mul_(5.0)
    return net


def test_clip_gives_the_best_action_and_value_within_the_bound():
    """Checked against a brute-force search over 4001 actions in the bound: the greedy
    action is Q's argmax there and the state's value its maximum, also where mu is beyond
    the bound (where the unclipped V would overstate the value)."""
    net = _clip_net_with_mu_beyond_the_bound()
    states = random_states(64)
    with torch.no_grad():
        value, greedy, _ = net.heads(states)
        raw_v, mu_preact, _ = net.raw_heads(states)
        grid = torch.linspace(-1.0, 1.0, 4001)
        q = torch.stack([net(states, torch.full((64, 1), a * PARAMS.max_rate))[0]
                         for a in grid.tolist()], dim=-1).squeeze(1)  # [64, 4001]
    outside = mu_preact.abs().squeeze(-1) > 1.0
    assert 10 <= int(outside.sum()) <= 54  # both kinds of states are checked
    best = q.max(dim=-1)
    torch.testing.assert_close(value.squeeze(-1), best.values, rtol=1e-5, atol=1e-5)
    assert float((greedy.squeeze(-1) - grid[best.indices]).abs().max()) <= 5e-4
    assert bool((raw_v.squeeze(-1)[outside] > value.squeeze(-1)[outside] + 1e-4).all())
    q_greedy, v, action, _, _ = net(states, greedy * PARAMS.max_rate)
    torch.testing.assert_close(q_greedy, value)
    torch.testing.assert_close(v, value)
    torch.testing.assert_close(action, greedy * PARAMS.max_rate)


def test_the_clip_target_bootstraps_the_value_within_the_bound():
    """y = r + gamma max_{|a| <= 1} Q'(s', a), the maximum found by brute force."""
    net = _clip_net_with_mu_beyond_the_bound()
    q = TensorDictModule(NAFQValue(net), in_keys=["observation", "action"],
                         out_keys=["state_action_value", "state_value", "loc", "loc_preact"])
    loss = NAFLoss(q)
    loss.make_value_estimator(gamma=GAMMA)
    data = batch(32, truncated=True, reward=0.5)
    target = loss.value_estimator.value_estimate(
        data, target_params=loss.target_q_network_params).squeeze(-1)
    nxt = data["next", "observation"]
    with torch.no_grad():
        best = torch.stack([net(nxt, torch.full((32, 1), a * PARAMS.max_rate))[0]
                            for a in torch.linspace(-1, 1, 4001).tolist()], -1).amax(-1)
    torch.testing.assert_close(target, 0.5 + GAMMA * best.squeeze(-1), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("mu_squash", ["tanh", "clip"])
def test_only_clip_keeps_the_gradient_of_a_mu_far_beyond_the_bound(mu_squash):
    """mu's head at 10 and every replayed action at -1: tanh's gradient there is about
    8e-9 of the clip form's, whose gradient P (a - mu) does not vanish."""
    net, loss = make_loss(mu_squash=mu_squash)
    with torch.no_grad():
        net.mu_head.weight.zero_()
        net.mu_head.bias.fill_(10.0)
    data = batch(64, reward=0.0)
    data["action"] = torch.full((64, 1), -PARAMS.max_rate)
    loss(data)["loss_value"].backward()
    grad = float(loss.q_network_params["module", "net", "mu_head", "bias"].grad.abs())
    if mu_squash == "tanh":
        assert grad < 1e-6
    else:
        assert grad > 1e-2


def test_mu_squash_must_be_tanh_or_clip():
    with pytest.raises(ValueError, match="mu_squash='sigmoid' is invalid"):
        NAFNetwork(PARAMS, mu_squash="sigmoid")


@pytest.mark.parametrize("bad", [0.0, -1.0])
def test_mu_bound_must_be_positive(bad):
    with pytest.raises(ValueError, match="mu_bound"):
        make_loss(mu_bound=bad)


def test_soft_update_moves_targets_by_tau():
    net, loss = make_loss()
    updater = SoftUpdate(loss, tau=0.1)
    with torch.no_grad():
        net.value_head.bias.add_(1.0)
    before = loss.target_q_network_params["module", "net", "value_head", "bias"].clone()
    updater.step()
    after = loss.target_q_network_params["module", "net", "value_head", "bias"]
    torch.testing.assert_close(after, 0.9 * before + 0.1 * net.value_head.bias.detach())


def test_set_keys_renames_outputs():
    _, loss = make_loss()
    loss.set_keys(reward="cost")
    data = batch(8)
    data["next", "cost"] = data["next"].pop("reward")
    assert math.isfinite(float(loss(data)["loss_value"]))
    assert ("next", "cost") in loss.in_keys


def test_non_finite_loss_is_a_clear_error_naming_the_step():
    net, loss = make_loss()
    optimizer = torch.optim.Adam(loss.parameters())
    before = [p.detach().clone() for p in loss.q_network_params.values(True, True)]

    def nan_loss(batch, applied=None):
        out = loss(batch)
        out["loss_value"] = out["loss_value"] * float("nan")
        return out

    algorithm = SimpleNamespace(compute_losses=nan_loss, applied_losses=lambda step: None)
    trainer = SimpleNamespace(optimizer=optimizer, clip_grad_norm=True, clip_norm=1.0,
                              _optim_count=42, collected_frames=4096)
    with pytest.raises(NonFiniteLossError, match="optimisation step 42"):
        GuardedOptimizationStepper(algorithm).step(trainer, batch(8))
    for p, b in zip(loss.q_network_params.values(True, True), before, strict=True):
        torch.testing.assert_close(p.detach(), b)  # nothing was applied


@pytest.mark.parametrize("value_type", ["TD1", "TDLambda"])
def test_multi_step_estimators_are_refused_over_single_transition_replay(value_type):
    from torchrl.objectives.utils import ValueEstimators

    _, loss = make_loss()
    with pytest.raises(NotImplementedError, match="single-transition replay"):
        loss.make_value_estimator(getattr(ValueEstimators, value_type), gamma=GAMMA)


def test_an_exported_clip_policy_is_the_clipped_head_in_rad_per_s(tmp_path):
    """policy.pt of a ``clip`` NAF: clip(mu's head, -1, 1) * max_rate, loaded with torch
    alone, also in the states where the head is beyond the bound."""
    from shiprl.models import NAFPolicy
    from shiprl.training.export import export_policy

    net = _clip_net_with_mu_beyond_the_bound()
    path = export_policy(NAFPolicy(net), PARAMS.max_rate, tmp_path / "policy.pt")
    states = random_states(64)
    with torch.no_grad():
        head = net.raw_heads(states)[1]
    action = torch.jit.load(str(path))(states)
    assert int((head.abs() > 1).sum()) >= 10
    torch.testing.assert_close(action, head.clamp(-1, 1) * PARAMS.max_rate)
