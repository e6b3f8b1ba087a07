"""prioritized_replay: the sampler's probabilities, weights and trees against values computed
here by hand; the fused losses' weighted terms and written priorities against TorchRL's
losses; a prioritised run through the CLI, and its resume."""

from __future__ import annotations

import io
import json
import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from shiprl.training.prioritized import PrioritizedSampler, beta_at
from tests.test_compile import _params, _setup
from tests.test_train_cli import SELECTION, read_rows, shiprl, train, without_wall_time


def _buffer(capacity: int, count: int, alpha: float, beta: float, eps: float = 1e-6,
            seed: int = 0):
    buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(capacity), priority_key="td_error",
        sampler=PrioritizedSampler(capacity, alpha=alpha, beta=beta, eps=eps),
        generator=torch.Generator().manual_seed(seed))
    buffer.extend(TensorDict({"obs": torch.arange(float(count)).unsqueeze(-1)}, [count]))
    return buffer


def test_draws_follow_the_priorities_to_the_power_alpha():
    priority = torch.tensor([1.0, 2.0, 3.0, 4.0, 0.0])
    buffer = _buffer(10, 5, alpha=0.5, beta=1.0)
    buffer.update_priority(torch.arange(5), priority)
    by_hand = (priority + 1e-6).sqrt()
    by_hand = by_hand / by_hand.sum()
    torch.testing.assert_close(buffer.sampler.probabilities(5), by_hand.double())
    draws = buffer.sample(100_000)["index"]
    frequency = torch.bincount(draws, minlength=5).double() / draws.numel()
    # four standard errors of a binomial proportion at 100,000 draws
    assert (frequency - by_hand.double()).abs().max() < 4 * math.sqrt(0.25 / 100_000)
    assert frequency[4] < 1e-3  # priority 0: eps^alpha = 1e-3 of the mass, barely drawn


def test_the_weights_are_the_importance_ratios_over_the_largest():
    priority = torch.tensor([1.0, 2.0, 3.0, 4.0])
    alpha, beta, eps = 0.7, 0.4, 1e-6
    buffer = _buffer(8, 4, alpha=alpha, beta=beta, eps=eps)
    buffer.update_priority(torch.arange(4), priority)
    batch = buffer.sample(64)
    p = (priority + eps) ** alpha
    probability = p / p.sum()
    # w_i = (N P(i))^-beta / max_j (N P(j))^-beta: the rarest transition weighs 1
    by_hand = (4 * probability) ** -beta / (4 * probability.min()) ** -beta
    torch.testing.assert_close(batch["priority_weight"], by_hand[batch["index"]])
    assert float(batch["priority_weight"].max()) <= 1.0


def test_new_transitions_get_the_largest_priority_seen():
    buffer = _buffer(8, 2, alpha=1.0, beta=1.0, eps=1e-9)
    buffer.update_priority(torch.arange(2), torch.tensor([0.5, 3.0]))
    buffer.extend(TensorDict({"obs": torch.tensor([[2.0], [3.0]])}, [2]))
    torch.testing.assert_close(buffer.sampler.probabilities(4),
                               torch.tensor([0.5, 3.0, 3.0, 3.0]).double() / 9.5)


def test_the_trees_agree_with_sums_and_minima_by_hand_after_many_updates():
    capacity, count, alpha = 1000, 777, 0.6  # not a power of two, not full
    buffer = _buffer(capacity, count, alpha=alpha, beta=0.5, eps=1e-6)
    generator = torch.Generator().manual_seed(3)
    priority = torch.ones(count)  # the default priority before any update
    for _ in range(50):  # batches with repeated indices, as a sampler with replacement draws
        index = torch.randint(count, (64,), generator=generator)
        value = torch.rand(64, generator=generator) * 10
        # a repeated index keeps one of its values: give repeats the same one
        unique, first = _first_occurrence(index)
        buffer.update_priority(unique, value[first])
        priority[unique] = value[first]
    sampler = buffer.sampler
    leaves = (priority.double() + 1e-6) ** alpha
    torch.testing.assert_close(sampler._sum.root, leaves.sum())
    torch.testing.assert_close(sampler._min.root, leaves.min())
    # a draw of mass m is the first transition whose running sum exceeds m
    mass = torch.rand(500, dtype=torch.float64, generator=generator) * leaves.sum()
    by_hand = torch.searchsorted(leaves.cumsum(0), mass, right=True)
    assert torch.equal(sampler._sum.find(mass), by_hand)


def _first_occurrence(index: torch.Tensor):
    unique, inverse = index.unique(return_inverse=True)
    first = torch.full(unique.shape, index.numel(), dtype=torch.long)
    first.scatter_reduce_(0, inverse, torch.arange(index.numel()), reduce="amin")
    return unique, first


def test_a_saved_sampler_draws_as_the_original():
    buffer = _buffer(100, 60, alpha=0.6, beta=0.4)
    priority = torch.rand(60, generator=torch.Generator().manual_seed(1))
    buffer.update_priority(torch.arange(60), priority)
    saved = io.BytesIO()
    torch.save(buffer.state_dict(), saved)
    saved.seek(0)
    copy = _buffer(100, 1, alpha=0.1, beta=0.9)  # other settings, overwritten by the load
    copy.load_state_dict(torch.load(saved, weights_only=False))
    assert (copy.sampler.alpha, copy.sampler.beta) == (0.6, 0.4)
    torch.testing.assert_close(copy.sampler.probabilities(60), buffer.sampler.probabilities(60))
    a, b = buffer.sample(32), copy.sample(32)
    assert torch.equal(a["index"], b["index"])
    assert torch.equal(a["priority_weight"], b["priority_weight"])


def test_bad_sampler_arguments_are_refused():
    for kwargs, message in [({"alpha": 0.0, "beta": 0.4}, "alpha=0.0"),
                            ({"alpha": 0.6, "beta": 1.5}, "beta=1.5"),
                            ({"alpha": 0.6, "beta": 0.4, "eps": 0.0}, "eps=0.0")]:
        with pytest.raises(ValueError, match=message):
            PrioritizedSampler(10, **kwargs)
    buffer = _buffer(10, 3, alpha=0.6, beta=0.4)
    with pytest.raises(ValueError, match="finite and >= 0"):
        buffer.update_priority(torch.arange(3), torch.tensor([1.0, float("nan"), 2.0]))


def test_beta_is_annealed_linearly_over_the_run():
    assert beta_at(0, 0.4, 1.0, 1000) == pytest.approx(0.4)
    assert beta_at(250, 0.4, 1.0, 1000) == pytest.approx(0.55)
    assert beta_at(1000, 0.4, 1.0, 1000) == pytest.approx(1.0)
    assert beta_at(5000, 0.4, 1.0, 1000) == pytest.approx(1.0)  # a resume past the end


def _weighted_batch(algo: str):
    _, learner, batch = _setup(algo)
    batch["priority_weight"] = 0.1 + 0.9 * torch.rand(batch.shape[0],
                                                      generator=torch.Generator().manual_seed(2))
    return learner, batch


@pytest.mark.parametrize("algo", ["ddpg", "td3", "sac"])
def test_weighted_fused_losses_match_torchrl_and_write_its_priorities(algo):
    learner, batch = _weighted_batch(algo)
    params = _params(learner)
    reference_batch, fused_batch = batch.clone(), batch.clone()
    torch.manual_seed(1)  # TD3's target smoothing noise, SAC's sampled actions
    reference = learner.loss(reference_batch)
    sum(v for k, v in reference.items() if k.startswith("loss")).backward()
    expected = [p.grad.clone() for p in params]
    for p in params:
        p.grad = None
    torch.manual_seed(1)
    fused = learner.compute_losses(fused_batch)
    sum(v for k, v in fused.items() if k.startswith("loss")).backward()
    for key in reference.keys():
        torch.testing.assert_close(fused[key], reference[key], rtol=1e-5, atol=1e-6)
    for p, grad in zip(params, expected, strict=True):
        torch.testing.assert_close(p.grad, grad, rtol=1e-4, atol=1e-7)
    torch.testing.assert_close(fused_batch["td_error"], reference_batch["td_error"],
                               rtol=1e-5, atol=1e-6)
    # the weights change the losses: the same batch without them gives others
    for p in params:
        p.grad = None
    torch.manual_seed(1)
    plain = learner.compute_losses(batch.exclude("priority_weight"))
    assert not torch.allclose(plain["loss_actor"], fused["loss_actor"])
    assert "td_error" not in batch.keys()  # nor is a priority written without them


def test_the_weighted_critic_loss_is_the_weighted_mean_of_squared_errors():
    learner, batch = _weighted_batch("ddpg")
    weights = batch["priority_weight"]
    plain = learner.compute_losses(batch.exclude("priority_weight"))
    weighted = learner.compute_losses(batch)
    squared = (plain["pred_value"] - plain["target_value"]) ** 2
    torch.testing.assert_close(weighted["loss_value"], (weights * squared).sum() / weights.sum())
    torch.testing.assert_close(batch["td_error"], squared)  # DDPG's priority, TorchRL's
    # equal weights are no weights
    batch["priority_weight"] = torch.full_like(weights, 0.25)
    torch.testing.assert_close(learner.compute_losses(batch)["loss_value"], plain["loss_value"])


def test_weighted_fused_naf_losses_are_naf_loss_bit_for_bit():
    learner, batch = _weighted_batch("naf")
    reference_batch, fused_batch = batch.clone(), batch.clone()
    reference = learner.loss(reference_batch)
    fused = learner.compute_losses(fused_batch)
    for key in reference.keys():
        assert torch.equal(fused[key], reference[key]), key
    assert torch.equal(fused_batch["td_error"], reference_batch["td_error"])
    plain = learner.compute_losses(batch.exclude("priority_weight"))
    assert not torch.equal(plain["loss_value"], fused["loss_value"])


PRIORITIZED = ["prioritized_replay.alpha=0.6", "prioritized_replay.annealing_frames=512"]


def _sampler_state(run_dir):
    """The prioritised sampler's state in the run's last checkpoint."""
    [path] = run_dir.glob("checkpoints/checkpoint-*/components/*replay_buffer/sampler/"
                          "prioritized_sampler.pt")
    return torch.load(path, weights_only=True)


def test_a_prioritized_run_writes_the_losses_priorities_and_anneals_beta(tmp_path):
    run_dir = train(tmp_path, "run", "algo=ddpg", *PRIORITIZED)
    state = _sampler_state(run_dir)
    leaves = state["leaves"][:512]  # 512 frames collected, every one stored
    assert bool((leaves > 0).all()) and bool((state["leaves"][512:] == 0).all())
    # the losses' priorities replaced the default one (1, stored as (1 + eps)^alpha) of
    # many transitions drawn, and new ones came in at the largest seen
    default = (1.0 + 1e-6) ** 0.6
    assert int(((leaves - default).abs() > 1e-9).sum()) > 100
    assert state["alpha"] == 0.6
    assert state["beta"] == pytest.approx(1.0)  # annealed to beta_end at the last batch
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["frames"] == 512


def test_a_prioritized_run_resumed_midway_is_the_uninterrupted_run(tmp_path):
    whole = train(tmp_path, "whole", "algo=td3", *SELECTION, *PRIORITIZED)
    part = train(tmp_path, "part", "algo=td3", *SELECTION, *PRIORITIZED,
                 "collector.total_frames=512")
    result = shiprl(str(part), "collector.total_frames=1024", cwd=tmp_path,
                    module="shiprl.resume")
    assert result.returncode == 0, result.stderr[-3000:]
    assert without_wall_time(part) == without_wall_time(whole)
    assert read_rows(part / "episodes.csv") == read_rows(whole / "episodes.csv")
    assert torch.equal(_sampler_state(part)["leaves"], _sampler_state(whole)["leaves"])
