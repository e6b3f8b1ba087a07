"""Replay sampling without TorchRL's per-call bookkeeping, for the same batches.

For a uniform ``RandomSampler`` (or prioritised replay's
:class:`shiprl.training.prioritized.PrioritizedSampler`) over a one-dimensional
``LazyTensorStorage``, TorchRL's ``TensorDictReplayBuffer.sample`` draws the indices with
the storage's generator, indexes the stored tensordict with them (every entry, the stored
``"index"`` too), and writes the drawn indices as ``"index"``. Here that cost about half a
millisecond per call: the tensordict indexing of a million-row storage, its locks and its
info handling, an eighth of NAF's whole update at batch 256 (docs/speed.md).

:class:`DirectSampler` draws the indices with the buffer's own sampler (so the same numbers
from the same generator, and a resumed run draws what the uninterrupted one did), gathers
each stored entry with one ``index_select`` and writes ``"index"`` (and the sampler's
``"priority_weight"``) as TorchRL does. The batch is TorchRL's, entry for entry (tests
compare the two on the same generator state); :func:`direct_sampler` returns None for any
buffer it does not cover (TorchRL's prioritised or slice samplers, transforms, other
storages, prefetching, pinned memory), which then samples through TorchRL itself.
"""

from __future__ import annotations

from tensordict import TensorDict, TensorDictBase

__all__ = ["DirectSampler", "direct_sampler"]


class DirectSampler:
    """``sample(batch_size)``: what ``replay_buffer.sample(batch_size)`` returns, for the
    buffers :func:`direct_sampler` accepts."""

    def __init__(self, replay_buffer):
        self.replay_buffer = replay_buffer

    def sample(self, batch_size: int) -> TensorDictBase:
        buffer = self.replay_buffer
        storage = buffer._storage
        index, info = buffer._sampler.sample(storage, batch_size)
        # the stored tensors as they are now (a loaded checkpoint may have replaced them);
        # the stored "index" is left out: the drawn rows are written instead, as TorchRL does
        rows = _gathered(storage._storage.exclude("index"), index)
        rows["index"] = index
        rows.update(info)  # prioritised replay: "priority_weight", as TorchRL adds it
        return TensorDict(rows, batch_size=index.shape, device=storage.device)


def _gathered(data: TensorDictBase, index) -> dict:
    """``data``'s rows at ``index``, as nested dicts of tensors (one ``index_select`` each)."""
    return {key: _gathered(value, index) if isinstance(value, TensorDictBase)
            else value.index_select(0, index) for key, value in data.items()}


def direct_sampler(replay_buffer) -> DirectSampler | None:
    """A :class:`DirectSampler` of ``replay_buffer``, or None where it would not return
    TorchRL's own batch: only a ``TensorDictReplayBuffer`` (exactly that class) with a
    ``RandomSampler`` (with replacement) or prioritised replay's
    :class:`~shiprl.training.prioritized.PrioritizedSampler`, a one-dimensional
    ``LazyTensorStorage``, the round-robin writer, no transforms, no prefetching and no
    pinned memory."""
    from torchrl.data import LazyTensorStorage, RandomSampler, TensorDictReplayBuffer
    from torchrl.data.replay_buffers.writers import TensorDictRoundRobinWriter

    from shiprl.training.prioritized import PrioritizedSampler

    buffer = replay_buffer
    if type(buffer) is not TensorDictReplayBuffer:
        return None
    storage = getattr(buffer, "_storage", None)
    if (type(getattr(buffer, "_sampler", None)) not in (RandomSampler, PrioritizedSampler)
            or type(storage) is not LazyTensorStorage
            or type(getattr(buffer, "_writer", None)) is not TensorDictRoundRobinWriter):
        return None
    transform = getattr(buffer, "_transform", None)
    if transform is not None and len(transform):
        return None
    if (getattr(buffer, "_sample_unit", None) is not None
            or getattr(buffer, "_prefetch_cap", 0)
            or getattr(buffer, "_pin_memory", False)
            or getattr(buffer._writer, "tracks_generations", False)
            or getattr(storage, "ndim", 1) != 1):
        return None
    return DirectSampler(buffer)
