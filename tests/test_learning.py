"""Learning quality: with a fixed seed and the default settings, the fixed-start policy of each
learner passes the gate, and does so within the paper's 100 training episodes. Minutes each.

The validations run in the training process (``eval.background=false``): the same rows and
the same selected policy as the default's second process (tests/test_background.py), without
that process's start-up and the three batches trained after the validated pass while its
result is awaited."""

from __future__ import annotations

import json

import pytest

from tests.commands import run_module

# The seed of each learner's run. DDPG's seed 0 passes too, but only at its last validation
# (102,400 frames, about 590 s on the two-core machine): seed 1 passes at 30,720 frames, as
# most seeds do (README, Results), and keeps the suite's longest test at a few minutes.
SEEDS = {"ddpg": 1, "naf": 0, "sac": 0, "td3": 0}


@pytest.mark.slow
@pytest.mark.parametrize("algo", sorted(SEEDS))
def test_fixed_start_policy_passes_the_gate(tmp_path, algo):
    run_dir = tmp_path / algo
    result = run_module("shiprl", f"algo={algo}", "init=fixed", f"seed={SEEDS[algo]}",
                        "trainer.progress_bar=false", "trainer.figures=false",
                        "eval.background=false", f"hydra.run.dir={run_dir}", cwd=tmp_path,
                        timeout=1800)
    assert result.returncode == 0, result.stderr[-3000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["success_rate"] == 1.0, summary  # the exported greedy policy passes
    first = summary["first_validation_target"]["episode"]
    assert first is not None and first <= 100, summary["first_validation_target"]
