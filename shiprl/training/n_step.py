"""n-step returns (``collector.n_steps``): each collected batch enters the replay buffer as
n-step transitions.

A transition from step t then carries the discounted sum of the next k rewards
``r_t + gamma r_{t+1} + ... + gamma^(k-1) r_{t+k-1}``, the observation k steps on, and
``"steps_to_next_obs" = k``, where k = n, or less where the episode ends (terminated or
truncated) or the batch ends first. TorchRL's TD(0) estimator, which every loss here uses,
then discounts the bootstrapped value by ``gamma ** k`` (``TD0Estimator.value_estimate``
reads ``"steps_to_next_obs"``), and so do the fused losses (:func:`discount`). One step is
the paper's TD(0) target unchanged: nothing is rewritten and no key is added.

The rewrite is TorchRL's ``MultiStep`` with one correction: ``MultiStep`` moves every
``"next"`` entry to the window's last step except the done flags, which it leaves at step t.
A window that ends at a termination would then bootstrap from the terminal observation
(``terminated`` is False at t). Here the done flags are taken at the window's last step too,
so the target stops at a termination and bootstraps across a truncation, as one step does.

The batch the other hooks see (episode records, the action check, the logs) is the
collected one; only what is stored changes. A batch is ``[..., T]`` with time last, as the
collector yields it.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data.postprocs import MultiStep

STEPS_KEY = "steps_to_next_obs"
DONE_KEYS = ("done", "terminated", "truncated")


def n_step_transitions(batch: TensorDictBase, n_steps: int, gamma: float) -> TensorDictBase:
    """``batch`` (``[..., T]``, time last) as n-step transitions; a new tensordict, ``batch``
    is left unchanged. ``n_steps == 1`` returns ``batch`` itself."""
    if n_steps == 1:
        return batch
    out = MultiStep(gamma=gamma, n_steps=n_steps)(batch)
    steps = out.get(STEPS_KEY)  # [..., T] or [..., T, 1]
    steps = steps.reshape(out.batch_size)
    time = torch.arange(out.batch_size[-1], device=steps.device)
    last = (time + steps - 1).long()  # the index of the window's last step
    nxt = out.get("next")
    for key in DONE_KEYS:
        flag = nxt.get(key, None)
        if flag is None:
            continue
        index = last.reshape(*last.shape, *([1] * (flag.ndim - last.ndim))).expand_as(flag)
        nxt.set(key, flag.gather(last.ndim - 1, index))
    out.set(STEPS_KEY, steps.unsqueeze(-1))
    return out


def discount(batch: TensorDictBase, gamma, flat: bool = False):
    """The discount of a replay batch's bootstrapped value: ``gamma`` itself for one-step
    transitions, ``gamma ** steps_to_next_obs`` for n-step ones (``[B, 1]`` as the reward,
    ``[B]`` with ``flat``)."""
    steps = batch.get(STEPS_KEY, None)
    if steps is None:
        return gamma
    steps = steps.to(torch.float32).reshape((-1,) if flat else (-1, 1))
    return torch.as_tensor(gamma, dtype=torch.float32, device=steps.device) ** steps
