"""Validation in a second process (``eval.background``, the default): the same rows, selection
and exported policies as validating in the training process, the early stop a fixed number
of batches later, a resumed run with a validation in flight the uninterrupted run, and a
failing or killed rollout process an error, not a hang."""

from __future__ import annotations

import json

import pytest
import torch

from tests.test_train_cli import TINY, read_rows, same_policies, shiprl, without_wall_time

# TINY validates in-process; these runs set eval.background themselves (later overrides win)
BASE = [*TINY, "collector.total_frames=1024", "eval.validation_starts=16",
        "trainer.figures=false"]


def run(tmp_path, name: str, background: bool, *overrides: str):
    run_dir = tmp_path / name
    result = shiprl(*BASE, f"eval.background={str(background).lower()}", *overrides,
                    f"hydra.run.dir={run_dir}", cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    return run_dir, json.loads((run_dir / "summary.json").read_text())


def without_times(summary: dict) -> dict:
    summary = {k: v for k, v in summary.items() if k != "wall_time_s"}
    for key in ("best", "first_validation_target"):
        if summary.get(key):
            summary[key] = {k: v for k, v in summary[key].items() if k != "wall_time_s"}
    return summary


def test_background_validation_gives_the_rows_selection_and_figures_of_in_process(tmp_path):
    """The validations roll the weights of the frames they are recorded at, in a process of
    their own: every row, the selection, the exported policy.pt and the figures drawn from it
    (the success map by that process) are those of validating in the training process.

    ``trainer.early_stop.patience=1``: the second validation (1024 frames, no better than
    the first) stops training. In-process the run stops there; in the background its result
    is taken eval.background_batches (3) batches of 128 frames later, so the run trains 384
    frames more. Its policy_last.pt, tested by the second process, has the results of the
    same test here."""
    from shiprl.configs import compose_config
    from shiprl.evaluation.rollout import rollout, summarize
    from shiprl.training.trainer import evaluation_seed, evaluation_starts
    from shiprl.validation import reward_params, ship_params

    extra = ("collector.total_frames=4096", "eval.every_frames=512", "trainer.figures=true",
             "trainer.early_stop.target_success=null", "trainer.early_stop.patience=1",
             "trainer.early_stop.patience_from_success=null")
    here, here_summary = run(tmp_path, "here", False, *extra)
    there, there_summary = run(tmp_path, "there", True, *extra)
    assert here_summary["stop_reason"].startswith("no better validation success for 1 "
                                                  "evaluations at 1024 frames")
    assert there_summary["stop_reason"] == here_summary["stop_reason"]
    assert (here_summary["frames"], there_summary["frames"]) == (1024, 1024 + 3 * 128)
    assert [int(r["frames"]) for r in read_rows(there / "evaluations.csv")] == [512, 1024]
    assert without_wall_time(there) == without_wall_time(here)  # none after the stop
    for key in ("best", "first_validation_target"):
        assert without_times(there_summary)[key] == without_times(here_summary)[key]
    assert without_times(there_summary)["success_rate"] == here_summary["success_rate"]
    same_policies(here, there, names=("policy.pt",))
    for name in ("success_map.png", "greedy_trajectories.png"):  # drawn from policy.pt
        assert (there / name).read_bytes() == (here / name).read_bytes(), name
    cfg = compose_config([*BASE, *extra])
    params = ship_params(cfg)
    torch.set_num_threads(1)  # as the run tested it: its rollouts run on one thread
    last = summarize(rollout(torch.jit.load(str(there / "policy_last.pt")),
                             evaluation_starts(cfg, params, "test"), params,
                             reward_params(cfg), seed=evaluation_seed(cfg, "test")))
    for key in ("success_rate", "out_of_bounds_rate", "timeout_rate", "mean_return"):
        assert there_summary["last"][key] == last[key], key


def test_a_resume_sends_the_validation_in_flight_again(tmp_path):
    """DDPG. The run's final checkpoint (512 frames) holds the validation sent at 512 frames,
    still in flight; resumed to 1024 frames, the run sends it again and ends as one run of
    1024 frames does: the same rows (512 included, once) and both policies."""
    extra = ("algo=ddpg", "trainer.early_stop.target_success=null")
    resumed, _ = run(tmp_path, "resumed", True, "collector.total_frames=512", *extra)
    result = shiprl(str(resumed), "collector.total_frames=1024", cwd=tmp_path,
                    module="shiprl.resume")
    assert result.returncode == 0, result.stderr[-3000:]
    whole, _ = run(tmp_path, "whole", True, "collector.total_frames=1024", *extra)
    frames = [int(r["frames"]) for r in read_rows(resumed / "evaluations.csv")]
    assert frames == [256, 512, 768, 1024]
    assert without_wall_time(resumed) == without_wall_time(whole)
    same_policies(resumed, whole)


def test_auto_validates_in_the_background_only_with_a_core_to_spare(monkeypatch):
    """``eval.background=auto``: on the CPU when the process may use more than one core;
    not on one core, not on CUDA, never without a periodic validation; true and false as
    set."""
    import os

    from shiprl.configs import compose_config
    from shiprl.validation import background_validation

    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    cpu, cuda = torch.device("cpu"), torch.device("cuda")

    def bg(*overrides, device=cpu):
        return background_validation(compose_config(list(overrides)), device)

    assert bg() and bg("threads=1")
    assert bg("threads=2") and not bg(device=cuda)  # training lends the rollouts a core
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0}, raising=False)
    assert not bg() and not bg("threads=1")  # one core: validate in the training process
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    assert not bg("eval.every_frames=0") and not bg("eval.every_frames=0", "eval.background=true")
    assert bg("threads=2", "eval.background=true") and not bg("eval.background=false")


def test_the_rollout_process_rolls_as_this_one_and_reports_its_failures():
    """One process for three checks: its rollout of given weights is this process's; weights
    that do not fit raise BackgroundRolloutError with the child's traceback, and the process
    answers again after it; a killed process raises it with the exit code, with no wait."""
    from shiprl.configs import compose_config
    from shiprl.evaluation.rollout import rollout
    from shiprl.training.background import BackgroundRolloutError, RolloutWorker
    from shiprl.training.trainer import make_learner
    from shiprl.validation import reward_params, ship_params

    cfg = compose_config([])
    params, reward = ship_params(cfg), reward_params(cfg)
    greedy = make_learner(cfg, params).greedy
    worker = RolloutWorker(greedy, params, reward)
    try:
        starts = torch.tensor([[100.0, 100.0, 0.5, 0.0], [500.0, 800.0, 1.0, 0.1],
                               [20.0, 500.0, -1.5, -0.2]])
        torch.nn.init.normal_(next(greedy.parameters()))  # not the weights it was sent with
        worker.submit(greedy.state_dict(), starts, seed=0)
        there = worker.result()
        here = rollout(greedy, starts, params, reward, seed=0)
        assert list(there.outcome) == list(here.outcome)
        assert there.steps.tolist() == here.steps.tolist()
        assert there.returns.tolist() == here.returns.tolist()

        wrong = {k + "_renamed": v for k, v in greedy.state_dict().items()}
        worker.submit(wrong, starts, seed=0)
        with pytest.raises(BackgroundRolloutError, match="(?s)Traceback.*Missing key"):
            worker.result()
        worker.submit(greedy.state_dict(), starts, seed=0)
        assert worker.result().steps.tolist() == here.steps.tolist()

        worker._process.kill()
        worker._process.join()
        with pytest.raises(BackgroundRolloutError, match="exit code -9: killed by signal 9"):
            worker.submit(greedy.state_dict(), starts, seed=0)
            worker.result()
        assert not worker.busy
    finally:
        worker.close()


def test_the_rollout_process_tests_an_exported_policy_on_the_cpu_whatever_its_device(
        tmp_path):
    """The training process tests policy.pt on the CPU, and random courses drawn on another
    device differ: so the process, which validates on the run's device, tests the exported
    policy_last.pt on the CPU too. Its device here is "meta", on which nothing can be rolled:
    a test rolled there would fail."""
    from shiprl.configs import compose_config
    from shiprl.envs.task import observation_layout
    from shiprl.evaluation.rollout import rollout
    from shiprl.training.background import RolloutWorker
    from shiprl.training.export import export_policy
    from shiprl.training.trainer import make_learner
    from shiprl.validation import reward_params, ship_params

    cfg = compose_config(["task=random_course"])
    params, reward = ship_params(cfg), reward_params(cfg)
    greedy = make_learner(cfg, params).greedy
    path = export_policy(greedy, params.max_rate, tmp_path / "policy_last.pt",
                         observation_layout(params))
    starts = torch.tensor([[100.0, 100.0, 0.5, 0.0], [500.0, 800.0, 1.0, 0.1]])
    worker = RolloutWorker(greedy, params, reward, device="meta")
    try:
        worker.submit(str(path), starts, seed=3)
        there = worker.result()
    finally:
        worker.close()
    here = rollout(torch.jit.load(str(path)), starts, params, reward, seed=3)
    assert list(there.outcome) == list(here.outcome)
    assert there.steps.tolist() == here.steps.tolist()
    assert there.returns.tolist() == here.returns.tolist()


def test_a_script_without_a_main_guard_validates_in_the_background(tmp_path):
    """The second process does not run the parent's main script (``spawn`` would, and a
    script calling ``run`` at its top level would start training again in it)."""
    import subprocess
    import sys

    from tests.test_train_cli import ROOT

    run_dir = tmp_path / "run"
    script = tmp_path / "train_here.py"
    script.write_text(
        "from shiprl.configs import compose_config\n"
        "from shiprl.training.trainer import run\n"
        "print('script body ran', flush=True)\n"
        f"cfg = compose_config({[*BASE, 'collector.total_frames=512', 'eval.background=true']!r})\n"
        f"run(cfg, {str(run_dir)!r})\n"
    )
    env = {**__import__("os").environ, "PYTHONPATH": str(ROOT), "PYTHONWARNINGS": "ignore"}
    result = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env,
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.count("script body ran") == 1
    assert [int(r["frames"]) for r in read_rows(run_dir / "evaluations.csv")] == [256, 512]


def test_ctrl_c_stops_a_background_run_cleanly(tmp_path):
    """Ctrl-C reaches the whole process group, the rollout process included: the run stops
    at the end of its batch and still writes its policies and summary (the rollout process
    ignores the signal and answers the validation in flight)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from tests.test_train_cli import ROOT

    run_dir = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONWARNINGS": "ignore"}
    args = [*BASE, "collector.total_frames=100000", "eval.background=true",
            "trainer.early_stop.target_success=null", f"hydra.run.dir={run_dir}"]
    proc = subprocess.Popen([sys.executable, "-m", "shiprl", *args], cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 240
        evaluations = run_dir / "evaluations.csv"
        while not (evaluations.exists() and len(evaluations.read_text().splitlines()) >= 3):
            assert proc.poll() is None and time.monotonic() < deadline, "no validation row"
            time.sleep(0.1)
        os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does
        _, err = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0, err[-3000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["stop_reason"].startswith("interrupted at")
    assert summary["frames"] < 100000
    assert (run_dir / "policy.pt").exists() and (run_dir / "policy_last.pt").exists()


def test_a_joblib_sweep_validates_in_the_background(tmp_path):
    """A job of Hydra's joblib launcher runs in a loky worker, whose global start method
    ("loky") a spawned child cannot set: the rollout process starts there too. With no
    OMP_NUM_THREADS, ``threads=auto`` gives each of the two jobs half the cores (one here)."""
    import os
    import subprocess
    import sys

    from tests.test_train_cli import ROOT

    sweep = tmp_path / "sweep"
    env = {**{k: v for k, v in os.environ.items() if k != "OMP_NUM_THREADS"},
           "PYTHONPATH": str(ROOT), "PYTHONWARNINGS": "ignore"}
    result = subprocess.run(
        [sys.executable, "-m", "shiprl", "-m", "algo=naf,ddpg", *BASE,
         "collector.total_frames=512", "eval.background=true", "threads=auto",
         "trainer.early_stop.target_success=null", "hydra/launcher=joblib",
         "hydra.launcher.n_jobs=2", f"hydra.sweep.dir={sweep}"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    for job in ("0", "1"):
        frames = [int(r["frames"]) for r in read_rows(sweep / job / "evaluations.csv")]
        assert frames == [256, 512], job
        summary = json.loads((sweep / job / "summary.json").read_text())
        assert summary["threads"] == max(1, len(os.sched_getaffinity(0)) // 2), job


class StubWorker:
    """A RolloutWorker's protocol, one request in flight at a time, recording the requests."""

    def __init__(self):
        self.requests, self.busy, self._reply = [], False, None

    def submit(self, state, starts, seed):
        assert not self.busy, "a request sent while another is in flight"
        self.requests.append("rollout")
        self.busy, self._reply = True, "rollout result"

    def submit_call(self, function, *args):
        assert not self.busy, "a request sent while another is in flight"
        self.requests.append("call")
        self.busy, self._reply = True, function(*args)

    def result(self):
        assert self.busy
        self.busy = False
        return self._reply


def test_idle_work_runs_between_validations_and_never_in_their_place():
    """``when_idle``'s call starts only once a validation is recorded and none is in flight,
    a validation due while it runs waits for its result first, and ``finish_idle`` returns it
    (once computed, again without a request)."""
    from types import SimpleNamespace

    from shiprl.training.hooks import GreedyEvaluator

    evaluator = GreedyEvaluator.__new__(GreedyEvaluator)
    evaluator.__dict__.update(
        worker=StubWorker(), pending=None, rows=0, _idle_call=None, _idle_running=False,
        idle_result=None, policy=torch.nn.Linear(2, 1), recorder=SimpleNamespace(episodes=3),
        lag_frames=0, starts=torch.zeros(2, 4), seed=0, last_frames=0)
    evaluator.when_idle(lambda a, b: a + b, 2, 3)
    evaluator._start_idle()
    assert evaluator.worker.requests == []  # no validation recorded yet
    evaluator._submit(512)
    evaluator._start_idle()
    assert evaluator.worker.requests == ["rollout"]  # a validation in flight
    evaluator.worker.result()
    evaluator.pending, evaluator.rows = None, 1  # recorded
    evaluator._start_idle()
    assert evaluator.worker.requests == ["rollout", "call"] and evaluator.worker.busy
    evaluator._submit(1024)  # the next validation takes the call's result first
    assert evaluator.worker.requests == ["rollout", "call", "rollout"]
    assert evaluator.idle_result == 5 and evaluator.finish_idle() == 5
    evaluator.worker.result()
    evaluator.pending = None
    evaluator._start_idle()  # once only
    assert evaluator.worker.requests == ["rollout", "call", "rollout"]


# The validation successes of SAC, seed 6, from random starts on the gate at this release's
# defaults (its evaluations.csv, every 10240 frames): a long start near 0, then learning.
SAC_SEED_6 = [0.026, 0.122, 0.02, 0.006, 0.022, 0.562, 0.938, 0.94, 0.876, 0.88, 0.89, 0.952,
              0.968, 0.968, 0.964, 0.968]


@pytest.mark.parametrize(
    ("patience", "floor", "stop_at"),
    [(3, None, 5),      # counted from the first validation: stopped before learning
     (3, 0.9, 11),      # counted once the best reached 0.9: three after 0.94
     (4, 0.9, None),    # 0.952 comes fourth after 0.94: never stopped
     (1, 1.0, None)],   # a floor never reached
)
def test_patience_counts_only_once_the_best_has_reached_its_floor(tmp_path, patience, floor,
                                                                  stop_at):
    """``GreedyEvaluator``'s early stop on patience, on a real run's validation successes:
    the number of the validation that stops it (None: none does)."""
    evaluator = _evaluator(tmp_path, patience=patience, patience_from=floor)
    assert _validate(evaluator, SAC_SEED_6) == stop_at
    if stop_at is not None:
        assert evaluator.stop_reason == (f"no better validation success for {patience} "
                                         f"evaluations at {10240 * stop_at} frames")


def _evaluator(tmp_path, **rules):
    from types import SimpleNamespace

    from shiprl.training.hooks import GreedyEvaluator, RunClock

    tmp_path.mkdir(exist_ok=True)
    return GreedyEvaluator(torch.nn.Linear(2, 1), torch.zeros(1, 4), None, None, tmp_path,
                           10240, SimpleNamespace(episodes=0), RunClock(), **rules)


def _validate(evaluator, successes, start: int = 1) -> int | None:
    """Record ``successes`` as validations ``start``, ``start + 1``, ...; the number of the
    one that stops the run (None: none does)."""
    for n, success in enumerate(successes, start=start):
        summary = {"success_rate": success, "out_of_bounds_rate": 1 - success,
                   "timeout_rate": 0.0, "mean_steps_to_gate": 1000.0, "mean_return": 0.0}
        evaluator._record(10240 * n, 0, summary, state={})
        if evaluator.stop_reason is not None:
            return n
    return None


@pytest.mark.parametrize(("first", "then", "stops_again"), [
    # stopped on patience 3 at validation 11; patience 4 would never have stopped it
    ({"patience": 3, "patience_from": 0.9}, {"patience": 4, "patience_from": 0.9}, None),
    # stopped at the first 0.95 (validation 12); a target of 0.968 stops it at 13
    ({"stop_at": 0.95}, {"stop_at": 0.968}, 13),
    # no early stop at all after the resume: the whole budget
    ({"stop_at": 0.95, "patience": 3, "patience_from": 0.9}, {}, None),
])
def test_an_early_stop_is_judged_again_by_the_rules_of_the_resume(tmp_path, first, then,
                                                                 stops_again):
    """A run stopped early and resumed with looser rules goes on as a run with those rules
    from the start (an uninterrupted evaluator on the same validations); under its own rules
    it stays stopped with the same reason."""
    stopped = _evaluator(tmp_path / "a", **first)
    at = _validate(stopped, SAC_SEED_6)
    assert at is not None
    state = stopped.state_dict()

    same = _evaluator(tmp_path / "a", **first)  # resumed in the run's folder
    same.load_state_dict(state)
    assert same.stop_reason == stopped.stop_reason

    resumed = _evaluator(tmp_path / "a", **then)
    resumed.load_state_dict(state)
    assert resumed.stop_reason is None
    uninterrupted = _evaluator(tmp_path / "d", **then)
    assert _validate(uninterrupted, SAC_SEED_6[:at]) is None
    assert _validate(resumed, SAC_SEED_6[at:], start=at + 1) == stops_again
    assert _validate(uninterrupted, SAC_SEED_6[at:], start=at + 1) == stops_again
    assert resumed.stop_reason == uninterrupted.stop_reason
    def selected(evaluator):  # the best validation, wall time aside
        return {k: v for k, v in evaluator.best.items() if k != "wall_time_s"}

    assert selected(resumed) == selected(uninterrupted)
    assert resumed.since_best == uninterrupted.since_best


def test_an_early_stop_is_judged_again_on_the_last_validation_the_checkpoint_covers(tmp_path):
    # SAC_SEED_6 stopped on patience 3 at 0.89 (validation 11, 112,640 frames). A row a
    # killed run wrote after the checkpoint (0.99) is cut, not judged: a target of 0.95
    # with patience 4 goes on.
    stopped = _evaluator(tmp_path / "a", patience=3, patience_from=0.9)
    _validate(stopped, SAC_SEED_6)
    state = stopped.state_dict()
    with (tmp_path / "a" / "evaluations.csv").open("a") as f:
        f.write("122880,0,1.0,0.99,0.01,0.0,1000.0,0.0\n")  # after the checkpoint: cut
    resumed = _evaluator(tmp_path / "a", stop_at=0.95, patience=4, patience_from=0.9)
    resumed.load_state_dict(state)
    assert resumed.stop_reason is None
    same = _evaluator(tmp_path / "a", patience=3, patience_from=0.9)
    same.load_state_dict(state)
    assert same.stop_reason == stopped.stop_reason
