"""Export a greedy policy as a self-contained TorchScript file (SPEC.md's contract).

The file maps the raw state ``[..., 4]`` (float32: x, y, theta, theta_dot in SI units) to
the action ``[..., 1]`` in rad/s, clamped to the rate bound. Normalisation lives inside, so
any program can run it with nothing but torch::

    policy = torch.jit.load("policy.pt")
    rate = policy(torch.tensor([[50.0, 50.0, 1.5708, 0.0]]))
"""

from __future__ import annotations

import copy
from pathlib import Path

import torch
from torch import nn


class ExportedPolicy(nn.Module):
    """Wraps a state -> rate module, checks the input shape and clamps to the bound."""

    def __init__(self, policy: nn.Module, max_rate: float):
        super().__init__()
        self.policy = policy
        self.max_rate = max_rate

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        if state.shape[-1] != 4:
            raise ValueError("expected a state [..., 4]: x, y, theta, theta_dot")
        action = self.policy(state.to(torch.float32))
        return action.clamp(-self.max_rate, self.max_rate)


def export_policy(policy: nn.Module, max_rate: float, path: str | Path) -> Path:
    """Script a copy of ``policy`` (in eval mode, on the CPU) and save it to ``path``.

    The file is written to a temporary name first and moved into place, so an existing
    ``policy.pt`` is never left half-written.
    """
    path = Path(path)
    module = ExportedPolicy(copy.deepcopy(policy).cpu().eval(), max_rate)
    for p in module.parameters():
        p.requires_grad_(False)
    scripted = torch.jit.script(module)
    tmp = path.with_name(path.name + ".tmp")
    scripted.save(str(tmp))
    tmp.replace(path)
    return path
