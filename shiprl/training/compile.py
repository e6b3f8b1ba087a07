"""The optimisation step as one function, optionally compiled: ``compile.*`` options.

:class:`UpdateStep` runs one whole update of a learner: its losses on a replay batch, the
backward pass of the loss terms the learner applies at this step (TD3's delayed actor: the
actor's forward pass too is left out on its critic-only steps, as Stable-Baselines3 does), the
gradient norm (and clipping), the optimiser step and, when the learner asks for it, the soft
target update as one ``torch._foreach_lerp_`` over all target tensors
(:class:`ForeachSoftUpdate`). It is split in two functions with one host check between them,
so that a step whose loss or gradient norm is NaN or Inf is refused before it is applied:

- ``forward_backward(batch)``: losses, backward, gradient norm, and the finite flag;
- ``apply()``: optimiser step, ``zero_grad`` and the soft update (or none of the latter).

With ``compile.enabled`` both are wrapped by ``torch.compile`` (``compile.mode``), as TorchRL's
sota-implementations do with their ``update`` functions; with ``compile.cudagraphs`` (CUDA
only) by ``tensordict.nn.CudaGraphModule`` as well. :func:`compile_policy` does the same for
the collector's policy. The optimiser itself is chosen by the ``optimizer`` group of the
config (TorchRL's ``AdamConfig`` has ``fused`` and ``foreach``); :func:`adam_kind` says which
implementation an Adam runs.

The config keys (proposed for ``conf/config.yaml``, defaults in :data:`COMPILE_DEFAULTS`)::

    compile:
      enabled: false     # torch.compile the update (loss, backward, Adam, soft update) and policy
      mode: null         # torch.compile mode: null (default) | reduce-overhead | max-autotune
      cudagraphs: false  # CUDA only: tensordict.nn.CudaGraphModule around the compiled update
      policy: true       # with enabled: compile the collector's policy too
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields

import torch
from tensordict import TensorDictBase

__all__ = [
    "COMPILE_DEFAULTS",
    "CompileOptions",
    "ForeachSoftUpdate",
    "UpdateStep",
    "adam_kind",
    "compile_policy",
    "compiled_transition",
    "make_update",
]

COMPILE_DEFAULTS = {"enabled": False, "mode": None, "cudagraphs": False, "policy": True}
COMPILE_MODES = (None, "default", "reduce-overhead", "max-autotune",
                 "max-autotune-no-cudagraphs")


@dataclass(frozen=True)
class CompileOptions:
    """The ``compile`` section: see the module docstring. ``from_config`` accepts None, a
    mapping (a dict or an OmegaConf ``DictConfig``) or an instance, and fills missing keys
    with :data:`COMPILE_DEFAULTS`."""

    enabled: bool = COMPILE_DEFAULTS["enabled"]
    mode: str | None = COMPILE_DEFAULTS["mode"]
    cudagraphs: bool = COMPILE_DEFAULTS["cudagraphs"]
    policy: bool = COMPILE_DEFAULTS["policy"]

    def __post_init__(self) -> None:
        if self.mode not in COMPILE_MODES:
            raise ValueError(f"compile.mode={self.mode!r} is invalid: expected one of "
                             f"{COMPILE_MODES}")
        for key in ("enabled", "cudagraphs", "policy"):
            if not isinstance(getattr(self, key), bool):
                raise ValueError(f"compile.{key}={getattr(self, key)!r} is invalid: "
                                 "expected true or false")

    @classmethod
    def from_config(cls, cfg=None) -> CompileOptions:
        if cfg is None:
            return cls()
        if isinstance(cfg, cls):
            return cfg
        if not isinstance(cfg, Mapping) and not hasattr(cfg, "keys"):
            raise ValueError(f"compile={cfg!r} is invalid: expected a mapping of "
                             f"{sorted(COMPILE_DEFAULTS)}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(cfg.keys()) - known)
        if unknown:
            raise ValueError(f"compile has unknown keys {unknown}: expected {sorted(known)}")
        return cls(**{k: cfg[k] for k in cfg.keys()})

    def check_device(self, device: torch.device | str) -> None:
        """CUDA graphs need CUDA, and capture the compiled update: refuse them, with one
        line, on any other device or without ``compile.enabled``."""
        device = torch.device(device)
        if self.cudagraphs and device.type != "cuda":
            raise ValueError(
                f"compile.cudagraphs=true is invalid on device {device}: CUDA graphs need a "
                "CUDA device (set device=cuda, or compile.cudagraphs=false)"
            )
        if self.cudagraphs and not self.enabled:
            raise ValueError(
                "compile.cudagraphs=true is invalid with compile.enabled=false: the graphs "
                "capture the compiled update (set compile.enabled=true too)"
            )

    def marks_steps(self, device: torch.device) -> bool:
        """Whether torch.compile itself records CUDA graphs (its reduce-overhead and
        max-autotune modes on a GPU), whose outputs the next replay overwrites: each update
        then begins with ``torch.compiler.cudagraph_mark_step_begin()`` and its losses are
        cloned, as TorchRL's sota-implementations do."""
        return (self.enabled and device.type == "cuda"
                and self.mode in ("reduce-overhead", "max-autotune"))


def adam_kind(optimizer: torch.optim.Optimizer) -> str:
    """Which Adam implementation runs: "fused", "foreach" or "for-loop" (torch's default
    on the CPU)."""
    group = optimizer.param_groups[0]
    if group.get("fused"):
        return "fused"
    if group.get("foreach"):
        return "foreach"
    if group.get("foreach") is None and all(
        p.is_cuda for g in optimizer.param_groups for p in g["params"]
    ):
        return "foreach"  # torch's default on CUDA
    return "for-loop"


class ForeachSoftUpdate:
    """TorchRL's ``SoftUpdate`` rule, target <- target + tau (source - target), as one
    ``torch._foreach_lerp_`` over all target tensors instead of one ``lerp_`` per tensor of
    a tensordict. Built from a ``SoftUpdate`` (which has already copied the sources into the
    targets); the tensors are gathered once, and loading a state dict keeps them (in place)."""

    def __init__(self, updater):
        self.updater = updater
        self.weight = 1.0 - float(updater.eps)
        sources, targets = [], []
        for key, source in updater._sources.items(True, True):
            key = key if isinstance(key, tuple) else (key,)
            sources.append(source.data)
            targets.append(updater._targets.get(("target_" + key[0], *key[1:])).data)
        self.sources, self.targets = sources, targets

    @torch.no_grad()
    def step(self) -> None:
        torch._foreach_lerp_(self.targets, self.sources, self.weight)


def _loss_keys(losses: TensorDictBase, applied) -> list[str]:
    return [k for k in losses.keys() if k.startswith("loss") and (applied is None or k in applied)]


class UpdateStep:
    """One optimisation step of ``algorithm`` (see the module docstring).

    Args:
        algorithm: a :class:`shiprl.algorithms.Algorithm` (its losses and schedule).
        optimizer: the optimiser over ``algorithm.param_groups()``.
        target_update: TorchRL ``SoftUpdate`` of the loss's targets (None: no target update).
        clip_norm: clip the gradients' global norm to this (None: no clipping; the norm is
            computed all the same, for the guard and the log).
        options: :class:`CompileOptions` (or a mapping of its keys).

    Calling ``step(batch, optim_step)`` returns the detached losses with ``grad_norm``, or
    raises :class:`shiprl.training.hooks.NonFiniteLossError` before applying a non-finite step.
    """

    def __init__(self, algorithm, optimizer: torch.optim.Optimizer, target_update=None,
                 clip_norm: float | None = None, options=None):
        self.algorithm, self.optimizer = algorithm, optimizer
        self.options = CompileOptions.from_config(options)
        self.params = [p for g in optimizer.param_groups for p in g["params"]]
        self.clip_norm = clip_norm
        self.target_update = None if target_update is None else ForeachSoftUpdate(target_update)
        self.device = device = self.params[0].device
        self.options.check_device(device)
        self._marks_steps = self.options.marks_steps(device)
        self._forward_backward: dict = {}
        self._apply: dict = {}

    # ------------------------------------------------------------------ the two halves
    def _make_forward_backward(self, applied, every_term: bool) -> Callable:
        algorithm, params, clip = self.algorithm, self.params, self.clip_norm
        asked = None if every_term else applied

        def forward_backward(batch: TensorDictBase):
            losses = algorithm.compute_losses(batch, asked)
            total = sum(losses.get(k) for k in _loss_keys(losses, applied))
            total.backward()
            grads = [p.grad for p in params if p.grad is not None]
            if clip is not None:
                grad_norm = torch.nn.utils.clip_grad_norm_(params, clip, foreach=True)
            else:
                grad_norm = torch.linalg.vector_norm(torch.stack(torch._foreach_norm(grads)))
            losses = losses.detach()
            losses.set("grad_norm", grad_norm.detach())
            return losses, torch.isfinite(total.detach()) & torch.isfinite(grad_norm)

        return self._wrap(forward_backward)

    def _make_apply(self, update_targets: bool) -> Callable:
        optimizer, target = self.optimizer, self.target_update
        soft = target is not None and update_targets

        def apply() -> None:
            optimizer.step()
            optimizer.zero_grad(set_to_none=True)
            if soft:
                target.step()

        return self._wrap(apply)

    def _wrap(self, fn: Callable) -> Callable:
        if not self.options.enabled:
            return fn
        fn = torch.compile(fn, mode=self.options.mode)
        if self.options.cudagraphs:
            from tensordict.nn import CudaGraphModule

            # on the parameters' GPU: its streams would otherwise be on the current one
            fn = CudaGraphModule(fn, warmup=5, device=self.device)
        return fn

    # ------------------------------------------------------------------ one step
    def _pass_key(self, optim_step: int, every_term: bool) -> tuple:
        """Which forward-backward function a step runs: the losses it applies, and whether
        it computes every term."""
        applied = self.algorithm.applied_losses(optim_step)
        return (None if applied is None else tuple(applied), every_term)

    def forward_backward(self, batch: TensorDictBase, key: tuple):
        fn = self._forward_backward.get(key)
        if fn is None:
            fn = self._forward_backward[key] = self._make_forward_backward(*key)
        return fn(batch)

    def apply(self, optim_step: int, after: tuple) -> None:
        """The Adam step and soft update following the forward-backward ``after``."""
        update_targets = (self.target_update is not None
                          and bool(self.algorithm.updates_targets(optim_step)))
        # Under CUDA graphs the gradients an Adam step reads live in the memory pool of the
        # forward-backward graph that wrote them, one pool per graph: each forward-backward
        # gets its own apply graph, recorded right after it, so that it reads that pool.
        key = (after, update_targets) if self.options.cudagraphs else update_targets
        fn = self._apply.get(key)
        if fn is None:
            fn = self._apply[key] = self._make_apply(update_targets)
        fn()

    def step(self, batch: TensorDictBase, optim_step: int, where: str = "",
             every_term: bool = False) -> TensorDictBase:
        """One whole update; ``where`` (e.g. "(frame 1024)") goes into a refusal's message.
        The losses the step does not apply (TD3's actor on a critic-only step) are left out
        where the learner's losses can leave them out, unless ``every_term``."""
        if self._marks_steps:
            torch.compiler.cudagraph_mark_step_begin()
        key = self._pass_key(optim_step, every_term)
        losses, finite = self.forward_backward(batch, key)
        if self._marks_steps:
            losses, finite = losses.clone(), finite.clone()
        if not bool(finite):  # the one host check of a step: refuse before applying
            self.optimizer.zero_grad(set_to_none=True)
            raise self._non_finite(losses, optim_step, where)
        self.apply(optim_step, key)
        return losses

    __call__ = step

    def _non_finite(self, losses: TensorDictBase, optim_step: int, where: str):
        from shiprl.training.hooks import NonFiniteLossError

        suffix = f" {where}" if where else ""
        for key in _loss_keys(losses, None):
            value = losses.get(key)
            if not bool(torch.isfinite(value).all()):
                return NonFiniteLossError(
                    f"{key}={float(value)} at optimisation step {optim_step}{suffix}: "
                    "training stopped before applying it; try a smaller learning rate or "
                    "algo.clip_grad_norm")
        grad_norm = float(losses.get("grad_norm"))
        if math.isfinite(grad_norm):  # a loss term this step does not apply
            grad_norm = math.nan
        return NonFiniteLossError(f"gradient norm={grad_norm} at optimisation step "
                                  f"{optim_step}{suffix}: training stopped before applying it")


def make_update(algorithm, optimizer: torch.optim.Optimizer, target_update=None,
                compile_cfg=None, clip_norm: float | None = None) -> UpdateStep:
    """The update of ``algorithm`` as :class:`UpdateStep` (the trainer's wiring)."""
    return UpdateStep(algorithm, optimizer, target_update, clip_norm, compile_cfg)


def compile_policy(policy, compile_cfg=None):
    """The collector's policy, compiled when ``compile.enabled`` and ``compile.policy``
    (TensorDict modules compile as they are; the exploration's annealing stays a buffer)."""
    options = CompileOptions.from_config(compile_cfg)
    if not (options.enabled and options.policy):
        return policy
    return torch.compile(policy, mode=options.mode)


# --------------------------------------------------------------------------- the environment
def compile_column_major(step: Callable, bool_fields: tuple[str, ...] = (),
                         **compile_kwargs) -> Callable:
    """``torch.compile(step)`` for a ``step(state [N, k], ...)`` of the ships, fed the state
    column by column in memory (``state.t().contiguous().t()``; no copy when it already is).
    torch.compile's CPU code is vectorised over contiguous columns only: on interleaved
    (x, y, theta, theta_dot) rows it stays scalar, about 3x slower at a million ships. One
    layout also keeps it to one graph.

    ``bool_fields`` names the boolean tensors of the step's result (a NamedTuple): the
    compiled code returns them as floats, turned back into bools outside it. torch.compile's
    CPU code stores bools slowly: the environment's whole step with its five flags ran at
    2.1-3.8e7 ship-steps/s stored as bools and 0.84-1.2e8 stored as floats, then converted
    (two threads, a million ships; docs/speed.md)."""
    inner = step
    if bool_fields:
        def step(*args, **kwargs):
            out = inner(*args, **kwargs)
            return out._replace(**{name: getattr(out, name).float() for name in bool_fields
                                   if getattr(out, name) is not None})

    compiled = torch.compile(step, **compile_kwargs)

    def run(state: torch.Tensor, *args, **kwargs):
        out = compiled(state.t().contiguous().t(), *args, **kwargs)
        if bool_fields:
            out = out._replace(**{name: getattr(out, name).bool() for name in bool_fields
                                  if getattr(out, name) is not None})
        return out

    return run


def compiled_transition(mode: str | None = None, dynamic: bool | None = None):
    """:func:`shiprl.envs.dynamics.transition` compiled by ``torch.compile``: the Euler step,
    the gate and wall tests and the reward fused into a few vectorised loops over the ships
    (the non-finite action check stays a host check, so it runs as two graphs)."""
    from shiprl.envs import dynamics

    return compile_column_major(dynamics.transition, ("gate_passed", "out_of_bounds"),
                                mode=mode, dynamic=dynamic)
