"""The value a training run returns to Hydra, which a sweeper (``hydra/sweeper=tune``)
maximises: how soon the run had a good controller, judged on validation only.

    objective = 1 + 1 / (1 + minutes)   if validation reached eval.target_success (97%),
                                        ``minutes`` the run's wall time until it did
              = best validation success  otherwise (in [0, 1))

Every run that reached the target scores above every run that did not, a faster one higher
(2 min: 1.33, 5 min: 1.17); below the target, the higher best validation success wins. The
test starts never enter it: nothing is tuned on the test starts.
"""

from __future__ import annotations


def objective(summary: dict) -> float:
    """The objective of a run's ``summary.json`` (see the module's docstring)."""
    seconds = (summary.get("first_validation_target") or {}).get("wall_time_s")
    if seconds is not None:
        return 1.0 + 1.0 / (1.0 + seconds / 60.0)
    best = summary.get("best") or {}
    return float(best.get("success_rate") or 0.0)
