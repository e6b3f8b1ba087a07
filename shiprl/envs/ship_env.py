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

Reset options: ``init="fixed"`` (the paper's start (50, 50, pi/2, 0)) or ``"random"``
(uniform over the field, heading and turning rate); or pass ``"start_state"`` ``[N, 4]`` in
the reset tensordict (see :meth:`ShipSteeringEnv.reset_to`) to start from given states.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from shiprl.envs.dynamics import ShipParams, transition, wrap_angle
from shiprl.envs.rewards import RewardParams, step_reward

INITS = ("fixed", "random")
FIXED_START = (50.0, 50.0, math.pi / 2, 0.0)
MAX_BATCH = 1 << 24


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


def validated_starts(
    given, params: ShipParams, n: int, dtype=torch.float32, device=None, name="start_state"
) -> torch.Tensor:
    """Given start states as a ``[n, 4]`` tensor, theta wrapped to [-pi, pi).

    Raises ``ValueError`` for a wrong shape, a non-finite value, a position outside the field
    or a turning rate beyond the bound.
    """
    p = params
    given = torch.as_tensor(given, dtype=dtype, device=device)
    if given.shape != (n, 4):
        raise ValueError(
            f"{name} has shape {tuple(given.shape)}: expected ({n}, 4) rows of "
            "(x, y, theta, theta_dot)"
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
    return torch.stack((x, y, theta, rate.clamp(-p.max_rate, p.max_rate)), -1)


class ShipSteeringEnv(EnvBase):
    """The ship-steering task of Miller, Sutton & Werbos as used by Tuyen et al. (2017).

    Args:
        num_ships: batch size N (1 to 2**24).
        init: "fixed" or "random" start states.
        params: physical/task constants (:class:`ShipParams`), paper values by default.
        reward: :class:`RewardParams` (kind "paper" or "time", success bonus, failure penalty).
        seed: seed of the environment's own ``torch.Generator`` (random starts).
        device, dtype: where and in which float type ships are simulated (float32 default).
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
        self.dtype = dtype
        self._generator = torch.Generator(device=self.device)
        self._make_specs()
        self.set_seed(0 if seed is None else seed)

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        p, n, dev, dt = self.params, self.batch_size, self.device, self.dtype
        margin = p.speed * p.dt  # a ship may end its last step just outside the field
        low = torch.tensor([-margin, -margin, -math.pi, -p.max_rate], dtype=dt)
        high = torch.tensor(
            [p.field_size + margin, p.field_size + margin, math.pi, p.max_rate], dtype=dt
        )
        flag = Bounded(0, 1, shape=(*n, 1), dtype=torch.bool, device=dev)
        self.observation_spec = Composite(
            observation=Bounded(
                low.expand(*n, 4), high.expand(*n, 4), shape=(*n, 4), dtype=dt, device=dev
            ),
            step_count=Bounded(0, p.max_steps, shape=(*n, 1), dtype=torch.int64, device=dev),
            success=flag.clone(),
            out_of_bounds=flag.clone(),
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
        n = self.batch_size[0]
        given = tensordict.get("start_state", None) if tensordict is not None else None
        if given is not None:
            starts = self._validated_starts(given)
        else:
            starts = sample_starts(n, self.init, self.params, self._generator, self.device,
                                   self.dtype)
        steps = torch.zeros(n, 1, dtype=torch.int64, device=self.device)
        mask = tensordict.get("_reset", None) if tensordict is not None else None
        if mask is not None and tensordict.get("observation", None) is not None:
            keep = ~mask.reshape(n, 1)
            starts = torch.where(keep, tensordict.get("observation"), starts)
            steps = torch.where(keep, tensordict.get("step_count"), steps)
        false = torch.zeros(n, 1, dtype=torch.bool, device=self.device)
        return TensorDict(
            observation=starts,
            step_count=steps,
            success=false,
            out_of_bounds=false.clone(),
            done=false.clone(),
            terminated=false.clone(),
            truncated=false.clone(),
            batch_size=self.batch_size,
            device=self.device,
        )

    def _validated_starts(self, given: torch.Tensor) -> torch.Tensor:
        return validated_starts(given, self.params, self.batch_size[0], self.dtype, self.device)

    def reset_to(self, states: torch.Tensor) -> TensorDictBase:
        """Reset every ship to the given start states ``[N, 4]`` (x, y, theta, theta_dot)."""
        states = self._validated_starts(states)  # a wrong shape is a ValueError, not a TD error
        return self.reset(TensorDict(start_state=states, batch_size=self.batch_size,
                                     device=self.device))

    # ------------------------------------------------------------------ step
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        state = tensordict.get("observation")
        action = tensordict.get("action").to(state.dtype)  # a float64 action must not leak
        result = transition(state, action, self.params)
        steps = tensordict.get("step_count") + 1
        success = result.gate_passed.unsqueeze(-1)
        out = result.out_of_bounds.unsqueeze(-1)
        terminated = success | out
        truncated = (steps >= self.params.max_steps) & ~terminated
        reward = step_reward(result, self.reward_params).unsqueeze(-1)
        return TensorDict(
            observation=result.next_state,
            step_count=steps,
            success=success,
            out_of_bounds=out,
            reward=reward,
            done=terminated | truncated,
            terminated=terminated,
            truncated=truncated,
            batch_size=self.batch_size,
            device=self.device,
        )
