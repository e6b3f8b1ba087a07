"""The penalty that keeps a tanh output's pre-activation where tanh still has a gradient
(NAF's ``mu_bound``, the actor-critics' ``actor_bound``; docs/training.md, "Saturated tanh
outputs")."""

from __future__ import annotations

import torch


def saturation_penalty(preact: torch.Tensor, bound: float, coef: float) -> torch.Tensor:
    """``coef * mean(relu(|preact| - bound)^2)``: zero inside the bound, the squared excess
    beyond it."""
    return coef * (preact.abs() - bound).clamp_min(0).pow(2).mean()
