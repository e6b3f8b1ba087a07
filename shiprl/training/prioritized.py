"""Prioritised experience replay (``prioritized_replay.alpha > 0``; Schaul et al., 2016,
proportional variant) as a TorchRL ``Sampler``, in plain torch.

TorchRL's own ``PrioritizedSampler`` keeps its sum and min trees in TorchRL's C++ extension,
which does not load against the torch this project pins (the extension's symbols are of
another torch build; ``import torchrl._torchrl`` fails and the sampler refuses to start).
:class:`PrioritizedSampler` here follows TorchRL's contract and arithmetic, so the
``TensorDictReplayBuffer`` and the losses treat it as theirs:

- a transition of priority ``p`` (what the loss writes under ``"td_error"``: the squared TD
  error for DDPG, TD3 and NAF, its absolute value for SAC, as TorchRL's losses write them)
  is drawn with probability ``(p + eps)^alpha / sum_j (p_j + eps)^alpha``;
- a newly stored transition gets the largest priority seen so far (1 before any), so it is
  likely to be drawn soon;
- each drawn row carries ``"priority_weight" = (P(i) / min_j P(j))^(-beta)``, the
  importance-sampling weight normalised by the largest one; TorchRL's losses (and the
  fused ones, :mod:`shiprl.algorithms.fused`) then average their terms with these weights;
- the draws use the buffer's generator where it has one, else torch's global one (which
  the run's checkpoint holds, so a resumed run draws what the uninterrupted one did), and
  :meth:`state_dict` holds the priorities, so a resumed run continues with them.

The trees are flat tensors, one per level, of fan-out 32 (float64, so the sums of a million
priorities keep their digits): a draw descends the four levels of a million transitions for
the whole batch at once, an update rewrites the changed leaves and their ancestors.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torchrl.data.replay_buffers.samplers import Sampler

__all__ = ["PrioritizedSampler", "beta_at", "is_prioritized"]


class _SegmentTree:
    """A complete tree of fan-out :attr:`FANOUT` over ``capacity`` leaves (padded to a power
    of the fan-out) whose nodes hold ``op`` (sum or min) of their children; ``levels[0]``
    is the root. A wide tree is shallow (four levels for a million leaves), so a draw or an
    update of a whole batch is a few tensor operations per level: a binary tree's twenty
    levels cost several times as much here."""

    FANOUT = 32

    def __init__(self, capacity: int, op: str, neutral: float):
        self.op = op
        depth, size = 1, self.FANOUT
        while size < capacity:
            depth, size = depth + 1, size * self.FANOUT
        self.levels = [torch.full((self.FANOUT ** d,), neutral, dtype=torch.float64)
                       for d in range(depth + 1)]

    @property
    def leaves(self) -> torch.Tensor:
        return self.levels[-1]

    def _combine(self, children: torch.Tensor) -> torch.Tensor:
        """Each row's ``op``: the parents' values of ``[parents, FANOUT]`` children."""
        return children.sum(-1) if self.op == "sum" else children.amin(-1)

    def _children(self, level: int, node: torch.Tensor) -> torch.Tensor:
        """``[len(node), FANOUT]``: the children at ``level`` of the nodes ``node`` above."""
        return self.levels[level].view(-1, self.FANOUT).index_select(0, node)

    def set(self, index: torch.Tensor, value: torch.Tensor) -> None:
        """Leaves ``index`` := ``value`` (a repeated index keeps one of its values), and
        their ancestors recomputed."""
        self.leaves[index] = value.to(torch.float64)
        node = index
        for level in range(len(self.levels) - 1, 0, -1):
            node = node // self.FANOUT  # a repeated parent is written twice, the same value
            self.levels[level - 1][node] = self._combine(self._children(level, node))

    def rebuild(self) -> None:
        """Every inner node recomputed from the leaves (after loading them)."""
        for level in range(len(self.levels) - 1, 0, -1):
            self.levels[level - 1] = self._combine(self.levels[level].view(-1, self.FANOUT))

    @property
    def root(self) -> torch.Tensor:
        return self.levels[0][0]

    def find(self, mass: torch.Tensor) -> torch.Tensor:
        """Sum tree: for each ``mass`` in [0, root), the first leaf whose running sum
        exceeds it."""
        node = torch.zeros(mass.shape, dtype=torch.long)
        last = self.FANOUT - 1
        for level in range(1, len(self.levels)):
            running = self._children(level, node).cumsum(-1)
            child = (running <= mass.unsqueeze(-1)).sum(-1).clamp_max_(last)
            before = running.gather(-1, (child - 1).clamp_min(0).unsqueeze(-1)).squeeze(-1)
            mass = mass - torch.where(child > 0, before, 0.0)
            node = node * self.FANOUT + child
        return node


class PrioritizedSampler(Sampler):
    """Proportional prioritised sampling over a one-dimensional storage of ``max_capacity``
    transitions (TorchRL's ``PrioritizedSampler``, its arguments and keys).

    Args:
        max_capacity: the storage's capacity.
        alpha: the priority exponent (> 0).
        beta: the importance-sampling exponent (0: no correction, 1: full); the trainer
            anneals it (:func:`beta_at`).
        eps: added to each priority before the exponent, so none is drawn with probability 0.
    """

    def __init__(self, max_capacity: int, alpha: float, beta: float, eps: float = 1e-6):
        if not alpha > 0:
            raise ValueError(f"alpha={alpha!r}: expected a number > 0")
        if not 0 <= beta <= 1:
            raise ValueError(f"beta={beta!r}: expected a number in [0, 1]")
        if not eps > 0:
            raise ValueError(f"eps={eps!r}: expected a number > 0")
        self._max_capacity = int(max_capacity)
        self._alpha, self._beta, self._eps = float(alpha), float(beta), float(eps)
        self._empty()

    def __repr__(self):
        return (f"{type(self).__name__}(alpha={self._alpha}, beta={self._beta}, "
                f"eps={self._eps})")

    # ------------------------------------------------------------------ TorchRL's API
    @property
    def max_size(self) -> int:
        return self._max_capacity

    @property
    def alpha(self) -> float:
        return self._alpha

    @property
    def beta(self) -> float:
        return self._beta

    @beta.setter
    def beta(self, value: float) -> None:
        self._beta = float(value)

    @property
    def default_priority(self) -> float:
        """The priority a new transition gets: the largest seen so far (1 before any)."""
        return self._max_priority

    def _empty(self) -> None:
        self._sum = _SegmentTree(self._max_capacity, "sum", 0.0)
        self._min = _SegmentTree(self._max_capacity, "min", float("inf"))
        self._max_priority = 1.0

    def sample(self, storage, batch_size: int):
        count = len(storage)
        if count == 0:
            raise RuntimeError("Cannot sample from an empty replay buffer")
        total = self._sum.root
        if not total > 0:
            raise RuntimeError("no stored transition has a priority: extend the buffer "
                               "through the replay buffer, which sets them")
        mass = torch.rand(batch_size, dtype=torch.float64, generator=self._rng) * total
        index = self._sum.find(mass).clamp_max_(count - 1)
        # a mass that rounds past the last positive leaf lands on a zero one: step back
        empty = self._sum.leaves[index] <= 0
        while bool(empty.any()):
            index = torch.where(empty, index - 1, index)
            empty = self._sum.leaves[index] <= 0
        # (P(i) / P_min)^(-beta) = (p_i / p_min)^(-beta): the weights over their maximum
        weight = (self._sum.leaves[index] / self._min.root).pow(-self._beta)
        # the trees live on the CPU; the batch is gathered on the storage's device
        device = getattr(storage, "device", None) or "cpu"
        return index.to(device), {"priority_weight": weight.to(device, torch.float32)}

    @torch.no_grad()
    def update_priority(self, index, priority, *, storage=None) -> None:
        """Transitions ``index`` get priority ``priority`` (one number, or one each);
        negative indices (rows a writer left out) are skipped."""
        index = torch.as_tensor(index).to("cpu", torch.long).reshape(-1)
        priority = torch.as_tensor(priority, dtype=torch.float64).detach().cpu()
        priority = priority.reshape(-1).expand(index.shape) if priority.numel() == 1 \
            else priority.reshape(index.shape)
        keep = index >= 0
        if not bool(keep.all()):
            index, priority = index[keep], priority[keep]
        if index.numel() == 0:
            return
        if not bool(torch.isfinite(priority).all()) or bool((priority < 0).any()):
            raise ValueError(f"priorities must be finite and >= 0, got {priority}")
        self._max_priority = max(self._max_priority, float(priority.max()))
        value = (priority + self._eps).pow(self._alpha)
        self._sum.set(index, value)
        self._min.set(index, value)

    def mark_update(self, index, *, storage=None) -> None:
        self.update_priority(index, self.default_priority, storage=storage)

    def state_dict(self) -> dict:
        return {"alpha": self._alpha, "beta": self._beta, "eps": self._eps,
                "max_priority": self._max_priority, "leaves": self._sum.leaves.clone()}

    def load_state_dict(self, state_dict: dict) -> None:
        self._alpha, self._beta = float(state_dict["alpha"]), float(state_dict["beta"])
        self._eps = float(state_dict["eps"])
        self._max_priority = float(state_dict["max_priority"])
        # the trees live on the CPU, also when map_location=cuda loaded the checkpoint
        leaves = state_dict["leaves"].to("cpu", torch.float64)
        self._sum.levels[-1] = leaves.clone()
        self._min.levels[-1] = torch.where(leaves > 0, leaves, float("inf"))
        self._sum.rebuild()
        self._min.rebuild()

    def dumps(self, path) -> None:
        """The state into the folder ``path`` (a replay buffer's ``dumps``, checkpoints)."""
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        torch.save(self.state_dict(), path / "prioritized_sampler.pt")

    def loads(self, path) -> None:
        self.load_state_dict(torch.load(Path(path) / "prioritized_sampler.pt",
                                        weights_only=True))

    # ------------------------------------------------------------------ for the tests
    def probabilities(self, count: int) -> torch.Tensor:
        """The draw probability of each of the first ``count`` stored transitions."""
        leaves = self._sum.leaves[:count]
        return leaves / leaves.sum()


def beta_at(frames: int, beta: float, beta_end: float, annealing_frames: int) -> float:
    """The importance-sampling exponent after ``frames`` collected frames: ``beta`` at the
    start, linearly to ``beta_end`` at ``annealing_frames`` and then constant (Schaul et al.
    anneal it to 1 over the run)."""
    fraction = min(1.0, max(0.0, frames / annealing_frames)) if annealing_frames > 0 else 1.0
    return beta + (beta_end - beta) * fraction


def is_prioritized(replay_buffer) -> bool:
    """Whether ``replay_buffer`` samples by priority (ours or TorchRL's sampler), so the
    trainer must write the losses' priorities back after each update."""
    sampler = getattr(replay_buffer, "_sampler", None)
    if isinstance(sampler, PrioritizedSampler):
        return True
    try:
        from torchrl.data import PrioritizedSampler as TorchRLPrioritized
    except ImportError:  # pragma: no cover
        return False
    return isinstance(sampler, TorchRLPrioritized)
