"""Shared test helpers: make the package importable from a plain checkout, load the golden CSVs."""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

# Under pytest-xdist (`make test`) each worker is one of the cores: one torch thread each, as
# the jobs of a two-job sweep run, since two threads per worker would contend for the same two
# cores.
if os.environ.get("PYTEST_XDIST_WORKER"):
    torch.set_num_threads(1)
# OMP_NUM_THREADS=1 caps `threads=auto` (shiprl.training.threads) in this process and in the
# runs it starts, so that every test trains as a sweep's job does, on one thread with the
# validation in the background (tests/test_threads.py unsets it to test auto itself).
os.environ["OMP_NUM_THREADS"] = "1"

DATA = Path(__file__).resolve().parent / "data"
POS_TOL = 1e-4  # m, one float32 step against the float64 golden values
ANGLE_TOL = 1e-6  # rad and rad/s


def _load(name: str) -> dict[str, np.ndarray]:
    raw = np.genfromtxt(DATA / name, delimiter=",", names=True, dtype=np.float64)
    return {
        "state": np.stack([raw["x"], raw["y"], raw["theta"], raw["theta_dot"]], -1),
        "action": raw["action"],
        "next_state": np.stack(
            [raw["next_x"], raw["next_y"], raw["next_theta"], raw["next_theta_dot"]], -1
        ),
        "gate_passed": raw["gate_passed"].astype(bool),
        "out_of_bounds": raw["out_of_bounds"].astype(bool),
        "paper_reward": raw["paper_reward"],
    }


@pytest.fixture(scope="session")
def one_step() -> dict[str, np.ndarray]:
    """The 400 golden single steps: arrays state [M, 4], action [M], next_state [M, 4], flags."""
    return _load("one_step.csv")


@pytest.fixture(scope="session")
def fixed_episode() -> dict[str, np.ndarray]:
    """The golden episode from the fixed start, one row per step, ending at the gate."""
    return _load("fixed_start_episode.csv")


def _check_states(actual, expected, pos_tol=POS_TOL, angle_tol=ANGLE_TOL) -> None:
    actual = np.asarray(actual, dtype=np.float64).reshape(-1, 4)
    expected = np.asarray(expected, dtype=np.float64).reshape(-1, 4)
    np.testing.assert_allclose(actual[:, :2], expected[:, :2], rtol=0, atol=pos_tol)
    dtheta = np.remainder(actual[:, 2] - expected[:, 2] + math.pi, 2 * math.pi) - math.pi
    np.testing.assert_allclose(dtheta, 0.0, rtol=0, atol=angle_tol)
    np.testing.assert_allclose(actual[:, 3], expected[:, 3], rtol=0, atol=angle_tol)


@pytest.fixture(scope="session")
def assert_states_close():
    """``assert_states_close(actual, expected)``: positions to 1e-4 m, theta (wrap-aware) and
    theta_dot to 1e-6; ``pos_tol`` / ``angle_tol`` keywords override."""
    return _check_states


def pytest_collection_modifyitems(config, items):
    """The tests marked slow (the learning tests and the compiling ones) first.
    pytest-xdist's worksteal hands each worker a share of the collected order and lets an
    idle worker take over the other's waiting tests, so runs of minutes started last would
    leave one worker alone at the end of ``make test``; started first, the short tests fill
    the other worker around them."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)  # stable: file order kept
