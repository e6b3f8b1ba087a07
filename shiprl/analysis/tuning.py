"""The tuning table of a hyperparameter sweep: ``python -m shiprl.tuning <folder>``.

A tuning sweep is one or more Hydra multiruns (``make tune-sweep``) over settings of the
training (``env.num_ships=32``, ``algo.lr=5e-4``, ...), each over several seeds. This table
judges the settings on **validation only** (the periodic greedy evaluation on
``eval.validation_starts``, never the test starts of ``summary.json``), so that choosing a
default from it does not tune on the test seed. Per setting (a job's command-line overrides,
less the seed and the output switches) it gives:

- how many seeds' validation reached ``eval.target_success`` (97%), and the median frames and
  wall time to that first validation over the seeds that did (the time a user waits);
- the best validation success (mean and lowest over seeds), the frames trained and the wall
  time of the whole run (mean).

Rows are ordered best first: most seeds reaching the target, then fewest frames to it.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import HydraException
from omegaconf import OmegaConf

from shiprl.analysis.report import job_dirs, load_summary, publish

#: overrides that do not change what is learned (or say which seed): not part of a setting
IGNORED_PREFIXES = ("seed=", "trainer.progress_bar=", "trainer.figures=", "hydra",
                    "threads=")
COLUMNS = ("setting", "seeds", "reached 97% val.", "frames to 97% (median)",
           "updates to 97% (median)", "time to 97% (median, s)",
           "best val. success: mean (min)", "frames trained (mean)", "wall time (mean, s)")


@dataclass
class Setting:
    """The validation results of one setting over its seeds."""

    name: str
    seeds: list[int]
    target: float
    reached_frames: list[float]
    reached_updates: list[float]
    reached_wall: list[float]
    best_success: list[float]
    frames: list[float]
    wall: list[float]

    @property
    def order(self) -> tuple:
        frames = float(np.median(self.reached_frames)) if self.reached_frames else math.inf
        return (-len(self.reached_frames) / len(self.seeds), frames, self.name)


_PARSER = OverridesParser.create()


def canonical_override(override: str) -> str:
    """One spelling per override, so that the jobs of one setting group together whatever
    their command lines wrote: the key as given, the value as Hydra parses it, then written
    back one way (``x=True`` and ``x=true`` are ``x=true``; ``lr=5e-4`` and ``lr=0.0005`` are
    ``lr=0.0005``; ``name='a'`` is ``name=a``). What Hydra cannot parse is kept as written."""
    try:
        parsed = _PARSER.parse_override(override)
        value = parsed.value()
    except HydraException:
        return override
    if isinstance(value, str):
        text = value
    elif isinstance(value, float):
        text = repr(value)
    else:  # bool, int, None, lists and dicts: JSON's spelling (true, null, [1,2])
        try:
            text = json.dumps(value, sort_keys=True, separators=(",", ":"))
        except TypeError:  # a sweep or interval value: no single spelling
            return override
    return f"{parsed.get_key_element()}={text}"


def overrides_of(job: Path) -> set[str]:
    """A job's overrides from ``.hydra/overrides.yaml``, less the ignored ones, each in its
    :func:`canonical_override` spelling."""
    path = job / ".hydra" / "overrides.yaml"
    overrides = list(OmegaConf.load(path)) if path.is_file() else []
    return {canonical_override(str(o)) for o in overrides
            if not str(o).startswith(IGNORED_PREFIXES)}


def setting_of(job: Path, common: set[str] = frozenset()) -> str:
    """A job's setting: its overrides less those ``common`` to every job of the sweep,
    sorted and joined by spaces; "defaults" when none is left."""
    return " ".join(sorted(overrides_of(job) - common)) or "defaults"


def updates_at(job: Path, frames: int) -> float:
    """The optimisation steps a job had made when it had collected ``frames`` frames, from
    its config: ``round(frames_per_batch * updates_per_frame)`` after every batch once
    ``init_random_frames`` are in (the trainer's schedule). With the frames, it is what a
    setting costs: a frame is cheap, an update is most of a step's time."""
    cfg = OmegaConf.load(job / "config.yaml")
    per_batch, warm = cfg.collector.frames_per_batch, cfg.collector.init_random_frames
    batches = sum(1 for k in range(1, frames // per_batch + 1) if k * per_batch >= warm)
    return float(batches * round(per_batch * cfg.trainer.updates_per_frame))


def finished_jobs(folder: str | Path) -> list[Path]:
    """The jobs of ``folder`` (and of the multirun folders inside it) with a summary.json;
    an error if there is none."""
    jobs = [job for job in job_dirs(folder) if (job / "summary.json").is_file()]
    if not jobs:
        raise ValueError(f"{folder}: no finished job (a numbered folder with summary.json)")
    return jobs


def common_overrides(jobs: list[Path]) -> set[str]:
    """The overrides every job shares (e.g. ``algo=naf init=random``)."""
    return set.intersection(*(overrides_of(job) for job in jobs))


def load_settings(folder: str | Path) -> list[Setting]:
    """Every finished job of ``folder``, grouped by setting, best first."""
    jobs = finished_jobs(folder)
    return group_settings(jobs, common_overrides(jobs))


def group_settings(jobs: list[Path], common: set[str]) -> list[Setting]:
    """``jobs`` grouped by setting (their overrides less ``common``), best first."""
    groups: dict[str, Setting] = {}
    for job in jobs:
        s = load_summary(job / "summary.json")
        first = s["first_validation_target"] or {}
        name = setting_of(job, common)
        group = groups.setdefault(name, Setting(name, [], float(first.get("success", 0.97)),
                                                [], [], [], [], [], []))
        group.seeds.append(int(s["seed"]))
        if first.get("frames") is not None:
            group.reached_frames.append(float(first["frames"]))
            group.reached_updates.append(updates_at(job, int(first["frames"])))
            group.reached_wall.append(float(first["wall_time_s"]))
        best = s.get("best") or {}
        group.best_success.append(float(best.get("success_rate", math.nan)))
        group.frames.append(float(s["frames"]))
        group.wall.append(float(s["wall_time_s"]))
    return sorted(groups.values(), key=lambda g: g.order)


def _median(values: list[float], fmt: str) -> str:
    return format(float(np.median(values)), fmt) if values else "-"


def markdown_table(settings: list[Setting]) -> str:
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for g in settings:
        cells = (
            g.name,
            ", ".join(str(s) for s in sorted(g.seeds)),
            f"{len(g.reached_frames)}/{len(g.seeds)}",
            _median(g.reached_frames, ",.0f"),
            _median(g.reached_updates, ",.0f"),
            _median(g.reached_wall, ".0f"),
            f"{np.mean(g.best_success):.3f} ({min(g.best_success):.3f})",
            f"{np.mean(g.frames):,.0f}",
            f"{np.mean(g.wall):.0f}",
        )
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def build_table(folder: str | Path) -> str:
    jobs = finished_jobs(folder)
    shared = common_overrides(jobs)
    settings = group_settings(jobs, shared)
    target = settings[0].target
    common = " ".join(sorted(shared)) or "none"
    note = (f"Every job's overrides: {common}; a setting adds its own. "
            f"Validation only (eval.validation_starts, seed eval.validation_seed); the test "
            f"starts are not read. 'Reached': seeds whose periodic validation reached "
            f"{target:.0%} success; frames and time to it are medians over those seeds. Best "
            "first: most seeds reaching the target, then fewest frames to it.")
    return f"# Tuning: {Path(folder)}\n\n{markdown_table(settings)}\n\n{note}\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m shiprl.tuning", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("folder", help="a multirun folder, or a folder of multirun folders")
    args = parser.parse_args(argv)
    return publish(args.folder, "tuning.md", lambda: build_table(args.folder))

