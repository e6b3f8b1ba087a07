"""``ShipSteeringEnv``: N ships stepping at once as a TorchRL ``EnvBase``.

The environment is stateless in the TorchRL sense: the ship state travels in the tensordict
(``"observation"``) together with a per-ship ``"step_count"``, so partial resets, collectors
and replay need no hidden state beyond the random generator.

Keys (all with leading batch dimension ``[N]``):

- ``observation`` float ``[N, 4]``: x, y (m), theta (rad, from north towards east),
  theta_dot (rad/s); raw SI units (policies normalise internally).
- ``action`` float ``[N, 1]``: desired turning rate r in rad/s, bounded to +-pi/12; an
  out-of-range value is clipped, a non-finite one raises ``ValueError``.
- ``reward`` ``[N, 1]``; ``done`` / ``terminated`` / ``truncated`` bool ``[N, 1]``: passing the
  gate and leaving the field terminate, reaching ``max_steps`` truncates.
- ``success`` and ``out_of_bounds`` bool ``[N, 1]``: why an episode ended, for counting.
- ``step_count`` int64 ``[N, 1]``: steps since the ship's last reset.

With a water current (``params.current.max_speed > 0``) the observation gains the ground
velocity (u, v) and the tensordict carries the episode's ``current`` ``[N, 2]`` (not observed,
for evaluation and figures); with a course (``params.course``) the observation gains the ends
of the target gate and the next one, and the tensordict carries ``course`` ``[N, K, 4]``,
``target_gate`` and ``gates_passed`` ``[N, 1]``. The layout is
:func:`shiprl.envs.task.observation_layout`; the state is always ``observation[..., :4]``.

Reset options: ``init="fixed"`` (the paper's start (50, 50, pi/2, 0)) or ``"random"``
(uniform over the field, heading and turning rate); or pass ``"start_state"`` ``[N, 4]`` in
the reset tensordict (see :meth:`ShipSteeringEnv.reset_to`) to start from given states.
``edge_fraction`` replaces that share of the random starts with ones near the field's edge,
heading out of it (:func:`sample_edge_starts`): a training distribution only.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from shiprl.envs.dynamics import ShipParams, wrap_angle
from shiprl.envs.rewards import RewardParams, step_reward
from shiprl.envs.task import (
    course_step,
    observation_layout,
    observe,
    sample_courses,
    sample_currents,
    start_ground_velocity,
    start_layout,
)

INITS = ("fixed", "random")
FIXED_START = (50.0, 50.0, math.pi / 2, 0.0)
MAX_BATCH = 1 << 24
STEP_FLAGS = ("success", "out_of_bounds", "done", "terminated", "truncated")  # bool, per ship


def sample_starts(
    n: int, init: str, params: ShipParams, generator: torch.Generator | None, device=None,
    dtype=torch.float32,
) -> torch.Tensor:
    """Start states ``[n, 4]`` for ``init`` in ("fixed", "random")."""
    if init == "fixed":
        return torch.tensor(FIXED_START, dtype=dtype, device=device).expand(n, 4).clone()
    if init != "random":
        raise ValueError(f"init={init!r} is invalid: expected one of {INITS}")
    u = torch.rand(n, 4, generator=generator, device=device, dtype=dtype)
    low = torch.tensor([0.0, 0.0, -math.pi, -params.max_rate], dtype=dtype, device=device)
    span = torch.tensor(
        [params.field_size, params.field_size, 2 * math.pi, 2 * params.max_rate],
        dtype=dtype,
        device=device,
    )
    starts = low + u * span
    starts[:, 2] = starts[:, 2].clamp(max=math.pi - 1e-6)  # keep theta in [-pi, pi)
    return starts


def sample_edge_starts(
    n: int, params: ShipParams, width: float, generator: torch.Generator | None, device=None,
    dtype=torch.float32,
) -> torch.Tensor:
    """Start states ``[n, 4]`` within ``width`` metres of a wall, heading out of the field.

    The wall is one of the four with equal chance, the position uniform along it and in depth,
    the heading uniform within 90 degrees of the wall's outward normal and the turning rate
    uniform in its bound. These are the starts where the direction of the first turn decides
    whether the ship stays in the field (docs/results.md, "How close to the attainable");
    uniform starts seldom give them.
    """
    size = params.field_size
    u = torch.rand(n, 5, generator=generator, device=device, dtype=dtype)
    wall = (u[:, 0] * 4).long().clamp(max=3)  # 0: west (x = 0), 1: east, 2: south (y = 0), 3: north
    along, depth = u[:, 1] * size, u[:, 2] * width
    x = torch.where(wall == 0, depth, torch.where(wall == 1, size - depth, along))
    y = torch.where(wall == 2, depth, torch.where(wall == 3, size - depth, along))
    outward = torch.tensor([-math.pi / 2, math.pi / 2, math.pi, 0.0], dtype=dtype,
                           device=device)[wall]  # headings from north towards east
    theta = wrap_angle(outward + (u[:, 3] - 0.5) * math.pi)
    rate = (2 * u[:, 4] - 1) * params.max_rate
    return torch.stack((x, y, theta, rate), -1)


def check_edge_starts(init: str, fraction: float, width: float, params: ShipParams,
                      names: tuple[str, str] = ("edge_fraction", "edge_width")) -> None:
    """Raise ``ValueError`` for an edge-start share outside [0, 1], one with fixed starts, or
    a depth outside (0, field_size / 2]; ``names`` are what the message calls the two values
    (the config passes its keys)."""
    fraction_name, width_name = names
    if not 0.0 <= fraction <= 1.0:
        raise ValueError(f"{fraction_name}={fraction!r} is invalid: expected a number in [0, 1]")
    if fraction > 0 and init != "random":
        raise ValueError(f"{fraction_name}={fraction!r} is invalid: expected 0 with "
                         f"init={init!r} (edge starts replace random starts)")
    if not 0.0 < width <= params.field_size / 2:
        raise ValueError(f"{width_name}={width!r} is invalid: expected a number in "
                         f"(0, {params.field_size / 2}] m")


def draw_starts(
    n: int, init: str, params: ShipParams, generator: torch.Generator | None, device=None,
    dtype=torch.float32, edge_fraction: float = 0.0, edge_width: float = 40.0,
) -> torch.Tensor:
    """The environments' own start states: :func:`sample_starts`, then, with
    ``edge_fraction > 0``, each replaced with that chance by one of
    :func:`sample_edge_starts` (drawn after the starts, from the same generator)."""
    starts = sample_starts(n, init, params, generator, device, dtype)
    if edge_fraction > 0:
        pick = torch.rand(n, 1, generator=generator, device=device, dtype=dtype)
        edge = sample_edge_starts(n, params, edge_width, generator, device, dtype)
        starts = torch.where(pick < edge_fraction, edge, starts)
    return starts


def validated_starts(
    given, params: ShipParams, n: int, dtype=torch.float32, device=None, name="start_state"
) -> torch.Tensor:
    """Given start states as a ``[n, 4]`` tensor, theta wrapped to [-pi, pi); with a current,
    ``[n, 6]`` rows (the state, then the current c_x, c_y in m/s) are accepted too.

    Raises ``ValueError`` for a wrong shape, a non-finite value, a position outside the field,
    a turning rate beyond the bound or a current faster than ``params.current.max_speed``.
    """
    p = params
    given = torch.as_tensor(given, dtype=dtype, device=device)
    widths = (4, 6) if p.has_current else (4,)
    if given.dim() != 2 or given.shape[0] != n or given.shape[1] not in widths:
        columns = " or ".join(f"({n}, {w})" for w in widths)
        raise ValueError(
            f"{name} has shape {tuple(given.shape)}: expected {columns} rows of "
            f"({', '.join(start_layout(p)[:widths[-1]])})"
        )
    current = None
    if given.shape[1] == 6:
        given, current = given[:, :4], given[:, 4:]
        speed = current.norm(dim=-1)
        fast = ~torch.isfinite(speed) | (speed > p.current.max_speed + 1e-5)
        if bool(fast.any()):
            row = int(fast.nonzero()[0])
            raise ValueError(
                f"{name} row {row} current = {current[row].tolist()} is invalid: expected a "
                f"finite current of at most env.current.max_speed = {p.current.max_speed} m/s"
            )
    x, y, theta, rate = given.unbind(-1)
    inside = (x >= 0) & (x <= p.field_size) & (y >= 0) & (y <= p.field_size)
    ok = torch.isfinite(given).all(-1) & inside & (rate.abs() <= p.max_rate + 1e-6)
    if not bool(ok.all()):
        row = int((~ok).nonzero()[0])
        raise ValueError(
            f"{name} row {row} = {given[row].tolist()} is invalid: expected x, y in "
            f"[0, {p.field_size}] m and |theta_dot| <= {p.max_rate:.6f} rad/s, all finite"
        )
    # wrap only what lies outside [-pi, pi): wrapping rounds, and in-range values stay exact
    theta = torch.where((theta >= -math.pi) & (theta < math.pi), theta, wrap_angle(theta))
    state = torch.stack((x, y, theta, rate.clamp(-p.max_rate, p.max_rate)), -1)
    return state if current is None else torch.cat((state, current), -1)


class ShipStep(NamedTuple):
    """What :func:`ship_step` returns, batched ``[N, ...]`` as the environment writes it."""

    next_state: torch.Tensor  # [N, 4]
    ground_velocity: torch.Tensor | None  # [N, 2] with a current, else None
    gates_passed: torch.Tensor | None  # [N, 1] int64 with a course (the target after the step)
    step_count: torch.Tensor  # [N, 1] int64
    reward: torch.Tensor  # [N, 1]
    success: torch.Tensor  # [N, 1] bool
    out_of_bounds: torch.Tensor  # [N, 1] bool
    terminated: torch.Tensor  # [N, 1] bool
    truncated: torch.Tensor  # [N, 1] bool
    done: torch.Tensor  # [N, 1] bool


SHIP_STEP_FLAGS = ("success", "out_of_bounds", "terminated", "truncated", "done")  # bools


def ship_step(state: torch.Tensor, action: torch.Tensor, step_count: torch.Tensor,
              params: ShipParams, reward: RewardParams, current: torch.Tensor | None = None,
              course: torch.Tensor | None = None, passed: torch.Tensor | None = None,
              check_action: bool = True) -> ShipStep:
    """Every per-ship computation of one environment step, on plain tensors: the task's step
    (:func:`shiprl.envs.task.course_step`), the reward, the step count and the done flags.
    Kept apart from the tensordict work so that ``compile_step=True`` fuses all of it into a few
    loops over the ships, not only the physics."""
    stepped = course_step(state, action, params, current, course, passed, check_action,
                          reward.shaped)
    result = stepped.result
    steps = step_count + 1
    success = stepped.success.unsqueeze(-1)
    out = stepped.out_of_bounds.unsqueeze(-1)
    terminated = success | out
    truncated = (steps >= params.episode_steps) & ~terminated
    gates = None if passed is None else stepped.target.unsqueeze(-1)
    return ShipStep(result.next_state, result.ground_velocity, gates, steps,
                    step_reward(result, reward).unsqueeze(-1), success, out, terminated,
                    truncated, terminated | truncated)


class ShipSteeringEnv(EnvBase):
    """The ship-steering task of Miller, Sutton & Werbos as used by Tuyen et al. (2017).

    Args:
        num_ships: batch size N (1 to 2**24).
        init: "fixed" or "random" start states.
        params: physical/task constants (:class:`ShipParams`), paper values by default.
        reward: :class:`RewardParams` (kind "paper", "track", "span", "progress" or "time",
            success bonus, failure penalty).
        seed: seed of the environment's own ``torch.Generator`` (random starts).
        device, dtype: where and in which float type ships are simulated (float32 default).
        check_actions: refuse a non-finite action on every step (one host synchronisation
            per step). The trainer turns it off and checks each collected batch instead.
        compile_step: step the ships through ``torch.compile`` (:func:`ship_step`: the
            dynamics, reward and done flags in one fused kernel instead of dozens of small
            ones; worth its compile time at large ``num_ships``). Not ``compile``: TorchRL's
            ``EnvBase`` takes that keyword itself (it compiles ``step_and_maybe_reset``).
        edge_fraction, edge_width: with random starts, each drawn start is replaced with
            chance ``edge_fraction`` by one of :func:`sample_edge_starts` (``edge_width``
            metres deep). 0, the default, draws nothing more: the paper's starts exactly.
    """

    batch_locked = True

    def __init__(
        self,
        num_ships: int = 1,
        init: str = "fixed",
        params: ShipParams | None = None,
        reward: RewardParams | None = None,
        seed: int | None = None,
        device: str | torch.device = "cpu",
        dtype: torch.dtype = torch.float32,
        check_actions: bool = True,
        compile_step: bool = False,
        edge_fraction: float = 0.0,
        edge_width: float = 40.0,
    ):
        if isinstance(num_ships, bool) or not isinstance(num_ships, int) or not (
            1 <= num_ships <= MAX_BATCH
        ):
            raise ValueError(
                f"num_ships={num_ships!r} is invalid: expected an integer in [1, {MAX_BATCH}]"
            )
        if init not in INITS:
            raise ValueError(f"init={init!r} is invalid: expected one of {INITS}")
        if dtype not in (torch.float32, torch.float64):
            raise ValueError(f"dtype={dtype} is invalid: expected torch.float32 or torch.float64")
        super().__init__(device=device, batch_size=torch.Size([num_ships]))
        self.params = params if params is not None else ShipParams()
        self.reward_params = reward if reward is not None else RewardParams()
        self.init = init
        check_edge_starts(init, edge_fraction, edge_width, self.params)
        self.edge_fraction, self.edge_width = float(edge_fraction), float(edge_width)
        self.dtype = dtype
        self.check_actions = check_actions
        if compile_step:
            from shiprl.training.compile import compile_column_major

            self._ship_step = compile_column_major(ship_step, SHIP_STEP_FLAGS, dynamic=False)
        else:
            self._ship_step = ship_step
        self._generator = torch.Generator(device=self.device)
        self._make_specs()
        self.set_seed(0 if seed is None else seed)

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        p, n, dev, dt = self.params, self.batch_size, self.device, self.dtype
        margin = p.speed * p.dt  # a ship may end its last step just outside the field
        low = [-margin, -margin, -math.pi, -p.max_rate]
        high = [p.field_size + margin, p.field_size + margin, math.pi, p.max_rate]
        if p.has_current:
            margin += p.current.max_speed * p.dt
            low[:2], high[:2] = [-margin] * 2, [p.field_size + margin] * 2
            fastest = p.speed + p.current.max_speed
            low, high = low + [-fastest] * 2, high + [fastest] * 2
        if p.has_course:
            low, high = low + [0.0] * 8, high + [p.field_size] * 8
        width = len(low)
        low, high = torch.tensor(low, dtype=dt), torch.tensor(high, dtype=dt)
        flag = Bounded(0, 1, shape=(*n, 1), dtype=torch.bool, device=dev)
        extra = {}
        if p.has_current:
            extra["current"] = Unbounded(shape=(*n, 2), dtype=dt, device=dev)
        if p.has_course:
            k = p.num_gates
            extra["course"] = Bounded(0, p.field_size, shape=(*n, k, 4), dtype=dt, device=dev)
            extra["target_gate"] = Bounded(0, k - 1, shape=(*n, 1), dtype=torch.int64,
                                           device=dev)
            extra["gates_passed"] = Bounded(0, k, shape=(*n, 1), dtype=torch.int64, device=dev)
        self.observation_spec = Composite(
            observation=Bounded(
                low.expand(*n, width), high.expand(*n, width), shape=(*n, width), dtype=dt,
                device=dev,
            ),
            step_count=Bounded(0, p.episode_steps, shape=(*n, 1), dtype=torch.int64,
                               device=dev),
            success=flag.clone(),
            out_of_bounds=flag.clone(),
            **extra,
            shape=n,
            device=dev,
        )
        self.action_spec = Bounded(-p.max_rate, p.max_rate, shape=(*n, 1), dtype=dt, device=dev)
        self.reward_spec = Unbounded(shape=(*n, 1), dtype=dt, device=dev)
        self.done_spec = Composite(
            done=flag.clone(), terminated=flag.clone(), truncated=flag.clone(), shape=n, device=dev
        )

    # ------------------------------------------------------------------ seeding
    def _set_seed(self, seed: int | None) -> None:
        self._generator.manual_seed(int(seed) if seed is not None else 0)

    # ------------------------------------------------------------------ reset
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        """Fresh episodes for every ship, or with a ``"_reset"`` mask for the masked ships.

        Only the ships that start anew draw from the generator and are observed, so the
        collector's resets of a few finished ships among many cost what those few cost. The
        other ships' entries are those of ``tensordict`` where it has them and zeros where it
        does not (``EnvBase.reset`` keeps the running ships' own values either way)."""
        n = self.batch_size[0]
        mask = tensordict.get("_reset", None) if tensordict is not None else None
        rows = mask.reshape(n).nonzero().squeeze(-1) if mask is not None else None
        if rows is not None and rows.numel() == n:
            rows = None
        given = tensordict.get("start_state", None) if tensordict is not None else None
        if given is not None:
            given = self._validated_starts(given)
            if rows is not None:
                given = given[rows]
        fresh = self._fresh_episodes(n if rows is None else rows.numel(), given)
        if rows is None:
            return fresh
        return self._placed(fresh, rows, tensordict)

    def _fresh_episodes(self, k: int, given: torch.Tensor | None = None) -> TensorDictBase:
        """``k`` new episodes (batch ``[k]``): every entry a reset writes, from the given
        starts ``[k, 4 | 6]`` or drawn as the generator's next ``k`` starts, then currents,
        then courses (same seed: same starts, currents and courses)."""
        p, dev, dt = self.params, self.device, self.dtype
        current = None
        if given is not None:
            starts = given
            if starts.shape[-1] == 6:
                starts, current = starts[:, :4], starts[:, 4:]
        else:
            starts = draw_starts(k, self.init, p, self._generator, dev, dt,
                                 self.edge_fraction, self.edge_width)
        parts = {}
        if p.has_current:
            drawn = sample_currents(k, p, self._generator, dev, dt)
            parts["current"] = drawn if current is None else current
        if p.has_course:
            parts["course"] = sample_courses(k, p, self._generator, dev, dt)
            parts["gates_passed"] = torch.zeros(k, 1, dtype=torch.int64, device=dev)
        parts["state"] = starts
        out = self._observed(TensorDict(batch_size=torch.Size([k]), device=dev), parts,
                             ground=None)
        # a fresh episode: no step taken, no flag set
        out.set("step_count", torch.zeros(k, 1, dtype=torch.int64, device=dev))
        for key in STEP_FLAGS:
            out.set(key, torch.zeros(k, 1, dtype=torch.bool, device=dev))
        return out

    def maybe_reset(self, tensordict: TensorDictBase) -> TensorDictBase:
        """``EnvBase.maybe_reset`` with the same result: the ships marked ``"done"`` start new
        episodes (the generator's next draws, one per ship), every other entry is kept.

        TorchRL's own path goes through ``reset``, whose partial-reset merge rewrites every
        entry of every ship with ``where`` after ``_reset`` has placed the new rows among
        zeros; with a few finished ships among thousands that merge cost as much as a
        third of the step. Here the new episodes are written at their rows into copies of
        the entries (copies: the collector keeps the old tensors as the step's ``"next"``),
        and a key the input lacks is zero on the running ships, as TorchRL pads it."""
        done = tensordict.get("done", None)
        if done is None:
            return super().maybe_reset(tensordict)
        rows = done.reshape(-1).nonzero().squeeze(-1)
        if rows.numel() == 0:
            return tensordict
        fresh = self._fresh_episodes(rows.numel())
        keys = list(tensordict.keys(True, True))
        present = set(keys)
        keys += [key for key in fresh.keys(True, True) if key not in present]
        return tensordict.update(self._placed(fresh, rows, tensordict, keys))

    def _placed(self, fresh: TensorDictBase, rows: torch.Tensor, tensordict: TensorDictBase,
                keys: list | None = None) -> TensorDictBase:
        """The whole batch of each of ``keys`` (``fresh``'s by default) with ``fresh`` (the
        new episodes) at ``rows``: the other rows are ``tensordict``'s values, or zeros for a
        key it does not have; a key ``fresh`` lacks is zero at ``rows``. Copies, never the
        input's tensors written in place."""
        n = self.batch_size[0]
        out = TensorDict(batch_size=self.batch_size, device=self.device)
        for key in fresh.keys(True, True) if keys is None else keys:
            old, new = tensordict.get(key, None), fresh.get(key, None)
            full = old.clone() if old is not None else new.new_zeros((n, *new.shape[1:]))
            full[rows] = new if new is not None else 0
            out.set(key, full)
        return out

    def _observed(self, out: TensorDictBase, parts: dict, ground) -> TensorDictBase:
        """Write the observation (and the task's hidden keys) of ``parts`` into ``out``."""
        p = self.params
        state = parts["state"]
        if p.has_current:
            out.set("current", parts["current"])
            if ground is None:
                ground = start_ground_velocity(state, parts["current"], p)
        target = None
        if p.has_course:
            passed = parts["gates_passed"]
            target = passed.squeeze(-1)
            out.set("course", parts["course"])
            out.set("gates_passed", passed)
            out.set("target_gate", passed.clamp(max=p.num_gates - 1))
        out.set("observation", observe(state, p, ground, parts.get("course"), target))
        return out

    def _validated_starts(self, given: torch.Tensor) -> torch.Tensor:
        return validated_starts(given, self.params, self.batch_size[0], self.dtype, self.device)

    @property
    def observation_layout(self) -> tuple[str, ...]:
        """The names of the observation's entries, in order."""
        return observation_layout(self.params)

    def reset_to(self, states: torch.Tensor) -> TensorDictBase:
        """Reset every ship to the given start states ``[N, 4]`` (x, y, theta, theta_dot), or
        with a current ``[N, 6]`` (then c_x, c_y in m/s; 4 columns draw the currents)."""
        states = self._validated_starts(states)  # a wrong shape is a ValueError, not a TD error
        return self.reset(TensorDict(start_state=states, batch_size=self.batch_size,
                                     device=self.device))

    # ------------------------------------------------------------------ step
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        p = self.params
        observation = tensordict.get("observation")
        state = observation[:, :4] if observation.shape[-1] != 4 else observation
        action = tensordict.get("action").to(state.dtype)  # a float64 action must not leak
        current = tensordict.get("current") if p.has_current else None
        course = tensordict.get("course") if p.has_course else None
        passed = tensordict.get("gates_passed").squeeze(-1) if p.has_course else None
        out = self._ship_step(state, action, tensordict.get("step_count"), p,
                              self.reward_params, current, course, passed, self.check_actions)
        observed = p.has_current or p.has_course  # the observation is more than the state
        entries = {} if observed else {"observation": out.next_state}
        entries.update(step_count=out.step_count, success=out.success,
                       out_of_bounds=out.out_of_bounds, reward=out.reward, done=out.done,
                       terminated=out.terminated, truncated=out.truncated)
        td = TensorDict(entries, batch_size=self.batch_size, device=self.device)
        if not observed:
            return td
        parts = {"state": out.next_state, "current": current, "course": course,
                 "gates_passed": out.gates_passed}
        return self._observed(td, parts, out.ground_velocity)
