"""The exported policy is compiled from the code a run started with."""

from __future__ import annotations

import importlib.util
import sys

import torch

from shiprl.training import trainer
from shiprl.training.export import check_exportable, export_policy

POLICY_SOURCE = '''
import torch
from torch import nn


class Policy(nn.Module):
    def __init__(self):
        super().__init__()
        self.scale = 0.5

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        return state[..., :1] * self.scale
'''


def _load(path, name):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def _break(path):
    path.write_text(POLICY_SOURCE.replace("* self.scale", "* NOT_DEFINED_ANYWHERE"))


def test_a_policy_checked_at_the_start_exports_after_its_source_file_changes(tmp_path):
    """Checked first, a policy class still exports (and acts as it did) after its file is
    edited into code that cannot be scripted; the same class unchecked fails to export,
    which is what the check at the start of a run prevents."""
    checked_file, unchecked_file = tmp_path / "checked_policy.py", tmp_path / "unchecked_policy.py"
    checked_file.write_text(POLICY_SOURCE)
    unchecked_file.write_text(POLICY_SOURCE)
    checked = _load(checked_file, "checked_policy").Policy()
    unchecked = _load(unchecked_file, "unchecked_policy").Policy()
    check_exportable(checked, 0.26)
    _break(checked_file)
    _break(unchecked_file)
    path = export_policy(checked, 0.26, tmp_path / "policy.pt")
    state = torch.tensor([[0.4, 1.0, 2.0, 3.0], [-1.0, 0.0, 0.0, 0.0]])
    torch.testing.assert_close(torch.jit.load(str(path))(state), torch.tensor([[0.2], [-0.26]]))
    try:
        export_policy(unchecked, 0.26, tmp_path / "unchecked.pt")
    except Exception as error:  # TorchScript's frontend error, its type not public
        assert "NOT_DEFINED_ANYWHERE" in str(error)
    else:
        raise AssertionError("an unchecked policy exported from a broken source file")


def test_a_run_checks_its_policy_before_training(tmp_path, monkeypatch):
    """``prepare`` (every run and resume goes through it) checks the greedy policy with the
    task's rate bound and observation layout before the trainer runs a step."""
    from shiprl.configs import compose_config

    seen = []
    monkeypatch.setattr(trainer, "check_exportable",
                        lambda policy, max_rate, layout: seen.append((policy, max_rate, layout)))
    cfg = compose_config(["task=current", "env.num_ships=2", "trainer.figures=false"])
    graph = trainer.prepare(cfg, tmp_path)
    assert len(seen) == 1 and seen[0][0] is graph.greedy
    assert seen[0][1] == graph.params.max_rate
    assert list(seen[0][2]) == ["x", "y", "theta", "theta_dot", "ground_u", "ground_v"]
    assert graph.trainer.collected_frames == 0
