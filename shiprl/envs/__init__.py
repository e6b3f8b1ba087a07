"""The ship-steering domain: dynamics, the TorchRL environment and the gymnasium environment."""

from shiprl.envs.dynamics import ShipParams, transition
from shiprl.envs.rewards import RewardParams
from shiprl.envs.ship_env import FIXED_START, ShipSteeringEnv, sample_starts

__all__ = [
    "FIXED_START",
    "RewardParams",
    "ShipParams",
    "ShipSteeringEnv",
    "sample_starts",
    "transition",
]
