"""SLURM sweeps through Hydra's submitit launcher, with a time limit from the training length.

``hydra/launcher=slurm`` (conf/hydra/launcher/slurm.yaml) selects :class:`SlurmLauncher`:
submitit's SLURM launcher, one task per job with one CPU per torch thread, whose time limit
(``timeout_min``), unless given, is computed for the longest job of the sweep::

    minutes = ceil(total_frames * updates_per_frame / updates_per_second / 60 + overhead_min)

Training time is dominated by the optimisation steps (docs/speed.md), so the steps a job may
take, at an assumed rate, set its limit; early stopping only ends a job sooner. Needs the
``slurm`` extra: ``pip install "shiprl[slurm]"`` (hydra-submitit-launcher).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from typing import Any

from hydra.plugins.launcher import Launcher

try:
    from hydra_plugins.hydra_submitit_launcher.submitit_launcher import (
        SlurmLauncher as _SubmititSlurmLauncher,
    )
except ImportError:  # the slurm extra is not installed
    _SubmititSlurmLauncher = None

log = logging.getLogger(__name__)
MISSING_EXTRA = ("hydra/launcher=slurm needs hydra-submitit-launcher: "
                 "pip install 'shiprl[slurm]'")


def time_limit_minutes(total_frames: int, updates_per_frame: float, updates_per_second: float,
                       overhead_min: float) -> int:
    """Minutes a job of ``total_frames`` frames needs at most, at ``updates_per_second``."""
    seconds = total_frames * updates_per_frame / updates_per_second
    return math.ceil(seconds / 60 + overhead_min)


if _SubmititSlurmLauncher is not None:

    class SlurmLauncher(_SubmititSlurmLauncher):
        """submitit's SLURM launcher whose ``timeout_min: null`` means "from the training
        length" (``updates_per_second`` and ``overhead_min`` are this launcher's own keys)."""

        def __init__(self, *, updates_per_second: float, overhead_min: float,
                     timeout_min: int | None = None, **params: Any) -> None:
            if not updates_per_second > 0:
                raise ValueError(f"hydra.launcher.updates_per_second={updates_per_second} is "
                                 "invalid: expected a number > 0")
            if not overhead_min >= 0:
                raise ValueError(f"hydra.launcher.overhead_min={overhead_min} is invalid: "
                                 "expected a number >= 0")
            if timeout_min is not None and not timeout_min >= 1:
                raise ValueError(f"hydra.launcher.timeout_min={timeout_min} is invalid: "
                                 "expected null (from the training length) or an integer >= 1")
            super().__init__(timeout_min=timeout_min, **params)
            self.auto_timeout = timeout_min is None
            self.updates_per_second = float(updates_per_second)
            self.overhead_min = float(overhead_min)

        def job_minutes(self, overrides: Sequence[str]) -> int:
            """The time limit of the job with these overrides, from its composed config."""
            cfg = self.hydra_context.config_loader.load_sweep_config(self.config,
                                                                     list(overrides))
            return time_limit_minutes(cfg.collector.total_frames, cfg.trainer.updates_per_frame,
                                      self.updates_per_second, self.overhead_min)

        def resolve_timeout(self, job_overrides: Sequence[Sequence[str]]) -> int:
            """Set ``timeout_min`` for a job array, unless given: the longest job's limit (one
            array shares one limit)."""
            if self.auto_timeout:
                self.params["timeout_min"] = max(self.job_minutes(o) for o in job_overrides)
                log.info("SLURM time limit %d min per job (from collector.total_frames)",
                         self.params["timeout_min"])
            return self.params["timeout_min"]

        def launch(self, job_overrides, initial_job_idx):
            self.resolve_timeout(job_overrides)
            return super().launch(job_overrides, initial_job_idx)

else:

    class SlurmLauncher(Launcher):
        """Stands in for the launcher when its extra is absent: says what to install."""

        def __init__(self, **params: Any) -> None:
            raise ImportError(MISSING_EXTRA)

        def setup(self, *, hydra_context, task_function, config) -> None:  # pragma: no cover
            raise ImportError(MISSING_EXTRA)

        def launch(self, job_overrides, initial_job_idx):  # pragma: no cover
            raise ImportError(MISSING_EXTRA)
