"""What a result was computed with: the software versions and the processor.

A seeded run is deterministic on one machine, but not across machines: the same code, seed and
package versions gave other validation rows with torch's AVX2 kernels than with its generic
ones (``ATEN_CPU_CAPABILITY=default``; README, "Two commands"), and a learner's training
amplifies such rounding differences into another run. So every ``summary.json`` records
:func:`provenance`, and ``python -m shiprl.bench`` prints it.
"""

from __future__ import annotations

import platform
from importlib import metadata

PACKAGES = ("torch", "torchrl", "tensordict", "numpy", "gymnasium", "hydra-core")


def cpu_model() -> str:
    """The processor's model name (``/proc/cpuinfo`` on Linux), else what ``platform`` says."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as cpuinfo:
            for line in cpuinfo:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def provenance() -> dict:
    """The versions of Python and the main packages, the processor, torch's CPU kernel set
    (``torch.backends.cpu.get_cpu_capability()``: e.g. AVX2 or AVX512) and the CUDA device."""
    import torch

    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return {
        "python": platform.python_version(),
        **versions,
        "machine": platform.machine(),
        "cpu": cpu_model(),
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "cuda": torch.cuda.get_device_name() if torch.cuda.is_available() else None,
    }


def describe(info: dict | None = None) -> str:
    """One line of :func:`provenance`, for a printed table's heading."""
    info = provenance() if info is None else info
    packages = ", ".join(f"{name} {info[name]}" for name in PACKAGES if info.get(name))
    gpu = f", CUDA: {info['cuda']}" if info.get("cuda") else ""
    return (f"python {info['python']}, {packages}; {info['machine']} {info['cpu']} "
            f"(torch CPU kernels: {info['cpu_capability']}){gpu}")
