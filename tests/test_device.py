"""The ``device`` option, the per-batch action check and the compiled environment step.

The CUDA tests run only where torch sees a GPU; everything else runs on the CPU."""

from __future__ import annotations

import json

import pytest
import torch

from shiprl.configs import compose_config
from shiprl.envs import ShipParams, ShipSteeringEnv
from shiprl.training.device import resolve_device
from shiprl.training.hooks import ActionCheck
from tests.test_train_cli import TINY, shiprl, train

CUDA = torch.cuda.is_available()
needs_cuda = pytest.mark.skipif(not CUDA, reason="needs a CUDA device")


# ----------------------------------------------------------------------------- device=
def test_auto_is_the_cpu_without_cuda_and_cuda_with_it(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_device("auto") == torch.device("cpu")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    assert resolve_device("auto") == torch.device("cuda")
    assert resolve_device("cuda:1") == torch.device("cuda", 1)
    assert resolve_device("CPU") == torch.device("cpu")


@pytest.mark.parametrize(("spec", "message"), [
    ("gpu", "device='gpu' is invalid: expected auto, cpu, cuda or cuda:N"),
    ("cuda:x", "device='cuda:x' is invalid: expected auto, cpu, cuda or cuda:N"),
    ("cuda:2", "device='cuda:2' is invalid: this machine has 2 CUDA device(s), cuda:0 to "
               "cuda:1"),
])
def test_bad_devices_are_refused_with_what_is_allowed(monkeypatch, spec, message):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    with pytest.raises(ValueError) as err:
        resolve_device(spec)
    assert str(err.value) == message


@pytest.mark.skipif(CUDA, reason="checks the refusal on a machine without CUDA")
def test_device_cuda_without_a_gpu_is_refused_before_any_work(tmp_path):
    run_dir = tmp_path / "run"
    result = shiprl(*TINY, "device=cuda", f"hydra.run.dir={run_dir}", cwd=tmp_path)
    assert result.returncode != 0
    assert ("shiprl: cannot start: device='cuda' is invalid: torch sees no CUDA device on this "
            "machine (use device=cpu or device=auto)") in result.stderr
    assert not (run_dir / "checkpoints").exists() and not (run_dir / "summary.json").exists()


def test_the_graph_lives_on_the_configured_device(tmp_path):
    from shiprl.training.trainer import build

    graph = build(compose_config([*TINY, "device=cpu"]), tmp_path)
    tensors = [*graph.learner.loss.parameters(), *graph.learner.loss.buffers()]
    assert tensors and {t.device for t in tensors} == {torch.device("cpu")}
    assert graph.trainer.collector.env.device == torch.device("cpu")
    storage = graph.trainer._modules["replay_buffer"].replay_buffer.storage
    assert storage.device == torch.device("cpu")


def test_a_resume_may_name_the_device(tmp_path):
    run_dir = train(tmp_path, "run")
    result = shiprl(str(run_dir), "collector.total_frames=640", "device=cpu", cwd=tmp_path,
                    module="shiprl.resume")
    assert result.returncode == 0, result.stderr[-3000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["frames"] == 640 and summary["device"] == "cpu"


def test_start_generators_saved_on_another_kind_of_device_are_reseeded_not_refused(
        tmp_path, caplog):
    """A GPU run resumed on the CPU hands the CPU environment a CUDA generator's state (16
    bytes of Philox seed and offset), which torch refuses to load into a CPU generator (5056
    bytes of Mersenne Twister); the resume reseeds it from that state instead, the same way
    each time, and says so."""
    from shiprl.training.trainer import build, env_generators

    graph = build(compose_config([*TINY, "device=cpu"]), tmp_path)
    streams = graph.trainer._modules["random_streams"]
    (generator,) = env_generators(graph.trainer.collector.env)
    saved = streams.state_dict()
    assert saved["envs"][0].numel() == 5056
    with pytest.raises(RuntimeError):  # what the resume would meet without the reseeding
        torch.Generator().set_state(torch.zeros(16, dtype=torch.uint8))

    def draws_after_loading(env_state):
        streams.load_state_dict({**saved, "envs": [env_state]})
        return torch.rand(4, generator=generator)

    own = saved["envs"][0].clone()
    expected = torch.rand(4, generator=torch.Generator().set_state(own))
    assert torch.equal(draws_after_loading(own), expected)  # same device: restored exactly
    assert "another kind of device" not in caplog.text
    philox = torch.arange(16, dtype=torch.uint8)
    first = draws_after_loading(philox)
    assert "another kind of device" in caplog.text
    assert torch.equal(draws_after_loading(philox), first)  # the same stream every time
    assert not torch.equal(draws_after_loading(philox.flip(0)), first)
    assert not torch.equal(first, expected)


# ----------------------------------------------------------------------------- action check
def test_the_environment_checks_actions_per_step_unless_told_not_to():
    bad = torch.tensor([[0.0], [float("nan")]])
    checked = ShipSteeringEnv(num_ships=2, init="random")
    td = checked.reset()
    td["action"] = bad
    with pytest.raises(ValueError, match="non-finite values"):
        checked.step(td)
    unchecked = ShipSteeringEnv(num_ships=2, init="random", check_actions=False)
    td = unchecked.reset()
    td["action"] = bad
    out = unchecked.step(td)["next", "observation"]
    assert torch.isfinite(out[0]).all() and not torch.isfinite(out[1]).all()


def test_the_action_check_refuses_a_batch_holding_a_nan_action():
    from tensordict import TensorDict

    check = ActionCheck(ShipParams())
    good = TensorDict(action=torch.zeros(4, 3, 1), batch_size=[4, 3])
    assert check(good) is good
    good["action"][2, 1] = float("inf")
    with pytest.raises(ValueError, match=r"action contains non-finite values \[inf\]"):
        check(good)


def test_training_stops_at_the_first_batch_with_a_nan_action_before_it_is_stored(tmp_path):
    from shiprl.training.trainer import build

    cfg = compose_config([*TINY, "collector.total_frames=512", "trainer.updates_per_frame=0",
                          "eval.every_frames=0", "trainer.early_stop.target_success=null"])
    graph = build(cfg, tmp_path)
    assert graph.trainer.collector.env.base_env.check_actions is False
    with torch.no_grad():
        for p in graph.learner.greedy.parameters():
            p.fill_(float("nan"))  # the policy's own actions (after the warm-up) are NaN
    with pytest.raises(ValueError, match="non-finite values"):
        graph.trainer.train()
    buffer = graph.trainer._modules["replay_buffer"].replay_buffer
    assert len(buffer) == 128  # the warm-up batch only: the NaN batch never got in
    assert torch.isfinite(buffer[:]["action"]).all()


# ----------------------------------------------------------------------------- env.compile
@pytest.mark.slow
@pytest.mark.parametrize("task", ["paper", "current", "slalom"])  # the state a slice of rows
def test_the_compiled_environment_steps_as_the_eager_one(task):
    from shiprl.envs.dynamics import CourseParams, CurrentParams

    extra = {"current": CurrentParams(max_speed=2.0)} if task == "current" else {}
    if task == "slalom":
        extra = {"course": CourseParams(name="slalom")}
    params = ShipParams(max_steps=6, **extra)  # truncations within the 20 steps
    eager = ShipSteeringEnv(num_ships=256, init="random", params=params, seed=3)
    fused = ShipSteeringEnv(num_ships=256, init="random", params=params, seed=3, compile_step=True,
                            check_actions=False)
    a, b = eager.reset(), fused.reset()
    torch.testing.assert_close(a["observation"], b["observation"], rtol=0, atol=0)
    gen = torch.Generator().manual_seed(0)
    truncated = 0
    torch._dynamo.reset()
    counters = torch._dynamo.utils.counters
    counters.clear()
    for _ in range(20):
        action = (torch.rand(256, 1, generator=gen) * 2 - 1) * params.max_rate * 1.5
        a["action"], b["action"] = action, action.clone()
        a, b = eager.step(a)["next"], fused.step(b)["next"]
        assert set(b.keys()) == set(a.keys())
        torch.testing.assert_close(b["observation"], a["observation"], rtol=1e-6, atol=1e-4)
        for key in ("success", "out_of_bounds", "reward", "done", "terminated", "truncated",
                    "step_count"):
            torch.testing.assert_close(b[key], a[key], rtol=1e-6, atol=1e-6)
        truncated += int(a["truncated"].sum())
        a = a.exclude("reward", "done", "terminated", "truncated")
        b = b.exclude("reward", "done", "terminated", "truncated")
    assert truncated > 0
    assert counters["stats"]["unique_graphs"] >= 1  # the fused step did run compiled


def test_env_compile_compiles_the_training_environment_step():
    from shiprl.envs.ship_env import ship_step
    from shiprl.training.trainer import make_env
    from shiprl.validation import reward_params, ship_params

    def base(overrides):
        cfg = compose_config([*TINY, *overrides])
        return make_env(cfg, ship_params(cfg), reward_params(cfg)).base_env

    assert base([])._ship_step is ship_step
    compiled = base(["env.compile=true"])._ship_step
    assert compiled is not ship_step and callable(compiled)


def test_env_compile_is_a_config_option(tmp_path):
    run_dir = train(tmp_path, "compiled", "env.compile=true", "collector.total_frames=256")
    assert json.loads((run_dir / "summary.json").read_text())["frames"] == 256


# ----------------------------------------------------------------------------- CUDA
@needs_cuda
def test_a_cuda_run_writes_files_that_load_on_the_cpu(tmp_path):
    from shiprl.training.trainer import checkpoint_frames, usable_checkpoint

    run_dir = train(tmp_path, "cuda", "device=cuda")
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["device"].startswith("cuda")
    policy = torch.jit.load(str(run_dir / "policy.pt"), map_location="cpu")
    assert policy(torch.tensor([[50.0, 50.0, 1.0, 0.0]])).device.type == "cpu"
    checkpoint, _ = usable_checkpoint(run_dir)
    assert checkpoint_frames(checkpoint) == summary["frames"]


@needs_cuda
def test_a_cpu_run_resumes_on_cuda(tmp_path):
    """Every saved tensor comes back on the GPU (map_location): the generator states and
    the recorded paths must still load."""
    run_dir = train(tmp_path, "cpu", "device=cpu")
    result = shiprl(str(run_dir), "collector.total_frames=640", "device=cuda", cwd=tmp_path,
                    module="shiprl.resume")
    assert result.returncode == 0, result.stderr[-3000:]
    assert json.loads((run_dir / "summary.json").read_text())["device"].startswith("cuda")


@needs_cuda
def test_a_cuda_run_resumes_on_the_cpu(tmp_path):
    run_dir = train(tmp_path, "cuda", "device=cuda")
    result = shiprl(str(run_dir), "collector.total_frames=640", "device=cpu", cwd=tmp_path,
                    module="shiprl.resume")
    assert result.returncode == 0, result.stderr[-3000:]
    assert json.loads((run_dir / "summary.json").read_text())["device"] == "cpu"
