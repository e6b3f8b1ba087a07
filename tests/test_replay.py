"""The trainer's replay sampling (uniform and prioritised) against TorchRL's own ``sample``."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import (
    LazyMemmapStorage,
    LazyTensorStorage,
    RandomSampler,
    ReplayBuffer,
    SamplerWithoutReplacement,
    SliceSampler,
    TensorDictReplayBuffer,
)
from torchrl.envs.transforms import Compose, RenameTransform

from shiprl.training.prioritized import PrioritizedSampler
from shiprl.training.replay import direct_sampler


def transitions(n: int, offset: int = 0) -> TensorDict:
    """n transitions in the stored layout: a state, an action and a nested "next"."""
    rows = torch.arange(offset, offset + n, dtype=torch.float32).unsqueeze(-1)
    return TensorDict({
        "observation": rows * torch.tensor([1.0, -1.0, 0.5, 2.0]),
        "action": -rows,
        "next": {"observation": rows + 0.25, "reward": rows * 0.1,
                 "done": rows % 3 == 0, "terminated": rows % 5 == 0},
    }, batch_size=[n])


def twin_buffers(max_size: int):
    """Two buffers holding the same data, each with its storage's generator at one state."""
    buffers = []
    for _ in range(2):
        buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(max_size), batch_size=32)
        generator = torch.Generator().manual_seed(7)
        buffer.set_rng(generator)
        buffers.append(buffer)
    return buffers


def assert_same_batch(expected: TensorDict, got: TensorDict) -> None:
    assert got.batch_size == expected.batch_size and got.device == expected.device
    assert set(got.keys(True, True)) == set(expected.keys(True, True))
    for key in expected.keys(True, True):
        assert got[key].dtype == expected[key].dtype, key
        assert torch.equal(got[key], expected[key]), key


@pytest.mark.parametrize("wrapped", [False, True])
def test_the_uniform_sample_is_torchrl_s_batch_from_the_same_draw(wrapped):
    """The same indices from the same generator (so the generators stay in step), every
    stored entry at those rows, and the drawn indices as "index"; also once the writer has
    wrapped around the storage and overwritten its first rows."""
    ours, theirs = twin_buffers(max_size=100)
    for buffer in (ours, theirs):
        buffer.extend(transitions(80))
        if wrapped:
            buffer.extend(transitions(60, offset=80))  # rows 0-39 now hold 100-139
    sampler = direct_sampler(ours)
    assert sampler is not None
    for _ in range(3):
        expected, got = theirs.sample(), sampler.sample(32)
        assert_same_batch(expected, got)
        rows = got["index"]
        # each row is what the writer put there, independently of either sampler
        stored = torch.where(rows < 40, rows + 100, rows) if wrapped else rows
        assert torch.equal(got["action"], -stored.float().unsqueeze(-1))
    assert torch.equal(ours._storage._rng.get_state(), theirs._storage._rng.get_state())


def test_the_prioritised_sample_is_torchrl_s_batch_with_its_weights():
    """Under prioritised replay the same rows from the same generator, and the sampler's
    importance-sampling weights as TorchRL's sample adds them."""
    buffers = []
    for _ in range(2):
        buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(100), batch_size=32,
                                        sampler=PrioritizedSampler(100, alpha=0.6, beta=0.4))
        buffer.set_rng(torch.Generator().manual_seed(7))
        buffer.extend(transitions(80))
        buffer.update_priority(torch.arange(80), torch.arange(80.0) % 7)
        buffers.append(buffer)
    ours, theirs = buffers
    sampler = direct_sampler(ours)
    assert sampler is not None
    for _ in range(3):
        expected, got = theirs.sample(), sampler.sample(32)
        assert "priority_weight" in expected.keys()
        assert_same_batch(expected, got)
        assert torch.equal(got["action"], -got["index"].float().unsqueeze(-1))
        assert not bool((got["index"] % 7 == 0).any())  # priority 0: eps^0.6, never drawn here


def test_the_uniform_sample_follows_a_storage_loaded_from_a_checkpoint():
    """A buffer loaded from a state dict (a resumed run's): the batch is of the loaded rows."""
    ours, theirs = twin_buffers(max_size=50)
    for buffer in (ours, theirs):
        buffer.extend(transitions(50))
    sampler = direct_sampler(ours)
    sampler.sample(8)
    source = TensorDictReplayBuffer(storage=LazyTensorStorage(50), batch_size=32)
    source.extend(transitions(50, offset=1000))
    for buffer in (ours, theirs):
        buffer.load_state_dict(source.state_dict())
        buffer.set_rng(torch.Generator().manual_seed(3))
    expected, got = theirs.sample(), sampler.sample(32)
    assert_same_batch(expected, got)
    assert got["action"].min() <= -1000


def test_an_empty_buffer_is_refused_as_torchrl_refuses_it():
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(10), batch_size=4)
    with pytest.raises(RuntimeError) as theirs:
        buffer.sample()
    with pytest.raises(RuntimeError) as ours:
        direct_sampler(buffer).sample(4)
    assert str(ours.value) == str(theirs.value)


@pytest.mark.parametrize("make", [
    lambda: TensorDictReplayBuffer(storage=LazyTensorStorage(10),
                                   sampler=SliceSampler(num_slices=2)),
    lambda: TensorDictReplayBuffer(storage=LazyTensorStorage(10),
                                   sampler=SamplerWithoutReplacement()),
    lambda: TensorDictReplayBuffer(storage=LazyMemmapStorage(10)),
    lambda: TensorDictReplayBuffer(storage=LazyTensorStorage(10), sampler=RandomSampler(),
                                   transform=Compose(RenameTransform(["action"], ["rate"]))),
    lambda: ReplayBuffer(storage=LazyTensorStorage(10)),
], ids=["slices", "without-replacement", "memmap", "transform", "not-tensordict"])
def test_buffers_it_does_not_cover_keep_torchrl_s_sample(make):
    assert direct_sampler(make()) is None


def test_the_trainer_samples_through_it_and_trains_as_with_torchrl_s(tmp_path):
    """The trainer's hook uses the uniform sampler, and a short run with it is the run with
    TorchRL's sample: the same rows replayed at every update, the same weights at the end."""
    from shiprl.configs import compose_config
    from shiprl.training.trainer import build
    from tests.test_train_cli import TINY

    overrides = [*TINY, "collector.total_frames=384", "eval.every_frames=0",
                 "trainer.early_stop.target_success=null"]
    rows, weights = [], []
    for fast in (True, False):
        graph = build(compose_config(overrides), tmp_path / str(fast))
        hook = graph.trainer._modules["replay_buffer"]
        assert hook.direct is not None
        if not fast:
            hook.direct = None  # TorchRL's ReplayBuffer.sample
        seen = []
        graph.trainer.register_op("process_optim_batch",
                                  lambda batch, seen=seen: seen.append(batch["index"]) or batch)
        graph.trainer.train()
        assert len(seen) == graph.trainer._optim_count > 0
        rows.append(torch.stack(seen))
        weights.append(graph.learner.loss.state_dict())
    assert torch.equal(rows[0], rows[1])
    assert weights[0].keys() == weights[1].keys()
    for key, value in weights[0].items():
        assert torch.equal(value, weights[1][key]), key
