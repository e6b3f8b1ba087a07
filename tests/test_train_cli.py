"""Tiny training runs through the real ``python -m shiprl`` entry point."""

from __future__ import annotations

import csv
import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from tests.commands import run_module, start_module

ROOT = Path(__file__).resolve().parents[1]

TINY = [
    "collector.total_frames=512",
    "collector.frames_per_batch=128",
    "collector.init_random_frames=128",
    "env.num_ships=4",
    "env.params.max_steps=100",
    "replay_buffer.storage.max_size=5000",
    "replay_buffer.batch_size=32",
    "eval.every_frames=256",
    "eval.validation_starts=4",
    "eval.test_starts=8",
    "trainer.checkpoint_every_frames=256",
    "trainer.progress_bar=false",
    "trainer.updates_per_frame=0.25",
    # validations in this process: a second one costs seconds of imports per run, which tiny
    # runs never win back (tests/test_background.py runs the default)
    "eval.background=false",
]
RUN_FILES = [".hydra/config.yaml", "config.yaml", "episodes.csv", "evaluations.csv",
             "train_trajectories.npz", "policy.pt", "policy_last.pt", "summary.json",
             "checkpoints"]
ALGOS = ["ddpg", "naf", "sac", "td3"]


def shiprl(*args: str, cwd: Path, module: str = "shiprl") -> subprocess.CompletedProcess:
    """``python -m shiprl *args`` (or another module of the package) in ``cwd``."""
    return run_module(module, *args, cwd=cwd, timeout=600)


def train(tmp_path: Path, name: str, *overrides: str, figures: bool = False) -> Path:
    run_dir = tmp_path / name
    result = shiprl(*TINY, f"trainer.figures={str(figures).lower()}",
                    f"hydra.run.dir={run_dir}", *overrides, cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    return run_dir


def read_rows(path: Path) -> list[dict]:
    with path.open() as f:
        return list(csv.DictReader(f))


def without_wall_time(run_dir: Path) -> list[dict]:
    """The rows of a run's evaluations.csv without the wall time column."""
    return [{k: v for k, v in r.items() if k != "wall_time_s"}
            for r in read_rows(run_dir / "evaluations.csv")]


@pytest.mark.parametrize("algo", ALGOS)
@pytest.mark.parametrize("init", ["fixed", "random"])
def test_tiny_run_leaves_a_complete_run_folder(tmp_path, algo, init):
    run_dir = train(tmp_path, f"{algo}_{init}", f"algo={algo}", f"init={init}",
                    figures=(algo, init) == ("ddpg", "random"))
    for name in RUN_FILES:
        assert (run_dir / name).exists(), name
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["algo"] == algo and summary["init"] == init and summary["seed"] == 0
    assert summary["frames"] == 512
    assert summary["evaluation_episodes"] == (1 if init == "fixed" else 8)
    assert 0.0 <= summary["success_rate"] <= 1.0
    rows = read_rows(run_dir / "episodes.csv")
    assert summary["episodes"] == len(rows)
    assert [int(r["episode"]) for r in rows] == list(range(len(rows)))
    for r in rows:  # each finished episode has exactly one outcome
        assert int(r["success"]) + int(r["out_of_bounds"]) + int(r["timed_out"]) == 1
        assert 1 <= int(r["length"]) <= 100
    evals = read_rows(run_dir / "evaluations.csv")
    assert [int(r["frames"]) for r in evals] == [256, 512]
    assert summary["stop_reason"] == "collector.total_frames=512 reached"
    assert summary["last"]["evaluation_episodes"] == summary["evaluation_episodes"]
    # Both exported policies follow the contract with nothing but torch.
    for name in ("policy.pt", "policy_last.pt"):
        policy = torch.jit.load(str(run_dir / name))
        action = policy(torch.tensor([[50.0, 50.0, 1.5708, 0.0], [500.0, 500.0, 0.0, 0.1]]))
        assert action.shape == (2, 1) and action.dtype == torch.float32
        assert bool((action.abs() <= torch.pi / 12 + 1e-6).all())
    assert (run_dir / "logs").is_dir()
    if (algo, init) == ("ddpg", "random"):
        assert list(run_dir.glob("*.png")), "the run's figures were not written"


def test_same_seed_gives_the_same_metrics(tmp_path):
    a = train(tmp_path, "a", "seed=3")
    b = train(tmp_path, "b", "seed=3")
    c = train(tmp_path, "c", "seed=4")
    assert (a / "episodes.csv").read_text() == (b / "episodes.csv").read_text()
    assert without_wall_time(a) == without_wall_time(b)  # wall times differ, all else equal
    assert (a / "episodes.csv").read_text() != (c / "episodes.csv").read_text()


def test_summary_records_the_versions_and_the_cpu_kernels_the_run_used(tmp_path):
    """A seed's run differs across torch's CPU kernel sets (README, "Two commands"), so the
    summary must say which one ran: here torch is told to use its generic kernels, in a fresh
    interpreter (the preloaded test server has chosen its kernels already)."""
    import tensordict
    import torchrl

    run_dir = tmp_path / "generic"
    env = {**os.environ, "ATEN_CPU_CAPABILITY": "default", "PYTHONWARNINGS": "ignore"}
    result = subprocess.run([sys.executable, "-m", "shiprl", *TINY, "trainer.figures=false",
                             f"hydra.run.dir={run_dir}"], cwd=tmp_path, env=env,
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    made = json.loads((run_dir / "summary.json").read_text())["provenance"]
    assert made["cpu_capability"] == "DEFAULT"
    assert (made["torch"], made["torchrl"], made["tensordict"]) == (
        torch.__version__, torchrl.__version__, tensordict.__version__)
    assert made["python"] == ".".join(map(str, sys.version_info[:3]))
    assert made["cuda"] == (torch.cuda.get_device_name() if torch.cuda.is_available() else None)
    assert made["cpu"]


def test_resume_continues_frames_and_metrics_without_lost_or_repeated_rows(tmp_path):
    run_dir = train(tmp_path, "run")
    first = read_rows(run_dir / "episodes.csv")
    result = shiprl(str(run_dir), "collector.total_frames=1024", cwd=tmp_path,
                    module="shiprl.resume")
    assert result.returncode == 0, result.stderr[-3000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["frames"] == 1024
    rows = read_rows(run_dir / "episodes.csv")
    assert rows[: len(first)] == first
    assert [int(r["episode"]) for r in rows] == list(range(len(rows)))
    frames = [int(r["frames"]) for r in rows]
    assert frames == sorted(frames) and frames[-1] > 512
    evals = [int(r["frames"]) for r in read_rows(run_dir / "evaluations.csv")]
    assert evals == [256, 512, 768, 1024]
    assert summary["optim_steps"] == round(0.25 * 1024)  # the count carried over the resume


def test_resume_refuses_a_shorter_run_and_unsafe_overrides(tmp_path):
    run_dir = train(tmp_path, "run")
    before = (run_dir / "episodes.csv").read_text()
    bad = shiprl(str(run_dir), "algo.actor_lr=0.1", cwd=tmp_path, module="shiprl.resume")
    assert bad.returncode != 0 and "algo.actor_lr=0.1" in bad.stderr
    short = shiprl(str(run_dir), "collector.total_frames=256", cwd=tmp_path,
                   module="shiprl.resume")
    assert short.returncode != 0 and "collector.total_frames=256" in short.stderr
    assert (run_dir / "episodes.csv").read_text() == before


def test_multirun_puts_each_job_in_its_own_folder(tmp_path):
    sweep = tmp_path / "sweep"
    result = shiprl("-m", "algo=ddpg,naf", *TINY, "collector.total_frames=256",
                    "eval.every_frames=0", "trainer.early_stop.target_success=null",
                    "trainer.figures=false",
                    f"hydra.sweep.dir={sweep}", cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    algos = sorted(json.loads((sweep / str(i) / "summary.json").read_text())["algo"]
                   for i in range(2))
    assert algos == ["ddpg", "naf"]
    assert (sweep / "multirun.yaml").exists()


BAD_VALUES = [
    ("algo.lr=-0.001", "algo.lr=-0.001 is invalid"),
    ("algo=td3 algo.actor_lr=-0.001", "algo.actor_lr=-0.001 is invalid"),
    ("algo.mu_bound=0", "algo.mu_bound=0.0 is invalid"),
    ("algo.mu_squash=sigmoid", "algo.mu_squash='sigmoid' is invalid: expected one of tanh, clip"),
    ("algo.prior=random", "algo.prior='random' is invalid"),
    ("algo=ddpg algo.actor_bound=-3", "algo.actor_bound=-3.0 is invalid"),
    ("trainer.early_stop.target_success=0.97 eval.every_frames=0",
     "eval.every_frames=0 is invalid"),
    ("replay_buffer.batch_size=20000", "replay_buffer.batch_size=20000 is invalid"),
    ("env.params.speed=0", "speed=0.0 is invalid"),
    ("task=current env.current.max_speed=-1", "env.current.max_speed=-1.0 is invalid"),
    ("env.course.name=custom", "env.course.gates=[] is invalid"),
    ("env.course.name=custom env.course.gates=[[0,0,1200,0]]", "env.course.gates[0]="),
    ("env.course.name=custom env.course.gates=[[0,0,10,0],[0,0,10,0]]", "env.course.gates[1]="),
    ("task=random_course env.course.num_gates=0", "env.course.num_gates=0 is invalid"),
    ("env.edge_starts.fraction=1.5", "env.edge_starts.fraction=1.5 is invalid"),
    ("init=fixed env.edge_starts.fraction=0.2", "env.edge_starts.fraction=0.2 is invalid"),
    ("env.edge_starts.width=0", "env.edge_starts.width=0.0 is invalid"),
    ("compile.cudagraphs=true", "compile.cudagraphs=true is invalid on device cpu"),
    ("compile.enabled=true compile.cudagraphs=true trainer.lr_schedule=linear",
     "trainer.lr_schedule='linear' is invalid: expected constant with compile.cudagraphs=true"),
    ("compile.enabled=true compile.cudagraphs=true prioritized_replay.alpha=0.6",
     "prioritized_replay.alpha=0.6 is invalid: expected 0 with compile.cudagraphs=true"),
    ("compile.mode=fastest", "compile.mode='fastest' is invalid"),
    ("eval.background_batches=0", "eval.background_batches=0 is invalid"),
    ("trainer.early_stop.patience_from_success=1.5",
     "trainer.early_stop.patience_from_success=1.5 is invalid"),
    ("eval.background=maybe", "eval.background='maybe' is invalid"),
    ("trainer.lr_schedule=cosine", "trainer.lr_schedule='cosine' is invalid: expected one of "
     "constant, linear"),
    ("trainer.lr_schedule=linear trainer.lr_end_fraction=1.5",
     "trainer.lr_end_fraction=1.5 is invalid"),
    ("trainer.policy_average=1", "trainer.policy_average=1.0 is invalid: expected a decay in "
     "[0, 1)"),
    ("trainer.policy_average=-0.5", "trainer.policy_average=-0.5 is invalid"),
    ("demonstrations.episodes=-1", "demonstrations.episodes=-1 is invalid"),
    ("demonstrations.starts=corner", "demonstrations.starts='corner' is invalid"),
    ("demonstrations.episodes=4 demonstrations.seed=12345",
     "demonstrations.seed=12345 is invalid: it is eval.test_seed"),
    ("demonstrations.episodes=4 demonstrations.seed=2024",
     "demonstrations.seed=2024 is invalid: it is eval.validation_seed"),
    ("task=slalom demonstrations.episodes=4", "demonstrations.episodes=4 is invalid with "
     "env.course.name='slalom'"),
    ("demonstrations.episodes=4 algo.prior=pursuit", "demonstrations.episodes=4 is invalid "
     "with algo.prior='pursuit'"),
    ("collector.n_steps=0", "collector.n_steps=0 is invalid: expected an integer >= 1"),
    ("prioritized_replay.alpha=-0.5", "prioritized_replay.alpha=-0.5 is invalid: expected a "
     "finite number >= 0"),
    ("prioritized_replay.alpha=0.6 prioritized_replay.beta=1.5",
     "prioritized_replay.beta=1.5 is invalid: expected a number in [0, 1]"),
]


@pytest.mark.parametrize(("override", "message"), BAD_VALUES)
def test_bad_values_are_refused_with_the_key_named(override, message):
    """What ``python -m shiprl`` checks first, before its run folder gets anything (the CLI
    rows below check that path end to end)."""
    from shiprl.configs import compose_config
    from shiprl.validation import ConfigError, validate_config

    with pytest.raises(ConfigError) as err:
        validate_config(compose_config([*TINY, *override.split()]))
    assert message in str(err.value)


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("algo=foo", "Could not find 'algo/foo'"),
        ("task=zigzag", "Could not find 'task/zigzag'"),
        ("algo.actor_lrr=0.1", "actor_lrr"),
        ("seed=abc", "seed"),
        BAD_VALUES[0],  # a learner's value and a course's, through the CLI end to end
        BAD_VALUES[11],
        pytest.param("logger=tensorboard", "TensorboardLogger", marks=pytest.mark.skipif(
            importlib.util.find_spec("tensorboard") is not None,
            reason="tensorboard is installed")),
    ],
)
def test_bad_overrides_fail_fast_and_leave_no_run(tmp_path, override, message):
    run_dir = tmp_path / "run"
    result = shiprl(*TINY, *override.split(), f"hydra.run.dir={run_dir}", cwd=tmp_path)
    assert result.returncode != 0
    assert message in result.stderr + result.stdout
    assert not run_dir.exists()


def test_help_lists_groups_and_cfg_job_prints_the_config(tmp_path):
    help_text = shiprl("--help", cwd=tmp_path).stdout
    assert "algo: ddpg, naf, sac, td3 " in help_text and "init: fixed, random " in help_text
    for group in ("algo", "init"):  # the help lists exactly the shipped options
        options = sorted(p.stem for p in (ROOT / "conf" / group).glob("*.yaml"))
        assert f"{group}: {', '.join(options)} " in help_text
    assert "\n  num_ships: 32\n" in help_text  # the config composed as a run would see it
    assert "name: naf" in help_text and "name: ddpg" not in help_text
    ddpg = shiprl("algo=ddpg", "init=fixed", "--help", cwd=tmp_path).stdout
    assert "name: ddpg" in ddpg and "\n  num_ships: 16\n" in ddpg  # with the overrides
    bad = shiprl("--help", "algo=foo", cwd=tmp_path)
    assert bad.returncode == 1 and "Could not find 'algo/foo'" in bad.stderr
    assert bad.stderr.strip().startswith("shiprl: ") and "Traceback" not in bad.stderr
    job = shiprl("--cfg", "job", "algo=naf", cwd=tmp_path).stdout
    assert "name: naf" in job and "log_diag_clamp" in job


def test_config_resolves_from_a_non_editable_install_in_any_directory(tmp_path):
    target = tmp_path / "site"
    build = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target",
         str(target), str(ROOT)], capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stderr[-2000:]
    assert (target / "shiprl" / "conf" / "algo" / "naf.yaml").is_file()
    # every module of the source tree is installed (pyproject.toml lists the packages by name)
    sources = {p.relative_to(ROOT) for p in (ROOT / "shiprl").rglob("*.py")}
    installed = {p.relative_to(target) for p in (target / "shiprl").rglob("*.py")}
    assert sources - installed == set()
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {**os.environ, "PYTHONPATH": str(target)}
    job = subprocess.run([sys.executable, "-m", "shiprl", "--cfg", "job", "algo=naf",
                          "init=fixed"], cwd=elsewhere, env=env, capture_output=True, text=True,
                         timeout=120)
    assert job.returncode == 0, job.stderr[-2000:]
    assert "name: naf" in job.stdout and "init: fixed" in job.stdout
    assert "num_ships: 8" in job.stdout  # conf/algo_init/naf_fixed.yaml was installed too
    probe = subprocess.run([sys.executable, "-c", "import shiprl; print(shiprl.__file__)"],
                           cwd=elsewhere, env=env, capture_output=True, text=True, timeout=120)
    assert probe.stdout.startswith(str(target))


def test_resuming_a_finished_run_redoes_only_its_outputs(tmp_path):
    run_dir = train(tmp_path, "run")
    episodes = (run_dir / "episodes.csv").read_text()
    before = json.loads((run_dir / "summary.json").read_text())
    (run_dir / "policy.pt").unlink()
    (run_dir / "summary.json").unlink()
    result = shiprl(str(run_dir), cwd=tmp_path, module="shiprl.resume")
    assert result.returncode == 0, result.stderr[-3000:]
    after = json.loads((run_dir / "summary.json").read_text())
    assert (run_dir / "policy.pt").is_file()
    assert (run_dir / "episodes.csv").read_text() == episodes
    for key in ("frames", "optim_steps", "episodes", "success_rate", "mean_return"):
        assert after[key] == before[key], key


def test_warm_up_frames_go_into_the_replay_buffer(tmp_path):
    from shiprl.configs import compose_config
    from shiprl.training.trainer import build

    cfg = compose_config([*TINY, "collector.total_frames=384", "collector.init_random_frames=256",
                          "eval.every_frames=0", "trainer.updates_per_frame=0.5"])
    graph = build(cfg, tmp_path)
    graph.trainer.train()
    buffer = graph.trainer._modules["replay_buffer"].replay_buffer
    assert len(buffer) == 384  # all three batches, the two warm-up batches included
    assert graph.trainer._optim_count == 2 * 64  # updates start once 256 frames are in


@pytest.mark.parametrize("algo", ["naf", "ddpg"])
def test_the_replay_buffer_stores_only_what_the_loss_reads(tmp_path, algo):
    from shiprl.configs import compose_config
    from shiprl.training.trainer import build

    cfg = compose_config([*TINY, f"algo={algo}", "collector.total_frames=256",
                          "eval.every_frames=0", "trainer.early_stop.target_success=null"])
    graph = build(cfg, tmp_path)
    graph.trainer.train()
    storage = graph.trainer._modules["replay_buffer"].replay_buffer.storage
    keys = set(storage[:].keys(True, True))
    # what TorchRL's losses (and NAFLoss) read from a replay batch, the n-step count where
    # collector.n_steps > 1 (DDPG's default here: 5) and the "index" that TorchRL's
    # tensordict writer adds; none of the other keys the collector writes
    n_step = {"steps_to_next_obs"} if algo == "ddpg" else set()
    assert cfg.collector.n_steps == (5 if algo == "ddpg" else 1)
    assert keys == {"observation", "action", ("next", "observation"), ("next", "reward"),
                    ("next", "done"), ("next", "terminated"), "index"} | n_step
    assert graph.trainer._optim_count == 2 * 32  # the updates ran on those batches


# ----------------------------------------------------------------------------- model selection
SELECTION = ["env.params.max_steps=400", "eval.validation_starts=64", "eval.test_starts=64",
             "collector.total_frames=1024"]


def validation_results(run_dir: Path, policy_file: str) -> tuple[float, float]:
    """(success rate, mean steps to the gate) of an exported policy on the run's validation
    starts, recomputed here from the run's config."""
    from omegaconf import OmegaConf

    from shiprl.envs import sample_starts
    from shiprl.evaluation.rollout import rollout, summarize
    from shiprl.validation import reward_params, ship_params

    cfg = OmegaConf.load(run_dir / "config.yaml")
    params = ship_params(cfg)
    starts = sample_starts(cfg.eval.validation_starts, "random", params,
                           torch.Generator().manual_seed(cfg.eval.validation_seed))
    policy = torch.jit.load(str(run_dir / policy_file))
    result = summarize(rollout(policy, starts, params, reward_params(cfg)))
    return result["success_rate"], result["mean_steps_to_gate"]


def best_row(rows: list[dict]) -> dict:
    """The best evaluation: highest success, then fewest mean steps (none counts as worst),
    then the earliest."""
    def key(item):
        i, r = item
        steps = float(r["mean_steps_to_gate"])
        return (-float(r["success_rate"]), steps if steps == steps else float("inf"), i)

    return min(enumerate(rows), key=key)[1]


def assert_same_result(actual: tuple[float, float], row: dict) -> None:
    assert actual[0] == pytest.approx(float(row["success_rate"]))
    steps = float(row["mean_steps_to_gate"])
    assert (actual[1] != actual[1] and steps != steps) or actual[1] == pytest.approx(steps)


def test_policy_pt_is_the_best_validated_policy_and_policy_last_the_last(tmp_path):
    run_dir = train(tmp_path, "run", "algo=naf", *SELECTION)
    rows = read_rows(run_dir / "evaluations.csv")
    assert [int(r["frames"]) for r in rows] == [256, 512, 768, 1024]
    best = best_row(rows)
    assert_same_result(validation_results(run_dir, "policy.pt"), best)
    assert_same_result(validation_results(run_dir, "policy_last.pt"), rows[-1])
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["policy"] == "best"
    assert summary["best"]["frames"] == int(best["frames"])
    assert summary["best"]["wall_time_s"] == pytest.approx(float(best["wall_time_s"]))
    assert summary["validation_starts"] == "64 random (seed 2024)"
    assert summary["eval_starts"] == "64 random (seed 12345)"


def test_validation_and_test_starts_are_disjoint():
    from shiprl.configs import compose_config
    from shiprl.training.trainer import evaluation_starts
    from shiprl.validation import ship_params

    cfg = compose_config([])
    params = ship_params(cfg)
    validation = evaluation_starts(cfg, params, "validation")
    test = evaluation_starts(cfg, params, "test")
    assert validation.shape == (500, 4) and test.shape == (1000, 4)
    assert not bool((validation[:, None, :] == test[None, :, :]).all(-1).any())


@pytest.mark.parametrize("overrides, label", [
    (["init=fixed"], "fixed"),
    (["init=random", "eval.test_starts=1"], "1 random (seed 12345)"),
    (["init=fixed", "task=current", "eval.test_starts=3"], "3 fixed-start (seed 12345)"),
    (["init=fixed", "task=current", "eval.test_starts=1"], "1 fixed-start (seed 12345)"),
])
def test_summary_names_the_test_starts_by_how_they_were_drawn(overrides, label):
    """One random start is still a random start (seed named), not "fixed"; the fixed start
    under a current is drawn once per test start, each with its own current."""
    from shiprl.configs import compose_config
    from shiprl.training.trainer import evaluation_label
    from shiprl.validation import ship_params

    cfg = compose_config(overrides)
    assert evaluation_label(cfg, ship_params(cfg), "test") == label


def test_select_best_false_exports_the_last_policy(tmp_path):
    run_dir = train(tmp_path, "run", "algo=naf", *SELECTION, "trainer.select_best=false")
    states = torch.rand(256, 4) * torch.tensor([1000.0, 1000.0, 6.28, 0.5]) - torch.tensor(
        [0.0, 0.0, 3.14, 0.25])
    policy = torch.jit.load(str(run_dir / "policy.pt"))
    last = torch.jit.load(str(run_dir / "policy_last.pt"))
    torch.testing.assert_close(policy(states), last(states))
    assert json.loads((run_dir / "summary.json").read_text())["policy"] == "last"


def test_a_resumed_run_keeps_the_best_policy_found_before_the_resume(tmp_path):
    run_dir = train(tmp_path, "run", "algo=naf", *SELECTION, "collector.total_frames=512")
    result = shiprl(str(run_dir), "collector.total_frames=1024", cwd=tmp_path,
                    module="shiprl.resume")
    assert result.returncode == 0, result.stderr[-3000:]
    rows = read_rows(run_dir / "evaluations.csv")
    assert [int(r["frames"]) for r in rows] == [256, 512, 768, 1024]
    best = best_row(rows)
    assert_same_result(validation_results(run_dir, "policy.pt"), best)
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["best"]["frames"] == int(best["frames"])


def test_early_stopping_on_patience_stops_and_stays_stopped_on_resume(tmp_path):
    # Untrained policies all fail in 100 steps: no evaluation beats the first, so patience 2
    # counted from the first validation stops training at the third evaluation.
    run_dir = train(tmp_path, "run", "collector.total_frames=4096",
                    "trainer.early_stop.patience=2",
                    "trainer.early_stop.patience_from_success=null")
    summary = json.loads((run_dir / "summary.json").read_text())
    rows = read_rows(run_dir / "evaluations.csv")
    assert all(float(r["success_rate"]) == 0.0 for r in rows)
    assert [int(r["frames"]) for r in rows] == [256, 512, 768]
    assert summary["frames"] == 768
    assert summary["stop_reason"] == "no better validation success for 2 evaluations at 768 frames"
    result = shiprl(str(run_dir), cwd=tmp_path, module="shiprl.resume")
    assert result.returncode == 0, result.stderr[-3000:]
    assert json.loads((run_dir / "summary.json").read_text())["frames"] == 768


@pytest.mark.parametrize("background", [False, True])
def test_a_run_stopped_on_patience_resumes_with_a_longer_one_as_if_run_with_it(tmp_path,
                                                                               background):
    # The run above, stopped by patience 2, resumed with patience 4: it goes on and stops
    # where a run with patience 4 from the start does, with the same rows, episodes and
    # policies. A background validation's result stops the run a batch or more after the
    # frames it validated, when the next validation may be due: the resume sends that one.
    common = ["collector.total_frames=4096", "trainer.early_stop.patience_from_success=null",
              f"eval.background={str(background).lower()}"]
    run_dir = train(tmp_path, "run", *common, "trainer.early_stop.patience=2")
    stopped = json.loads((run_dir / "summary.json").read_text())
    assert stopped["stop_reason"] == "no better validation success for 2 evaluations at 768 frames"
    assert stopped["frames"] == (1024 if background else 768)
    result = shiprl(str(run_dir), "trainer.early_stop.patience=4", cwd=tmp_path,
                    module="shiprl.resume")
    assert result.returncode == 0, result.stderr[-3000:]
    straight = train(tmp_path, "straight", *common, "trainer.early_stop.patience=4")
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["stop_reason"] == "no better validation success for 4 evaluations at 1280 frames"
    straight_summary = json.loads((straight / "summary.json").read_text())
    assert (summary["stop_reason"], summary["frames"]) == (straight_summary["stop_reason"],
                                                           straight_summary["frames"])
    assert [int(r["frames"]) for r in read_rows(run_dir / "evaluations.csv")] == [
        256, 512, 768, 1024, 1280]
    assert without_wall_time(run_dir) == without_wall_time(straight)
    assert read_rows(run_dir / "episodes.csv") == read_rows(straight / "episodes.csv")
    same_policies(run_dir, straight)
    for name in ("evaluations.csv", "episodes.csv"):  # one line ending, before the cut and after
        assert b"\r" not in (run_dir / name).read_bytes(), name


def test_patience_waits_for_the_best_validation_to_reach_its_floor(tmp_path):
    # The same untrained run with the default floor (0.9): its best validation stays at 0,
    # so the patience never counts and the run trains its whole budget.
    run_dir = train(tmp_path, "run", "collector.total_frames=1536",
                    "trainer.early_stop.patience=2")
    rows = read_rows(run_dir / "evaluations.csv")
    assert all(float(r["success_rate"]) == 0.0 for r in rows)
    assert [int(r["frames"]) for r in rows] == [256, 512, 768, 1024, 1280, 1536]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["frames"] == 1536
    assert summary["stop_reason"] == "collector.total_frames=1536 reached"


@pytest.mark.parametrize(("saved", "overrides", "floor"), [
    (0.9, [], 0.9),       # written with the floor: kept
    (None, [], None),     # written before it existed: counted from the first validation
    (None, ["trainer.early_stop.patience_from_success=0.5"], 0.5),  # the command line wins
])
def test_a_resume_keeps_the_patience_floor_the_run_was_written_with(tmp_path, saved, overrides,
                                                                    floor):
    from omegaconf import OmegaConf

    from shiprl.configs import compose_config
    from shiprl.training.resume import load_run_config

    cfg = OmegaConf.create(OmegaConf.to_container(compose_config([])))  # as a run saves it
    if saved is None:
        del cfg.trainer.early_stop["patience_from_success"]
    (tmp_path / ".hydra").mkdir()
    OmegaConf.save(cfg, tmp_path / ".hydra" / "config.yaml")
    assert load_run_config(tmp_path, overrides).trainer.early_stop.patience_from_success == floor


def test_every_metric_is_logged_once_at_the_configured_interval(tmp_path):
    run_dir = train(tmp_path, "run", "algo=ddpg", "trainer.log_every_frames=128")
    scalars = next((run_dir / "logs").glob("*/scalars"))
    logged = sorted(str(p.relative_to(scalars)) for p in scalars.rglob("*.csv"))
    names = [Path(p).stem for p in logged]
    assert len(names) == len(set(names)), logged  # no metric under two names
    for name in ("optim_steps", "loss_actor", "loss_value", "grad_norm"):
        with (scalars / f"{name}.csv").open() as f:
            steps = [int(float(line.split(",")[0])) for line in f if line.strip()]
        assert steps == [128, 256, 384, 512], name  # one row per batch of 128 frames
    every_256 = train(tmp_path, "run256", "algo=ddpg", "trainer.log_every_frames=256")
    scalars = next((every_256 / "logs").glob("*/scalars"))
    with (scalars / "optim_steps.csv").open() as f:
        assert [int(float(line.split(",")[0])) for line in f if line.strip()] == [256, 512]


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


def test_a_refused_resume_leaves_the_run_folder_byte_for_byte(tmp_path):
    run_dir = train(tmp_path, "run")
    before = snapshot(run_dir)
    short = shiprl(str(run_dir), "collector.total_frames=256", cwd=tmp_path,
                   module="shiprl.resume")
    assert short.returncode != 0 and "Traceback" not in short.stderr
    assert short.stderr.strip().splitlines()[-1] == (
        "shiprl.resume: collector.total_frames=256 is invalid for this resume: expected at "
        "least the 512 frames already trained")
    assert snapshot(run_dir) == before
    import shutil

    shutil.rmtree(run_dir / "checkpoints")
    before = snapshot(run_dir)
    none = shiprl(str(run_dir), cwd=tmp_path, module="shiprl.resume")
    assert none.returncode != 0 and "Traceback" not in none.stderr
    assert "no checkpoint to resume from" in none.stderr.strip().splitlines()[-1]
    assert snapshot(run_dir) == before


def test_a_bug_while_building_keeps_its_traceback_and_the_run_folder(tmp_path):
    run_dir = tmp_path / "run"
    code = (
        "import sys, shiprl.training.trainer as t\n"
        "def broken(*args, **kwargs):\n"
        "    raise ValueError('a bug, not a bad value')\n"
        "t.make_collector = broken\n"
        "from shiprl.__main__ import main\n"
        f"sys.argv = ['shiprl', *{TINY!r}, 'hydra.run.dir={run_dir}']\n"
        "main()\n"
    )
    env = {**os.environ, "RL_WARNINGS": "False", "PYTHONWARNINGS": "ignore",
           "HYDRA_FULL_ERROR": "1"}
    result = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                            capture_output=True, text=True, timeout=300)
    assert result.returncode != 0
    assert "Traceback" in result.stderr and "a bug, not a bad value" in result.stderr
    assert "cannot start" not in result.stderr
    assert run_dir.is_dir()


def test_a_killed_and_resumed_run_is_the_uninterrupted_run(tmp_path):
    """SIGKILL after the first checkpoint, resume: the metrics and the final policy are those
    of the same run left alone (wall times aside), with the learning rates' schedule too (the
    linear schedule: its rates change every batch, so a resume that restored them wrongly, or
    restored the constant schedule's, would train another run)."""
    import signal
    import time

    config = [*TINY, "collector.total_frames=2048", "trainer.checkpoint_every_frames=512",
              "trainer.updates_per_frame=1", "algo=td3", "trainer.figures=false",
              "trainer.lr_schedule=linear", "trainer.lr_end_fraction=0.1"]
    whole = tmp_path / "whole"
    assert shiprl(*config, f"hydra.run.dir={whole}", cwd=tmp_path).returncode == 0
    killed = tmp_path / "killed"
    proc = start_module("shiprl", *config, f"hydra.run.dir={killed}", cwd=tmp_path)
    deadline = time.monotonic() + 300
    while not list((killed / "checkpoints").glob("checkpoint-*")):
        assert proc.poll() is None and time.monotonic() < deadline, "no checkpoint written"
        time.sleep(0.02)
    proc.kill()  # SIGKILL
    assert proc.wait().returncode == -signal.SIGKILL
    from shiprl.training.trainer import checkpoint_frames, usable_checkpoint

    newest, _ = usable_checkpoint(killed)
    assert checkpoint_frames(newest) < 2048  # it was really interrupted
    assert not (killed / "summary.json").exists()
    result = shiprl(str(killed), cwd=tmp_path, module="shiprl.resume")
    assert result.returncode == 0, result.stderr[-3000:]
    assert (killed / "episodes.csv").read_text() == (whole / "episodes.csv").read_text()

    assert without_wall_time(killed) == without_wall_time(whole)
    same_policies(killed, whole)


def same_policies(a: Path, b: Path, names=("policy.pt", "policy_last.pt")) -> None:
    """The exported policies ``names`` of run folders ``a`` and ``b`` have equal weights."""
    for name in names:
        x = torch.jit.load(str(a / name)).state_dict()
        y = torch.jit.load(str(b / name)).state_dict()
        assert x.keys() == y.keys()
        for key in x:
            assert torch.equal(x[key], y[key]), (name, key)


def damage(checkpoint: Path) -> str:
    """Delete one file the checkpoint's manifest lists; returns its relative path."""
    manifest = json.loads((checkpoint / "manifest.json").read_text())
    component = manifest["components"]["loss_module"]
    relative = f"{component['path']}/{component['files'][0]}"
    (checkpoint / relative).unlink()
    return relative


def test_a_damaged_newest_checkpoint_is_named_and_the_previous_one_used(tmp_path):
    run_dir = train(tmp_path, "run", "trainer.keep_checkpoints=2",
                    "trainer.checkpoint_every_frames=128")
    checkpoints = sorted((run_dir / "checkpoints").glob("checkpoint-*"))
    assert len(checkpoints) == 2 and checkpoints[-1].name == "checkpoint-000000000512"
    missing = damage(checkpoints[-1])
    result = shiprl(str(run_dir), "collector.total_frames=1024", cwd=tmp_path,
                    module="shiprl.resume")
    assert result.returncode == 0, result.stderr[-3000:]
    assert (f"checkpoint-000000000512: damaged, missing {missing}; resuming from "
            f"{checkpoints[0].name}") in result.stderr
    evals = [int(r["frames"]) for r in read_rows(run_dir / "evaluations.csv")]
    assert evals == [256, 512, 768, 1024]
    assert json.loads((run_dir / "summary.json").read_text())["frames"] == 1024


def test_a_resume_with_only_a_damaged_checkpoint_refuses_in_one_line(tmp_path):
    run_dir = train(tmp_path, "run")
    (checkpoint,) = (run_dir / "checkpoints").glob("checkpoint-*")
    missing = damage(checkpoint)
    before = snapshot(run_dir)
    result = shiprl(str(run_dir), "collector.total_frames=1024", cwd=tmp_path,
                    module="shiprl.resume")
    assert result.returncode != 0 and "Traceback" not in result.stderr
    last = result.stderr.strip().splitlines()[-1]
    assert last.startswith("shiprl.resume: no checkpoint to resume from")
    assert f"checkpoint-000000000512: damaged, missing {missing}" in last
    assert snapshot(run_dir) == before


@pytest.mark.parametrize("noise", ["ou", "gaussian"])
def test_the_noise_anneals_over_annealing_frames_of_collected_frames(tmp_path, noise):
    """``exploration.annealing_frames`` counts frames (ships x steps), as TorchRL's training
    scripts count them: with 4 ships and 128 frames a batch the multiplier falls by
    0.9 * 128 / 512 a batch (the collector's ``frames_per_batch`` attribute is 32 here, the
    steps per ship, which once made the noise anneal num_ships times too slowly)."""
    run_dir = train(tmp_path, "run", "algo=ddpg", f"algo.noise={noise}",
                    "exploration.eps_init=1.0", "exploration.eps_end=0.1",
                    "exploration.annealing_frames=512", "trainer.log_every_frames=128")
    (log,) = run_dir.glob("logs/*/scalars/exploration_eps.csv")
    with log.open() as f:
        logged = {int(float(frames)): float(eps) for frames, eps in csv.reader(f)}
    assert sorted(logged) == [128, 256, 384, 512]
    for frames, eps in logged.items():
        assert eps == pytest.approx(max(0.1, 1.0 - 0.9 * frames / 512), abs=1e-5), frames


def test_the_linear_schedule_sets_every_group_s_rate_from_the_frames_collected():
    """Hand-computed rates: 1000 frames, down to 0.1 of the configured ones, so at 500 frames
    the multiplier is 1 - 0.9 * 0.5 = 0.55, and it stays at 0.1 past the budget."""
    from shiprl.training.hooks import LearningRateSchedule

    weights = [torch.nn.Parameter(torch.zeros(2)), torch.nn.Parameter(torch.zeros(3))]
    optimizer = torch.optim.Adam([{"params": [weights[0]], "lr": 1e-3},
                                  {"params": [weights[1]], "lr": 4e-4}])
    schedule = LearningRateSchedule(optimizer, total_frames=1000, end_fraction=0.1)

    class Trainer:  # what the hook reads and writes of TorchRL's Trainer
        collected_frames = 0
        logged: list = []

        def register_op(self, dest, op):
            assert dest == "pre_optim_steps"
            self.op = op

        def _log(self, **values):
            self.logged.append(values)

    trainer = Trainer()
    schedule.register(trainer)
    for frames, factor in [(0, 1.0), (500, 0.55), (1000, 0.1), (2000, 0.1)]:
        trainer.collected_frames = frames
        trainer.op()
        lrs = [group["lr"] for group in optimizer.param_groups]
        assert lrs == pytest.approx([1e-3 * factor, 4e-4 * factor], rel=1e-12), frames
        assert trainer.logged[-1] == {"lr_factor": pytest.approx(factor)}


def test_a_run_on_the_linear_schedule_logs_its_rates_multiplier_per_batch(tmp_path):
    """512 frames down to a quarter: the multiplier 1 - 0.75 * frames / 512 at each batch
    (the first after the 128 warm-up frames); the constant default logs none."""
    run_dir = train(tmp_path, "run", "algo=ddpg", "trainer.lr_schedule=linear",
                    "trainer.lr_end_fraction=0.25", "trainer.log_every_frames=128")
    (log,) = run_dir.glob("logs/*/scalars/lr_factor.csv")
    with log.open() as f:
        logged = {int(float(frames)): float(factor) for frames, factor in csv.reader(f)}
    assert logged == pytest.approx({128: 0.8125, 256: 0.625, 384: 0.4375, 512: 0.25})
    constant = train(tmp_path, "constant", "algo=ddpg", "trainer.log_every_frames=128")
    assert not list(constant.glob("logs/*/scalars/lr_factor.csv"))
    # the same run but for the rates: its last weights differ
    scheduled, same = (torch.jit.load(str(d / "policy_last.pt")).state_dict()
                       for d in (run_dir, constant))
    assert any(not torch.equal(scheduled[k], same[k]) for k in scheduled)


def _snapshot(folder: Path) -> dict:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


def test_a_new_run_in_a_folder_holding_a_run_is_refused_and_changes_nothing(tmp_path):
    run_dir = train(tmp_path, "run")
    before = _snapshot(run_dir)
    result = shiprl(*TINY, f"hydra.run.dir={run_dir}", "seed=1", cwd=tmp_path)
    assert result.returncode == 1
    lines = result.stderr.strip().splitlines()
    assert lines[-1].startswith(f"shiprl: cannot start: hydra.run.dir={run_dir} already "
                                "holds a run (.hydra/config.yaml, evaluations.csv")
    assert f"python -m shiprl.resume {run_dir}" in lines[-1]
    assert "Traceback" not in result.stderr
    assert _snapshot(run_dir) == before  # rows, policies, checkpoints, .hydra and the log
    fresh = tmp_path / "empty"
    fresh.mkdir()  # an existing folder without a run is fine
    train(tmp_path, "empty")
    assert (fresh / "summary.json").is_file()


def test_a_run_starting_in_a_folder_another_run_just_claimed_is_refused(tmp_path):
    """Two runs started in the same second under the default outputs/<date>/<time> both find
    the folder free; the first to create its .hydra/ claims it, the other stops."""
    run_dir = tmp_path / "run"
    (run_dir / ".hydra").mkdir(parents=True)  # what the first run has made, nothing more yet
    result = shiprl(*TINY, f"hydra.run.dir={run_dir}", cwd=tmp_path)
    assert result.returncode == 1
    assert result.stderr.strip().splitlines()[-1] == (
        f"shiprl: cannot start: hydra.run.dir={run_dir} was taken by another run starting "
        "at the same time (its .hydra/ exists): give another hydra.run.dir")
    assert [p.relative_to(run_dir) for p in run_dir.rglob("*")] == [Path(".hydra")]


def test_a_sweep_into_a_folder_holding_runs_is_refused_and_changes_nothing(tmp_path):
    sweep = tmp_path / "sweep"
    args = ("-m", "seed=0", *TINY, "collector.total_frames=256", "eval.every_frames=0",
            "trainer.early_stop.target_success=null", "trainer.figures=false",
            f"hydra.sweep.dir={sweep}")
    assert shiprl(*args, cwd=tmp_path).returncode == 0
    before = _snapshot(sweep)
    result = shiprl(*args, cwd=tmp_path)
    assert result.returncode == 1
    assert result.stderr.strip().splitlines()[-1].startswith(
        f"shiprl: cannot start: hydra.sweep.dir={sweep} already holds runs (0)")
    assert _snapshot(sweep) == before
