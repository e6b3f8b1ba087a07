"""Loss modules TorchRL lacks."""

from shiprl.objectives.naf import NAFLoss

__all__ = ["NAFLoss"]
