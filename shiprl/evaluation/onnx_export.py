"""Export a run's TorchScript policy as ONNX: ``python -m shiprl.onnx_export RUN_DIR``.

``policy.onnx`` keeps the contract of ``policy.pt`` (:mod:`shiprl.training.export`): input
``state``, the raw observation float32 ``[N, obs_dim]`` in SI units (normalisation is inside),
output ``rate``, the turning rate ``[N, 1]`` in rad/s clamped to the rate bound. ONNX fixes the
rank, so the input is a batch of rows (``[1, obs_dim]`` for one state); ``N`` is free. The
model's ``metadata_props`` record ``observation_layout`` (the comma-joined names of the
observation's columns, read from the TorchScript file's ``observation_layout`` attribute, or x,
y, theta, theta_dot for files written before it existed), ``max_rate`` and the units.

The export uses torch's TorchScript-based exporter (``torch.onnx.export(..., dynamo=False)``):
it converts the saved ScriptModule directly, while the ``torch.export``-based exporter cannot
trace a ScriptModule. The course tasks' features (a list of tensors the script builds) are
beyond that converter; for them the policy is rebuilt from its run folder's config with the
TorchScript file's weights, and traced. Either way, before the file is moved into place,
onnxruntime runs it on random states and its output must match the TorchScript policy's to
``--tolerance``.

Needs the ``onnx`` extra: ``pip install "shiprl[onnx]"`` (onnx, onnxruntime).
"""

from __future__ import annotations

import argparse
import math
import sys
import warnings
from pathlib import Path

import numpy as np
import torch

DEFAULT_LAYOUT = ("x", "y", "theta", "theta_dot")
# Ranges of the random states of the export check, per observation name or name prefix
# (gate ends in m, ground velocity in m/s; others: [-1, 1]).
CHECK_RANGES = {"x": (0.0, 1000.0), "y": (0.0, 1000.0), "theta": (-math.pi, math.pi),
                "theta_dot": (-0.3, 0.3), "gate_": (0.0, 1000.0), "next_": (0.0, 1000.0),
                "ground_": (-5.0, 5.0)}


def check_range(name: str) -> tuple[float, float]:
    if name in CHECK_RANGES:
        return CHECK_RANGES[name]
    prefix = next((p for p in CHECK_RANGES if p.endswith("_") and name.startswith(p)), None)
    return CHECK_RANGES[prefix] if prefix else (-1.0, 1.0)
OPSET = 17


class ExportError(RuntimeError):
    """A one-line reason why a policy cannot be exported."""


def observation_layout(policy: torch.jit.ScriptModule) -> list[str]:
    """The names of the observation's columns that ``policy`` expects."""
    layout = getattr(policy, "observation_layout", None)
    return [str(name) for name in layout] if layout else list(DEFAULT_LAYOUT)


def random_states(layout: list[str], n: int, seed: int = 0) -> torch.Tensor:
    """``n`` random observations ``[n, len(layout)]`` within each column's usual range."""
    g = torch.Generator().manual_seed(seed)
    low, high = zip(*(check_range(name) for name in layout), strict=True)
    u = torch.rand(n, len(layout), generator=g)
    return torch.tensor(low) + u * (torch.tensor(high) - torch.tensor(low))


def resolve_policy(path: str | Path) -> Path:
    """A run folder means its ``policy.pt``; a file is taken as it is."""
    path = Path(path)
    if path.is_dir():
        path = path / "policy.pt"
    if not path.is_file():
        raise ExportError(f"{path}: no such policy file (expected a run folder or a .pt file)")
    return path


def _import_onnx():
    try:
        import onnx
        import onnxruntime
    except ImportError as err:
        raise ExportError(f"{err.name} is not installed: pip install 'shiprl[onnx]'") from None
    return onnx, onnxruntime


def max_difference(onnx_path: Path, policy: torch.jit.ScriptModule, states: torch.Tensor) -> float:
    """Largest absolute difference between onnxruntime's and the policy's rates on ``states``."""
    _, ort = _import_onnx()
    session = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    (out,) = session.run(["rate"], {"state": states.numpy()})
    with torch.no_grad():
        expected = policy(states).numpy()
    if out.shape != expected.shape:
        raise ExportError(f"{onnx_path}: output shape {out.shape}, expected {expected.shape}")
    return float(np.abs(out - expected).max())


def _to_onnx(module: torch.nn.Module, layout: list[str], path: Path, opset: int) -> None:
    with warnings.catch_warnings():  # the TorchScript exporter announces its deprecation
        warnings.simplefilter("ignore")
        torch.onnx.export(module, (random_states(layout, 2),), str(path), dynamo=False,
                          opset_version=opset, input_names=["state"], output_names=["rate"],
                          dynamic_axes={"state": {0: "N"}, "rate": {0: "N"}})


def rebuilt_policy(policy_path: Path, policy: torch.jit.ScriptModule,
                   layout: list[str]) -> torch.nn.Module | None:
    """The eager module of a run's exported policy: its learner's greedy policy built from the
    run's config (``.hydra/config.yaml`` beside the file), with the TorchScript file's
    weights; ``None`` without a config."""
    from shiprl.evaluation.evaluate import load_run_config
    from shiprl.training.export import ExportedPolicy
    from shiprl.training.residual import greedy_policy, prior_name
    from shiprl.training.trainer import make_learner
    from shiprl.validation import ship_params

    cfg = load_run_config(policy_path.parent)
    if cfg is None:
        return None
    params = ship_params(cfg)
    greedy = greedy_policy(make_learner(cfg, params).greedy, prior_name(cfg.algo), params)
    module = ExportedPolicy(greedy, float(policy.max_rate), layout)
    try:
        module.load_state_dict(policy.state_dict(), strict=True)
    except RuntimeError as err:
        raise ExportError(f"{policy_path}: its weights do not fit the policy of its run "
                          f"config: {str(err).splitlines()[0]}") from None
    return module.eval()


def export_onnx(policy_path: str | Path, onnx_path: str | Path | None = None,
                opset: int = OPSET, tolerance: float = 1e-5, check_states: int = 1024) -> Path:
    """Write the ONNX form of the TorchScript file ``policy_path`` (default: beside it, with
    the suffix ``.onnx``), checked against it on ``check_states`` random states."""
    onnx, _ = _import_onnx()
    policy_path = resolve_policy(policy_path)
    onnx_path = Path(onnx_path) if onnx_path else policy_path.with_suffix(".onnx")
    try:
        policy = torch.jit.load(str(policy_path), map_location="cpu").eval()
    except (RuntimeError, ValueError) as err:
        raise ExportError(f"{policy_path}: not a TorchScript policy: "
                          f"{str(err).splitlines()[0]}") from None
    layout = observation_layout(policy)
    tmp = onnx_path.with_name(onnx_path.name + ".tmp")
    try:
        _to_onnx(policy, layout, tmp, opset)
    except torch.onnx.errors.OnnxExporterError as err:
        eager = rebuilt_policy(policy_path, policy, layout)
        if eager is None:
            raise ExportError(f"{policy_path}: {str(err).splitlines()[0]} (and no run config "
                              "beside it to rebuild the policy from)") from None
        _to_onnx(eager, layout, tmp, opset)
    model = onnx.load(str(tmp))
    props = {"observation_layout": ",".join(layout), "observation_units": "SI (m, rad, rad/s)",
             "action": "turning rate in rad/s, clamped to +-max_rate",
             "source": policy_path.name}
    if hasattr(policy, "max_rate"):
        props["max_rate"] = repr(float(policy.max_rate))
    onnx.helper.set_model_props(model, props)
    model.doc_string = "shiprl policy: raw state [N, obs_dim] -> turning rate [N, 1] in rad/s"
    onnx.checker.check_model(model)
    onnx.save(model, str(tmp))
    diff = max_difference(tmp, policy, random_states(layout, check_states, seed=1))
    if not diff <= tolerance:
        tmp.unlink()
        raise ExportError(f"{policy_path}: onnxruntime differs from TorchScript by {diff:.3g} "
                          f"(> tolerance {tolerance:g}); nothing written")
    tmp.replace(onnx_path)
    return onnx_path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m shiprl.onnx_export",
        description="Write policy.onnx beside a run's policy.pt (same contract, layout in the "
                    "ONNX metadata), checked with onnxruntime.")
    parser.add_argument("policy", help="a run folder (its policy.pt) or a TorchScript .pt file")
    parser.add_argument("-o", "--output", help="the ONNX file (default: beside the .pt file)")
    parser.add_argument("--opset", type=int, default=OPSET, help=f"ONNX opset (default {OPSET})")
    parser.add_argument("--tolerance", type=float, default=1e-5,
                        help="largest allowed |onnxruntime - TorchScript| (default 1e-5)")
    args = parser.parse_args(argv)
    if args.opset < 9:
        parser.error(f"--opset={args.opset} is invalid: expected an ONNX opset >= 9")
    if not args.tolerance >= 0:
        parser.error(f"--tolerance={args.tolerance} is invalid: expected a number >= 0")
    try:
        path = export_onnx(args.policy, args.output, opset=args.opset, tolerance=args.tolerance)
    except ExportError as err:
        print(f"shiprl.onnx_export: {err}", file=sys.stderr)
        return 1
    print(path)
    return 0

