"""How many start states can be steered through the gate at all:
``python -m shiprl.reachability [POLICY ...]``.

A learner's success on the random starts reads differently once it is known how many of
those starts any controller can save: a ship that starts a few metres from a wall, heading
out, leaves the field whatever it is told (its turning rate lags the command with the time
constant T). This module estimates that set for the one gate of the paper's task, with or
without a current, with a family of simple controllers: turn hard to one side
(``-max_rate`` or ``+max_rate``) for ``k`` steps, then steer with the pursuit baseline (under a
current the course-over-ground pursuit, ``cog_pursuit``, which compensates it). ``k = 0`` is
that pursuit itself. A start is *reachable* when some member of the family passes the gate
from it within the time limit.

The reachable fraction is a lower bound of what the best controller attains (each member is a
controller that passes from those starts), and the starts outside it are what the family
cannot save, not a proof that nothing can. On the 1000 test starts the pursuit passes from
97.5% and the family from 98.1%; every start outside it lies within about 20 m of a wall,
heading out (docs/results.md, "How close to the attainable").

Given controllers (run folders, ``policy.pt`` files or baselines, as ``shiprl.evaluate``'s
``policy=``) are rolled from the same starts, and the
table says where each one loses starts the family saves.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from shiprl.analysis.report import DEFAULT_NUM_STARTS, DEFAULT_START_SEED, print_markdown
from shiprl.envs.dynamics import CurrentParams, ShipParams, transition
from shiprl.envs.task import observe, start_ground_velocity
from shiprl.evaluation.baselines import PursuitController
from shiprl.evaluation.evaluate import check_count, load_controller, make_starts
from shiprl.evaluation.rollout import PASSED, rollout

#: the default family: hard turns of 5, 10, ..., 200 steps (up to 40 s) to either side
MAX_TURN_STEPS = 200
TURN_STEP = 5


@dataclass
class Reachability:
    """Per start (index-aligned with ``starts``): whether the pursuit passes, whether some
    member of the family does, and a hard turn that saves it where the pursuit does not."""

    starts: torch.Tensor  # [M, 4], or [M, 6] with the current (c_x, c_y)
    pursuit: np.ndarray  # [M] bool: the pursuit baseline passes
    reachable: np.ndarray  # [M] bool: some member of the family passes
    turn: np.ndarray  # [M] int: a saving hard turn, -1 (left) or +1 (right); else 0
    turn_steps: np.ndarray  # [M] int: how many steps it turns hard (0 where turn is 0)


def family(max_turn_steps: int = MAX_TURN_STEPS, turn_step: int = TURN_STEP
           ) -> list[tuple[int, int]]:
    """The members as ``(direction, steps)``: the pursuit ``(0, 0)`` first, then every hard
    turn of ``turn_step, 2 turn_step, ..., max_turn_steps`` steps to the left (-1), then to
    the right (+1)."""
    check_count("max_turn_steps", max_turn_steps)
    check_count("turn_step", turn_step)
    if turn_step > max_turn_steps:
        raise ValueError(f"turn_step={turn_step} is invalid: expected at most "
                         f"max_turn_steps={max_turn_steps}")
    steps = range(turn_step, max_turn_steps + 1, turn_step)
    return [(0, 0)] + [(d, k) for d in (-1, 1) for k in steps]


def base_controller(params: ShipParams) -> PursuitController:
    """The member with no turn: the pursuit, over ground under a current (``cog_pursuit``)."""
    return PursuitController(params, over_ground=params.has_current)


@torch.no_grad()
def _passes(starts: torch.Tensor, members: list[tuple[int, int]], params: ShipParams
            ) -> torch.Tensor:
    """``[len(members), M]``: whether each member passes the gate from each start. A start's
    remaining members stop sailing once one of them has passed, so a False there means
    "not needed" as well as "fails"; only the rows still sailing are simulated."""
    m, v = starts.shape[0], len(members)
    row = torch.arange(v * m)  # member-major: row i * m + j is member i from start j
    state = starts[:, :4].repeat(v, 1)
    current = ground = None
    if params.has_current:
        current = starts[:, 4:6].repeat(v, 1)
        ground = start_ground_velocity(state, current, params)
    hard = torch.tensor([d * params.max_rate for d, _ in members]).repeat_interleave(m)
    turning = torch.tensor([k for _, k in members]).repeat_interleave(m)
    pursuit = base_controller(params)
    passed = torch.zeros(v * m, dtype=torch.bool)
    for step in range(params.max_steps):
        steer = pursuit(observe(state, params, ground)).squeeze(-1)
        action = torch.where(step < turning, hard, steer)
        result = transition(state, action.unsqueeze(-1), params, current, check_action=False)
        passed[row[result.gate_passed]] = True
        saved = passed.reshape(v, m).any(0)
        keep = ~(result.gate_passed | result.out_of_bounds) & ~saved[row % m]
        if not bool(keep.any()):
            break
        row, state = row[keep], result.next_state[keep]
        turning, hard = turning[keep], hard[keep]
        if current is not None:
            current, ground = current[keep], result.ground_velocity[keep]
    return passed.reshape(v, m)


def reachability(starts: torch.Tensor, params: ShipParams | None = None,
                 max_turn_steps: int = MAX_TURN_STEPS, turn_step: int = TURN_STEP
                 ) -> Reachability:
    """Roll the pursuit from every start, then every hard turn of the family from the starts
    the pursuit loses (one batch of members x starts ships), each until it passes, leaves
    the field or reaches ``params.max_steps``. With a current, ``starts`` are ``[M, 6]``
    rows (the state, then the current), as :func:`shiprl.evaluation.evaluate.make_starts`
    draws them."""
    params = params or ShipParams()
    _check_one_gate(params, "the task")
    members = family(max_turn_steps, turn_step)
    width = 6 if params.has_current else 4
    starts = torch.as_tensor(starts, dtype=torch.float32)
    if starts.dim() != 2 or starts.shape[1] != width:
        raise ValueError(f"starts have shape {tuple(starts.shape)}: expected (M, {width}) rows "
                         f"for a current of up to {params.current.max_speed} m/s")
    pursuit = _passes(starts, members[:1], params)[0]
    lost = (~pursuit).nonzero().flatten()
    turns = _passes(starts[lost], members[1:], params)  # [members - 1, lost]
    saved = turns.any(0)
    first = turns.int().argmax(0)  # the first member that passed, where one did
    turn = torch.zeros(len(starts), dtype=torch.int64)
    steps = torch.zeros(len(starts), dtype=torch.int64)
    turn[lost[saved]] = torch.tensor([d for d, _ in members[1:]])[first[saved]]
    steps[lost[saved]] = torch.tensor([k for _, k in members[1:]])[first[saved]]
    reachable = pursuit.clone()
    reachable[lost] = saved
    return Reachability(starts, pursuit.numpy(), reachable.numpy(), turn.numpy(), steps.numpy())


def _check_one_gate(params: ShipParams, what: str) -> None:
    if params.has_course:
        raise ValueError(f"reachability covers the paper's one gate (with or without a "
                         f"current): {what} has course {params.course.name}")


def compare(name: str, passed: np.ndarray, reach: Reachability) -> dict:
    """One controller's row: its success and where it differs from the pursuit and the
    reachable set."""
    return {
        "controller": name,
        "success": float(passed.mean()),
        "passes where the pursuit fails": int((passed & ~reach.pursuit).sum()),
        "fails where the pursuit passes": int((~passed & reach.pursuit).sum()),
        "fails on reachable starts": int((~passed & reach.reachable).sum()),
        "passes outside the reachable set": int((passed & ~reach.reachable).sum()),
    }


def build_table(num_starts: int = DEFAULT_NUM_STARTS, start_seed: int = DEFAULT_START_SEED,
                policies: tuple[str, ...] = (), max_turn_steps: int = MAX_TURN_STEPS,
                turn_step: int = TURN_STEP, current_max_speed: float = 0.0) -> str:
    """The Markdown table of the pursuit, the family and each controller of ``policies``
    (run folders, ``policy.pt`` files or baselines, as ``shiprl.evaluate``'s ``policy=``)
    on ``num_starts`` random starts drawn with ``start_seed``: the paper's task, or with
    ``current_max_speed`` > 0 its gate under a current of up to that speed (m/s)."""
    params = ShipParams(current=CurrentParams(max_speed=current_max_speed))
    starts = make_starts("random", num_starts, start_seed, params)
    family(max_turn_steps, turn_step)  # refuse a bad family before any work
    loaded = []
    for spec in policies:
        controller = load_controller(str(spec))
        _check_one_gate(controller.params, str(spec))
        if controller.params.current.max_speed != params.current.max_speed:
            raise ValueError(f"{spec} is of a task with a current of up to "
                             f"{controller.params.current.max_speed} m/s, not "
                             f"{params.current.max_speed} m/s: pass --current-max-speed "
                             f"{controller.params.current.max_speed}")
        loaded.append((str(spec), controller.module))
    reach = reachability(starts, params, max_turn_steps, turn_step)
    base = "cog_pursuit baseline" if params.has_current else "pursuit baseline"
    rows = [compare(base, reach.pursuit, reach),
            compare(f"reachable: a hard turn of 0-{max_turn_steps} steps, then the pursuit",
                    reach.reachable, reach)]
    for name, module in loaded:
        episodes = rollout(module, starts, params)
        rows.append(compare(name, episodes.outcome == PASSED, reach))
    columns = list(rows[0])
    lines = [
        f"## Reachability: {num_starts} random starts (seed {start_seed}), "
        + (f"the gate under a current of up to {params.current.max_speed} m/s (the pursuit: "
           "cog_pursuit)" if params.has_current else "the paper's task"),
        "",
        "| " + " | ".join(columns) + " |",
        "|" + "|".join("---" if c == "controller" else "---:" for c in columns) + "|",
    ]
    for row in rows:
        cells = [f"{row[c]:.3f}" if c == "success" else str(row[c]) for c in columns]
        lines.append("| " + " | ".join(cells) + " |")
    outside = ~reach.reachable
    farthest = _wall_distance(starts[outside], params)
    lines += [
        "",
        f"{int(outside.sum())} starts no member of the family saves; their distance to the "
        f"nearest wall: at most {farthest:.1f} m. The pursuit's losses "
        f"that a hard turn saves: {int((reach.reachable & ~reach.pursuit).sum())}.",
    ]
    return "\n".join(lines) + "\n"


def _wall_distance(starts: torch.Tensor, params: ShipParams) -> float:
    """The largest distance of ``starts`` to their nearest wall, m (0 for no start)."""
    if starts.numel() == 0:
        return 0.0
    xy = starts[:, :2]
    return float(torch.minimum(xy, params.field_size - xy).min(-1).values.max())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m shiprl.reachability", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("policies", nargs="*", metavar="POLICY",
                        help="run folders, policy.pt files or baseline:NAME (of the task: "
                             "one gate, the current's speed as given) to compare, as "
                             "shiprl.evaluate's policy=")
    parser.add_argument("--num-starts", type=int, default=DEFAULT_NUM_STARTS,
                        help=f"random starts (default {DEFAULT_NUM_STARTS}, the test starts)")
    parser.add_argument("--start-seed", type=int, default=DEFAULT_START_SEED,
                        help=f"seed of the starts (default {DEFAULT_START_SEED}, the test seed)")
    parser.add_argument("--max-turn-steps", type=int, default=MAX_TURN_STEPS,
                        help=f"longest hard turn, in steps (default {MAX_TURN_STEPS})")
    parser.add_argument("--turn-step", type=int, default=TURN_STEP,
                        help=f"spacing of the turn lengths, in steps (default {TURN_STEP})")
    parser.add_argument("--current-max-speed", type=float, default=0.0,
                        help="m/s: a current of up to this speed, drawn per start as the "
                             "evaluation draws it (default 0: the paper's task)")
    parser.add_argument("--output", type=Path, default=None,
                        help="also write the table to this Markdown file")
    args = parser.parse_args(argv)
    return print_markdown(
        lambda: build_table(args.num_starts, args.start_seed, tuple(args.policies),
                            args.max_turn_steps, args.turn_step, args.current_max_speed),
        args.output)

