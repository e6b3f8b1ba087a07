"""A gymnasium front end to the same dynamics, for Stable-Baselines3, CleanRL and friends.

Registered as ``shiprl/ShipSteering-v0`` on ``import shiprl``::

    env = gymnasium.make("shiprl/ShipSteering-v0", init="random")
    obs, info = env.reset(seed=0, options={"state": [50, 50, 1.5708, 0]})

Observation ``[x, y, theta, theta_dot]`` (float32, SI units), action ``[r]`` in rad/s within
+-pi/12. ``info`` carries ``"success"`` (the gate was passed) and ``"out_of_bounds"``.
``edge_fraction`` and ``edge_width`` draw that share of the random starts near a wall, heading
out of the field, as ``ShipSteeringEnv``'s do (a training distribution).

With a current or a course (``params=ShipParams(current=..., course=...)``) the observation
follows :func:`shiprl.envs.task.observation_layout`, ``info`` adds the episode's ``"current"``
and the course's ``"target_gate"`` and ``"gates_passed"``, and ``reset`` takes
``options={"state": [...], "current": [c_x, c_y]}``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from shiprl.envs.dynamics import ShipParams
from shiprl.envs.rewards import RewardParams
from shiprl.envs.ship_env import (
    INITS,
    ShipSteeringEnv,
    check_edge_starts,
    draw_starts,
    ship_step,
    validated_starts,
)
from shiprl.envs.task import (
    observe,
    sample_courses,
    sample_currents,
    start_ground_velocity,
)


class ShipSteeringGymEnv(gym.Env):
    """One ship, stepped by :func:`shiprl.envs.ship_env.ship_step` (the TorchRL environment's
    step: the dynamics, reward and done flags) in float32."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        init: str = "fixed",
        params: ShipParams | None = None,
        reward: RewardParams | None = None,
        render_mode: str | None = None,
        edge_fraction: float = 0.0,
        edge_width: float = 40.0,
        **param_overrides,
    ):
        if init not in INITS:
            raise ValueError(f"init={init!r} is invalid: expected one of {INITS}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(
                f"render_mode={render_mode!r} is invalid: expected None or 'rgb_array'"
            )
        if params is None:
            params = ShipParams(**param_overrides)
        elif param_overrides:
            raise ValueError("pass either params or individual parameters, not both")
        self.params = params
        self.reward_params = reward if reward is not None else RewardParams()
        self.init = init
        # a share of the random starts near a wall, heading out (as ShipSteeringEnv's)
        check_edge_starts(init, edge_fraction, edge_width, params)
        self.edge_fraction, self.edge_width = float(edge_fraction), float(edge_width)
        self.render_mode = render_mode
        p = self.params
        # the same bounds as the TorchRL environment's observation spec
        spec = ShipSteeringEnv(1, params=p).observation_spec["observation"]
        self.observation_space = spaces.Box(
            low=spec.space.low[0].numpy(), high=spec.space.high[0].numpy(), dtype=np.float32
        )
        self.action_space = spaces.Box(-p.max_rate, p.max_rate, shape=(1,), dtype=np.float32)
        self._state = torch.zeros(1, 4)
        self._current = self._ground = self._course = self._passed = None
        self._steps = 0
        self._path: list[tuple[float, float]] = []
        self._generator = torch.Generator()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._generator.manual_seed(int(seed))
        elif not hasattr(self, "_seeded"):
            self._generator.manual_seed(int(self.np_random.integers(2**31)))
        self._seeded = True
        options = options or {}
        state = options.get("state")
        if state is not None:
            state = np.asarray(state, dtype=np.float32).reshape(-1)
            if state.shape != (4,) or not np.isfinite(state).all():
                raise ValueError(
                    f"options['state']={state.tolist()} is invalid: expected 4 finite numbers "
                    "(x, y, theta, theta_dot)"
                )
            # the same checks as ShipSteeringEnv.reset_to: inside the field, rate within the
            # bound, theta wrapped to [-pi, pi) (so the observation lies in the space)
            self._state = validated_starts(
                torch.from_numpy(state.copy()).reshape(1, 4), self.params, 1,
                name="options['state']",
            )
        else:
            self._state = draw_starts(1, self.init, self.params, self._generator,
                                      edge_fraction=self.edge_fraction,
                                      edge_width=self.edge_width)
        p = self.params
        if p.has_current:  # drawn after the state, as in ShipSteeringEnv
            self._current = sample_currents(1, p, self._generator)
            if options.get("current") is not None:
                given = np.asarray(options["current"], dtype=np.float32).reshape(-1)
                if given.shape != (2,):
                    raise ValueError(f"options['current']={given.tolist()} is invalid: "
                                     "expected two numbers c_x, c_y in m/s")
                self._current = validated_starts(
                    torch.cat((self._state, torch.from_numpy(given.copy()).reshape(1, 2)), -1),
                    p, 1, name="options['current']")[:, 4:]
            self._ground = start_ground_velocity(self._state, self._current, p)
        elif options.get("current") is not None:
            raise ValueError("options['current'] is invalid for this task: it has no current "
                             "(params.current.max_speed = 0)")
        if p.has_course:
            self._course = sample_courses(1, p, self._generator)
            self._passed = torch.zeros(1, dtype=torch.int64)
        self._steps = 0
        self._path = [tuple(self._state[0, :2].tolist())]
        return self._observation(), self._info(False, False)

    def _observation(self) -> np.ndarray:
        obs = observe(self._state, self.params, self._ground, self._course, self._passed)
        return obs[0].numpy().copy()

    def _info(self, success: bool, out: bool) -> dict:
        info = {"success": success, "out_of_bounds": out}
        if self.params.has_current:
            info["current"] = self._current[0].numpy().copy()
        if self.params.has_course:
            passed = int(self._passed[0])
            info["gates_passed"] = passed
            info["target_gate"] = min(passed, self.params.num_gates - 1)
            info["course"] = self._course[0].numpy().copy()
        return info

    def step(self, action):
        action = torch.as_tensor(np.asarray(action, dtype=np.float32).reshape(1, 1))
        # the TorchRL environment's own step: reward, done flags and time limit in one place
        stepped = ship_step(self._state, action, torch.tensor([[self._steps]]), self.params,
                            self.reward_params, self._current, self._course, self._passed)
        self._state = stepped.next_state
        self._ground = stepped.ground_velocity
        if stepped.gates_passed is not None:
            self._passed = stepped.gates_passed.squeeze(-1)
        self._steps = int(stepped.step_count[0, 0])
        self._path.append(tuple(self._state[0, :2].tolist()))
        success, out = bool(stepped.success[0, 0]), bool(stepped.out_of_bounds[0, 0])
        return (self._observation(), float(stepped.reward[0, 0]), bool(stepped.terminated[0, 0]),
                bool(stepped.truncated[0, 0]), self._info(success, out))

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from shiprl.analysis.render import render_field

        return render_field(self.params, [np.asarray(self._path)], self._state[0].numpy())
