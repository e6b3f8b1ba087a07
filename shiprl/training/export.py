"""Export a greedy policy as a self-contained TorchScript file (SPEC.md's contract).

The file maps the raw observation ``[..., D]`` (float32, SI units; for the paper's task the
state x, y, theta, theta_dot, D = 4) to the action ``[..., 1]`` in rad/s, clamped to the rate
bound. Normalisation lives inside, so any program can run it with nothing but torch. The
file records its observation layout (names in order, :func:`shiprl.envs.task.
observation_layout`) as the attribute ``observation_layout``, so a program can check what it
feeds it::

    policy = torch.jit.load("policy.pt")
    policy.observation_layout        # ['x', 'y', 'theta', 'theta_dot']
    rate = policy(torch.tensor([[50.0, 50.0, 1.5708, 0.0]]))
"""

from __future__ import annotations

import copy
from pathlib import Path

import torch
from torch import nn

STATE_LAYOUT = ["x", "y", "theta", "theta_dot"]
VALIDATED_DIR = "validated"  # a run's validated policies (eval.save_policies): policy_<frames>.pt


class ExportedPolicy(nn.Module):
    """Wraps an observation -> rate module, checks the input width and clamps to the bound."""

    def __init__(self, policy: nn.Module, max_rate: float,
                 observation_layout: list[str] | tuple[str, ...] = tuple(STATE_LAYOUT)):
        super().__init__()
        self.policy = policy
        self.max_rate = max_rate
        self.observation_layout = list(observation_layout)
        self.width = len(self.observation_layout)
        self.expected = "expected an observation [..., " + str(self.width) + "]: " + ", ".join(
            self.observation_layout)

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        if state.shape[-1] != self.width:
            raise ValueError(self.expected)
        action = self.policy(state.to(torch.float32))
        return action.clamp(-self.max_rate, self.max_rate)


def policy_layout(module) -> list[str]:
    """The observation layout an exported policy records (files from before layouts were
    recorded take the paper's state)."""
    return list(getattr(module, "observation_layout", STATE_LAYOUT))


def export_policy(policy: nn.Module, max_rate: float, path: str | Path,
                  observation_layout: list[str] | tuple[str, ...] = tuple(STATE_LAYOUT)) -> Path:
    """Script a copy of ``policy`` (in eval mode, on the CPU) and save it to ``path``.

    The file is written to a temporary name first and moved into place, so an existing
    ``policy.pt`` is never left half-written.
    """
    path = Path(path)
    module = ExportedPolicy(copy.deepcopy(policy).cpu().eval(), max_rate, observation_layout)
    for p in module.parameters():
        p.requires_grad_(False)
    scripted = torch.jit.script(module)
    tmp = path.with_name(path.name + ".tmp")
    scripted.save(str(tmp))
    tmp.replace(path)
    return path
