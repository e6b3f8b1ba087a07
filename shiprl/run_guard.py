"""Refuse to start a run in a folder that already holds one: a Hydra callback.

A fresh run appends its rows to ``evaluations.csv`` and ``episodes.csv`` and replaces
``policy.pt``, ``summary.json`` and the checkpoints, and Hydra rewrites ``.hydra/`` before the
run begins. So a second run given the folder of a first (an explicit ``hydra.run.dir``, a
sweep repeated into the same ``hydra.sweep.dir``, or two runs started within the same second
under the default ``outputs/<date>/<time>``) would mix two runs' rows and replace the first
one's config and policies. The check runs in Hydra's ``on_run_start`` and
``on_multirun_start``, before Hydra creates or writes anything, and a run then claims its
folder by creating ``.hydra/`` itself, which only one process can do; a run is continued with
``python -m shiprl.resume RUN_DIR`` instead. A search of the tune sweeper continues in its
folder by design (its trials are numbered on from the stored study), so only Hydra's grid
sweeper, which numbers its jobs from 0 again, is checked.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig

# what a shiprl run leaves in its folder, any one of which means the folder holds a run
RUN_MARKERS = (".hydra/config.yaml", "evaluations.csv", "episodes.csv", "summary.json",
               "policy.pt", "checkpoints")


# Hydra's grid sweeper numbers a sweep's jobs from 0 each time: repeated into a folder, its
# jobs land in the folders of the earlier ones
BASIC_SWEEPER = "hydra._internal.core_plugins.basic_sweeper.BasicSweeper"


def run_markers(folder: Path) -> list[str]:
    """The files of a run that ``folder`` holds, in :data:`RUN_MARKERS` order."""
    return [name for name in RUN_MARKERS if (folder / name).exists()]


class UsedRunFolderError(SystemExit):
    """The folder of a new run (or sweep) already holds a run; exits with the message."""


class RefuseUsedRunFolder(Callback):
    """Registered in ``conf/config.yaml`` under ``hydra.callbacks``."""

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        folder = Path(str(config.hydra.run.dir))
        found = run_markers(folder)
        if found:
            raise UsedRunFolderError(
                f"shiprl: cannot start: hydra.run.dir={folder} already holds a run "
                f"({', '.join(found)}): continue it with `python -m shiprl.resume {folder}`, "
                "or give another hydra.run.dir")
        subdir = config.hydra.output_subdir
        if subdir is None:
            return
        # Claim the folder by creating Hydra's output subfolder (.hydra) ourselves, which
        # only one process can do: two runs started in the same second under the default
        # outputs/<date>/<time> both pass the check above; the second stops here. Hydra
        # writes its files into the folder made here.
        folder.mkdir(parents=True, exist_ok=True)
        try:
            (folder / str(subdir)).mkdir()
        except FileExistsError:
            raise UsedRunFolderError(
                f"shiprl: cannot start: hydra.run.dir={folder} was taken by another run "
                f"starting at the same time (its {subdir}/ exists): give another "
                "hydra.run.dir") from None

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        if config.hydra.sweeper.get("_target_") != BASIC_SWEEPER:
            return  # e.g. the tune sweeper numbers its trials on from its stored study
        sweep = Path(str(config.hydra.sweep.dir))
        if not sweep.is_dir():
            return
        used = [job for job in sorted(sweep.iterdir()) if job.is_dir() and run_markers(job)]
        if used:
            raise UsedRunFolderError(
                f"shiprl: cannot start: hydra.sweep.dir={sweep} already holds runs "
                f"({', '.join(job.name for job in used[:5])}{', ...' if len(used) > 5 else ''}"
                "): a new sweep would write its jobs into their folders; give another "
                "hydra.sweep.dir (or continue a job with `python -m shiprl.resume JOB_DIR`)")
