"""ONNX export (``python -m shiprl.onnx_export``): onnxruntime computes what policy.pt does."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch

from tests.commands import run_module

onnx = pytest.importorskip("onnx", reason="the onnx extra is not installed: pip install "
                           "'shiprl[onnx]'")
ort = pytest.importorskip("onnxruntime", reason="the onnx extra is not installed: pip "
                          "install 'shiprl[onnx]'")

from shiprl.evaluation.onnx_export import export_onnx  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
LAYOUT = "x,y,theta,theta_dot"


def run_folder(tmp_path: Path, algo: str, seed: int = 0) -> Path:
    """A run folder holding a greedy policy of ``algo`` with random weights as policy.pt (an
    untrained network's last layer is initialised near zero; these rates span the bound)."""
    from shiprl.configs import compose_config
    from shiprl.training.export import export_policy
    from shiprl.training.trainer import make_learner
    from shiprl.validation import ship_params

    torch.manual_seed(seed)
    cfg = compose_config([f"algo={algo}"])
    params = ship_params(cfg)
    run_dir = tmp_path / algo
    run_dir.mkdir()
    greedy = make_learner(cfg, params).greedy
    with torch.no_grad():
        for p in greedy.parameters():
            p.copy_(0.3 * torch.randn_like(p))
    export_policy(greedy, params.max_rate, run_dir / "policy.pt")
    return run_dir


def states(n: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    low = torch.tensor([-50.0, -50.0, -math.pi, -0.4])
    high = torch.tensor([1050.0, 1050.0, math.pi, 0.4])
    return low + torch.rand(n, 4, generator=g) * (high - low)


def ort_rates(path: Path, x: torch.Tensor) -> torch.Tensor:
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return torch.from_numpy(session.run(["rate"], {"state": x.numpy()})[0])


@pytest.mark.parametrize("algo", ["ddpg", "naf", "sac", "td3"])
def test_onnxruntime_matches_the_torchscript_policy(tmp_path, algo):
    run_dir = run_folder(tmp_path, algo)
    path = export_onnx(run_dir)
    assert path == run_dir / "policy.onnx" and not list(run_dir.glob("*.tmp"))
    policy = torch.jit.load(str(run_dir / "policy.pt"))
    for n, seed in ((1, 0), (257, 1), (4096, 2)):  # any batch size
        x = states(n, seed)
        out = ort_rates(path, x)
        assert out.shape == (n, 1) and out.dtype == torch.float32
        torch.testing.assert_close(out, policy(x), rtol=0, atol=1e-5)
        assert bool((out.abs() <= math.pi / 12 + 1e-6).all())
    assert float(ort_rates(path, states(4096, 3)).std()) > 0.01  # not a constant function
    model = onnx.load(str(path))
    props = {p.key: p.value for p in model.metadata_props}
    assert props["observation_layout"] == LAYOUT
    assert float(props["max_rate"]) == pytest.approx(math.pi / 12)


def test_the_command_writes_policy_onnx_and_names_a_missing_policy(tmp_path, capsys):
    run_dir = run_folder(tmp_path, "naf")
    ok = run_module("shiprl.onnx_export", str(run_dir), cwd=ROOT, timeout=300)
    assert ok.returncode == 0, ok.stderr[-2000:]
    assert ok.stdout.strip() == str(run_dir / "policy.onnx")
    x = states(64, 4)
    torch.testing.assert_close(ort_rates(run_dir / "policy.onnx", x),
                               torch.jit.load(str(run_dir / "policy.pt"))(x), rtol=0, atol=1e-5)
    from shiprl.evaluation.onnx_export import main  # the refusal, in-process

    assert main([str(tmp_path / "nowhere")]) == 1
    assert capsys.readouterr().err.strip() == (
        f"shiprl.onnx_export: {tmp_path / 'nowhere'}: no such policy file (expected a run "
        "folder or a .pt file)")


class LayoutPolicy(torch.nn.Module):
    """A policy.pt that names its observation layout, as newer exports do."""

    def __init__(self):
        super().__init__()
        self.observation_layout = ["x", "y", "theta", "theta_dot", "gate_x"]
        self.max_rate = math.pi / 12
        self.linear = torch.nn.Linear(5, 1)

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        return self.linear(state).clamp(-self.max_rate, self.max_rate)


@pytest.mark.parametrize("task", ["slalom", "random_course"])
def test_a_course_policy_is_rebuilt_from_its_run_config_and_keeps_its_layout(tmp_path, task):
    from omegaconf import OmegaConf

    from shiprl.configs import compose_config
    from shiprl.envs.task import observation_layout
    from shiprl.evaluation.onnx_export import random_states
    from shiprl.training.export import export_policy
    from shiprl.training.trainer import make_learner
    from shiprl.validation import ship_params

    cfg = compose_config([f"task={task}", "algo=td3"])
    params = ship_params(cfg)
    layout = list(observation_layout(params))
    (tmp_path / ".hydra").mkdir()
    OmegaConf.save(cfg, tmp_path / ".hydra" / "config.yaml")
    greedy = make_learner(cfg, params).greedy
    with torch.no_grad():
        for p in greedy.parameters():
            p.copy_(0.3 * torch.randn_like(p))
    pt = export_policy(greedy, params.max_rate, tmp_path / "policy.pt", layout)
    path = export_onnx(tmp_path)
    props = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
    assert props["observation_layout"] == ",".join(layout) and len(layout) == 12
    x = random_states(layout, 512, seed=5)
    torch.testing.assert_close(ort_rates(path, x), torch.jit.load(str(pt))(x), rtol=0, atol=1e-5)


def test_the_layout_attribute_of_the_torchscript_file_goes_into_the_metadata(tmp_path):
    pt = tmp_path / "layout.pt"
    torch.jit.script(LayoutPolicy()).save(str(pt))
    path = export_onnx(pt)
    assert path == tmp_path / "layout.onnx"
    props = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
    assert props["observation_layout"] == "x,y,theta,theta_dot,gate_x"
    x = torch.randn(32, 5)
    torch.testing.assert_close(ort_rates(path, x), torch.jit.load(str(pt))(x), rtol=0, atol=1e-5)


def test_a_residual_policy_exports_with_its_prior_inside(tmp_path):
    """A run on ``algo.prior=cog_pursuit``: the ONNX graph computes prior plus residual, so it
    follows the baseline where the residual is zero and departs from it where it is not."""
    from omegaconf import OmegaConf

    from shiprl.configs import compose_config
    from shiprl.envs.task import observation_layout
    from shiprl.evaluation.baselines import make_baseline
    from shiprl.evaluation.onnx_export import random_states
    from shiprl.training.export import export_policy
    from shiprl.training.residual import greedy_policy
    from shiprl.training.trainer import make_learner
    from shiprl.validation import ship_params

    cfg = compose_config(["task=current", "algo=ddpg", "algo.prior=cog_pursuit"])
    params = ship_params(cfg)
    layout = list(observation_layout(params))
    (tmp_path / ".hydra").mkdir()
    OmegaConf.save(cfg, tmp_path / ".hydra" / "config.yaml")
    residual = make_learner(cfg, params).greedy
    x = random_states(layout, 512, seed=6)
    prior = make_baseline("cog_pursuit", params)(x)
    with torch.no_grad():
        for p in residual.parameters():
            p.zero_()
    export_policy(greedy_policy(residual, "cog_pursuit", params), params.max_rate,
                  tmp_path / "zero.pt", layout)
    torch.testing.assert_close(ort_rates(export_onnx(tmp_path / "zero.pt"), x), prior,
                               rtol=0, atol=1e-5)  # a zero residual: the baseline itself
    with torch.no_grad():
        for p in residual.parameters():
            p.copy_(0.3 * torch.randn_like(p))
    pt = export_policy(greedy_policy(residual, "cog_pursuit", params), params.max_rate,
                       tmp_path / "policy.pt", layout)
    out = ort_rates(export_onnx(tmp_path), x)
    torch.testing.assert_close(out, torch.jit.load(str(pt))(x), rtol=0, atol=1e-5)
    assert float((out - prior).abs().max()) > 0.01  # the residual moved it off the baseline
