"""Typed structured configs, registered in Hydra's ConfigStore.

The YAML files under ``conf/`` fill these schemas; Hydra checks every override against them,
so a mistyped key or a wrong type fails at start-up with Hydra's own message. TorchRL's own
registered configs are used where they fit (replay buffer and storage, optimizer, logger);
the rest (the ship environment, the learners, OU exploration, the trainer's schedule) are ours.
Value ranges (a negative learning rate, a batch larger than the buffer, ...) are checked by
:func:`shiprl.validation.validate_config` before any work starts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, OmegaConf

# Importing this module registers TorchRL's config groups (logger, optimizer, replay_buffer,
# storage, ...) in the ConfigStore.
from torchrl.trainers.algorithms.configs import (
    LazyTensorStorageConfig,
    TensorDictReplayBufferConfig,
)


@dataclass
class ShipParamsConfig:
    """Mirror of :class:`shiprl.envs.ShipParams` (the paper's Table I)."""

    time_constant: float = 5.0
    speed: float = 3.0
    dt: float = 0.2
    field_size: float = 1000.0
    gate_start: list[float] = field(default_factory=lambda: [850.0, 900.0])
    gate_end: list[float] = field(default_factory=lambda: [950.0, 900.0])
    max_rate: float = math.pi / 12
    max_steps: int = 5000


@dataclass
class RewardConfig:
    kind: str = "paper"
    success_bonus: float = 100.0
    failure_penalty: float = 0.0


@dataclass
class EdgeStartsConfig:
    """Training starts near the field's edge (``ShipSteeringEnv(edge_fraction, edge_width)``)."""

    fraction: float = 0.0
    width: float = 40.0


@dataclass
class CurrentConfig:
    """Mirror of :class:`shiprl.envs.dynamics.CurrentParams`."""

    max_speed: float = 0.0


@dataclass
class CourseConfig:
    """Mirror of :class:`shiprl.envs.dynamics.CourseParams`."""

    name: str = "paper"
    gates: list[Any] = field(default_factory=list)  # [[ax, ay, bx, by], ...]: CourseParams checks
    num_gates: int = 3
    gate_length: float = 100.0
    min_spacing: float = 250.0
    centre_low: float = 150.0
    centre_high: float = 850.0


@dataclass
class EnvConfig:
    init: str = "random"
    num_ships: int = 16
    num_envs: int = 1
    compile: bool = False
    edge_starts: EdgeStartsConfig = field(default_factory=EdgeStartsConfig)
    params: ShipParamsConfig = field(default_factory=ShipParamsConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    current: CurrentConfig = field(default_factory=CurrentConfig)
    course: CourseConfig = field(default_factory=CourseConfig)


@dataclass
class CollectorConfig:
    frames_per_batch: int = 1024
    total_frames: int = 163_840
    init_random_frames: int = 10_240
    n_steps: int = 1


@dataclass
class ExplorationConfig:
    theta: float = 0.15
    sigma: float = 1.0
    dt: float = 1.0
    eps_init: float = 1.0
    eps_end: float = 0.1
    annealing_frames: int = 1_600_000
    gaussian_std: float = 0.1


@dataclass
class AlgoConfig:
    """Fields shared by every learner."""

    name: str = MISSING
    gamma: float = 0.99
    tau: float = 0.001
    features: str = "gate"
    clip_grad_norm: float | None = None
    noise: str = "ou"
    prior: str = "none"


@dataclass
class DDPGConfig(AlgoConfig):
    name: str = "ddpg"
    actor_hidden: list[int] = field(default_factory=lambda: [200, 200])
    critic_hidden: list[int] = field(default_factory=lambda: [400, 300])
    actor_lr: float = 1e-4
    critic_lr: float = 1e-3
    actor_final_init: float = 3e-3
    critic_final_init: float = 3e-4
    critic_norm: str = "none"
    fused_loss: bool = True
    actor_bound: float | None = 3.0
    actor_bound_coef: float = 1.0


@dataclass
class TD3Config(DDPGConfig):
    name: str = "td3"
    tau: float = 0.005
    actor_lr: float = 1e-4
    critic_lr: float = 1e-3
    policy_delay: int = 2
    policy_noise: float = 0.2
    noise_clip: float = 0.5
    loss_function: str = "l2"
    actor_bound: float | None = None


@dataclass
class SACConfig(DDPGConfig):
    name: str = "sac"
    tau: float = 0.005
    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    alpha_lr: float = 3e-4
    alpha_init: float = 1.0
    learn_alpha: bool = True
    target_entropy: Any = "auto"
    noise: str = "none"
    loss_function: str = "l2"
    actor_bound: float | None = None


@dataclass
class NAFConfig(AlgoConfig):
    name: str = "naf"
    hidden: list[int] = field(default_factory=lambda: [200, 200])
    lr: float = 1e-3
    final_init: float = 3e-4
    log_diag_clamp: float = 5.0
    mu_squash: str = "tanh"
    mu_bound: float | None = None
    mu_bound_coef: float = 1.0
    clip_grad_norm: float | None = 1.0
    fused_loss: bool = True


@dataclass
class EvalConfig:
    every_frames: int = 10_240
    validation_starts: int = 500
    validation_seed: int = 2024
    test_starts: int = 1000
    test_seed: int = 12345
    target_success: float = 0.97
    background: Any = "auto"  # auto | true | false (shiprl.validation.background_validation)
    background_batches: int = 3
    save_policies: bool = False


@dataclass
class EarlyStopConfig:
    target_success: float | None = 0.97
    patience: int | None = None
    patience_from_success: float | None = 0.9


@dataclass
class TrainerConfig:
    updates_per_frame: float = 0.25
    log_every_frames: int = 1024
    checkpoint_every_frames: int = 100_000
    keep_checkpoints: int = 1
    progress_bar: bool = True
    trajectory_stride: int = 10
    figures: bool = True
    select_best: bool = True
    lr_schedule: str = "constant"
    lr_end_fraction: float = 0.0
    policy_average: float = 0.0
    early_stop: EarlyStopConfig = field(default_factory=EarlyStopConfig)


@dataclass
class DemonstrationsConfig:
    """Search-controller episodes in the replay buffer (:mod:`shiprl.training.demonstrations`)."""

    episodes: int = 0
    starts: str = "edge"
    seed: int = 99


@dataclass
class PrioritizedReplayConfig:
    """Prioritised experience replay (:mod:`shiprl.training.prioritized`); alpha 0 = off."""

    alpha: float = 0.0
    beta: float = 0.4
    beta_end: float = 1.0
    annealing_frames: int = 163840
    eps: float = 1.0e-6


@dataclass
class CompileConfig:
    """Mirror of :class:`shiprl.training.compile.CompileOptions`."""

    enabled: bool = False
    mode: str | None = None
    cudagraphs: bool = False
    policy: bool = True


@dataclass
class ShipRLConfig:
    seed: int = 0
    threads: Any = 1  # an integer >= 1 | auto (shiprl.training.threads)
    device: str = "auto"
    env: EnvConfig = field(default_factory=EnvConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    replay_buffer: TensorDictReplayBufferConfig = field(
        default_factory=lambda: TensorDictReplayBufferConfig(
            storage=LazyTensorStorageConfig(max_size=1_000_000), batch_size=256
        )
    )
    prioritized_replay: PrioritizedReplayConfig = field(default_factory=PrioritizedReplayConfig)
    exploration: ExplorationConfig = field(default_factory=ExplorationConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    demonstrations: DemonstrationsConfig = field(default_factory=DemonstrationsConfig)
    compile: CompileConfig = field(default_factory=CompileConfig)
    algo: Any = MISSING
    optimizer: Any = MISSING
    logger: Any = MISSING


def register_configs() -> None:
    cs = ConfigStore.instance()
    cs.store(name="shiprl_schema", node=ShipRLConfig)
    cs.store(group="algo", name="ddpg_schema", node=DDPGConfig)
    cs.store(group="algo", name="naf_schema", node=NAFConfig)
    cs.store(group="algo", name="td3_schema", node=TD3Config)
    cs.store(group="algo", name="sac_schema", node=SACConfig)
    # ${cpus_per_job:${threads}}: the CPUs a SLURM or Ray launcher reserves for one job
    if not OmegaConf.has_resolver("cpus_per_job"):
        from shiprl.training.threads import cpus_per_job

        OmegaConf.register_new_resolver("cpus_per_job", cpus_per_job)


register_configs()


def compose_config(overrides: list[str] | tuple[str, ...] = (), config_name: str = "config",
                   return_hydra_config: bool = False):
    """The composed training config (as ``python -m shiprl`` would see it), or another config
    of ``shiprl.conf`` (``evaluate``), for code that builds parts of the pipeline outside the
    CLI (benchmarks, tests, notebooks, ``--help``)."""
    from hydra import compose, initialize_config_module

    with initialize_config_module(config_module="shiprl.conf", version_base="1.3"):
        return compose(config_name, overrides=list(overrides),
                       return_hydra_config=return_hydra_config)
