"""The trainer graph, built from a composed Hydra config.

    ShipSteeringEnv (+ InitTracker, RewardSum) -> Collector (OU-noisy policy)
      -> TensorDictReplayBuffer (LazyTensorStorage) -> DDPGLoss | NAFLoss -> Adam
      -> SoftUpdate -> torchrl.trainers.Trainer with hooks (episodes, evaluation, checkpoints)

One ``make_*`` factory per node, in the style of TorchRL's sota-implementations; the config
is read here only, never inside the training loop. :func:`run` trains, then exports
``policy.pt``, writes ``summary.json`` and the figures.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass
from pathlib import Path

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.checkpoint import Checkpoint, CheckpointRotation
from torchrl.collectors import Collector
from torchrl.envs import Compose, EnvBase, InitTracker, RewardSum, SerialEnv, TransformedEnv
from torchrl.envs.utils import ExplorationType
from torchrl.modules import OrnsteinUhlenbeckProcessModule, ValueOperator
from torchrl.objectives import DDPGLoss, LossModule, SoftUpdate
from torchrl.trainers import ReplayBufferTrainer, TargetNetUpdaterHook, Trainer, UpdateWeights

from shiprl.envs import RewardParams, ShipParams, ShipSteeringEnv, sample_starts
from shiprl.export import export_policy
from shiprl.hooks import (
    EpisodeRecorder,
    ExplorationAnnealer,
    GreedyEvaluator,
    GuardedOptimizationStepper,
    LossLogger,
    RunClock,
)
from shiprl.models import DDPGActor, DDPGCritic, NAFNetwork, NAFPolicy, NAFQValue
from shiprl.objectives import NAFLoss
from shiprl.rollout import rollout, summarize
from shiprl.validation import ConfigError, reward_params, ship_params, validate_config

log = logging.getLogger(__name__)
CHECKPOINT_DIR = "checkpoints"


# --------------------------------------------------------------------------- factories
def make_env(cfg: DictConfig, params: ShipParams, reward: RewardParams) -> EnvBase:
    """Batched ship environment(s) with the transforms the pipeline needs: InitTracker (the
    OU noise restarts with each episode) and RewardSum (episode returns)."""

    def one_env() -> ShipSteeringEnv:
        return ShipSteeringEnv(cfg.env.num_ships, init=cfg.env.init, params=params,
                               reward=reward)

    base = one_env() if cfg.env.num_envs == 1 else SerialEnv(cfg.env.num_envs, one_env)
    env = TransformedEnv(base, Compose(InitTracker(), RewardSum()))
    env.set_seed(cfg.seed)
    return env


@dataclass
class Learner:
    """The networks and loss of one algorithm."""

    greedy: nn.Module  # raw state -> rate (rad/s), the policy that is evaluated and exported
    policy: TensorDictModule  # the same, reading "observation" and writing "action"
    loss: LossModule
    param_groups: list[dict]  # optimiser parameter groups with their learning rates


def make_learner(cfg: DictConfig, params: ShipParams) -> Learner:
    algo = cfg.algo
    if algo.name == "ddpg":
        actor = DDPGActor(params, tuple(algo.actor_hidden), algo.features, algo.actor_final_init)
        critic = DDPGCritic(params, tuple(algo.critic_hidden), algo.features,
                            algo.critic_final_init)
        policy = TensorDictModule(actor, in_keys=["observation"], out_keys=["action"])
        value = ValueOperator(critic, in_keys=["observation", "action"])
        loss = DDPGLoss(policy, value, delay_actor=True, delay_value=True)
        groups = [
            {"params": list(loss.actor_network_params.values(True, True)), "lr": algo.actor_lr},
            {"params": list(loss.value_network_params.values(True, True)), "lr": algo.critic_lr},
        ]
        greedy = actor
    else:
        net = NAFNetwork(params, tuple(algo.hidden), algo.features, algo.final_init,
                         algo.log_diag_clamp)
        greedy = NAFPolicy(net)
        policy = TensorDictModule(greedy, in_keys=["observation"], out_keys=["action"])
        q_net = TensorDictModule(NAFQValue(net), in_keys=["observation", "action"],
                                 out_keys=["state_action_value", "state_value", "loc"])
        loss = NAFLoss(q_net)
        groups = [{"params": list(loss.q_network_params.values(True, True)), "lr": algo.lr}]
    loss.make_value_estimator(gamma=algo.gamma)
    return Learner(greedy, policy, loss, groups)


def make_exploration(cfg: DictConfig, policy: TensorDictModule, env: EnvBase, params):
    """Policy + Ornstein-Uhlenbeck noise. The noise is defined on the normalised action
    a / max_rate, so its sigma is scaled by max_rate to act on rad/s. The OU module sits
    flat in the sequence next to the actor (see TorchRL's weight-update constraints)."""
    ex = cfg.exploration
    ou = OrnsteinUhlenbeckProcessModule(
        spec=env.action_spec,
        eps_init=ex.eps_init,
        eps_end=ex.eps_end,
        annealing_num_steps=ex.annealing_frames,
        theta=ex.theta,
        sigma=ex.sigma * params.max_rate,
        dt=ex.dt,
    )
    return TensorDictSequential(policy, ou), ou


def make_collector(cfg: DictConfig, env: EnvBase, policy) -> Collector:
    return Collector(
        env,
        policy,
        frames_per_batch=cfg.collector.frames_per_batch,
        total_frames=cfg.collector.total_frames,
        init_random_frames=cfg.collector.init_random_frames,
        exploration_type=ExplorationType.RANDOM,
    )


class FlatReplayBufferTrainer(ReplayBufferTrainer):
    """Stores each collected batch as individual transitions (ships x time flattened),
    leaving the batch itself untouched for the other hooks."""

    def extend(self, batch):
        self.replay_buffer.extend(batch.reshape(-1))
        return batch

    def register(self, trainer: Trainer, name: str = "replay_buffer") -> None:
        # Uniform sampling: no priorities to update after the loss.
        trainer.register_op("batch_process", self.extend)
        trainer.register_op("process_optim_batch", self.sample)
        trainer.register_module(name, self)


def make_logger(cfg: DictConfig, run_dir: Path):
    name = f"{cfg.algo.name}_{cfg.env.init}_seed{cfg.seed}"
    kwargs = {"exp_name": name}
    if "log_dir" in cfg.logger:
        kwargs["log_dir"] = str(run_dir / "logs")
    return instantiate(cfg.logger, **kwargs)


def evaluation_starts(cfg: DictConfig, params: ShipParams, count: int) -> torch.Tensor:
    """The fixed start for init=fixed, else ``count`` random starts drawn with eval.seed."""
    if cfg.env.init == "fixed":
        return sample_starts(1, "fixed", params, None)
    generator = torch.Generator().manual_seed(cfg.eval.seed)
    return sample_starts(count, "random", params, generator)


@dataclass
class TrainingGraph:
    trainer: Trainer
    learner: Learner
    recorder: EpisodeRecorder
    evaluator: GreedyEvaluator
    clock: RunClock
    params: ShipParams
    reward: RewardParams


def build(cfg: DictConfig, run_dir: Path) -> TrainingGraph:
    """Build the whole graph (no training yet). ``cfg`` must have passed validation."""
    run_dir = Path(run_dir)
    logger = make_logger(cfg, run_dir)  # first: a missing logger package fails early
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    params, reward = ship_params(cfg), reward_params(cfg)
    env = make_env(cfg, params, reward)
    learner = make_learner(cfg, params)
    explore_policy, ou = make_exploration(cfg, learner.policy, env, params)
    collector = make_collector(cfg, env, explore_policy)
    replay_buffer = instantiate(cfg.replay_buffer)
    optimizer = instantiate(cfg.optimizer)(learner.param_groups)
    updates = round(cfg.collector.frames_per_batch * cfg.trainer.updates_per_frame)
    clip = cfg.algo.clip_grad_norm
    trainer = Trainer(
        collector=collector,
        total_frames=cfg.collector.total_frames,
        frame_skip=1,
        optim_steps_per_batch=updates,
        loss_module=learner.loss,
        optimizer=optimizer,
        optimization_stepper=GuardedOptimizationStepper(),
        logger=logger,
        clip_grad_norm=clip is not None,
        clip_norm=clip,
        progress_bar=cfg.trainer.progress_bar,
        save_trainer_interval=cfg.trainer.checkpoint_every_frames,
        log_interval=cfg.trainer.log_every_frames,
        checkpoint=Checkpoint(),
        checkpoint_rotation=CheckpointRotation(
            run_dir / CHECKPOINT_DIR, keep_last=cfg.trainer.keep_checkpoints
        ),
    )
    recorder = EpisodeRecorder(run_dir, stride=cfg.trainer.trajectory_stride)
    recorder.register(trainer)  # before the replay buffer hook: it reads the raw batch
    FlatReplayBufferTrainer(replay_buffer, batch_size=cfg.replay_buffer.batch_size).register(
        trainer
    )
    # The soft target update follows every optimisation step (TargetNetUpdaterHook.register
    # would attach it once per batch).
    trainer.register_op("post_optim", TargetNetUpdaterHook(SoftUpdate(learner.loss,
                                                                      tau=cfg.algo.tau)))
    ExplorationAnnealer(ou).register(trainer)
    trainer.exploration_module = ou  # checkpointed with the run
    UpdateWeights(collector, update_weights_interval=1).register(trainer)
    LossLogger().register(trainer)
    evaluator = GreedyEvaluator(
        learner.greedy, evaluation_starts(cfg, params, cfg.eval.num_starts), params, reward,
        run_dir, cfg.eval.every_frames, recorder,
    )
    evaluator.register(trainer)
    clock = RunClock()
    clock.register(trainer)
    return TrainingGraph(trainer, learner, recorder, evaluator, clock, params, reward)


# --------------------------------------------------------------------------- running
def latest_checkpoint(run_dir: Path) -> Path | None:
    folder = Path(run_dir) / CHECKPOINT_DIR
    if not folder.is_dir() or not any(folder.iterdir()):
        return None
    return CheckpointRotation(folder, keep_last=1).latest()


def prepare(cfg: DictConfig, run_dir: str | Path, resume: bool = False) -> TrainingGraph:
    """Validate the config and build the graph; when resuming, load the newest checkpoint.
    Nothing is trained yet, and a fresh run folder gets no file of shiprl's own."""
    validate_config(cfg)
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    graph = build(cfg, run_dir)
    if resume:
        checkpoint = latest_checkpoint(run_dir)
        if checkpoint is None:
            raise FileNotFoundError(f"no checkpoint to resume from in {run_dir / CHECKPOINT_DIR}")
        graph.trainer.load_from_file(checkpoint)
        done = graph.trainer.collected_frames
        if done > cfg.collector.total_frames:
            raise ConfigError(
                f"collector.total_frames={cfg.collector.total_frames} is invalid for this "
                f"resume: expected at least the {done} frames already trained"
            )
        log.info("resumed from %s at %d frames", checkpoint, done)
    return graph


def train(cfg: DictConfig, run_dir: str | Path, graph: TrainingGraph) -> dict:
    """Train until ``collector.total_frames`` (nothing to do for a finished run being
    resumed), then write the run's outputs."""
    if graph.trainer.collected_frames < cfg.collector.total_frames:
        with graph.trainer.stop_on_signal():
            graph.trainer.train()
    return finish(cfg, Path(run_dir), graph)


def run(cfg: DictConfig, run_dir: str | Path, resume: bool = False) -> dict:
    """Train (or continue a run from its newest checkpoint), then write the run's outputs."""
    return train(cfg, run_dir, prepare(cfg, run_dir, resume))


def finish(cfg: DictConfig, run_dir: Path, graph: TrainingGraph) -> dict:
    """Final greedy evaluation, policy export, summary.json and figures."""
    trainer, greedy = graph.trainer, graph.learner.greedy
    graph.recorder.save_trajectories()
    frames = trainer.collected_frames
    if graph.evaluator.last_frames != frames or graph.evaluator.rows == 0:
        graph.evaluator.evaluate(frames)
    policy_path = export_policy(greedy, graph.params.max_rate, run_dir / "policy.pt")
    policy = torch.jit.load(str(policy_path))
    final = summarize(rollout(policy, evaluation_starts(cfg, graph.params,
                                                        cfg.eval.final_num_starts),
                              graph.params, graph.reward))
    final["evaluation_episodes"] = final.pop("episodes")
    summary = {
        "algo": cfg.algo.name,
        "init": cfg.env.init,
        "seed": cfg.seed,
        **final,
        "eval_starts": "fixed" if cfg.env.init == "fixed"
        else f"{cfg.eval.final_num_starts} random (seed {cfg.eval.seed})",
        "episodes": graph.recorder.episodes,  # training episodes
        "frames": frames,
        "optim_steps": trainer._optim_count,
        "wall_time_s": graph.clock.elapsed(),
        "first_success_90": graph.evaluator.first_target,
        "threads": cfg.threads,
    }
    summary = {k: None if isinstance(v, float) and math.isnan(v) else v
               for k, v in summary.items()}  # JSON has no NaN: "no episode reached the gate"
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    OmegaConf.save(cfg, run_dir / "config.yaml")
    if cfg.trainer.figures:
        write_figures(run_dir)
    return summary


def write_figures(run_dir: Path) -> None:
    from shiprl.plots import write_run_figures  # matplotlib is imported only when drawing

    write_run_figures(run_dir)
