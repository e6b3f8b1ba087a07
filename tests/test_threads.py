"""``threads=auto``: a run alone takes the cores it may use, a job of a joblib sweep its share,
and at most OMP_NUM_THREADS; the cluster launchers reserve one CPU per job for it."""

from __future__ import annotations

import json
import os

import pytest
from hydra.core.hydra_config import HydraConfig

from shiprl.configs import compose_config
from shiprl.training.threads import concurrent_jobs, resolve_threads
from shiprl.validation import ConfigError, validate_config


@pytest.fixture
def cores(monkeypatch):
    """Pretend the process may use ``n`` cores, with no OMP_NUM_THREADS set."""
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)

    def set_cores(n: int) -> None:
        monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(n)), raising=False)

    return set_cores


@pytest.fixture
def sweep_job():
    """Run the test as a job of a Hydra multirun with the given launcher overrides."""
    def enter(*overrides):
        cfg = compose_config(["hydra.mode=MULTIRUN", *overrides], return_hydra_config=True)
        HydraConfig.instance().set_config(cfg)

    yield enter
    HydraConfig.instance().cfg = None


def test_auto_takes_every_core_of_a_run_alone(cores):
    cores(2)
    assert resolve_threads("auto") == 2
    cores(16)
    assert resolve_threads("auto") == 16
    assert resolve_threads(3) == 3  # a number is the number, whatever the cores


def test_auto_is_at_most_omp_num_threads(cores, monkeypatch):
    cores(8)
    monkeypatch.setenv("OMP_NUM_THREADS", "3")  # as Ray sets it for a task of 3 CPUs
    assert resolve_threads("auto") == 3
    monkeypatch.setenv("OMP_NUM_THREADS", "32")
    assert resolve_threads("auto") == 8


def test_auto_shares_the_cores_among_a_joblib_sweep_s_jobs(cores, sweep_job):
    cores(2)
    sweep_job("hydra/launcher=joblib", "hydra.launcher.n_jobs=2")
    assert concurrent_jobs() == 2 and resolve_threads("auto") == 1
    cores(8)
    assert resolve_threads("auto") == 4
    sweep_job("hydra/launcher=joblib", "hydra.launcher.n_jobs=-1")  # joblib: every core
    assert concurrent_jobs() == 8 and resolve_threads("auto") == 1
    sweep_job("hydra/launcher=joblib", "hydra.launcher.n_jobs=-3")  # all but two
    assert concurrent_jobs() == 6 and resolve_threads("auto") == 1
    sweep_job()  # the basic launcher runs its jobs in turn
    assert concurrent_jobs() == 1 and resolve_threads("auto") == 8


@pytest.mark.parametrize("value", ["two", 0, -1, 1.5, True])
def test_a_bad_thread_count_is_refused_by_name(value):
    cfg = compose_config([f"threads={str(value).lower() if value is True else value}"])
    with pytest.raises(ConfigError, match=r"threads=.* is invalid: expected auto or an "
                                          r"integer >= 1"):
        validate_config(cfg)


@pytest.mark.parametrize("launcher, key", [("slurm", "cpus_per_task"),
                                           ("ray_local", "ray.remote.num_cpus")])
def test_the_cluster_launchers_reserve_the_cpus_of_a_job(launcher, key):
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher" if launcher == "slurm"
                        else "hydra_plugins.hydra_ray_launcher")
    from omegaconf import OmegaConf

    def reserved(*overrides):
        cfg = compose_config([f"hydra/launcher={launcher}", *overrides],
                             return_hydra_config=True)
        return OmegaConf.select(cfg.hydra.launcher, key)

    assert reserved("threads=auto") == 1  # one CPU, and the job trains on what it is given
    assert reserved() == 1 and reserved("threads=4") == 4  # the default one thread, and 4


def test_a_run_alone_trains_on_every_core_and_is_the_run_of_one_thread(tmp_path, monkeypatch):
    """The CLI with ``threads=auto`` and no OMP_NUM_THREADS trains on the cores
    this machine lets the process use (two in CI) and records it in summary.json. On this
    project's machine the run is the one-thread run bit for bit (the validations and tests
    roll on one thread either way): the same validation rows, training episodes and policies.
    Updates of the default batch of 256, so that the products are large enough to be split
    among threads."""
    from tests.test_train_cli import read_rows, same_policies, train, without_wall_time

    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    batch = ("replay_buffer.batch_size=256", "collector.frames_per_batch=256",
             "collector.init_random_frames=256", "collector.total_frames=768")
    alone = train(tmp_path, "alone", *batch, "threads=auto")
    one = train(tmp_path, "one", *batch)  # the default, one thread
    cores = len(os.sched_getaffinity(0))
    assert json.loads((alone / "summary.json").read_text())["threads"] == cores
    assert json.loads((one / "summary.json").read_text())["threads"] == 1
    assert without_wall_time(alone) == without_wall_time(one)
    episodes = [{k: v for k, v in row.items() if "wall" not in k}
                for row in read_rows(alone / "episodes.csv")]
    assert episodes == [{k: v for k, v in row.items() if "wall" not in k}
                        for row in read_rows(one / "episodes.csv")]
    same_policies(alone, one)


@pytest.mark.parametrize("lend", [True, False])
def test_training_lends_the_rollouts_a_core_while_a_validation_is_in_flight(tmp_path, lend):
    """With every core taken by training (``threads=auto`` alone), the background process
    (a real one, rolling the learner's greedy policy) takes one training thread from its
    start to its first result, from each validation's sending to the taking of its result,
    at batches fixed by the frames, and while the idle work runs; it rolls on one thread
    itself. Without lending the threads never change. Closing it gives them back."""
    from types import SimpleNamespace

    import torch

    from shiprl.training import hooks
    from shiprl.training.trainer import make_learner
    from shiprl.validation import reward_params, ship_params

    cfg = compose_config([])
    params, reward = ship_params(cfg), reward_params(cfg)
    greedy = make_learner(cfg, params).greedy
    starts = torch.tensor([[100.0, 100.0, 0.5, 0.0], [500.0, 800.0, 1.0, 0.1]])
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        evaluator = hooks.GreedyEvaluator(
            greedy, starts, params, reward, tmp_path, every_frames=300,
            recorder=SimpleNamespace(episodes=0), clock=SimpleNamespace(elapsed=lambda: 0.0),
            lag_frames=100)
        evaluator.trainer = SimpleNamespace(collected_frames=0, _log=lambda **kw: None)
        evaluator.start_worker(lend_core=lend)
        threads = []
        for frames in range(100, 900, 100):
            if frames == 800:  # answered by the worker, with no validation in flight
                evaluator.when_idle(torch.get_num_threads)
            evaluator.trainer.collected_frames = frames
            evaluator()
            threads.append(torch.get_num_threads())
        assert evaluator.rows == 2
        worker_threads = evaluator.finish_idle()  # its own threads
        after_idle = torch.get_num_threads()
        evaluator.close_worker()
        closed = torch.get_num_threads()
    finally:
        torch.set_num_threads(before)
    # lent from the start of the process to the first result (400 frames), then from each
    # sending (300 and 600 frames) to its taking 100 frames later, and from the idle work's
    # start (800) to its result
    assert threads == ([1, 1, 1, 2, 2, 1, 2, 1] if lend else [2] * 8)
    assert worker_threads == 1 and after_idle == 2 and closed == 2
