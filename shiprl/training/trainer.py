"""The trainer graph, built from a composed Hydra config.

    ShipSteeringEnv (+ InitTracker, RewardSum) -> Collector (OU-noisy policy)
      -> TensorDictReplayBuffer (LazyTensorStorage) -> the algorithm's loss (DDPG, TD3, SAC,
      NAF: shiprl.algorithms) -> Adam -> SoftUpdate -> torchrl.trainers.Trainer with hooks
      (episodes, validation and model selection, early stopping, checkpoints)

One ``make_*`` factory per node, in the style of TorchRL's sota-implementations; the config
is read here only, never inside the training loop. :func:`run` trains, then exports the
selected ``policy.pt`` and the last ``policy_last.pt``, writes ``summary.json`` and the
figures.
"""

from __future__ import annotations

import copy
import json
import logging
import math
from dataclasses import dataclass
from pathlib import Path

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from torchrl.checkpoint import Checkpoint, CheckpointRotation
from torchrl.collectors import Collector
from torchrl.envs import Compose, EnvBase, InitTracker, RewardSum, SerialEnv, TransformedEnv
from torchrl.envs.utils import ExplorationType
from torchrl.objectives import SoftUpdate
from torchrl.trainers import ReplayBufferTrainer, Trainer, UpdateWeights

from shiprl.algorithms import ALGORITHMS, Algorithm
from shiprl.envs import RewardParams, ShipParams, ShipSteeringEnv, sample_starts
from shiprl.envs.task import observation_layout, sample_currents
from shiprl.evaluation.rollout import one_cpu_thread, rollout, success_by_current, summarize
from shiprl.provenance import provenance
from shiprl.training.compile import compile_policy
from shiprl.training.demonstrations import add_demonstrations
from shiprl.training.export import VALIDATED_DIR, check_exportable, export_policy
from shiprl.training.hooks import (
    ActionCheck,
    EpisodeRecorder,
    ExplorationAnnealer,
    GreedyEvaluator,
    GuardedOptimizationStepper,
    LearningRateSchedule,
    PolicyAverage,
    RandomStreams,
    RunClock,
    TargetUpdater,
)
from shiprl.training.n_step import STEPS_KEY, n_step_transitions
from shiprl.training.prioritized import PrioritizedSampler, beta_at, is_prioritized
from shiprl.training.replay import direct_sampler
from shiprl.training.residual import PriorAction, greedy_policy, make_prior, prior_name
from shiprl.training.threads import resolve_threads, usable_cores
from shiprl.validation import (
    ConfigError,
    background_validation,
    reward_params,
    run_device,
    ship_params,
    validate_config,
)

log = logging.getLogger(__name__)
CHECKPOINT_DIR = "checkpoints"


# --------------------------------------------------------------------------- factories
def make_env(cfg: DictConfig, params: ShipParams, reward: RewardParams,
             device: torch.device | str = "cpu") -> EnvBase:
    """Batched ship environment(s) with the transforms the pipeline needs: InitTracker (the
    OU noise restarts with each episode), RewardSum (episode returns) and, with
    ``algo.prior``, PriorAction (the action corrects the prior's). Actions are checked
    once per collected batch (:class:`shiprl.training.hooks.ActionCheck`), not on every step."""

    def one_env() -> ShipSteeringEnv:
        return ShipSteeringEnv(cfg.env.num_ships, init=cfg.env.init, params=params,
                               reward=reward, device=device, check_actions=False,
                               compile_step=cfg.env.compile,
                               edge_fraction=cfg.env.edge_starts.fraction,
                               edge_width=cfg.env.edge_starts.width)

    base = one_env() if cfg.env.num_envs == 1 else SerialEnv(cfg.env.num_envs, one_env)
    transforms = [InitTracker(), RewardSum()]
    prior = make_prior(prior_name(cfg.algo), params)
    if prior is not None:  # the policy's action is a correction to the prior's (residual.py)
        transforms.append(PriorAction(prior, params.max_rate))
    env = TransformedEnv(base, Compose(*transforms))
    env.set_seed(cfg.seed)
    return env


def make_learner(cfg: DictConfig, params: ShipParams,
                 device: torch.device | str = "cpu") -> Algorithm:
    """The learner of ``algo.name`` (:data:`shiprl.algorithms.ALGORITHMS`): its greedy
    policy, collector policy with exploration, loss and optimiser parameter groups."""
    return ALGORITHMS[cfg.algo.name](cfg.algo, cfg.exploration, params, device)


def make_collector(cfg: DictConfig, env: EnvBase, policy,
                   device: torch.device | str = "cpu") -> Collector:
    return Collector(
        env,
        policy,
        frames_per_batch=cfg.collector.frames_per_batch,
        total_frames=cfg.collector.total_frames,
        init_random_frames=cfg.collector.init_random_frames,
        exploration_type=ExplorationType.RANDOM,
        device=device,
        track_traj_ids=False,  # ("collector", "traj_ids"): nothing reads them; a cost per step
    )


def make_replay_buffer(cfg: DictConfig, device: torch.device | str = "cpu"):
    """TorchRL's replay buffer of ``replay_buffer``, its storage on the run's device; with
    ``prioritized_replay.alpha > 0`` it samples by priority
    (:class:`shiprl.training.prioritized.PrioritizedSampler`)."""
    per = cfg.get("prioritized_replay")
    kwargs = {}
    if per is not None and per.alpha > 0:
        kwargs["sampler"] = PrioritizedSampler(cfg.replay_buffer.storage.max_size, per.alpha,
                                               per.beta, per.eps)
    return instantiate(OmegaConf.merge(cfg.replay_buffer, {"storage": {"device": str(device)}}),
                       **kwargs)


def replay_transitions(batch, keys=None, n_steps: int = 1, gamma: float = 0.99):
    """A collected batch as the replay buffer stores it: flat transitions (ships x time),
    ``n_steps``-step ones (:mod:`shiprl.training.n_step`), only the entries of ``keys``
    (None: all of them)."""
    stored = n_step_transitions(batch, n_steps, gamma)
    stored = stored if keys is None else stored.select(*keys, strict=False)
    return stored.reshape(-1)


def replay_keys(learner: Algorithm, n_steps: int) -> list:
    """What the replay buffer stores: the loss's entries, and the n-step count if any."""
    keys = list(learner.loss.in_keys)
    return keys + [STEPS_KEY] if n_steps > 1 else keys


def beta_schedule(cfg: DictConfig):
    """frames -> prioritised replay's importance-sampling exponent (None: uniform replay)."""
    per = cfg.get("prioritized_replay")
    if per is None or not per.alpha > 0:
        return None
    beta, end, frames_to_end = float(per.beta), float(per.beta_end), int(per.annealing_frames)
    return lambda frames: beta_at(frames, beta, end, frames_to_end)


class FlatReplayBufferTrainer(ReplayBufferTrainer):
    """Stores each collected batch as individual transitions (ships x time flattened),
    leaving the batch itself untouched for the other hooks.

    ``keys``: only these entries are stored (the loss's ``in_keys``, of those the collector
    writes); the collector writes about 19, the losses read 6, and sampling the others cost
    most of a millisecond per update (docs/speed.md). None stores everything.

    The buffer is sampled by :class:`shiprl.training.replay.DirectSampler`: TorchRL's
    batch from the same draw, without its bookkeeping (a third of the time per sample).

    Under prioritised replay, after each update the priorities the loss
    wrote into the replay batch are stored, and ``beta_schedule(frames)`` (if given) sets
    the sampler's importance-sampling exponent before each batch's updates."""

    def __init__(self, replay_buffer, batch_size: int, keys=None, n_steps: int = 1,
                 gamma: float = 0.99, beta_schedule=None):
        super().__init__(replay_buffer, batch_size=batch_size)
        self.keys = None if keys is None else list(keys)
        self.n_steps, self.gamma = n_steps, gamma
        plain = not getattr(self, "iterate", False) and getattr(self, "device", None) is None
        self.direct = direct_sampler(replay_buffer) if plain else None
        self.prioritized = is_prioritized(replay_buffer)
        self.beta_schedule = beta_schedule  # frames -> the sampler's beta (prioritised replay)

    def sample(self, batch):
        if self.direct is None:
            return super().sample(batch)
        return self.direct.sample(self.batch_size)

    def extend(self, batch):
        self.replay_buffer.extend(replay_transitions(batch, self.keys, self.n_steps,
                                                     self.gamma))
        return batch

    def anneal(self) -> None:
        """The sampler's beta for this batch's updates, from the frames collected so far
        (this batch's included), as the learning-rate schedule reads them."""
        self.replay_buffer.sampler.beta = self.beta_schedule(self.trainer.collected_frames)

    def update_priority(self, batch) -> None:
        """The priorities the loss wrote into the replay batch (``"td_error"``), stored at
        the batch's ``"index"`` (directly: ``update_tensordict_priority`` serves TorchRL's
        own sampler class only); registered under prioritised replay only."""
        self.replay_buffer.update_priority(batch.get("index"),
                                           batch.get(self.replay_buffer.priority_key))

    def register(self, trainer: Trainer, name: str = "replay_buffer") -> None:
        self.trainer = trainer
        trainer.register_op("batch_process", self.extend)
        trainer.register_op("process_optim_batch", self.sample)
        if self.beta_schedule is not None:
            trainer.register_op("pre_optim_steps", self.anneal)
        if self.prioritized:  # after each update (uniform sampling has none to write)
            after_step = getattr(trainer.optimization_stepper, "after_step", None)
            if after_step is not None:  # the stepper bypasses the trainer's post_loss ops
                after_step.append(self.update_priority)
            else:
                trainer.register_op("post_loss", self.update_priority)
        trainer.register_module(name, self)


def make_logger(cfg: DictConfig, run_dir: Path):
    name = f"{cfg.algo.name}_{cfg.env.init}_seed{cfg.seed}"
    kwargs = {"exp_name": name}
    if "log_dir" in cfg.logger:
        kwargs["log_dir"] = str(run_dir / "logs")
    return instantiate(cfg.logger, **kwargs)


def only_the_fixed_start(cfg: DictConfig, params: ShipParams) -> bool:
    """Whether every evaluation is the one fixed start: init=fixed with nothing drawn per
    episode (no current, no random course)."""
    varies = params.has_current or params.course.name == "random"
    return cfg.env.init == "fixed" and not varies


def evaluation_starts(cfg: DictConfig, params: ShipParams, split: str) -> torch.Tensor:
    """The start states of ``split``: "validation" (periodic evaluation, model selection,
    early stopping) or "test" (summary.json), each drawn with its own seed (with a current,
    each start carries its current, drawn with the same seed). For init=fixed both are the
    fixed start, the only start of that task; with a current or random courses, the fixed
    start ``{split}_starts`` times, each with its own draw."""
    if split not in ("validation", "test"):
        raise ValueError(f"split={split!r} is invalid: expected 'validation' or 'test'")
    if only_the_fixed_start(cfg, params):
        return sample_starts(1, "fixed", params, None)
    count, seed = cfg.eval[f"{split}_starts"], cfg.eval[f"{split}_seed"]
    generator = torch.Generator().manual_seed(seed)
    starts = sample_starts(count, cfg.env.init, params, generator)
    if params.has_current:
        starts = torch.cat((starts, sample_currents(count, params, generator)), -1)
    return starts


def evaluation_seed(cfg: DictConfig, split: str) -> int:
    """The seed of what a split's episodes draw in the environment (random courses)."""
    return int(cfg.eval[f"{split}_seed"])


def evaluation_label(cfg: DictConfig, params: ShipParams, split: str) -> str:
    """How summary.json names a split's starts."""
    if only_the_fixed_start(cfg, params):
        return "fixed"
    what = "fixed-start" if cfg.env.init == "fixed" else "random"
    return f"{cfg.eval[f'{split}_starts']} {what} (seed {evaluation_seed(cfg, split)})"


def export_weights(greedy, state: dict, params: ShipParams, path: Path) -> Path:
    """Export a copy of ``greedy`` holding the weights ``state`` (a validated policy), in
    the contract of ``policy.pt``; ``greedy`` itself keeps its own."""
    module = copy.deepcopy(greedy)
    module.load_state_dict(state)
    return export_policy(module, params.max_rate, path, observation_layout(params))


def validated_policy_saver(greedy, params: ShipParams, run_dir: Path):
    """``(weights, frames) ->`` export ``greedy`` with those weights as
    ``validated/policy_<frames>.pt``, in the contract of ``policy.pt`` (eval.save_policies)."""
    folder = Path(run_dir) / VALIDATED_DIR

    def save(state: dict, frames: int) -> None:
        folder.mkdir(exist_ok=True)
        export_weights(greedy, state, params, folder / f"policy_{frames}.pt")

    return save


def env_generators(env: EnvBase) -> list[torch.Generator]:
    """The start-state generators of the ship environments behind ``env``."""
    base = env.base_env
    if isinstance(base, SerialEnv):
        base.start()  # builds its environments if not done yet
        return [e._generator for e in base._envs]
    return [base._generator]


@dataclass
class TrainingGraph:
    trainer: Trainer
    learner: Algorithm
    greedy: torch.nn.Module  # validated and exported: the learner's greedy (+ algo.prior's)
    recorder: EpisodeRecorder
    evaluator: GreedyEvaluator
    clock: RunClock
    params: ShipParams
    reward: RewardParams


def build(cfg: DictConfig, run_dir: Path, demonstrate: bool = True) -> TrainingGraph:
    """Build the whole graph (no training yet). ``cfg`` must have passed validation.
    ``demonstrate``: put the configured demonstrations in the replay buffer (a resumed run
    does not: its checkpoint's buffer, demonstrations included, replaces the buffer)."""
    run_dir = Path(run_dir)
    logger = make_logger(cfg, run_dir)  # first: a missing logger package fails early
    torch.set_num_threads(resolve_threads(cfg.threads))
    torch.manual_seed(cfg.seed)
    params, reward = ship_params(cfg), reward_params(cfg)
    device = run_device(cfg)
    env = make_env(cfg, params, reward, device)
    learner = make_learner(cfg, params, device)
    collector = make_collector(cfg, env, compile_policy(learner.collector_policy, cfg.compile),
                               device)
    replay_buffer = make_replay_buffer(cfg, device)
    optimizer = instantiate(cfg.optimizer)(learner.param_groups())
    updates = round(cfg.collector.frames_per_batch * cfg.trainer.updates_per_frame)
    clip = cfg.algo.clip_grad_norm
    trainer = Trainer(
        collector=collector,
        total_frames=cfg.collector.total_frames,
        frame_skip=1,
        optim_steps_per_batch=updates,
        loss_module=learner.loss,
        optimizer=optimizer,
        optimization_stepper=GuardedOptimizationStepper(learner, compile_cfg=cfg.compile),
        logger=logger,
        clip_grad_norm=clip is not None,
        clip_norm=clip,
        progress_bar=cfg.trainer.progress_bar,
        save_trainer_interval=cfg.trainer.checkpoint_every_frames,
        # Trainer._log writes a key when more than log_interval frames passed since its last
        # row; one less than the configured interval gives a row every log_every_frames.
        # The losses are logged by the Trainer itself (auto_log_optim_steps).
        log_interval=cfg.trainer.log_every_frames - 1,
        checkpoint=Checkpoint(),
        checkpoint_rotation=CheckpointRotation(
            run_dir / CHECKPOINT_DIR, keep_last=cfg.trainer.keep_checkpoints
        ),
    )
    ActionCheck(params).register(trainer)  # first: no hook sees a batch it refuses
    recorder = EpisodeRecorder(run_dir, stride=cfg.trainer.trajectory_stride)
    recorder.register(trainer)  # before the replay buffer hook: it reads the raw batch
    n_steps = cfg.collector.get("n_steps", 1)
    stored = replay_keys(learner, n_steps)
    FlatReplayBufferTrainer(replay_buffer, batch_size=cfg.replay_buffer.batch_size,
                            keys=stored, n_steps=n_steps, gamma=cfg.algo.gamma,
                            beta_schedule=beta_schedule(cfg)).register(trainer)
    demonstrated = demonstrate and add_demonstrations(cfg, params, reward, replay_buffer,
                                                      stored, device)
    if demonstrated:
        log.info("replay buffer: %d demonstrated transitions (the passing episodes from %d "
                 "starts)", demonstrated, cfg.demonstrations.episodes)
    TargetUpdater(SoftUpdate(learner.loss, tau=cfg.algo.tau), learner).register(trainer)
    if learner.exploration is not None:
        ExplorationAnnealer(learner.exploration).register(trainer)
        trainer.exploration_module = learner.exploration  # checkpointed with the run
    UpdateWeights(collector, update_weights_interval=1).register(trainer)
    if cfg.trainer.get("lr_schedule", "constant") == "linear":
        LearningRateSchedule(optimizer, cfg.collector.total_frames,
                             cfg.trainer.lr_end_fraction).register(trainer)
    clock = RunClock()
    clock.register(trainer)
    stop = cfg.trainer.early_stop
    validated = learner.greedy  # the online weights, or their average (trainer.policy_average)
    if cfg.trainer.get("policy_average", 0.0):
        averager = PolicyAverage(learner.greedy, cfg.trainer.policy_average)
        averager.register(trainer)
        validated = averager.module
    greedy = greedy_policy(validated, prior_name(cfg.algo), params)
    evaluator = GreedyEvaluator(
        greedy, evaluation_starts(cfg, params, "validation"), params, reward,
        run_dir, cfg.eval.every_frames, recorder, clock, target=cfg.eval.target_success,
        stop_at=stop.target_success, patience=stop.patience,
        patience_from=stop.get("patience_from_success"),
        seed=evaluation_seed(cfg, "validation"), device=device,
        lag_frames=cfg.eval.background_batches * cfg.collector.frames_per_batch,
        save_policy=(validated_policy_saver(greedy, params, run_dir)
                     if cfg.eval.get("save_policies", False) else None),
    )
    evaluator.register(trainer)
    RandomStreams(collector, lambda: env_generators(env)).register(trainer)  # last
    return TrainingGraph(trainer, learner, greedy, recorder, evaluator, clock, params, reward)


# --------------------------------------------------------------------------- running
def checkpoint_frames(checkpoint: Path) -> int:
    """The frames a checkpoint was written at, from its name (``checkpoint-<frames>``)."""
    return int(Path(checkpoint).name.rsplit("-", 1)[-1])


def checkpoint_problem(checkpoint: Path) -> str | None:
    """Why a checkpoint cannot be loaded, or None when its manifest reads and every file it
    lists is there. (TorchRL writes a checkpoint under a temporary name and renames it, so
    a kill during a write leaves the previous one whole; this catches later damage.)"""
    try:
        manifest = Checkpoint.manifest(checkpoint)
        components = manifest["components"].values()
    except Exception as err:  # any unreadable manifest means the same to a resume
        return f"unreadable manifest ({type(err).__name__}: {err})"
    for component in components:
        for name in component["files"]:
            if not (Path(checkpoint) / component["path"] / name).is_file():
                return f"missing {component['path']}/{name}"
    return None


def usable_checkpoint(run_dir: Path) -> tuple[Path | None, list[str]]:
    """The newest whole checkpoint of a run (None if there is none), and one line for each
    newer, damaged one."""
    folder = Path(run_dir) / CHECKPOINT_DIR
    found = [p for p in folder.glob("checkpoint-*") if p.name.rsplit("-", 1)[-1].isdigit()]
    damaged = []
    for checkpoint in sorted(found, key=checkpoint_frames, reverse=True):
        problem = checkpoint_problem(checkpoint)
        if problem is None:
            return checkpoint, damaged
        damaged.append(f"{checkpoint}: damaged, {problem}")
    return None, damaged


def resumable_checkpoint(cfg: DictConfig, run_dir: Path) -> tuple[Path, list[str]]:
    """The checkpoint a resume of ``run_dir`` with ``cfg`` continues from, and a line for each
    damaged newer one it skips; touches nothing. No whole checkpoint, or fewer
    ``collector.total_frames`` than already trained, raise FileNotFoundError or ConfigError."""
    checkpoint, damaged = usable_checkpoint(run_dir)
    if checkpoint is None:
        raise FileNotFoundError(f"no checkpoint to resume from in {Path(run_dir) / CHECKPOINT_DIR}"
                                + "".join(f"; {line}" for line in damaged))
    done = checkpoint_frames(checkpoint)
    if done > cfg.collector.total_frames:
        raise ConfigError(
            f"collector.total_frames={cfg.collector.total_frames} is invalid for this resume: "
            f"expected at least the {done} frames already trained"
        )
    return checkpoint, damaged


def prepare(cfg: DictConfig, run_dir: str | Path, resume: bool = False) -> TrainingGraph:
    """Validate the config and build the graph; when resuming, load the newest checkpoint.
    Nothing is trained yet, and a fresh run folder gets no file of shiprl's own."""
    validate_config(cfg)
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    graph = build(cfg, run_dir, demonstrate=not resume)
    check_exportable(graph.greedy, graph.params.max_rate, observation_layout(graph.params))
    if resume:
        checkpoint, damaged = resumable_checkpoint(cfg, run_dir)
        for line in damaged:
            log.warning("skipping %s; resuming from %s", line, checkpoint.name)
        graph.trainer.load_from_file(checkpoint, map_location=graph.learner.device)
        done = graph.trainer.collected_frames
        log.info("resumed from %s at %d frames", checkpoint, done)
    return graph


def train(cfg: DictConfig, run_dir: str | Path, graph: TrainingGraph) -> dict:
    """Train until ``collector.total_frames`` (nothing to do for a finished run being
    resumed), then write the run's outputs."""
    if background_validation(cfg, graph.learner.device):
        graph.evaluator.start_worker(lend_core=torch.get_num_threads() >= usable_cores())
        if cfg.trainer.figures:  # their policy-free part, while the worker waits
            graph.evaluator.when_idle(figure_baselines, Path(run_dir))
    try:
        graph.evaluator.validate_if_due()  # a resumed run whose early stop the resume lifted
        stopped = graph.evaluator.stop_reason is not None  # an early-stopped run resumed
        if graph.trainer.collected_frames < cfg.collector.total_frames and not stopped:
            with graph.trainer.stop_on_signal():
                graph.trainer.train()
        return finish(cfg, Path(run_dir), graph)
    finally:
        graph.evaluator.close_worker()


def run(cfg: DictConfig, run_dir: str | Path, resume: bool = False) -> dict:
    """Train (or continue a run from its newest checkpoint), then write the run's outputs."""
    return train(cfg, run_dir, prepare(cfg, run_dir, resume))


def _test(policy_path: Path, cfg: DictConfig, graph: TrainingGraph, episodes=None) -> dict:
    """Greedy results of an exported policy on the test starts (``episodes``: its rollout
    there, when already rolled)."""
    if episodes is None:
        policy = torch.jit.load(str(policy_path))
        with one_cpu_thread():
            episodes = rollout(policy, evaluation_starts(cfg, graph.params, "test"),
                               graph.params, graph.reward, seed=evaluation_seed(cfg, "test"))
    result = summarize(episodes)
    result["evaluation_episodes"] = result.pop("episodes")
    if graph.params.has_current:
        result["success_by_current"] = success_by_current(episodes)
    return result


def _stop_reason(cfg: DictConfig, graph: TrainingGraph) -> str:
    if graph.evaluator.stop_reason is not None:
        return graph.evaluator.stop_reason
    if graph.trainer.collected_frames >= cfg.collector.total_frames:
        return f"collector.total_frames={cfg.collector.total_frames} reached"
    return f"interrupted at {graph.trainer.collected_frames} frames"


def finish(cfg: DictConfig, run_dir: Path, graph: TrainingGraph) -> dict:
    """Final validation, export of the selected (``policy.pt``) and the last
    (``policy_last.pt``) greedy policy, their test results in summary.json, and figures."""
    trainer, evaluator, last = graph.trainer, graph.evaluator, graph.greedy
    graph.recorder.save_trajectories()
    frames = trainer.collected_frames
    evaluator.take_pending()  # a background validation still in flight
    baselines = evaluator.finish_idle()  # the figures' policy-free part, if computed there
    # the last policy is validated too, unless the validation stopped training (a background
    # one stops it eval.background_batches batches after the frames it validated)
    if evaluator.stop_reason is None and (evaluator.last_frames != frames
                                          or evaluator.rows == 0):
        evaluator.evaluate(frames)
    max_rate, layout = graph.params.max_rate, observation_layout(graph.params)
    last_path = export_policy(last, max_rate, run_dir / "policy_last.pt", layout)
    if cfg.trainer.select_best:
        policy_path = export_weights(last, evaluator.best_state, graph.params,
                                     run_dir / "policy.pt")
    else:
        policy_path = export_policy(last, max_rate, run_dir / "policy.pt", layout)
    worker = evaluator.worker  # tests policy_last.pt while this process tests policy.pt
    if worker is not None:
        worker.submit(last_path, evaluation_starts(cfg, graph.params, "test"),
                      evaluation_seed(cfg, "test"))
    final = _test(policy_path, cfg, graph)
    last_test = _test(last_path, cfg, graph, worker.result() if worker is not None else None)
    summary = {
        "algo": cfg.algo.name,
        "prior": prior_name(cfg.algo),  # the baseline a residual learner corrects
        "init": cfg.env.init,
        "seed": cfg.seed,
        **final,  # policy.pt on the test starts
        "task": {"current_max_speed": graph.params.current.max_speed,
                 "course": graph.params.course.name, "gates": graph.params.num_gates,
                 "observation_layout": list(observation_layout(graph.params))},
        "eval_starts": evaluation_label(cfg, graph.params, "test"),
        "validation_starts": evaluation_label(cfg, graph.params, "validation"),
        "policy": "best" if cfg.trainer.select_best else "last",
        "best": evaluator.best,  # the selected evaluation: frames, wall time, validation
        "last": last_test,  # policy_last.pt on the test starts
        "first_validation_target": {"success": cfg.eval.target_success,
                                    **evaluator.first_target},
        "stop_reason": _stop_reason(cfg, graph),
        "episodes": graph.recorder.episodes,  # training episodes
        "frames": frames,
        "optim_steps": trainer._optim_count,
        "wall_time_s": graph.clock.elapsed(),
        "threads": resolve_threads(cfg.threads),  # training's torch threads (auto resolved)
        "device": str(graph.learner.device),
        "provenance": provenance(),  # versions and processor: a seed's run differs across them
    }
    (run_dir / "summary.json").write_text(json.dumps(_no_nan(summary), indent=2) + "\n")
    OmegaConf.save(cfg, run_dir / "config.yaml")
    if cfg.trainer.figures:
        write_figures(run_dir, worker, baselines)  # the success map drawn by the worker, if any
    evaluator.close_worker()
    return summary


def _no_nan(value):
    """JSON has no NaN: a NaN statistic means "no episode reached the gate" -> null."""
    if isinstance(value, dict):
        return {k: _no_nan(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_no_nan(v) for v in value]
    return None if isinstance(value, float) and math.isnan(value) else value


def write_figures(run_dir: Path, worker=None, baselines: dict | None = None) -> None:
    from shiprl.analysis.plots import write_run_figures  # matplotlib is imported only when drawing

    write_run_figures(run_dir, worker=worker, baselines=baselines)


def figure_baselines(run_dir: Path) -> dict:
    """:func:`shiprl.analysis.plots.figure_baselines`, imported where it runs (the background
    process), so that the training process does not import matplotlib to send it."""
    from shiprl.analysis.plots import figure_baselines as compute

    return compute(run_dir)
