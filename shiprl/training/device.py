"""The ``device`` option: where a run's environment, networks, replay storage, collector and
validation live.

``auto`` is CUDA when torch sees a GPU and the CPU otherwise (Stable-Baselines3's meaning);
``cpu``, ``cuda`` and ``cuda:N`` name a device. Everything a run writes (``policy.pt``, the
checkpoints, the CSVs) loads on a CPU-only machine: the exported policy is scripted on the CPU
and checkpoints are read with ``map_location`` set to the device of the resuming run.
"""

from __future__ import annotations

import re

import torch

DEVICE_CHOICES = "auto, cpu, cuda or cuda:N"
_PATTERN = re.compile(r"^(auto|cpu|cuda(:\d+)?)$")


def resolve_device(spec: str) -> torch.device:
    """The ``torch.device`` of ``device=spec``; a ValueError naming the value and what is
    allowed for anything else, and for a CUDA device this machine does not have."""
    text = str(spec).strip().lower()
    if not _PATTERN.match(text):
        raise ValueError(f"device={spec!r} is invalid: expected {DEVICE_CHOICES}")
    if text == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(text)
    if device.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count == 0:
            raise ValueError(f"device={spec!r} is invalid: torch sees no CUDA device on this "
                             "machine (use device=cpu or device=auto)")
        if device.index is not None and device.index >= count:
            raise ValueError(f"device={spec!r} is invalid: this machine has {count} CUDA "
                             f"device(s), cuda:0 to cuda:{count - 1}")
    return device
