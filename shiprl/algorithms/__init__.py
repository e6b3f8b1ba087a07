"""The learners, by ``algo.name``. Adding one: a subclass of :class:`Algorithm` here and a
``conf/algo/<name>.yaml`` (typed by a dataclass in :mod:`shiprl.configs`)."""

from shiprl.algorithms.base import Algorithm, rate_spec
from shiprl.algorithms.ddpg import DDPG
from shiprl.algorithms.naf import NAF
from shiprl.algorithms.sac import SAC
from shiprl.algorithms.td3 import TD3

ALGORITHMS: dict[str, type[Algorithm]] = {cls.name: cls for cls in (DDPG, NAF, TD3, SAC)}

__all__ = ["ALGORITHMS", "Algorithm", "DDPG", "NAF", "SAC", "TD3", "rate_spec"]
