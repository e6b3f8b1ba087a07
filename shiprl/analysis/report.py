"""The results table of a sweep: ``python -m shiprl.report <multirun folder>``.

Reads the ``summary.json`` of every job of a Hydra multirun folder
(``outputs/multirun/<date>/<time>/<n>/``), groups the jobs by algorithm x init, and writes one
Markdown table (printed, and saved as ``<folder>/report.md``) with, per group: the test success
of the exported (selected) policy with its 95% interval and its range over seeds, the last
policy's success, the steps to the gate, the wall time and frames until the periodic validation
first reached the target success (97% by default), the wall time and the seeds; beside the
pursuit and random baselines evaluated on the test starts of the same task, and the paper's
claims.

Across seeds the numbers are means (time and frames to the target: medians over the seeds
that got there); the success interval is described in :func:`success_interval`.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf
from scipy import stats

from shiprl.evaluation.evaluate import (
    baseline_controllers,
    evaluate_controllers,
    load_run_config,
)
from shiprl.evaluation.rollout import wilson_interval
from shiprl.provenance import describe
from shiprl.training.trainer import evaluation_starts
from shiprl.validation import reward_params, ship_params

REQUIRED_KEYS = (
    "algo", "init", "seed", "success_rate", "success_ci95", "mean_steps_to_gate",
    "p95_steps_to_gate", "first_validation_target", "wall_time_s",
)
PAPER_CLAIMS = {
    ("ddpg", "fixed"): "late training trajectories reach the gate within 100 episodes",
    ("naf", "fixed"): "late training trajectories reach the gate within 100 episodes",
    ("ddpg", "random"): "a good controller after about 200 episodes",
    ("td3", "fixed"): "not in the paper",
    ("sac", "fixed"): "not in the paper",
    ("td3", "random"): "not in the paper",
    ("sac", "random"): "not in the paper",
    ("naf", "random"): "a good controller after about 100 episodes",
    ("random", "fixed"): "earns less return than both learners",
    ("random", "random"): "earns less return than both learners",
}
DEFAULT_NUM_STARTS, DEFAULT_START_SEED = 1000, 12345


@dataclass
class Job:
    """One run of a sweep: its folder and its summary."""

    path: Path
    summary: dict

    @property
    def key(self) -> tuple[str, str]:
        """(algorithm, starts): the starts named with the task beyond the paper's, e.g.
        ``random, current 2 m/s`` or ``random, slalom``, so that tasks never mix in a row; a
        learner on a prior (``algo.prior``) is ``naf + cog_pursuit``, apart from plain NAF."""
        algo, prior = str(self.summary["algo"]), self.summary.get("prior", "none")
        if prior != "none":
            algo = f"{algo} + {prior}"
        return (algo, str(self.summary["init"]) + task_suffix(self.summary))


def task_suffix(summary: dict) -> str:
    """``""`` for the paper's task, else its current and course, as the report names them."""
    task = summary.get("task") or {}
    parts = []
    if task.get("current_max_speed"):
        parts.append(f"current {task['current_max_speed']:g} m/s")
    if task.get("course", "paper") != "paper":
        parts.append(str(task["course"]))
    return "".join(f", {p}" for p in parts)


@dataclass
class Row:
    """One line of the table: a learned algorithm x init over seeds, or a baseline."""

    controller: str
    init: str
    success: str
    ci: tuple[float, float]
    steps_mean: float
    steps_p95: float
    mean_return: float = float("nan")
    spread: str = "-"
    last: str = "-"
    time_to_target: str = "-"
    frames_to_target: str = "-"
    wall_time_s: float = float("nan")
    seeds: list = field(default_factory=list)
    claim: str = ""


def mean_ci95(values) -> tuple[float, float, float]:
    """Mean and Student-t 95% interval of the mean (scipy.stats.t); the interval is NaN for
    fewer than 2 values."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return (float("nan"),) * 3
    mean = float(v.mean())
    if len(v) < 2:
        return mean, float("nan"), float("nan")
    sem = float(v.std(ddof=1)) / math.sqrt(len(v))
    if sem == 0:
        return mean, mean, mean
    low, high = stats.t.interval(0.95, len(v) - 1, loc=mean, scale=sem)
    return mean, float(low), float(high)


# ----------------------------------------------------------------------------- reading
def print_markdown(build, output: Path | None) -> int:
    """A table command's ending: print the Markdown ``build()`` returns, and write it to
    ``output`` too when given; the exit status (2, with the error's one line on stderr, when
    ``build`` refuses its inputs with a ValueError or a missing file)."""
    try:
        text = build()
    except (ValueError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(text, end="")
    if output is not None:
        output.write_text(text)
        print(f"written to {output}")
    return 0


def job_dirs(folder: str | Path) -> list[Path]:
    """The numbered job folders of a multirun folder, in numeric order, then those of every
    multirun folder inside it (a results folder may gather several sweeps, e.g. one extended
    by another later), each with run outputs."""
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such folder")
    jobs = sorted((p for p in folder.iterdir() if p.is_dir() and p.name.isdigit()),
                  key=lambda p: int(p.name))
    for part in sorted(p for p in folder.iterdir()
                       if p.is_dir() and not p.name.isdigit() and (p / "multirun.yaml").is_file()):
        jobs += job_dirs(part)
    return [p for p in jobs if (p / "summary.json").is_file() or (p / "episodes.csv").is_file()]


def is_multirun(folder: str | Path) -> bool:
    """Whether ``folder`` holds numbered job folders with run outputs."""
    return Path(folder).is_dir() and bool(job_dirs(folder))


def load_summary(path: str | Path) -> dict:
    """A run's ``summary.json``, checked for the keys the table needs."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such summary file")
    try:
        summary = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}:{err.lineno}: not valid JSON ({err.msg})") from err
    if not isinstance(summary, dict):
        raise ValueError(f"{path}: expected a JSON object, got {type(summary).__name__}")
    missing = [k for k in REQUIRED_KEYS if k not in summary]
    if missing:
        raise ValueError(f"{path}: summary lacks the keys {missing}")
    return summary


def load_jobs(folder: str | Path) -> list[Job]:
    """Every finished job (one with ``summary.json``) of a multirun folder; an error if none."""
    dirs = [d for d in job_dirs(folder) if (d / "summary.json").is_file()]
    if not dirs:
        raise ValueError(
            f"{folder}: not a multirun folder: expected numbered job folders 0/, 1/, ... "
            "with summary.json"
        )
    return [Job(d, load_summary(d / "summary.json")) for d in dirs]


def unfinished_jobs(folder: str | Path) -> list[str]:
    """The job folders (relative to ``folder``) that have no ``summary.json`` yet."""
    return [str(d.relative_to(folder)) for d in job_dirs(folder)
            if not (d / "summary.json").is_file()]


def find_job(folder: str | Path, algo: str, init: str, seed: int) -> Path:
    """The finished job of ``folder`` that trained ``algo`` from ``init`` starts with
    ``seed`` (the first, if several did)."""
    for job in load_jobs(folder):
        if job.key == (algo, init) and int(job.summary["seed"]) == int(seed):
            return job.path
    raise ValueError(f"{folder}: no finished job with algo={algo}, init={init}, seed={seed}")


# ----------------------------------------------------------------------------- aggregation
def _first_target(jobs: list[Job], key: str, fmt) -> str:
    """Median over the seeds whose validation reached the target, and how many did."""
    reached = [j.summary["first_validation_target"].get(key) for j in jobs
               if isinstance(j.summary["first_validation_target"], dict)]
    values = [float(v) for v in reached if v is not None]
    count = f"{len(values)}/{len(jobs)} seeds"
    if not values:
        return f"not reached ({count})"
    return f"{fmt(float(np.median(values)))} ({count})"


def _range(rates: list[float]) -> str:
    return f"{min(rates):.3f}-{max(rates):.3f}" if len(rates) > 1 else f"{rates[0]:.3f}"


def learned_rows(jobs: list[Job]) -> list[Row]:
    """One row per algorithm x init, ordered by init then algorithm."""
    groups: dict[tuple[str, str], list[Job]] = {}
    for job in jobs:
        groups.setdefault(job.key, []).append(job)
    rows = []
    for (algo, init), group in sorted(groups.items(), key=lambda item: item[0][::-1]):
        success, ci = success_interval(group)
        rates = [float(j.summary["success_rate"]) for j in group]
        last = [j.summary["last"]["success_rate"] for j in group
                if isinstance(j.summary.get("last"), dict)]
        rows.append(Row(
            controller=algo,
            init=init,
            success=success,
            ci=ci,
            spread=_range(rates),
            last=_range(last) if last else "-",
            steps_mean=_nanmean([j.summary["mean_steps_to_gate"] for j in group]),
            steps_p95=_nanmean([j.summary["p95_steps_to_gate"] for j in group]),
            mean_return=_nanmean([j.summary.get("mean_return") for j in group]),
            time_to_target=_first_target(group, "wall_time_s", lambda v: f"{v:.0f}"),
            frames_to_target=_first_target(group, "frames", _int),
            wall_time_s=_nanmean([j.summary["wall_time_s"] for j in group]),
            seeds=sorted(j.summary["seed"] for j in group),
            claim=PAPER_CLAIMS.get((algo, init), ""),
        ))
    return rows


def success_interval(group: list[Job]) -> tuple[str, tuple[float, float]]:
    """The success cell of a learner over its seeds, and its 95% interval.

    - Fixed start (one deterministic test episode per seed): "k/n seeds" passed, with the
      Wilson interval of that proportion over seeds.
    - Random starts, several seeds: the mean of the per-seed test success rates, with the
      Student-t interval of that mean over seeds (the seed-to-seed spread).
    - Random starts, one seed: its rate, with the Wilson interval over its test episodes.
    """
    rates = [float(j.summary["success_rate"]) for j in group]
    if group[0].key[1] == "fixed":
        passed = sum(r == 1.0 for r in rates)
        return f"{passed}/{len(rates)} seeds", wilson_interval(passed, len(rates))
    if len(group) == 1:
        n = int(group[0].summary.get("evaluation_episodes") or 0)
        ci = wilson_interval(round(rates[0] * n), n) if n else (float("nan"),) * 2
        return f"{rates[0]:.3f}", ci
    mean, low, high = mean_ci95(rates)
    return f"{mean:.3f}", (max(0.0, low), min(1.0, high))


def baseline_rows(
    jobs: list[Job], num_starts: int | None = None, start_seed: int | None = None
) -> tuple[list[Row], dict[str, str]]:
    """The pursuit and random baselines per init of the sweep, on the task of its first job.

    The start states are those of the runs' test (``eval.test_starts`` random starts drawn
    with ``eval.test_seed`` in the job's config, 1000 and 12345 where absent) unless
    ``num_starts`` / ``start_seed`` are given. Returns the rows and, per init, which starts.
    """
    rows, used = [], {}
    for label in sorted({job.key[1] for job in jobs}):
        first = next(j for j in jobs if j.key[1] == label)
        init = str(first.summary["init"])
        cfg = load_run_config(first.path)
        params, reward = ship_params(cfg), reward_params(cfg)
        count = int(num_starts or _select(cfg, "eval.test_starts", DEFAULT_NUM_STARTS))
        seed = int(start_seed if start_seed is not None
                   else _select(cfg, "eval.test_seed", DEFAULT_START_SEED))
        # the runs' own test starts (and currents), drawn as the trainer draws them
        split = OmegaConf.create({"env": {"init": init},
                                  "eval": {"test_starts": count, "test_seed": seed}})
        starts = evaluation_starts(split, params, "test")
        spec = "fixed" if len(starts) == 1 else "random"
        summaries = evaluate_controllers(baseline_controllers(params, reward), spec, starts,
                                         count, draw_seed=seed)
        used[label] = ("the fixed start (the random controller: " + f"{count} episodes)"
                       if spec == "fixed"
                       else f"{count} {'fixed' if init == 'fixed' else 'random'} starts drawn "
                       f"with seed {seed}")
        init = label
        for name, s in summaries.items():
            n = s["episodes"]
            rows.append(Row(
                controller=f"{name} baseline",
                init=init,
                success=f"{s['success_rate']:.3f}",
                ci=wilson_interval(round(s["success_rate"] * n), n),
                steps_mean=s["mean_steps_to_gate"],
                steps_p95=s["p95_steps_to_gate"],
                mean_return=s["mean_return"],
                claim=PAPER_CLAIMS.get((name, init), "not in the paper"),
            ))
    return rows, used


def _select(cfg, key: str, default):
    from omegaconf import OmegaConf

    return default if cfg is None else OmegaConf.select(cfg, key, default=default)


def _nanmean(values) -> float:
    v = np.asarray([np.nan if x is None else x for x in values], dtype=float)
    return float(np.nanmean(v)) if np.isfinite(v).any() else float("nan")


def _int(value: float) -> str:
    return "-" if not math.isfinite(value) else f"{round(value):,}"


# ----------------------------------------------------------------------------- table
COLUMNS = (
    "controller", "init", "success [95% CI]", "per seed", "last policy",
    "steps to gate: mean (p95)", "mean return", "time to 97% (s)", "frames to 97%",
    "wall time (s)", "seeds", "paper",
)


def markdown_table(rows: list[Row]) -> str:
    """The rows as a Markdown table (columns: :data:`COLUMNS`)."""
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for r in rows:
        cells = (
            r.controller,
            r.init,
            f"{r.success} [{r.ci[0]:.3f}, {r.ci[1]:.3f}]",
            r.spread,
            r.last,
            f"{_int(r.steps_mean)} ({_int(r.steps_p95)})",
            "-" if not math.isfinite(r.mean_return) else f"{r.mean_return:.1f}",
            r.time_to_target,
            r.frames_to_target,
            "-" if not math.isfinite(r.wall_time_s) else f"{r.wall_time_s:.0f}",
            ", ".join(str(s) for s in r.seeds) or "-",
            r.claim or "-",
        )
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def provenance_note(jobs: list[Job]) -> str:
    """Which software and processor computed the jobs (``summary.json``'s ``provenance``),
    one entry per distinct combination: a seed's run differs across them."""
    groups: dict[str, list[str]] = {}
    for job in jobs:
        info = job.summary.get("provenance")
        label = describe(info) if isinstance(info, dict) else "not recorded (older runs)"
        groups.setdefault(label, []).append(job.path.name)
    if len(groups) == 1:
        return f"Computed with: {next(iter(groups))}."
    return "Computed with: " + "; ".join(
        f"{label} (jobs {', '.join(sorted(names))})" for label, names in groups.items()) + "."


def build_report(
    folder: str | Path, baselines: bool = True, num_starts: int | None = None,
    start_seed: int | None = None,
) -> str:
    """The Markdown report of a multirun folder: a title, the table and how to read it."""
    jobs = load_jobs(folder)
    rows = learned_rows(jobs)
    note = (
        "Learned rows: numbers from each job's summary.json, averaged over seeds; success is "
        "that of the exported policy.pt (the best on the validation starts) on the test "
        "starts, 'last policy' that of policy_last.pt (range over seeds). Time and frames to "
        "97%: median over the seeds whose periodic validation reached 97% success, wall "
        "time of the run at that validation. Interval: random starts, Student-t 95% of the "
        "mean of the per-seed success rates (one seed: Wilson 95% over its test episodes); "
        "fixed start, seeds whose policy passed, with the Wilson 95% interval over seeds. "
        "Steps are environment steps of 0.2 s; mean return is that of the greedy test "
        "episodes under the run's reward."
    )
    if baselines:
        extra, used = baseline_rows(jobs, num_starts, start_seed)
        rows = sorted(rows + extra, key=lambda r: r.init)  # stable: learners, then baselines
        note += " Baseline rows, evaluated now: " + "; ".join(
            f"{init}: {text}" for init, text in used.items()) + "."
    note += " " + provenance_note(jobs)
    missing = unfinished_jobs(folder)
    if missing:
        note += f" Left out, no summary.json yet: jobs {', '.join(missing)}."
    # The folder's own name only: the report is copied into docs/ (make docs), where the
    # path of the machine that ran the sweep would mean nothing.
    return f"# Results: {Path(folder).resolve().name}\n\n{markdown_table(rows)}\n\n{note}\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m shiprl.report", description="Markdown results table of a multirun folder."
    )
    parser.add_argument("folder", help="a multirun folder: outputs/multirun/<date>/<time>")
    parser.add_argument("--num-starts", type=int, default=None,
                        help="random start states for the baseline rows (default: the runs' "
                        f"eval.test_starts, else {DEFAULT_NUM_STARTS})")
    parser.add_argument("--start-seed", type=int, default=None,
                        help="seed of those start states (default: the runs' eval.test_seed, else "
                        f"{DEFAULT_START_SEED})")
    parser.add_argument("--no-baselines", action="store_true", help="leave out the baselines")
    parser.add_argument("--job", nargs=3, metavar=("ALGO", "INIT", "SEED"),
                        help="only print the folder of that finished job (no report)")
    args = parser.parse_args(argv)
    if args.job:
        try:
            print(find_job(args.folder, args.job[0], args.job[1], int(args.job[2])))
        except (ValueError, FileNotFoundError) as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        return 0
    return publish(args.folder, "report.md", lambda: build_report(
        args.folder, not args.no_baselines, args.num_starts, args.start_seed))


def publish(folder: str | Path, filename: str, build) -> int:
    """Print the Markdown ``build()`` returns and save it as ``folder/filename``; a bad
    folder is one line on stderr and exit status 2."""
    try:
        text = build()
    except (ValueError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    out = Path(folder) / filename
    out.write_text(text)
    print(text)
    print(f"written to {out}")
    return 0

