"""A local Ray on the loopback address: ``hydra/launcher=ray_local``.

Hydra's Ray launcher with one change: before Ray is imported, Ray's single-machine mode is
switched on (``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``, the mode Ray uses on macOS and Windows),
in which Ray takes 127.0.0.1 as the node's address. Elsewhere Ray 2.x replaces a loopback
``_node_ip_address`` by the machine's reachable address, and its processes would talk over
that interface. The driver's environment passes to Ray's processes. Needs the ``ray`` extra:
``pip install "shiprl[ray]"`` (hydra-ray-launcher).
"""

from __future__ import annotations

import logging
import os
import sys

from hydra.plugins.launcher import Launcher

try:
    from hydra_plugins.hydra_ray_launcher.ray_launcher import RayLauncher as _RayLauncher
except ImportError:  # the ray extra is not installed
    _RayLauncher = None

log = logging.getLogger(__name__)
SINGLE_MACHINE = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
MISSING_EXTRA = "hydra/launcher=ray_local needs hydra-ray-launcher: pip install 'shiprl[ray]'"


if _RayLauncher is not None:

    class LocalRayLauncher(_RayLauncher):
        """Hydra's Ray launcher, on a Ray of its own bound to the loopback address."""

        def launch(self, job_overrides, initial_job_idx):
            if "ray" in sys.modules and os.environ.get(SINGLE_MACHINE) != "0":
                from ray._private import ray_constants  # imported before: set it there too

                ray_constants.ENABLE_RAY_CLUSTER = False
            os.environ[SINGLE_MACHINE] = "0"
            return super().launch(job_overrides, initial_job_idx)

else:

    class LocalRayLauncher(Launcher):
        """Stands in for the launcher when its extra is absent: says what to install."""

        def __init__(self, **params) -> None:
            raise ImportError(MISSING_EXTRA)

        def setup(self, *, hydra_context, task_function, config) -> None:  # pragma: no cover
            raise ImportError(MISSING_EXTRA)

        def launch(self, job_overrides, initial_job_idx):  # pragma: no cover
            raise ImportError(MISSING_EXTRA)
