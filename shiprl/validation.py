"""Value checks of a composed config, run before any work starts.

Hydra's schema already rejects unknown keys and wrong types; this catches values of the
right type that make no sense (a negative learning rate, a batch larger than the buffer).
Each error names the key, its value and what is allowed.
"""

from __future__ import annotations

import math
from dataclasses import fields, replace

import torch
from omegaconf import DictConfig, OmegaConf

from shiprl.algorithms import ALGORITHMS
from shiprl.envs import RewardParams, ShipParams
from shiprl.envs.dynamics import CourseParams, CurrentParams
from shiprl.envs.ship_env import INITS, check_edge_starts
from shiprl.models import FEATURES
from shiprl.training.compile import CompileOptions
from shiprl.training.demonstrations import check_demonstrations
from shiprl.training.device import resolve_device
from shiprl.training.hooks import LR_SCHEDULES
from shiprl.training.residual import PRIORS
from shiprl.training.threads import resolve_threads, usable_cores

NOISES = ("ou", "gaussian", "none")


class ConfigError(ValueError):
    """A configuration value is out of its allowed range."""


def _check(ok: bool, key: str, value, allowed: str) -> None:
    if not ok:
        raise ConfigError(f"{key}={value!r} is invalid: expected {allowed}")


def _positive(cfg: DictConfig, key: str, allow_zero: bool = False) -> None:
    value = _get(cfg, key)
    ok = isinstance(value, int | float) and math.isfinite(value)
    ok = ok and (value >= 0 if allow_zero else value > 0)
    _check(ok, key, value, "a finite number >= 0" if allow_zero else "a finite number > 0")


def _get(cfg: DictConfig, key: str):
    node = cfg
    for part in key.split("."):
        node = node[part]
    return node


def _from_section(cfg: DictConfig | None, section: str, cls):
    """``cls`` built from the config section's fields; absent fields (or an absent config,
    e.g. a run folder without one) keep the paper's defaults, unknown ones are ignored."""
    node = OmegaConf.select(cfg, section) if cfg is not None else None
    given = OmegaConf.to_container(node, resolve=True) if node is not None else {}
    known = {f.name for f in fields(cls)}
    return cls(**{k: v for k, v in given.items() if k in known})


def ship_params(cfg: DictConfig | None) -> ShipParams:
    """:class:`ShipParams` from ``env.params``, ``env.current`` and ``env.course`` (a run
    folder from before currents and courses gets the paper's task); a bad value raises
    :class:`ConfigError` naming its key."""
    try:
        current = _from_section(cfg, "env.current", CurrentParams)
    except ValueError as err:
        raise ConfigError(f"env.current.{err}") from None
    try:
        course = _from_section(cfg, "env.course", CourseParams)
    except ValueError as err:
        raise ConfigError(f"env.course.{err}") from None
    try:
        params = _from_section(cfg, "env.params", ShipParams)
    except ValueError as err:
        raise ConfigError(f"env.params.{err}") from None
    try:
        return replace(params, current=current, course=course)
    except ValueError as err:
        raise ConfigError(f"env.course.{err}") from None


def reward_params(cfg: DictConfig | None) -> RewardParams:
    """:class:`RewardParams` from ``env.reward``; a bad value raises :class:`ConfigError`."""
    try:
        return _from_section(cfg, "env.reward", RewardParams)
    except ValueError as err:
        raise ConfigError(f"env.reward.{err}") from None


def run_device(cfg: DictConfig) -> torch.device:
    """The device of ``cfg.device`` (``auto`` resolved), or the config error naming it."""
    try:
        return resolve_device(cfg.get("device", "auto"))
    except ValueError as err:
        raise ConfigError(str(err)) from None


BACKGROUND = ("auto", True, False)


def background_validation(cfg: DictConfig, device: torch.device) -> bool:
    """Whether the run validates in a second process (``eval.background``): ``auto`` means
    on the CPU when this process may use more than one core (a SLURM task of one CPU, or a
    one-core machine, validates in the training process); a run whose threads take every
    core lends the rollouts one of them while they run
    (:meth:`shiprl.training.hooks.GreedyEvaluator.start_worker`). True and false say so.
    Never without a periodic validation."""
    value = cfg.eval.background
    if not cfg.eval.every_frames:
        return False
    if value == "auto":
        cores = usable_cores()
        return torch.device(device).type == "cpu" and cores > 1
    return bool(value)


def validate_config(cfg: DictConfig) -> None:
    """Raise :class:`ConfigError` for the first out-of-range value of ``cfg``."""
    algos = tuple(ALGORITHMS)
    _check(cfg.algo.name in algos, "algo.name", cfg.algo.name, f"one of {algos}")
    _check(cfg.env.init in INITS, "env.init", cfg.env.init, f"one of {INITS}")
    params = ship_params(cfg)
    reward_params(cfg)
    try:
        resolve_threads(cfg.threads)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    device = run_device(cfg)
    _check(cfg.seed >= 0, "seed", cfg.seed, "an integer >= 0")
    _check(cfg.env.num_ships >= 1, "env.num_ships", cfg.env.num_ships, "an integer >= 1")
    _check(cfg.env.num_envs >= 1, "env.num_envs", cfg.env.num_envs, "an integer >= 1")
    edge = cfg.env.edge_starts
    try:  # the environments' own check, naming the config's keys
        check_edge_starts(cfg.env.init, edge.fraction, edge.width, params,
                          ("env.edge_starts.fraction", "env.edge_starts.width"))
    except ValueError as err:
        raise ConfigError(str(err)) from None
    try:
        check_demonstrations(cfg, params)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    ships = cfg.env.num_ships * cfg.env.num_envs
    fpb = cfg.collector.frames_per_batch
    _check(fpb >= ships and fpb % ships == 0, "collector.frames_per_batch", fpb,
           f"a positive multiple of env.num_ships x env.num_envs = {ships}")
    _check(cfg.collector.total_frames >= fpb, "collector.total_frames",
           cfg.collector.total_frames, f"an integer >= collector.frames_per_batch = {fpb}")
    _check(cfg.collector.init_random_frames >= 0, "collector.init_random_frames",
           cfg.collector.init_random_frames, "an integer >= 0")
    n_steps = cfg.collector.get("n_steps", 1)
    _check(isinstance(n_steps, int) and not isinstance(n_steps, bool) and n_steps >= 1,
           "collector.n_steps", n_steps, "an integer >= 1 (1: one-step TD(0) targets)")
    capacity = cfg.replay_buffer.storage.max_size
    _check(isinstance(capacity, int) and capacity >= 1, "replay_buffer.storage.max_size",
           capacity, "an integer >= 1")
    batch = cfg.replay_buffer.batch_size
    _check(isinstance(batch, int) and 1 <= batch <= capacity, "replay_buffer.batch_size", batch,
           f"an integer in [1, replay_buffer.storage.max_size = {capacity}]")
    per = cfg.prioritized_replay
    _positive(cfg, "prioritized_replay.alpha", allow_zero=True)
    for key in ("beta", "beta_end"):
        _check(0 <= per[key] <= 1, f"prioritized_replay.{key}", per[key], "a number in [0, 1]")
    _positive(cfg, "prioritized_replay.eps")
    _positive(cfg, "prioritized_replay.annealing_frames")
    algo = cfg.algo
    _check(0 < algo.gamma < 1, "algo.gamma", algo.gamma, "a number in (0, 1)")
    _check(0 < algo.tau <= 1, "algo.tau", algo.tau, "a number in (0, 1]")
    _check(algo.features in FEATURES, "algo.features", algo.features, f"one of {FEATURES}")
    _check(algo.noise in NOISES, "algo.noise", algo.noise, f"one of {NOISES}")
    _check(algo.prior in PRIORS, "algo.prior", algo.prior, f"one of {PRIORS}")
    if algo.clip_grad_norm is not None:
        _positive(cfg, "algo.clip_grad_norm")
    algorithm = ALGORITHMS[algo.name]
    for key in algorithm.learning_rate_keys:
        _positive(cfg, f"algo.{key}")
    for key, expected in algorithm.layer_keys.items():
        sizes = list(algo[key])
        ok = len(sizes) >= 1 and all(s >= 1 for s in sizes)
        ok = ok and (expected is None or len(sizes) == expected)
        _check(ok, f"algo.{key}", sizes,
               f"exactly {expected} positive layer sizes" if expected
               else "one or more positive sizes")
    algorithm.check_config(algo, _check)
    for key in ("theta", "sigma", "dt", "eps_init", "annealing_frames", "gaussian_std"):
        _positive(cfg, f"exploration.{key}",
                  allow_zero=key in ("sigma", "eps_init", "gaussian_std"))
    _positive(cfg, "exploration.eps_end", allow_zero=True)
    _check(cfg.exploration.eps_end <= cfg.exploration.eps_init, "exploration.eps_end",
           cfg.exploration.eps_end,
           f"a number <= exploration.eps_init = {cfg.exploration.eps_init}")
    _positive(cfg, "trainer.updates_per_frame", allow_zero=True)
    for key in ("log_every_frames", "checkpoint_every_frames", "keep_checkpoints",
                "trajectory_stride"):
        _positive(cfg, f"trainer.{key}")
    _positive(cfg, "eval.every_frames", allow_zero=True)
    for key in ("validation_starts", "test_starts", "background_batches"):
        _positive(cfg, f"eval.{key}")
    _check(any(cfg.eval.background is v for v in BACKGROUND[1:])
           or cfg.eval.background == "auto", "eval.background", cfg.eval.background,
           "auto, true or false")
    _check(cfg.eval.validation_seed != cfg.eval.test_seed, "eval.validation_seed",
           cfg.eval.validation_seed, f"a seed other than eval.test_seed = {cfg.eval.test_seed} "
           "(validation starts must not be test starts)")
    _check(0 < cfg.eval.target_success <= 1, "eval.target_success", cfg.eval.target_success,
           "a number in (0, 1]")
    schedule = cfg.trainer.get("lr_schedule", "constant")
    _check(schedule in LR_SCHEDULES, "trainer.lr_schedule", schedule,
           f"one of {', '.join(LR_SCHEDULES)}")
    end = cfg.trainer.get("lr_end_fraction", 0.0)
    _check(isinstance(end, int | float) and not isinstance(end, bool) and 0 <= end <= 1,
           "trainer.lr_end_fraction", end, "a number in [0, 1]")
    average = cfg.trainer.get("policy_average", 0.0)
    _check(isinstance(average, int | float) and not isinstance(average, bool)
           and 0 <= average < 1, "trainer.policy_average", average,
           "a decay in [0, 1) (0: off, the online policy is validated and exported)")
    stop = cfg.trainer.early_stop
    if stop.target_success is not None:
        _check(0 < stop.target_success <= 1, "trainer.early_stop.target_success",
               stop.target_success, "a number in (0, 1], or null (off)")
    if stop.patience is not None:
        _check(stop.patience >= 1, "trainer.early_stop.patience", stop.patience,
               "an integer >= 1, or null (off)")
    floor = stop.get("patience_from_success")
    if floor is not None:
        _check(0 <= floor <= 1, "trainer.early_stop.patience_from_success", floor,
               "a number in [0, 1], or null (from the first validation)")
    if stop.target_success is not None or stop.patience is not None:
        _check(cfg.eval.every_frames > 0, "eval.every_frames", cfg.eval.every_frames,
               "an integer > 0 while trainer.early_stop is on (it reads the periodic "
               "validation; trainer.early_stop.target_success=null turns it off)")
    _positive(cfg, "optimizer.eps")
    if "compile" in cfg:
        if cfg.compile.get("cudagraphs"):
            # a captured update replays what it recorded: the learning rate it was captured
            # with, and TD errors written into its own copy of the batch
            _check(schedule == "constant", "trainer.lr_schedule", schedule,
                   "constant with compile.cudagraphs=true (a captured Adam step keeps the "
                   "learning rate it was captured with)")
            _check(cfg.prioritized_replay.alpha == 0, "prioritized_replay.alpha",
                   cfg.prioritized_replay.alpha,
                   "0 with compile.cudagraphs=true (the captured update cannot hand its TD "
                   "errors back to the priorities)")
        try:
            CompileOptions.from_config(cfg.compile).check_device(device)
        except ValueError as err:
            raise ConfigError(str(err)) from None
