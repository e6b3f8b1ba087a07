"""A gymnasium front end to the same dynamics, for Stable-Baselines3, CleanRL and friends.

Registered as ``shiprl/ShipSteering-v0`` on ``import shiprl``::

    env = gymnasium.make("shiprl/ShipSteering-v0", init="random")
    obs, info = env.reset(seed=0, options={"state": [50, 50, 1.5708, 0]})

Observation ``[x, y, theta, theta_dot]`` (float32, SI units), action ``[r]`` in rad/s within
+-pi/12. ``info`` carries ``"success"`` (the gate was passed) and ``"out_of_bounds"``.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from shiprl.envs.dynamics import ShipParams, transition
from shiprl.envs.rewards import RewardParams, step_reward
from shiprl.envs.ship_env import INITS, sample_starts, validated_starts


class ShipSteeringGymEnv(gym.Env):
    """One ship, stepped by :func:`shiprl.envs.dynamics.transition` in float32."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        init: str = "fixed",
        params: ShipParams | None = None,
        reward: RewardParams | None = None,
        render_mode: str | None = None,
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
        self.render_mode = render_mode
        p = self.params
        margin = p.speed * p.dt
        self.observation_space = spaces.Box(
            low=np.array([-margin, -margin, -math.pi, -p.max_rate], dtype=np.float32),
            high=np.array(
                [p.field_size + margin, p.field_size + margin, math.pi, p.max_rate],
                dtype=np.float32,
            ),
            dtype=np.float32,
        )
        self.action_space = spaces.Box(-p.max_rate, p.max_rate, shape=(1,), dtype=np.float32)
        self._state = torch.zeros(1, 4)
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
        state = (options or {}).get("state")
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
            self._state = sample_starts(1, self.init, self.params, self._generator)
        self._steps = 0
        self._path = [tuple(self._state[0, :2].tolist())]
        return self._state[0].numpy().copy(), {"success": False, "out_of_bounds": False}

    def step(self, action):
        action = torch.as_tensor(np.asarray(action, dtype=np.float32).reshape(1, 1))
        result = transition(self._state, action, self.params)
        reward = float(step_reward(result, self.reward_params)[0])
        self._state = result.next_state
        self._steps += 1
        self._path.append(tuple(self._state[0, :2].tolist()))
        success = bool(result.gate_passed[0])
        out = bool(result.out_of_bounds[0])
        terminated = success or out
        truncated = (not terminated) and self._steps >= self.params.max_steps
        info = {"success": success, "out_of_bounds": out}
        return self._state[0].numpy().copy(), reward, terminated, truncated, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from shiprl.render import render_field

        return render_field(self.params, [np.asarray(self._path)], self._state[0].numpy())
