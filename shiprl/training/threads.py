"""The ``threads`` option: torch's intra-op threads of a training run.

``auto`` gives a run the cores it has to itself: the cores this process may use
(its CPU affinity: a SLURM task's ``cpus_per_task``, a container's CPU set), divided by the
jobs Hydra's joblib launcher runs at once in a sweep (``hydra.launcher.n_jobs``), and at most
``OMP_NUM_THREADS`` where that is set (Ray sets it to each task's ``num_cpus``). So a run
alone on a two-core machine trains on two threads, and each job of a two-job sweep on one;
two threads per job there would contend for the same two cores, which measured several times
slower. A number sets the threads itself; the default is 1, which ran ``make train`` (NAF)
alone as fast as ``auto`` did (docs/training.md, "Threads").

The thread count changes the last bits of some floats (a parallel reduction adds in another
order), so a run is reproduced, and resumed exactly, with the same count: ``summary.json``
records the count the run used.
"""

from __future__ import annotations

import os

from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode

__all__ = ["THREADS_CHOICES", "concurrent_jobs", "cpus_per_job", "resolve_threads",
           "usable_cores"]

THREADS_CHOICES = "auto or an integer >= 1"


def usable_cores() -> int:
    """The CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def concurrent_jobs(cores: int | None = None) -> int:
    """How many jobs of this process's Hydra sweep run at once on this machine: the joblib
    launcher's ``n_jobs`` (negative counts back from the cores, as joblib's does) in a
    multirun, else 1 (one run, the basic launcher's jobs in turn, or a launcher that places
    each job on cores of its own)."""
    if not HydraConfig.initialized():
        return 1
    hydra_cfg = HydraConfig.get()
    if hydra_cfg.mode != RunMode.MULTIRUN:
        return 1
    launcher = hydra_cfg.launcher
    if "joblib" not in str(launcher.get("_target_", "")).lower():
        return 1
    cores = usable_cores() if cores is None else cores
    n_jobs = launcher.get("n_jobs", -1)
    n_jobs = int(n_jobs) if n_jobs is not None else 1
    if n_jobs < 0:
        n_jobs = cores + 1 + n_jobs
    return max(1, n_jobs)


def _is_auto(spec) -> bool:
    return isinstance(spec, str) and spec.strip().lower() == "auto"


def resolve_threads(spec) -> int:
    """The thread count of ``threads=spec``; a ValueError naming the value and what is allowed
    for anything but ``auto`` or an integer >= 1."""
    if _is_auto(spec):
        cores = usable_cores()
        threads = max(1, cores // concurrent_jobs(cores))
        omp = os.environ.get("OMP_NUM_THREADS", "").strip()
        if omp.isdigit() and int(omp) >= 1:
            threads = min(threads, int(omp))
        return threads
    if isinstance(spec, bool) or not isinstance(spec, int) or spec < 1:
        raise ValueError(f"threads={spec!r} is invalid: expected {THREADS_CHOICES}")
    return spec


def cpus_per_job(spec) -> int:
    """The CPUs a cluster launcher reserves for one job (``${cpus_per_job:${threads}}`` in
    the SLURM and Ray launcher configs): the threads when given, one for ``auto``, which then
    trains on what the job was given (its affinity, or Ray's ``OMP_NUM_THREADS``)."""
    return 1 if _is_auto(spec) else resolve_threads(spec)
