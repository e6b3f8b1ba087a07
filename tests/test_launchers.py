"""Sweeps through Hydra's cluster launchers: submitit (SLURM's local stand-in and the SLURM
config's resources) and Ray (a local Ray on 127.0.0.1)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tempfile
from contextlib import contextmanager
from pathlib import Path

import pytest

SWEEP = [
    "algo=ddpg,naf",
    "collector.total_frames=1024",
    "collector.frames_per_batch=256",
    "collector.init_random_frames=256",
    "env.num_ships=4",
    "env.params.max_steps=200",
    "replay_buffer.storage.max_size=5000",
    "replay_buffer.batch_size=64",
    "eval.every_frames=512",
    "eval.validation_starts=8",
    "eval.test_starts=16",
    "trainer.progress_bar=false",
    "trainer.figures=false",
    "threads=1",
    "eval.background=false",  # no second process per job: its imports outweigh a tiny run
]
ROOT = Path(__file__).resolve().parents[1]
IPV4 = re.compile(r"\b(?:\d{1,3}\.){3}\d{1,3}\b")
SUBMITIT = "hydra_plugins.hydra_submitit_launcher"
RAY = "hydra_plugins.hydra_ray_launcher"


def need(module: str, extra: str) -> None:
    pytest.importorskip(module, reason=f"the {extra} extra is not installed: pip install "
                        f"'shiprl[{extra}]'")


def python(*args: str, cwd: Path, env: dict | None = None,
           timeout: int = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "RL_WARNINGS": "False", "PYTHONWARNINGS": "ignore", **(env or {})}
    return subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)


def assert_two_finished_jobs(sweep: Path) -> None:
    summaries = [json.loads((sweep / str(i) / "summary.json").read_text()) for i in range(2)]
    assert sorted(s["algo"] for s in summaries) == ["ddpg", "naf"]
    for s in summaries:
        assert s["frames"] == 1024 and s["threads"] == 1
        assert s["stop_reason"] == "collector.total_frames=1024 reached"
        assert 0.0 <= s["success_rate"] <= 1.0
    assert (sweep / "multirun.yaml").is_file()


# ----------------------------------------------------------------------------- submitit
def test_a_sweep_through_submitit_runs_each_job_and_the_report_reads_it(tmp_path):
    need(SUBMITIT, "slurm")
    sweep = tmp_path / "sweep"
    result = python("-m", "shiprl", "-m", *SWEEP, "hydra/launcher=submitit_local",
                    f"hydra.sweep.dir={sweep}", cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    assert_two_finished_jobs(sweep)
    assert len(list((sweep / ".submitit").iterdir())) >= 1  # submitit's job folders
    from shiprl.analysis.report import main as report  # python -m shiprl.report, in-process

    assert report([str(sweep)]) == 0
    table = (sweep / "report.md").read_text()
    assert "| ddpg | random |" in table and "| naf | random |" in table


@contextmanager
def slurm_launcher(tmp_path: Path, *overrides: str):
    """The ``hydra/launcher=slurm`` launcher as Hydra builds it, set up for a sweep."""
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.utils import setup_globals
    from hydra.types import HydraContext
    from hydra.utils import instantiate

    import shiprl.configs  # noqa: F401  (registers the structured configs)

    try:
        from hydra.core.callbacks import Callbacks
    except ImportError:  # pragma: no cover - older hydra-core
        Callbacks = None  # noqa: N806

    setup_globals()
    with initialize_config_module("shiprl.conf", version_base="1.3"):
        cfg = compose("config", return_hydra_config=True,
                      overrides=["hydra/launcher=slurm", f"hydra.sweep.dir={tmp_path / 'sweep'}",
                                 *overrides])
        launcher = instantiate(cfg.hydra.launcher)
        context = HydraContext(config_loader=GlobalHydra.instance().config_loader(),
                               callbacks=Callbacks(cfg) if Callbacks else None)
        launcher.setup(hydra_context=context, task_function=lambda c: None, config=cfg)
        yield launcher


def test_the_slurm_config_asks_one_cpu_task_per_job_and_a_limit_from_the_training_length(
        tmp_path, monkeypatch):
    need(SUBMITIT, "slurm")
    import submitit

    # submitit's SLURM executor only looks for srun on the PATH; nothing is submitted here.
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "srun").write_text("#!/bin/sh\nexit 1\n")
    (bin_dir / "srun").chmod(0o755)
    monkeypatch.setenv("PATH", f"{bin_dir}{os.pathsep}{os.environ['PATH']}")
    executors = []

    class Job:
        def results(self):
            return ["done"]

    def map_array(self, fn, *args):  # stands in for sbatch: keeps the executor
        executors.append(self)
        return [Job() for _ in args[0]]

    monkeypatch.setattr(submitit.AutoExecutor, "map_array", map_array)
    with slurm_launcher(tmp_path, "hydra.launcher.partition=cpu") as launcher:
        # NAF on the gate from random starts: 143360 frames x 0.25 updates at 25/s = 23.9 min,
        # + 10 min; DDPG: 163840 frames, 27.3 + 10; fixed: 102400 frames
        assert launcher.job_minutes(["algo=naf"]) == 34
        assert launcher.job_minutes(["algo=ddpg"]) == 38
        assert launcher.job_minutes(["init=fixed"]) == 28
        assert launcher.job_minutes(["trainer.updates_per_frame=1"]) == 106  # 143360/25 s + 10
        jobs = [["algo=ddpg", "init=fixed"], ["algo=naf", "collector.total_frames=409600"]]
        assert launcher.launch(jobs, initial_job_idx=0) == ["done", "done"]
    (executor,) = executors
    script = executor._executor._make_submission_file_text("python -m shiprl", "uid")
    for line in ("#SBATCH --time=79", "#SBATCH --cpus-per-task=1", "#SBATCH --ntasks-per-node=1",
                 "#SBATCH --nodes=1", "#SBATCH --mem=2GB", "#SBATCH --partition=cpu",
                 "#SBATCH --job-name=shiprl"):
        assert line in script.splitlines(), (line, script)
    with slurm_launcher(tmp_path, "hydra.launcher.timeout_min=5") as launcher:
        assert launcher.resolve_timeout([["algo=naf"]]) == 5  # a given limit is kept


def test_the_slurm_config_refuses_a_bad_rate_in_one_line(tmp_path):
    need(SUBMITIT, "slurm")
    from hydra.errors import InstantiationException

    with pytest.raises(InstantiationException, match=r"hydra.launcher.updates_per_second=0 is "
                       r"invalid: expected a number > 0"):
        with slurm_launcher(tmp_path, "hydra.launcher.updates_per_second=0"):
            pass


# ----------------------------------------------------------------------------- ray
def ray_processes(temp_dir: str) -> list[str]:
    """Command lines of running processes that belong to the Ray started in ``temp_dir``."""
    found = []
    for proc in Path("/proc").iterdir():
        try:
            cmdline = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if temp_dir in cmdline:
            found.append(cmdline)
    return found


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc to check Ray's processes")
def test_a_sweep_on_a_local_ray_runs_each_job_and_shuts_ray_down(tmp_path):
    need(RAY, "ray")
    sweep = tmp_path / "sweep"
    # Ray's socket paths must stay short: its session folder lives in a short temp folder.
    with tempfile.TemporaryDirectory(prefix="shiprl-ray-", dir="/tmp") as temp_dir:
        # From the checkout (ray_local is shiprl's plugin; see tests/test_tune.py); HOME:
        # where Ray keeps its token; RAY_ADDRESS: ray_local must not join another Ray.
        result = python("-m", "shiprl", "-m", *SWEEP, "hydra/launcher=ray_local",
                        "hydra.launcher.ray.init.num_cpus=2",
                        f"+hydra.launcher.ray.init._temp_dir={temp_dir}",
                        f"hydra.sweep.dir={sweep}", cwd=ROOT,
                        env={"HOME": str(tmp_path), "RAY_ADDRESS": "127.0.0.1:1"},
                        timeout=900)  # 40 s alone; Ray's workers start slowly on a busy machine
        assert result.returncode == 0, result.stderr[-3000:]
        assert "Started a local Ray instance" in result.stdout + result.stderr
        assert_two_finished_jobs(sweep)
        assert ray_processes(temp_dir) == []  # the driver's exit shut its Ray down
        # Ray's processes addressed each other on the loopback only
        addresses = set()
        for log in Path(temp_dir).glob("session_*/logs/**/*"):
            if log.is_file():
                addresses |= set(IPV4.findall(log.read_text(errors="replace")))
        assert "127.0.0.1" in addresses
        assert {a for a in addresses if not a.startswith("127.")} == set()


# ----------------------------------------------------------------------------- discovery
def test_hydra_finds_shiprls_plugins_where_their_extras_are_installed():
    need(SUBMITIT, "slurm")
    need(RAY, "ray")
    need("hydra_plugins.hydra_optuna_sweeper", "tune")
    from hydra.core.plugins import Plugins
    from hydra.plugins.launcher import Launcher
    from hydra.plugins.sweeper import Sweeper

    def names(kind):
        return {f"{c.__module__}.{c.__name__}" for c in Plugins.instance().discover(kind)}

    assert {"hydra_plugins.shiprl_plugins.slurm_launcher.SlurmLauncher",
            "hydra_plugins.shiprl_plugins.ray_local_launcher.LocalRayLauncher"} <= names(Launcher)
    assert "hydra_plugins.shiprl_plugins.tune_sweeper.TuneSweeper" in names(Sweeper)
