"""shiprl: deep reinforcement learning for steering an underactuated ship through a gate."""

import gymnasium as _gym

from shiprl.envs import RewardParams, ShipParams, ShipSteeringEnv

__version__ = "0.1.0"
__all__ = ["RewardParams", "ShipParams", "ShipSteeringEnv", "__version__"]

if "shiprl/ShipSteering-v0" not in _gym.registry:
    _gym.register(
        id="shiprl/ShipSteering-v0",
        entry_point="shiprl.envs.gym_env:ShipSteeringGymEnv",
        max_episode_steps=None,  # the environment truncates at params.max_steps itself
    )
