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


def _exported(policy: nn.Module, max_rate: float,
              observation_layout: list[str] | tuple[str, ...]) -> ExportedPolicy:
    module = ExportedPolicy(copy.deepcopy(policy).cpu().eval(), max_rate, observation_layout)
    for p in module.parameters():
        p.requires_grad_(False)
    return module


def check_exportable(policy: nn.Module, max_rate: float,
                     observation_layout: list[str] | tuple[str, ...] = tuple(STATE_LAYOUT)
                     ) -> None:
    """Script ``policy`` as :func:`export_policy` would, writing nothing, before training.

    TorchScript compiles a module class from its source file, read when the class is first
    scripted in the process, and reuses that compilation afterwards. A run exports at every
    validation and at the end; scripting once at its start means a policy that cannot be
    exported fails before any frame is trained, and the exports of a long run are compiled
    from the code it trained with, not from whatever the source files hold by the time it
    ends (edited, or another branch checked out: the export would fail, or script other
    code, and a joblib sweep's worker cannot even send that error back)."""
    torch.jit.script(_exported(policy, max_rate, observation_layout))


def export_policy(policy: nn.Module, max_rate: float, path: str | Path,
                  observation_layout: list[str] | tuple[str, ...] = tuple(STATE_LAYOUT)) -> Path:
    """Script a copy of ``policy`` (in eval mode, on the CPU) and save it to ``path``.

    The file is written to a temporary name first and moved into place, so an existing
    ``policy.pt`` is never left half-written.
    """
    path = Path(path)
    scripted = torch.jit.script(_exported(policy, max_rate, observation_layout))
    tmp = path.with_name(path.name + ".tmp")
    scripted.save(str(tmp))
    tmp.replace(path)
    return path
