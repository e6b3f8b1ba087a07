"""What model selection gains, judged on starts nothing was selected on:
``python -m shiprl.selection RUN [RUN ...]``.

A run trained with ``eval.save_policies=true`` keeps every policy it validated, in the
contract of ``policy.pt`` (``validated/policy_<frames>.pt``). This command rolls each of them
from two sets of random starts of the run's task:

- more validation starts (``--validation-starts``, default 2000, drawn with the run's
  ``eval.validation_seed``, as its periodic validation draws its ``eval.validation_starts``);
- held-out starts (``--num-starts``, default 2000, ``--start-seed``, default 777), whose
  seed must be neither the run's validation seed nor its test seed: the test starts stay
  unread, so that a selection rule chosen from this table is not tuned on them.

Per run it prints every validated policy's success on the run's own validation
(``evaluations.csv``), on the larger validation set and on the held-out starts; over the runs,
the held-out success of the policy each rule picks (ties broken by fewer mean steps, as the
run's own selection breaks them):

- the run's own choice (``policy.pt``: the best of its periodic validations);
- the best on the larger validation set;
- the last validated policy (``policy_last.pt``, unless an early stop came before the end);
- the best on the held-out starts themselves: what no rule can beat on them, not a rule;

and the pursuit baseline (the course-over-ground pursuit under a current) on the held-out
starts. Folders may be runs or multirun folders (their finished jobs are taken).
"""

from __future__ import annotations

import argparse
import csv
import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path

from shiprl.analysis.report import mean_ci95, print_markdown
from shiprl.analysis.tuning import finished_jobs
from shiprl.evaluation.baselines import make_baseline
from shiprl.evaluation.evaluate import (
    check_count,
    evaluate,
    load_policy,
    load_run_config,
    make_starts,
)
from shiprl.training.export import VALIDATED_DIR
from shiprl.validation import reward_params, ship_params

DEFAULT_VALIDATION_STARTS = 2000
DEFAULT_NUM_STARTS = 2000
DEFAULT_START_SEED = 777
POLICY_FILE = re.compile(r"policy_(\d+)\.pt")


@dataclass
class Scored:
    """One validated policy's results: (success, mean steps to the gate) per set of starts."""

    frames: int
    run_validation: tuple[float, float]  # the run's own row of evaluations.csv
    validation: tuple[float, float]  # the larger validation set
    held_out: tuple[float, float]


def _key(score: tuple[float, float]) -> tuple[float, float]:
    """Sort key of the run's selection rule: higher success, then fewer mean steps."""
    success, steps = score
    return (-success, steps if not math.isnan(steps) else math.inf)


def validated_policies(run: Path) -> list[tuple[int, Path]]:
    """``(frames, file)`` of a run's validated policies, in the order they were validated."""
    folder = Path(run) / VALIDATED_DIR
    found = [(int(m.group(1)), p) for p in folder.glob("policy_*.pt")
             if (m := POLICY_FILE.fullmatch(p.name))] if folder.is_dir() else []
    if not found:
        raise ValueError(f"{run}: no validated policies in {VALIDATED_DIR}/: train the run "
                         "with eval.save_policies=true")
    return sorted(found)


def run_validations(run: Path) -> dict[int, tuple[float, float]]:
    """The run's ``evaluations.csv``: frames -> (success, mean steps to the gate)."""
    path = Path(run) / "evaluations.csv"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    with path.open() as f:
        return {int(row["frames"]): (float(row["success_rate"]), float(row["mean_steps_to_gate"]))
                for row in csv.DictReader(f)}


def _rate(result_summary: dict) -> tuple[float, float]:
    return result_summary["success_rate"], result_summary["mean_steps_to_gate"]


def check_seeds(run: Path, cfg, start_seed: int) -> None:
    """Refuse held-out starts that are the run's validation or test starts."""
    for split in ("validation", "test"):
        seed = int(cfg.eval[f"{split}_seed"])
        if start_seed == seed:
            raise ValueError(f"--start-seed {start_seed} is the {split} seed of {run}: expected "
                             "a seed of neither its validation nor its test starts")


@dataclass
class CheckedRun:
    """A run folder that passed :func:`checked_run`, with what the checks read."""

    run: Path
    cfg: object  # the run's config
    rows: dict[int, tuple[float, float]]  # its evaluations.csv (run_validations)
    policies: list[tuple[int, Path]]  # its validated policies (validated_policies)


def checked_run(run: Path, start_seed: int) -> CheckedRun:
    """The run, after the checks that need no rollout: a run folder of random starts with
    validated policies, each with its row in ``evaluations.csv``, and held-out starts that
    are neither its validation nor its test starts."""
    cfg = load_run_config(run)
    if cfg is None:
        raise FileNotFoundError(f"{run}: not a run folder (no .hydra/config.yaml)")
    if cfg.env.init != "random":
        raise ValueError(f"{run}: trained with init={cfg.env.init}: selection is studied on "
                         "random starts (init=random)")
    check_seeds(run, cfg, start_seed)
    rows, policies = run_validations(run), validated_policies(run)
    for frames, path in policies:
        if frames not in rows:
            raise ValueError(f"{path}: no row of {frames} frames in {run}/evaluations.csv")
    return CheckedRun(run, cfg, rows, policies)


def score_run(checked: CheckedRun, validation_starts: int, num_starts: int, start_seed: int,
              log=print) -> tuple[list[Scored], tuple[float, float]]:
    """Every validated policy of a checked run scored, and the baseline on the held-out
    starts."""
    run, cfg = checked.run, checked.cfg
    params, reward = ship_params(cfg), reward_params(cfg)
    validation_seed = int(cfg.eval.validation_seed)
    sets = {"validation": (make_starts("random", validation_starts, validation_seed, params),
                           validation_seed),
            "held_out": (make_starts("random", num_starts, start_seed, params), start_seed)}
    scored = []
    for frames, path in checked.policies:
        policy = load_policy(path, params)
        rates = {name: _rate(evaluate(policy, starts, params, reward, seed)[1])
                 for name, (starts, seed) in sets.items()}
        scored.append(Scored(frames, checked.rows[frames], rates["validation"],
                             rates["held_out"]))
        log(f"{run}: {path.name}: validation {rates['validation'][0]:.4f}, "
            f"held-out {rates['held_out'][0]:.4f}")
    baseline = "cog_pursuit" if params.has_current else "pursuit"
    starts, seed = sets["held_out"]
    base = _rate(evaluate(make_baseline(baseline, params, seed), starts, params, reward,
                          seed)[1])
    return scored, base


def picks(cfg, scored: list[Scored], validation_starts: int) -> dict[str, Scored]:
    """The policy each rule picks from a run's scored policies."""
    own = (min(scored, key=lambda s: (_key(s.run_validation), s.frames))
           if cfg.trainer.get("select_best", True) else scored[-1])
    return {
        "the run's own choice (policy.pt)": own,
        f"the best on {validation_starts} validation starts": min(
            scored, key=lambda s: (_key(s.validation), s.frames)),
        "the last validated policy": scored[-1],
        "the best on the held-out starts (a bound, not a rule)": min(
            scored, key=lambda s: (_key(s.held_out), s.frames)),
    }


def build_table(runs: list[Path], validation_starts: int = DEFAULT_VALIDATION_STARTS,
                num_starts: int = DEFAULT_NUM_STARTS, start_seed: int = DEFAULT_START_SEED,
                log=print) -> str:
    """The Markdown tables described in the module's docstring."""
    check_count("--validation-starts", validation_starts)
    check_count("--num-starts", num_starts)
    checked = [checked_run(run, start_seed) for run in runs]  # every run, before any work
    lines, chosen, bases = [], {}, []
    for one in checked:
        run, cfg = one.run, one.cfg
        scored, base = score_run(one, validation_starts, num_starts, start_seed, log)
        bases.append(base[0])
        lines += [f"### {run} ({cfg.algo.name}, seed {cfg.seed})", "",
                  f"| frames | validation ({cfg.eval.validation_starts}, the run's) | "
                  f"validation ({validation_starts}, seed {cfg.eval.validation_seed}) | "
                  f"held-out ({num_starts}, seed {start_seed}) |", "|---:|---:|---:|---:|"]
        lines += [f"| {s.frames:,} | {s.run_validation[0]:.3f} | {s.validation[0]:.4f} | "
                  f"{s.held_out[0]:.4f} |" for s in scored]
        lines.append("")
        for rule, pick in picks(cfg, scored, validation_starts).items():
            chosen.setdefault(rule, []).append(pick)
    lines += [f"### Held-out success of each rule's policy ({num_starts} starts, seed "
              f"{start_seed}), over {len(runs)} run(s)", "",
              "| rule | per run: success (frames) | mean [t 95%] | lowest |",
              "|---|---|---|---|"]
    for rule, pick in chosen.items():
        rates = [p.held_out[0] for p in pick]
        mean, low, high = mean_ci95(rates)
        interval = f" [{low:.4f}, {high:.4f}]" if len(rates) > 1 else ""
        per_run = ", ".join(f"{p.held_out[0]:.4f} ({p.frames:,})" for p in pick)
        lines.append(f"| {rule} | {per_run} | {mean:.4f}{interval} | {min(rates):.4f} |")
    names = sorted(set(f"{b:.4f}" for b in bases))
    lines += ["", f"The baseline (pursuit; the course-over-ground pursuit under a current) "
              f"passes from {', '.join(names)} of the held-out starts.", ""]
    return "\n".join(lines)


def run_folders(folders: list[Path]) -> list[Path]:
    """Each folder as a run, or a multirun folder's finished jobs."""
    runs = []
    for folder in folders:
        if not folder.is_dir():
            raise FileNotFoundError(f"{folder}: no such folder")
        runs += ([folder] if (folder / ".hydra" / "config.yaml").is_file()
                 else finished_jobs(folder))
    return runs


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m shiprl.selection", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("folders", nargs="+", type=Path, metavar="RUN",
                        help="run folders trained with eval.save_policies=true, or multirun "
                             "folders of them")
    parser.add_argument("--validation-starts", type=int, default=DEFAULT_VALIDATION_STARTS,
                        help="validation starts of the run's validation seed "
                             f"(default {DEFAULT_VALIDATION_STARTS})")
    parser.add_argument("--num-starts", type=int, default=DEFAULT_NUM_STARTS,
                        help=f"held-out starts (default {DEFAULT_NUM_STARTS})")
    parser.add_argument("--start-seed", type=int, default=DEFAULT_START_SEED,
                        help=f"seed of the held-out starts (default {DEFAULT_START_SEED}; "
                             "never a run's validation or test seed)")
    parser.add_argument("--output", type=Path, default=None,
                        help="also write the tables to this Markdown file")
    args = parser.parse_args(argv)
    return print_markdown(
        lambda: build_table(run_folders(args.folders), args.validation_starts,
                            args.num_starts, args.start_seed,
                            log=lambda line: print(line, file=sys.stderr)),
        args.output)

