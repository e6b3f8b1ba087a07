"""The fast update path: fused DDPG losses, UpdateStep (eager and compiled), the foreach soft
update, the compile options. No timing is asserted here (see ``make bench``)."""

from __future__ import annotations

import copy

import pytest
import torch
from torchrl.objectives import SoftUpdate

from shiprl.algorithms import ALGORITHMS
from shiprl.algorithms.fused import (
    FusedDDPGLosses,
    FusedNAFLosses,
    FusedSACLosses,
    FusedTD3Losses,
)
from shiprl.configs import compose_config
from shiprl.envs import ShipSteeringEnv
from shiprl.training.compile import CompileOptions, ForeachSoftUpdate, UpdateStep, adam_kind
from shiprl.training.hooks import NonFiniteLossError
from shiprl.validation import ship_params


def _setup(algo: str, seed: int = 0):
    # DDPG's actor bound (on by default) adds a loss of its own, which TorchRL's losses
    # compared with here do not have
    cfg = compose_config([f"algo={algo}"] + (["algo.actor_bound=null"] if algo == "ddpg" else []))
    params = ship_params(cfg)
    torch.manual_seed(seed)
    learner = ALGORITHMS[algo](cfg.algo, cfg.exploration, params)
    env = ShipSteeringEnv(num_ships=64, init="random", params=params, seed=seed)
    batch = env.rollout(4, break_when_any_done=False).reshape(-1)  # 256 transitions
    return cfg, learner, batch


def _params(learner):
    return [p for g in learner.param_groups() for p in g["params"]]


@pytest.mark.parametrize(("algo", "kind"), [("ddpg", FusedDDPGLosses),
                                           ("td3", FusedTD3Losses),
                                           ("sac", FusedSACLosses)])
def test_fused_losses_match_torchrl_values_and_gradients(algo, kind):
    _, learner, batch = _setup(algo)
    learner.compute_losses(batch.clone())
    assert type(learner._fused) is kind
    params = _params(learner)
    torch.manual_seed(1)  # TD3's target smoothing noise, SAC's sampled actions
    reference = learner.loss(batch.clone())
    sum(v for k, v in reference.items() if k.startswith("loss")).backward()
    expected = [p.grad.clone() for p in params]
    for p in params:
        p.grad = None
    torch.manual_seed(1)
    fused = learner.compute_losses(batch.clone())
    sum(v for k, v in fused.items() if k.startswith("loss")).backward()
    assert set(fused.keys()) == set(reference.keys())
    for key in reference.keys():
        torch.testing.assert_close(fused[key], reference[key], rtol=1e-5, atol=1e-6)
    for p, grad in zip(params, expected, strict=True):
        torch.testing.assert_close(p.grad, grad, rtol=1e-4, atol=1e-7)


@pytest.mark.parametrize("algo", ["ddpg", "td3", "sac"])
def test_the_actor_bound_from_the_fused_actor_pass_is_the_separate_one(algo):
    """With the fused losses the actor bound takes the pre-tanh output of their actor pass
    instead of a pass of its own: the same loss and gradients."""
    cfg = compose_config([f"algo={algo}", "algo.actor_bound=1e-4"])  # almost every state
    _, _, batch = _setup(algo)
    torch.manual_seed(0)
    learner = ALGORITHMS[algo](cfg.algo, cfg.exploration, ship_params(cfg))
    params = _params(learner)
    torch.manual_seed(1)
    fused = learner.compute_losses(batch.clone())
    assert learner._fused is not None and "actor_preactivation" not in fused.keys()
    fused["loss_actor_bound"].backward()
    expected = float(fused["loss_actor_bound"].detach())
    grads = [p.grad.clone() if p.grad is not None else None for p in params]
    for p in params:
        p.grad = None
    pre = learner.greedy.preactivation(batch["observation"])
    separate = torch.relu(pre.abs() - 1e-4).pow(2).mean()  # the penalty, computed here
    separate.backward()
    assert expected == pytest.approx(float(separate), rel=1e-5) and expected > 0
    for p, grad in zip(params, grads, strict=True):
        if grad is None:
            assert p.grad is None or float(p.grad.abs().sum()) == 0
        else:
            torch.testing.assert_close(p.grad, grad, rtol=1e-4, atol=1e-8)


def test_fused_ddpg_losses_bootstrap_only_non_terminal_states():
    _, learner, batch = _setup("ddpg")
    batch[("next", "terminated")][:128] = True
    reference = learner.loss(batch.clone())
    fused = learner.compute_losses(batch.clone())
    torch.testing.assert_close(fused["target_value"], reference["target_value"])
    torch.testing.assert_close(fused["target_value"][:128],
                               batch[("next", "reward")][:128].squeeze(-1))


def test_fused_sac_losses_bootstrap_only_non_terminal_states():
    _, learner, batch = _setup("sac")
    batch[("next", "terminated")][:128] = True
    torch.manual_seed(2)
    reference = learner.loss(batch.clone())
    torch.manual_seed(2)
    fused = learner.compute_losses(batch.clone())
    for key in ("loss_qvalue", "loss_actor", "loss_alpha"):
        torch.testing.assert_close(fused[key], reference[key], rtol=1e-5, atol=1e-6)
    # with every next state terminal the target is the reward alone: the critics' loss is
    # the sum over both critics of their mean squared error to the reward
    batch[("next", "terminated")][:] = True
    fused = learner.compute_losses(batch.clone())
    reward = batch[("next", "reward")].squeeze(-1)
    expected = 0.0
    with torch.no_grad():
        for i in range(2):
            with learner.loss.qvalue_network_params[i]["module"].to_module(learner.critic_net):
                q = learner.critic_net(batch["observation"], batch["action"]).squeeze(-1)
            expected = expected + (q - reward).pow(2).mean()
    torch.testing.assert_close(fused["loss_qvalue"].detach(), expected, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize(("task", "mu_squash"), [("gate", "tanh"), ("current", "tanh"),
                                                 ("slalom", "tanh"), ("gate", "clip")])
def test_fused_naf_losses_are_naf_loss_bit_for_bit(task, mu_squash):
    """The same values and gradients as NAFLoss exactly (not within a tolerance), with the
    mu bound active, terminal and non-terminal next states, actions away from mu and targets
    that differ from the parameters: so a NAF run is the run NAFLoss would have made."""
    cfg = compose_config(["algo=naf", f"task={task}", "algo.mu_bound=1e-6",
                          f"algo.mu_squash={mu_squash}"])
    params = ship_params(cfg)
    torch.manual_seed(0)
    learner = ALGORITHMS["naf"](cfg.algo, cfg.exploration, params)
    env = ShipSteeringEnv(num_ships=64, init="random", params=params, seed=0)
    batch = env.rollout(4, break_when_any_done=False).reshape(-1)
    batch["action"] = (torch.rand_like(batch["action"]) - 0.5) * params.max_rate
    batch[("next", "terminated")][:100] = True
    with torch.no_grad():
        for target in learner.loss.target_q_network_params.values(True, True):
            target.add_(0.01 * torch.randn_like(target))
    weights = _params(learner)
    reference = learner.loss(batch.clone())
    sum(v for k, v in reference.items() if k.startswith("loss")).backward()
    expected = [p.grad.clone() for p in weights]
    for p in weights:
        p.grad = None
    fused = learner.compute_losses(batch.clone())
    assert type(learner._fused) is FusedNAFLosses
    sum(v for k, v in fused.items() if k.startswith("loss")).backward()
    assert set(fused.keys()) == set(reference.keys())
    assert float(reference["loss_mu_bound"]) > 0
    for key in reference.keys():
        assert torch.equal(fused[key], reference[key]), key
    for p, grad in zip(weights, expected, strict=True):
        assert torch.equal(p.grad, grad)


@pytest.mark.parametrize("mu_squash", ["tanh", "clip"])
def test_fused_naf_target_is_the_reward_at_terminal_states(mu_squash):
    """y = r where the next state is terminal, r + gamma V'(s') elsewhere, V' from the
    target parameters: computed here with NAFNetwork itself (tanh) or as the largest Q' over
    actions within the bound (clip, a brute-force search, the target's mu head scaled so that
    it lies beyond the bound in many states)."""
    cfg = compose_config(["algo=naf", f"algo.mu_squash={mu_squash}"])
    _, _, batch = _setup("naf")
    torch.manual_seed(0)
    learner = ALGORITHMS["naf"](cfg.algo, cfg.exploration, ship_params(cfg))
    batch[("next", "terminated")][:128] = True
    with torch.no_grad():
        for target in learner.loss.target_q_network_params.values(True, True):
            target.mul_(2.0)
        if mu_squash == "clip":
            for name in ("weight", "bias"):
                learner.loss.target_q_network_params["module", "net", "mu_head", name].mul_(
                    1000.0)
    fused = learner.compute_losses(batch.clone())
    reward = batch[("next", "reward")].squeeze(-1)
    nxt = batch[("next", "observation")]
    with torch.no_grad(), learner.loss.target_q_network_params.to_module(
            learner.loss.q_network):
        if mu_squash == "tanh":
            next_value = learner.net.heads(nxt)[0].squeeze(-1)
        else:
            mu_preact = learner.net.raw_heads(nxt)[1]
            assert 20 <= int((mu_preact.abs() > 1).sum()) <= 236
            grid = torch.linspace(-1, 1, 4001) * learner.net.max_rate
            next_value = torch.stack([learner.net(nxt, torch.full_like(mu_preact, a))[0]
                                      for a in grid.tolist()], -1).amax(-1).squeeze(-1)
    expected = torch.cat((reward[:128], reward[128:] + 0.99 * next_value[128:]))
    assert float(next_value.abs().max()) > 0
    torch.testing.assert_close(fused["target_value"], expected.mean())


@pytest.mark.parametrize("algo", ["ddpg", "td3", "sac", "naf"])
def test_fused_loss_false_keeps_the_torchrl_loss(algo):
    cfg = compose_config([f"algo={algo}", "algo.fused_loss=false"])
    learner = ALGORITHMS[algo](cfg.algo, cfg.exploration, ship_params(cfg))
    _, _, batch = _setup(algo)
    learner.compute_losses(batch)
    assert learner.__dict__.get("_fused") is None


def test_foreach_soft_update_matches_torchrl_soft_update():
    _, learner, _ = _setup("ddpg")
    ref_loss = copy.deepcopy(learner.loss)
    ours, theirs = SoftUpdate(learner.loss, tau=0.1), SoftUpdate(ref_loss, tau=0.1)
    fast = ForeachSoftUpdate(ours)
    with torch.no_grad():
        for loss in (learner.loss, ref_loss):
            for p in loss.parameters():
                p.add_(1.0)
    fast.step()
    theirs.step()
    for a, b in zip(learner.loss.target_value_network_params.values(True, True),
                    ref_loss.target_value_network_params.values(True, True), strict=True):
        torch.testing.assert_close(a, b)


def _update_step(cfg, learner, compile_cfg=None, fused: bool = True):
    optimizer = torch.optim.Adam(learner.param_groups(), eps=1e-8, fused=fused)
    return UpdateStep(learner, optimizer, SoftUpdate(learner.loss, tau=cfg.algo.tau),
                      cfg.algo.clip_grad_norm, compile_cfg), optimizer


@pytest.mark.parametrize("algo", ["ddpg", "td3", "naf", "sac"])
def test_update_step_equals_the_eager_loop(algo):
    """UpdateStep (the learner's losses, DDPG's fused, backward, foreach soft update) gives the
    losses and parameters of the loop the pipeline ran before (TorchRL's losses and
    SoftUpdate), with the same Adam (fused Adam rounds differently)."""
    cfg, learner, batch = _setup(algo)
    twin = copy.deepcopy(learner)
    twin._fused = None
    step, _ = _update_step(cfg, learner, fused=False)
    optimizer = torch.optim.Adam(twin.param_groups(), eps=1e-8)
    soft = SoftUpdate(twin.loss, tau=cfg.algo.tau)
    for i in range(1, 5):
        torch.manual_seed(i)
        losses = step(batch, i)
        torch.manual_seed(i)
        reference = twin.loss(batch.clone())
        applied = twin.applied_losses(i)
        sum(v for k, v in reference.items()
            if k.startswith("loss") and (applied is None or k in applied)).backward()
        if cfg.algo.clip_grad_norm is not None:
            torch.nn.utils.clip_grad_norm_(_params(twin), cfg.algo.clip_grad_norm)
        optimizer.step()
        optimizer.zero_grad()
        if twin.updates_targets(i):
            soft.step()
        for key in reference.keys():
            if key.startswith("loss") and (applied is None or key in applied):
                torch.testing.assert_close(losses[key], reference[key].detach(),
                                           rtol=1e-4, atol=1e-6)
        # a critic-only step of TD3 leaves the actor's pass out (its terms too)
        skipped = set(reference.keys()) - set(losses.keys())
        assert skipped == ({"loss_actor", "state_action_value_actor"} if applied is not None
                           else set()), (algo, i)
        assert torch.isfinite(losses["grad_norm"])
    for a, b in zip(learner.loss.state_dict().values(), twin.loss.state_dict().values(),
                    strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)


def test_update_step_refuses_a_non_finite_step_before_applying_it():
    cfg, learner, batch = _setup("ddpg")
    step, _ = _update_step(cfg, learner)
    before = {k: v.clone() for k, v in learner.loss.state_dict().items()}
    batch[("next", "reward")][0] = float("nan")
    with pytest.raises(NonFiniteLossError, match="loss_value=nan at optimisation step 3"):
        step(batch, 3, "(frame 10)")
    for key, value in learner.loss.state_dict().items():
        torch.testing.assert_close(value, before[key], equal_nan=True)
    assert all(p.grad is None for p in _params(learner))


def test_compile_options():
    assert CompileOptions.from_config(None) == CompileOptions()
    assert CompileOptions.from_config({"enabled": True}).enabled
    with pytest.raises(ValueError, match="unknown keys"):
        CompileOptions.from_config({"enable": True})
    with pytest.raises(ValueError, match="compile.mode='fast' is invalid"):
        CompileOptions(mode="fast")
    with pytest.raises(ValueError, match="cudagraphs=true is invalid on device cpu"):
        CompileOptions(cudagraphs=True).check_device("cpu")
    # checked on a CUDA device's name, which needs no GPU to parse
    with pytest.raises(ValueError, match="cudagraphs=true is invalid with compile.enabled=false"):
        CompileOptions(cudagraphs=True).check_device("cuda")
    CompileOptions(enabled=True, cudagraphs=True).check_device("cuda:1")
    cfg, learner, _ = _setup("ddpg")
    with pytest.raises(ValueError, match="CUDA graphs need a CUDA device"):
        _update_step(cfg, learner, {"cudagraphs": True})


@pytest.mark.parametrize(("options", "device", "marks"), [
    ({"enabled": True, "mode": "reduce-overhead"}, "cuda", True),
    ({"enabled": True, "mode": "max-autotune"}, "cuda:0", True),
    ({"enabled": True, "mode": "max-autotune-no-cudagraphs"}, "cuda", False),
    ({"enabled": True, "mode": None}, "cuda", False),
    ({"enabled": False, "mode": "reduce-overhead"}, "cuda", False),
    ({"enabled": True, "mode": "reduce-overhead"}, "cpu", False),
])
def test_only_torch_compiles_own_cuda_graphs_mark_each_update(options, device, marks):
    """torch.compile records CUDA graphs in reduce-overhead and max-autotune on a GPU, and
    only there must each update mark a new step (its outputs are overwritten otherwise)."""
    assert CompileOptions(**options).marks_steps(torch.device(device)) is marks


@pytest.mark.parametrize("algo", ["ddpg", "td3"])
def test_under_cuda_graphs_each_adam_step_follows_one_forward_backward_only(algo, monkeypatch):
    """A recorded Adam step reads the gradients in the memory pool of the forward-backward
    graph recorded before it: one Adam-step graph after two forward-backward graphs (DDPG's
    every-term first step of a batch, TD3's critic-only steps) would read the wrong pool.
    The graphs are replaced by a log of which function each call ran (no GPU needed)."""
    cfg, learner, batch = _setup(algo)
    step, _ = _update_step(cfg, learner)
    step.options = CompileOptions(enabled=True, cudagraphs=True)  # as on a GPU
    made, calls = {}, []

    def wrap(fn):
        made[fn] = len(made)
        return lambda *args: (calls.append(made[fn]), fn(*args))[1]

    monkeypatch.setattr(step, "_wrap", wrap)
    for optim_step in range(6):
        step(batch, optim_step, every_term=optim_step % 3 == 0)
    follows: dict[int, set] = {}
    for before, after in zip(calls[::2], calls[1::2], strict=True):
        follows.setdefault(after, set()).add(before)
    graphs = len(step._forward_backward)  # several forward-backward graphs, as on a GPU
    assert (graphs == 2) if algo == "ddpg" else (graphs >= 3)
    assert all(len(before) == 1 for before in follows.values()), follows


def test_adam_kind():
    w = [torch.nn.Parameter(torch.zeros(2))]
    assert adam_kind(torch.optim.Adam(w)) == "for-loop"
    assert adam_kind(torch.optim.Adam(w, foreach=True)) == "foreach"
    assert adam_kind(torch.optim.Adam(w, fused=True)) == "fused"


@pytest.mark.slow
def test_compiled_update_gives_the_eager_losses():
    """torch.compile of the whole update (losses, backward, Adam, soft update): the same
    losses and parameters as the eager UpdateStep on a fixed batch, over steps that apply
    the update (so the compiled optimiser and soft update are checked too)."""
    cfg, learner, batch = _setup("ddpg")
    twin = copy.deepcopy(learner)
    compiled, _ = _update_step(cfg, learner, {"enabled": True})
    eager, _ = _update_step(cfg, twin)
    for i in range(1, 4):
        got, want = compiled(batch, i), eager(batch, i)
        for key in ("loss_actor", "loss_value", "grad_norm"):
            torch.testing.assert_close(got[key], want[key], rtol=1e-4, atol=1e-6)
    for a, b in zip(learner.loss.state_dict().values(), twin.loss.state_dict().values(),
                    strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)


def test_compile_policy_is_the_policy_itself_unless_enabled():
    _, learner, _ = _setup("ddpg")
    policy = learner.collector_policy
    from shiprl.training.compile import compile_policy

    assert compile_policy(policy, None) is policy
    assert compile_policy(policy, {"enabled": True, "policy": False}) is policy


@pytest.mark.slow
def test_compiled_collector_policy_gives_the_eager_actions():
    """The OU-noisy DDPG policy, compiled: the same actions from the same seed."""
    from shiprl.training.compile import compile_policy

    _, learner, batch = _setup("ddpg")
    td = batch[:16].select("observation").clone()
    td["is_init"] = torch.ones(16, 1, dtype=torch.bool)  # the collector's InitTracker key
    compiled = compile_policy(learner.collector_policy, {"enabled": True})
    torch.manual_seed(0)
    want = learner.collector_policy(td.clone())["action"]
    torch.manual_seed(0)
    # inductor draws its own random numbers unless told to fall back to torch's
    with torch._inductor.config.patch(fallback_random=True):
        got = compiled(td.clone())["action"]
    torch.testing.assert_close(got, want)


def test_loading_a_state_dict_reaches_the_gathered_tensors():
    """The fused losses and the foreach soft update gather the loss's tensors once; loading
    a checkpoint (in place) must reach them."""
    _, learner, batch = _setup("ddpg")
    learner.compute_losses(batch)
    soft = ForeachSoftUpdate(SoftUpdate(learner.loss, tau=0.1))
    _, other, _ = _setup("ddpg", seed=5)
    learner.loss.load_state_dict(other.loss.state_dict())
    torch.testing.assert_close(learner._fused.critic[0],
                               other.loss.value_network_params["module", "first", "weight"])
    sources = [t.clone() for t in soft.sources]
    targets = [t.clone() for t in soft.targets]
    soft.step()
    for t, before, s in zip(soft.targets, targets, sources, strict=True):
        torch.testing.assert_close(t, before + 0.1 * (s - before))
    torch.testing.assert_close(learner.compute_losses(batch)["loss_value"],
                               other.compute_losses(batch)["loss_value"])
