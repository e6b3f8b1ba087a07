"""Evaluate a controller on a set of start states: ``python -m shiprl.evaluate``.

The controller (``policy=``) is a run folder, an exported ``policy.pt`` or a baseline
(``baseline:pursuit``, ``baseline:random``); the start states (``starts=``) are ``fixed``,
``random`` (``num_starts`` of them, drawn with ``start_seed``) or a CSV file of
``x,y,theta,theta_dot`` rows. All episodes run at once in the batched environment. Written to
``output_dir``: ``evaluation_<label>.csv`` per controller (one row per episode:
``x,y,theta,theta_dot,outcome,steps,return``) and ``evaluation.json`` (the summaries); a short
table is printed. A learned policy is reported next to the baselines on the same starts.

Example::

    python -m shiprl.evaluate policy=outputs/2026-01-01/12-00-00 starts=random num_starts=5000

This module also reads run folders for the figures and the report (:func:`load_run_config`,
:func:`load_policy`; task parameters come from :mod:`shiprl.validation`).
"""

from __future__ import annotations

import csv
import json
import math
import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from shiprl.envs.dynamics import CourseParams, CurrentParams, ShipParams
from shiprl.envs.rewards import RewardParams
from shiprl.envs.ship_env import ShipSteeringEnv, sample_starts
from shiprl.envs.task import CURRENT_COLUMNS, observation_layout, sample_currents
from shiprl.evaluation.baselines import BASELINES, make_baseline
from shiprl.evaluation.rollout import (
    RolloutResult,
    one_cpu_thread,
    rollout,
    steps_on_common_successes,
    success_by_current,
    summarize,
)
from shiprl.training.export import VALIDATED_DIR, policy_layout
from shiprl.validation import reward_params, ship_params

BASELINE_PREFIX = "baseline:"
START_KINDS = ("fixed", "random")
EPISODE_COLUMNS = ("x", "y", "theta", "theta_dot", "outcome", "steps", "return")
STATE_COLUMNS = EPISODE_COLUMNS[:4]
COURSES = ("paper", "slalom", "random")


@dataclass
class Controller:
    """A controller ready to roll out, with the task it was trained on."""

    label: str  # "policy", "pursuit" or "random": names the output files and table rows
    module: Any  # callable raw state [M, 4] -> action [M, 1] in rad/s
    source: str  # where it came from: a path or "baseline:<name>"
    params: ShipParams
    reward: RewardParams


# ----------------------------------------------------------------------------- run folders
def load_run_config(run_dir: str | Path):
    """The run's composed Hydra config (``.hydra/config.yaml``), or ``None`` if it has none."""
    from omegaconf import OmegaConf

    path = Path(run_dir) / ".hydra" / "config.yaml"
    if not path.is_file():
        return None
    try:
        return OmegaConf.load(path)
    except Exception as err:  # a YAML syntax error: name the file
        raise ValueError(f"{path}: not a readable YAML config: {err}") from err


def load_policy(path: str | Path, params: ShipParams | None = None):
    """Load an exported TorchScript policy and check it against the policy contract and the
    task's observation layout.

    Raises ``FileNotFoundError`` if the file is missing and ``ValueError`` naming the file if it
    is not TorchScript, records an observation layout other than the task's, or does not map
    observations ``[M, D]`` to finite actions ``[M, 1]``.
    """
    params = params or ShipParams()
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such policy file")
    try:
        module = torch.jit.load(str(path), map_location="cpu")
    except Exception as err:
        raise ValueError(f"{path}: not a TorchScript policy file ({err})") from err
    module.eval()
    layout, expected = policy_layout(module), list(observation_layout(params))
    if layout != expected:
        raise ValueError(
            f"{path}: the policy observes [{', '.join(layout)}] but the task (current up "
            f"to {params.current.max_speed} m/s, course {params.course.name}) gives "
            f"[{', '.join(expected)}]"
        )
    probe = ShipSteeringEnv(3, init="random", params=params).reset()["observation"]
    try:
        with torch.no_grad():
            out = module(probe)
    except Exception as err:
        raise ValueError(
            f"{path}: the policy fails on an observation batch of shape [3, {len(expected)}] "
            f"({', '.join(expected)}): "
            f"{str(err).strip().splitlines()[-1] if str(err).strip() else err}"
        ) from err
    if not isinstance(out, torch.Tensor) or tuple(out.shape) != (3, 1):
        shape = tuple(out.shape) if isinstance(out, torch.Tensor) else type(out).__name__
        raise ValueError(
            f"{path}: the policy maps observations [3, {len(expected)}] to {shape}: expected "
            "actions of shape [3, 1]"
        )
    if not bool(torch.isfinite(out).all()):
        raise ValueError(f"{path}: the policy returns non-finite actions {out.flatten().tolist()}")
    return module


def resolve_policy(spec: str) -> tuple[str, str]:
    """Classify ``policy=``: ``("baseline", name)``, ``("run", dir)`` or ``("file", path)``."""
    spec = str(spec)
    allowed = (
        "a run folder, a policy.pt file, or one of "
        + ", ".join(BASELINE_PREFIX + b for b in BASELINES)
    )
    if spec.startswith(BASELINE_PREFIX):
        name = spec[len(BASELINE_PREFIX):]
        if name not in BASELINES:
            raise ValueError(f"policy={spec!r} is invalid: expected {allowed}")
        return "baseline", name
    path = Path(spec)
    if path.is_dir():
        if not (path / "policy.pt").is_file():
            raise FileNotFoundError(f"{path}: run folder without policy.pt")
        return "run", str(path)
    if path.is_file():
        return "file", str(path)
    raise FileNotFoundError(f"policy={spec!r}: no such file or folder; expected {allowed}")


def load_controller(spec: str, seed: int = 0, max_steps: int | None = None,
                    current_max_speed: float | None = None,
                    course: str | None = None) -> Controller:
    """The controller named by ``policy=`` with the task (params, reward) of its run, if any.

    A ``policy.pt`` inside a run folder (or a validated policy in its ``validated/``) takes the
    task from that folder's config; a baseline or a lone file gets the default task.
    ``max_steps`` overrides the time limit, ``current_max_speed`` and ``course`` (one of
    :data:`COURSES`) the task's current and course; a policy whose observation layout does
    not match the task is refused.
    """
    kind, target = resolve_policy(spec)
    run_dir = None
    if kind == "run":
        run_dir = Path(target)
    elif kind == "file":
        folder = Path(target).parent
        if folder.name == VALIDATED_DIR:  # a run's validated/policy_<frames>.pt
            folder = folder.parent
        if (folder / ".hydra" / "config.yaml").is_file():
            run_dir = folder
    cfg = load_run_config(run_dir) if run_dir is not None else None
    params, reward = ship_params(cfg), reward_params(cfg)
    if max_steps is not None:
        params = replace(params, max_steps=max_steps)
    if current_max_speed is not None:
        params = replace(params, current=CurrentParams(max_speed=float(current_max_speed)))
    if course is not None:
        params = replace(params, course=CourseParams(name=course))
    if kind == "baseline":
        return Controller(target, make_baseline(target, params, seed), spec, params, reward)
    path = Path(target) / "policy.pt" if kind == "run" else Path(target)
    return Controller("policy", load_policy(path, params), str(path), params, reward)


# ----------------------------------------------------------------------------- start states
def make_starts(
    spec: str, num_starts: int = 1000, start_seed: int = 12345, params: ShipParams | None = None
) -> torch.Tensor:
    """Start states ``[N, 4]``: ``fixed`` (one state), ``random`` or the rows of a CSV file.
    With a current, random starts carry their current (``[N, 6]``, drawn with ``start_seed``
    after the states), and so may a CSV's rows (``current_x, current_y`` columns)."""
    params = params or ShipParams()
    if spec == "fixed":
        return sample_starts(1, "fixed", params, None)
    if spec == "random":
        check_count("num_starts", num_starts)
        gen = torch.Generator().manual_seed(int(start_seed))
        starts = sample_starts(int(num_starts), "random", params, gen)
        if params.has_current:
            starts = torch.cat((starts, sample_currents(int(num_starts), params, gen)), -1)
        return starts
    check_starts_spec(spec)
    starts = read_starts_csv(Path(spec), params)
    if starts.shape[1] == 6 and not params.has_current:
        raise ValueError(f"{spec}: rows carry a current, but the task has none "
                         "(current_max_speed=0): drop the current columns or set it")
    return starts


def check_count(name: str, value, minimum: int = 1) -> None:
    """Refuse ``value`` unless it is an integer of at least ``minimum``, naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name}={value!r} is invalid: expected an integer >= {minimum}")


def check_starts_spec(spec: str) -> None:
    """Fail early on a ``starts=`` value that is neither a start kind nor a CSV file."""
    spec = str(spec)
    if spec in START_KINDS:
        return
    path = Path(spec)
    if path.is_dir() or (path.suffix.lower() != ".csv" and not path.is_file()):
        raise ValueError(
            f"starts={spec!r} is invalid: expected one of {START_KINDS} or the path of a CSV "
            "file of x,y,theta,theta_dot rows"
        )
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such starts file")


def read_starts_csv(path: str | Path, params: ShipParams | None = None) -> torch.Tensor:
    """Start states from a CSV file, ``[N, 4]`` float32.

    Rows are ``x, y, theta, theta_dot`` in SI units, with or without a header; with a header
    the columns are found by name and other columns are ignored (so an evaluation's per-episode
    CSV is itself a starts file). Blank lines and lines starting with ``#`` are skipped. Any
    malformed row raises ``ValueError`` naming the file and the line.
    """
    params = params or ShipParams()
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such starts file")
    rows: list[list[float]] = []
    columns: list[int] | None = None
    width = None
    with path.open(newline="") as handle:
        for line_no, fields_ in enumerate(csv.reader(handle), start=1):
            cells = [c.strip() for c in fields_]
            if not cells or not any(cells) or cells[0].startswith("#"):
                continue
            if columns is None and not rows and not _all_numbers(cells):
                columns, width = _header_columns(path, line_no, cells), len(cells)
                continue
            if width is None and len(cells) in (4, 6):
                width = len(cells)  # no header: four numbers, or six with the current
            if len(cells) != width:
                raise ValueError(
                    f"{path}:{line_no}: expected {width or 4} values, got {len(cells)}: "
                    f"{fields_}"
                )
            picked = [cells[i] for i in columns] if columns is not None else cells
            rows.append(_state_row(path, line_no, picked, params))
    if not rows:
        raise ValueError(f"{path}: no start states (expected rows of x,y,theta,theta_dot)")
    return torch.tensor(rows, dtype=torch.float32)


def _all_numbers(cells: list[str]) -> bool:
    try:
        [float(c) for c in cells]
    except ValueError:
        return False
    return True


def _header_columns(path: Path, line_no: int, cells: list[str]) -> list[int]:
    missing = [c for c in STATE_COLUMNS if c not in cells]
    if missing:
        raise ValueError(
            f"{path}:{line_no}: header {cells} lacks the columns {missing}: expected "
            f"{','.join(STATE_COLUMNS)} (or rows of four numbers without a header)"
        )
    names = STATE_COLUMNS + (CURRENT_COLUMNS if all(c in cells for c in CURRENT_COLUMNS)
                             else ())
    return [cells.index(c) for c in names]


def _state_row(path: Path, line_no: int, cells: list[str], params: ShipParams) -> list[float]:
    try:
        x, y, theta, theta_dot, *current = (float(c) for c in cells)
    except ValueError:
        raise ValueError(
            f"{path}:{line_no}: {cells} is not four numbers x,y,theta,theta_dot (then "
            "current_x,current_y with a current)"
        ) from None
    if current:
        speed = math.hypot(*current)
        if not math.isfinite(speed) or speed > params.current.max_speed + 1e-6:
            raise ValueError(
                f"{path}:{line_no}: current {current} is invalid: expected at most "
                f"current_max_speed = {params.current.max_speed} m/s"
            )
    size, bound = params.field_size, params.max_rate
    if not all(math.isfinite(v) for v in (x, y, theta, theta_dot)):
        raise ValueError(f"{path}:{line_no}: non-finite value in {cells}")
    if not (0 <= x <= size and 0 <= y <= size):
        raise ValueError(
            f"{path}:{line_no}: position ({x}, {y}) is outside the field [0, {size}]^2"
        )
    if abs(theta_dot) > bound + 1e-6:
        raise ValueError(
            f"{path}:{line_no}: theta_dot={theta_dot} is outside [-{bound:.6f}, {bound:.6f}] rad/s"
        )
    return [x, y, math.remainder(theta, 2 * math.pi), theta_dot, *current]


def write_starts_csv(path: str | Path, starts) -> Path:
    """Write start states ``[N, 4]`` as a CSV with the header ``x,y,theta,theta_dot`` (and
    ``current_x,current_y`` for ``[N, 6]`` starts)."""
    path = Path(path)
    starts = np.asarray(starts)
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(STATE_COLUMNS + (CURRENT_COLUMNS if starts.shape[1] == 6 else ()))
        writer.writerows([repr(float(v)) for v in row] for row in np.asarray(starts))
    return path


# ----------------------------------------------------------------------------- evaluation
def evaluate(
    controller, starts, params: ShipParams | None = None, reward: RewardParams | None = None,
    seed: int = 0,
) -> tuple[RolloutResult, dict]:
    """Greedy rollout of ``controller`` from every start; the per-episode result and summary
    (``seed``: what the environment draws, e.g. random courses)."""
    with one_cpu_thread():
        result = rollout(controller, starts, params, reward, seed=seed)
    summary = summarize(result)
    if (params or ShipParams()).has_current:
        summary["success_by_current"] = success_by_current(result)
    return result, summary


def starts_for(controller: Controller, starts: torch.Tensor, spec: str, num_starts: int):
    """The random controller is stochastic: from the single fixed start it runs ``num_starts``
    episodes, so that its rates are estimates and not one coin flip."""
    if spec == "fixed" and getattr(controller.module, "stochastic", False):
        return starts.expand(num_starts, starts.shape[1]).clone()
    return starts


def write_episodes_csv(path: str | Path, result: RolloutResult) -> Path:
    """One row per episode: ``x,y,theta,theta_dot,outcome,steps,return`` (with a current,
    ``current_x,current_y`` after the state; with a course, ``gates_passed`` at the end)."""
    path = Path(path)
    current = CURRENT_COLUMNS if result.starts.shape[1] == 6 else ()
    gates = result.gates_passed
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(STATE_COLUMNS + current + EPISODE_COLUMNS[4:]
                        + (("gates_passed",) if gates is not None else ()))
        for i, (start, outcome, steps, ret) in enumerate(zip(
            result.starts, result.outcome, result.steps, result.returns, strict=True
        )):
            values = [repr(float(v)) for v in start]
            extra = [int(gates[i])] if gates is not None else []
            writer.writerow([*values, outcome, int(steps), repr(float(ret)), *extra])
    return path


def format_table(summaries: dict[str, dict]) -> str:
    """A fixed-width text table of summaries, one line per controller."""
    head = (
        f"{'controller':<11} {'episodes':>8} {'success':>7} {'95% CI':>15} {'out':>6} "
        f"{'timeout':>7} {'steps mean':>10} {'median':>7} {'p95':>7}"
    )
    lines = [head, "-" * len(head)]
    for label, s in summaries.items():
        low, high = s["success_ci95"]
        lines.append(
            f"{label:<11} {s['episodes']:>8d} {s['success_rate']:>7.3f} "
            f"{f'[{low:.3f}, {high:.3f}]':>15} {s['out_of_bounds_rate']:>6.3f} "
            f"{s['timeout_rate']:>7.3f} {s['mean_steps_to_gate']:>10.1f} "
            f"{s['median_steps_to_gate']:>7.1f} {s['p95_steps_to_gate']:>7.1f}"
        )
    return "\n".join(lines)


def evaluate_policy(
    policy: str,
    starts: str = "random",
    num_starts: int = 1000,
    start_seed: int = 12345,
    seed: int = 0,
    max_steps: int | None = None,
    compare_baselines: bool = True,
    output_dir: str | Path | None = None,
    current_max_speed: float | None = None,
    course: str | None = None,
) -> dict[str, dict]:
    """The whole evaluation: load, roll out, write files into ``output_dir`` (if given).

    Every argument is checked before any rollout. Returns ``{label: summary}``: the policy
    first, then (for a learned policy with ``compare_baselines``) the baselines on the same
    starts.
    """
    check_count("num_starts", num_starts)
    check_count("start_seed", start_seed, minimum=0)
    check_count("seed", seed, minimum=0)
    if max_steps is not None:
        check_count("max_steps", max_steps)
    if not isinstance(compare_baselines, bool):
        raise ValueError(
            f"compare_baselines={compare_baselines!r} is invalid: expected true or false"
        )
    if current_max_speed is not None and not (
        isinstance(current_max_speed, int | float) and math.isfinite(current_max_speed)
        and current_max_speed >= 0
    ):
        raise ValueError(f"current_max_speed={current_max_speed!r} is invalid: expected a "
                         "finite number >= 0 (m/s), or null (the run's)")
    if course is not None and course not in COURSES:
        raise ValueError(f"course={course!r} is invalid: expected one of {COURSES}, or null "
                         "(the run's)")
    check_starts_spec(starts)
    main = load_controller(policy, seed=seed, max_steps=max_steps,
                           current_max_speed=current_max_speed, course=course)
    start_states = make_starts(starts, num_starts, start_seed, main.params)
    controllers = [main]
    if compare_baselines and main.label == "policy":
        controllers += baseline_controllers(main.params, main.reward, seed)
    summaries = evaluate_controllers(controllers, starts, start_states, num_starts, output_dir,
                                     draw_seed=start_seed)
    if output_dir is not None:
        record = {"policy": str(policy), "starts": str(starts), "num_starts": num_starts,
                  "start_seed": start_seed, "seed": seed, "max_steps": main.params.max_steps,
                  "current_max_speed": main.params.current.max_speed,
                  "course": main.params.course.name, "results": summaries}
        (Path(output_dir) / "evaluation.json").write_text(json.dumps(record, indent=2) + "\n")
    return summaries


def baseline_controllers(
    params: ShipParams, reward: RewardParams | None = None, seed: int = 0
) -> list[Controller]:
    """Every baseline, set up for the given task."""
    reward = reward or RewardParams()
    names = [n for n in BASELINES if n != "cog_pursuit" or params.has_current]
    return [Controller(name, make_baseline(name, params, seed), BASELINE_PREFIX + name, params,
                       reward) for name in names]


def evaluate_controllers(
    controllers: list[Controller],
    starts_spec: str,
    start_states: torch.Tensor,
    num_starts: int = 1000,
    output_dir: str | Path | None = None,
    draw_seed: int = 0,
) -> dict[str, dict]:
    """Roll every controller out on the same start states (and the same draws of
    ``draw_seed``: random courses); ``{label: summary}``.

    With ``output_dir``, each controller's episodes go to ``evaluation_<label>.csv`` there.
    """
    out = Path(output_dir) if output_dir is not None else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    summaries: dict[str, dict] = {}
    results: dict[str, RolloutResult] = {}
    for ctrl in controllers:
        states = starts_for(ctrl, start_states, starts_spec, num_starts)
        result, summary = evaluate(ctrl.module, states, ctrl.params, ctrl.reward, draw_seed)
        summaries[ctrl.label] = {"source": ctrl.source, **summary}
        results[ctrl.label] = result
        if out is not None:
            write_episodes_csv(out / f"evaluation_{ctrl.label}.csv", result)
    first = controllers[0].label if controllers else None
    if first == "policy":  # a learned policy against each baseline, on the starts both pass
        summaries[first]["steps_vs"] = {
            label: steps_on_common_successes(results[first], other)
            for label, other in results.items()
            if label != first and len(other) == len(results[first])
        }
    return summaries


# ----------------------------------------------------------------------------- CLI
def _run(cfg) -> None:
    from omegaconf import OmegaConf

    if OmegaConf.is_missing(cfg, "policy"):
        print("error: policy is required: policy=<run folder | policy.pt | baseline:pursuit | "
              "baseline:cog_pursuit | baseline:random>", file=sys.stderr)
        sys.exit(2)
    try:
        summaries = evaluate_policy(
            policy=cfg.policy,
            starts=str(cfg.starts),
            num_starts=cfg.num_starts,
            start_seed=cfg.start_seed,
            seed=cfg.seed,
            max_steps=cfg.max_steps,
            compare_baselines=cfg.compare_baselines,
            output_dir=cfg.output_dir,
            current_max_speed=cfg.current_max_speed,
            course=cfg.course,
        )
    except (ValueError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    print(format_table(summaries))
    for label, cmp in summaries[next(iter(summaries))].get("steps_vs", {}).items():
        if not cmp["common_successes"]:
            print(f"policy vs {label}: no start passed by both")
            continue
        print(f"policy vs {label} on the {cmp['common_successes']} starts both pass: mean steps "
              f"{cmp['mean_steps']:.1f} vs {cmp['other_mean_steps']:.1f} ({cmp['ratio']:.3f}x)")
    print(f"written to {Path(cfg.output_dir).resolve()}")


def main() -> None:
    import hydra

    from shiprl.cli_help import print_help_or_exit, wants_help

    if wants_help(sys.argv[1:]):  # answered without Hydra's slow group listing (cli_help.py)
        print_help_or_exit("shiprl.evaluate", "evaluate", sys.argv[1:])
        return
    hydra.main(version_base="1.3", config_path="pkg://shiprl.conf", config_name="evaluate")(
        _run
    )()

