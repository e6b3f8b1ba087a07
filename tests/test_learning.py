"""Learning quality: with a fixed seed and the default settings, the fixed-start policy of each
learner passes the gate, and does so within the paper's 100 training episodes. Minutes each."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["ddpg", "naf", "sac", "td3"])
def test_fixed_start_policy_passes_the_gate(tmp_path, algo):
    run_dir = tmp_path / algo
    env = {**os.environ, "RL_WARNINGS": "False", "PYTHONWARNINGS": "ignore"}
    result = subprocess.run(
        [sys.executable, "-m", "shiprl", f"algo={algo}", "init=fixed", "seed=0",
         "trainer.progress_bar=false", "trainer.figures=false", f"hydra.run.dir={run_dir}"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=1800,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["success_rate"] == 1.0, summary  # the exported greedy policy passes
    first = summary["first_validation_target"]["episode"]
    assert first is not None and first <= 100, summary["first_validation_target"]
