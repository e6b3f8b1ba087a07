"""collector.n_steps: the stored n-step transitions, computed by hand here, and the targets
the losses build from them."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from shiprl.training.n_step import n_step_transitions
from tests.test_train_cli import read_rows, train

GAMMA = 0.5


def _episode_batch() -> TensorDict:
    """One ship, 7 steps: observations 0..6 (the next ones 1..7), rewards 1, 2, ..., 7; the
    episode terminates at step 2 (into observation 3) and is truncated at step 5 (into 6)."""
    t = 7
    terminated = torch.zeros(1, t, 1, dtype=torch.bool)
    truncated = torch.zeros(1, t, 1, dtype=torch.bool)
    terminated[0, 2] = True
    truncated[0, 5] = True
    return TensorDict({
        "observation": torch.arange(t, dtype=torch.float32).view(1, t, 1),
        "action": torch.zeros(1, t, 1),
        "next": TensorDict({
            "observation": torch.arange(1, t + 1, dtype=torch.float32).view(1, t, 1),
            "reward": torch.arange(1, t + 1, dtype=torch.float32).view(1, t, 1),
            "terminated": terminated, "truncated": truncated,
            "done": terminated | truncated,
        }, batch_size=[1, t]),
    }, batch_size=[1, t])


def test_three_step_transitions_stop_at_the_episode_and_batch_ends():
    batch = _episode_batch()
    before = batch.clone()
    out = n_step_transitions(batch, 3, GAMMA)
    # by hand: from step t the window runs to min(t + 2, the episode's last step, 6)
    #   t=0: r 1 + .5*2 + .25*3 = 2.75, next obs 3 (terminal), 3 steps, terminated
    #   t=1: 2 + .5*3 = 3.5, obs 3, 2 steps, terminated; t=2: 3, obs 3, 1 step, terminated
    #   t=3: 4 + .5*5 + .25*6 = 8.0, obs 6 (truncated there), 3 steps, not terminated
    #   t=4: 5 + .5*6 = 8.0, obs 6, 2 steps, truncated; t=5: 6, obs 6, 1 step, truncated
    #   t=6: 7, obs 7, 1 step (the batch ends)
    assert out["next", "reward"].view(-1).tolist() == [2.75, 3.5, 3.0, 8.0, 8.0, 6.0, 7.0]
    assert out["next", "observation"].view(-1).tolist() == [3, 3, 3, 6, 6, 6, 7]
    assert out["steps_to_next_obs"].view(-1).tolist() == [3, 2, 1, 3, 2, 1, 1]
    assert out["next", "terminated"].view(-1).tolist() == [True, True, True, False, False,
                                                           False, False]
    assert out["next", "truncated"].view(-1).tolist() == [False, False, False, True, True,
                                                          True, False]
    assert out["next", "done"].view(-1).tolist() == [True] * 6 + [False]
    assert out["observation"].view(-1).tolist() == list(range(7))  # the start stays
    assert (batch == before).all()  # the hooks' batch is untouched
    assert n_step_transitions(batch, 1, GAMMA) is batch


def _n_step_batch(algo: str):
    """A rollout batch of 256 transitions as 1-, 2- and 3-step ones, a fifth terminal, and
    the learner with its target critics' output raised by 20."""
    from tests.test_compile import _setup

    _, learner, batch = _setup(algo)
    with torch.no_grad():  # next values of about 20, so that their discount shows
        for name, tensor in learner.loss.named_buffers():
            if (name.startswith("target_") and "actor" not in name
                    and name.endswith((".head.bias", ".value_head.bias"))):
                tensor.add_(20.0)
    g = torch.Generator().manual_seed(3)
    batch["steps_to_next_obs"] = torch.randint(1, 4, (batch.numel(), 1), generator=g)
    batch["next", "terminated"] = torch.rand(batch.numel(), 1, generator=g) < 0.2
    return learner, batch


@pytest.mark.parametrize("algo", ["ddpg", "td3", "sac", "naf"])
def test_fused_and_torchrl_losses_agree_on_n_step_transitions(algo):
    """TorchRL's losses discount by gamma ** steps_to_next_obs in their TD(0) estimator; the
    fused losses must too (they are what the trainer runs)."""
    learner, batch = _n_step_batch(algo)
    torch.manual_seed(1)  # TD3's smoothing noise, SAC's sampled actions
    reference = learner.loss(batch.clone())
    torch.manual_seed(1)
    fused = learner.compute_losses(batch.clone())
    assert learner._fused is not None
    for key in reference.keys():
        if key.startswith("loss"):
            torch.testing.assert_close(fused[key], reference[key], rtol=1e-5, atol=1e-6)
    torch.manual_seed(1)  # and the steps matter: one step everywhere is another loss
    one_step = learner.compute_losses(batch.exclude("steps_to_next_obs"))
    critic = "loss_value" if "loss_value" in fused.keys() else "loss_qvalue"
    assert not torch.allclose(one_step[critic], fused[critic], rtol=1e-3)


@pytest.mark.parametrize("algo", ["ddpg", "td3"])
def test_the_bootstrapped_value_is_discounted_by_gamma_to_the_steps(algo):
    """y_k - r = gamma ** (k - 1) (y_1 - r) for every transition: the same next value,
    discounted once more per step (zero where the transition is terminal)."""
    learner, batch = _n_step_batch(algo)
    torch.manual_seed(1)
    k_steps = learner.compute_losses(batch.clone())["target_value"].detach()
    torch.manual_seed(1)
    one = learner.compute_losses(batch.exclude("steps_to_next_obs"))["target_value"].detach()
    reward = batch["next", "reward"].squeeze(-1)
    k = batch["steps_to_next_obs"].squeeze(-1).double()
    expected = (one - reward).double() * learner.cfg.gamma ** (k - 1)
    torch.testing.assert_close((k_steps - reward).double(), expected, rtol=1e-5, atol=1e-4)
    terminal = batch["next", "terminated"].squeeze(-1)
    assert terminal.any() and torch.equal(k_steps[terminal], reward[terminal])
    assert (k > 1).any() and not torch.allclose(k_steps[k > 1], one[k > 1])


def test_the_trainer_stores_each_batch_as_n_step_transitions(tmp_path):
    """What the replay hook writes from a collected batch: row for row the 3-step
    transitions of that batch, rebuilt here from its raw steps."""
    from shiprl.configs import compose_config
    from shiprl.training.trainer import build
    from tests.test_train_cli import TINY

    cfg = compose_config([*TINY, "env.params.max_steps=10", "collector.n_steps=3",
                          "eval.every_frames=0",
                          "trainer.early_stop.target_success=null"])
    graph = build(cfg, tmp_path / "run")
    hook = graph.trainer._modules["replay_buffer"]
    batch = next(iter(graph.trainer.collector))  # [ships, T]
    hook.extend(batch)
    stored = hook.replay_buffer[:]
    ships, steps = batch.batch_size
    assert len(stored) == ships * steps
    gamma = cfg.algo.gamma
    reward, done = batch["next", "reward"][..., 0], batch["next", "done"][..., 0]
    assert bool(done.any())  # episodes end inside the batch (10 steps each)
    for ship in range(ships):
        for t in range(steps):
            k, total = 0, 0.0
            while True:  # up to 3 steps, to the episode's end or the batch's
                total += gamma ** k * float(reward[ship, t + k])
                k += 1
                if k == 3 or bool(done[ship, t + k - 1]) or t + k == steps:
                    break
            row = stored[ship * steps + t]
            last = t + k - 1
            assert int(row["steps_to_next_obs"]) == k
            assert float(row["next", "reward"]) == pytest.approx(total, rel=1e-5, abs=1e-5)
            assert torch.equal(row["next", "observation"], batch["next", "observation"][ship, last])
            assert torch.equal(row["next", "terminated"], batch["next", "terminated"][ship, last])
            assert torch.equal(row["observation"], batch["observation"][ship, t])
    assert int(stored["steps_to_next_obs"].max()) == 3
    graph.trainer.collector.shutdown()


def test_demonstrations_enter_an_n_step_buffer_as_one_step_transitions(tmp_path):
    from shiprl.configs import compose_config
    from shiprl.training.trainer import build

    cfg = compose_config(["env.num_ships=4", "collector.frames_per_batch=64",
                          "collector.total_frames=128", "demonstrations.episodes=6",
                          "collector.n_steps=3", "eval.background=false",
                          "trainer.progress_bar=false"])
    graph = build(cfg, tmp_path / "run")
    stored = graph.trainer._modules["replay_buffer"].replay_buffer[:]
    assert len(stored) > 0 and bool((stored["steps_to_next_obs"] == 1).all())
    graph.trainer.collector.shutdown()


def test_a_run_with_three_step_returns_trains_through_the_cli(tmp_path):
    run_dir = train(tmp_path, "naf", "algo=naf", "collector.n_steps=3")
    assert read_rows(run_dir / "evaluations.csv"), "no validation row"
    assert (run_dir / "policy.pt").is_file()
