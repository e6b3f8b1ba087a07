"""Throughput benchmarks: ``python -m shiprl.bench [--section env] [--sizes 1,16] [--repeats 5]``.

Each section is a function ``(args) -> None`` that prints its own table, registered in
:data:`SECTIONS` by name (use :func:`section` as a decorator to add one); ``main()`` runs the
requested sections, all of them by default.

Section ``env``: environment frames per second (one frame = one ship-step) for N ships at once,
the environment built as the trainer builds it (actions checked per batch, not per step):

- ``env.step``: a Python loop of ``env.step`` taking ``["next"]``;
- ``env.rollout``: ``env.rollout(T, policy, break_when_any_done=False)`` (auto-reset);
- ``Collector``: ``torchrl.collectors.Collector``, ``frames_per_batch = N * T``, one batch
  timed per repeat;
- ``env.step, compiled``: the ``env.step`` loop of ``ShipSteeringEnv(compile_step=True)``
  (the ``env.compile`` option: the per-ship step compiled by ``torch.compile``);
- ``bare``: the same equations as plain tensor code, :func:`shiprl.envs.dynamics.transition`
  in a loop;
- ``compiled transition``: ``bare`` with the compiled transition
  (:func:`shiprl.training.compile.compiled_transition`);
- ``random actions``: drawing one random action per ship, alone.

Every loop takes its actions from the same few random action tensors drawn before timing
(:class:`ActionPool`; the rollout and the Collector through :func:`pool_policy`), so that
each column times the environment, not the drawing of actions, which the last column shows
apart (a learner's policy computes its actions instead). Each rate is the median over
``--repeats`` timed repeats after one warm-up (which compiles; the
repeats go round-robin, so that all see the same machine load), and ``step/bare``, the ratio
of the time per step of ``env.step`` to that of ``bare``. Above N = 65536 (default sizes end
at 1,048,576) rollout and Collector are left out and T is 10.

Section ``optim``: optimisation steps per second (batch 256, the paper's sizes) of the
pipeline's learners, of its DDPG update as it ran before :mod:`shiprl.training.compile`, of its
NAF update on TorchRL's own replay sampling (the pipeline samples with
:class:`shiprl.training.replay.DirectSampler`, the same batches), of a plain PyTorch DDPG
loop and of Stable-Baselines3's DDPG, TD3 and SAC (``pip install .[bench]``), all
round-robin in one process, for each ``--optim-threads``; and the FLOP bound: every matrix
product of the DDPG update (forward and backward, batch 256) as torch sgemm calls and nothing
else (:func:`gemm_runner`), timed in the same round-robin, gives the updates/s bound and,
times the update's FLOP count, the machine's sgemm GFLOP/s.

Section ``train``: end-to-end training throughput of each learner.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from functools import partial

import torch

from shiprl.envs.dynamics import ShipParams, transition
from shiprl.envs.ship_env import ShipSteeringEnv
from shiprl.provenance import describe

SECTIONS: dict[str, Callable[[argparse.Namespace], None]] = {}
DEFAULT_SIZES = (1, 16, 1024, 65536, 1 << 20)
MAX_COLLECTED = 65536  # the largest N whose rollout and Collector batch are timed
MIN_COMPILED = 1024  # the smallest N whose compiled steps are timed


def section(name: str):
    """Register ``fn(args)`` as the benchmark section ``name``."""

    def register(fn):
        SECTIONS[name] = fn
        return fn

    return register


def steps_for(n: int, frames: int = 1 << 19, low: int = 50, high: int = 1000) -> int:
    """How many steps T to time for N ships: about ``frames`` ship-steps, within [low, high]
    (10 steps at most above 2**16 ships, where one step is already a million frames)."""
    if n > MAX_COLLECTED:
        return 10
    return max(low, min(high, frames // n))


def median_rates(runners: dict[str, Callable[[], int]], repeats: int) -> dict[str, float]:
    """Median frames/s of each runner (a function returning the frames it produced).

    Every runner is warmed up once, then the timed repeats go round-robin over the runners so
    that all of them see the same machine conditions (load, allocator state).
    """
    for run in runners.values():
        run()
    rates: dict[str, list[float]] = {name: [] for name in runners}
    for _ in range(repeats):
        for name, run in runners.items():
            start = time.perf_counter()
            frames = run()
            rates[name].append(frames / (time.perf_counter() - start))
    return {name: statistics.median(values) for name, values in rates.items()}


def si(value: float) -> str:
    for scale, suffix in ((1e9, "G"), (1e6, "M"), (1e3, "k")):
        if value >= scale:
            return f"{value / scale:.3g}{suffix}"
    return f"{value:.3g}"


def print_table(header: list[str], rows: list[list[str]]) -> None:
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]

    def line(cells: list[str]) -> str:
        return "| " + " | ".join(c.rjust(w) for c, w in zip(cells, widths, strict=True)) + " |"

    print(line(header))
    print("|" + "|".join("-" * (w + 1) + ":" for w in widths) + "|")
    for row in rows:
        print(line(row))


# ----------------------------------------------------------------------------- env section
def _env(n: int, compile_step: bool = False) -> ShipSteeringEnv:
    # random starts; the default time limit (5000 steps) so that auto-resets happen as in
    # training, out-of-field ships included; actions checked per batch, as the trainer does
    return ShipSteeringEnv(num_ships=n, init="random", params=ShipParams(), seed=0,
                           check_actions=False, compile_step=compile_step)


def _random_actions(n: int, params: ShipParams, generator: torch.Generator) -> torch.Tensor:
    return (torch.rand(n, 1, generator=generator) * 2 - 1) * params.max_rate


class ActionPool:
    """A few random action tensors ``[n, 1]``, drawn once and handed out in turn."""

    SIZE = 4

    def __init__(self, n: int, params: ShipParams, seed: int = 0):
        generator = torch.Generator().manual_seed(seed)
        self.actions = [_random_actions(n, params, generator) for _ in range(self.SIZE)]
        self._next = 0

    def __call__(self) -> torch.Tensor:
        action = self.actions[self._next]
        self._next = (self._next + 1) % self.SIZE
        return action


def pool_policy(pool: ActionPool):
    """A policy writing ``pool``'s next actions as ``"action"``: a plain callable on the
    tensordict, as TorchRL's ``RandomPolicy`` is (no module for the Collector to inspect;
    pass it with ``trust_policy=True``)."""

    def policy(tensordict):
        tensordict.set("action", pool())
        return tensordict

    return policy


def step_runner(n: int, steps: int, compile_step: bool = False) -> Callable[[], int]:
    env = _env(n, compile_step)
    pool = ActionPool(n, env.params)
    td = env.reset()

    def run() -> int:
        nonlocal td
        for _ in range(steps):
            td["action"] = pool()
            td = env.step(td)["next"]
        return n * steps

    return run


def actions_runner(n: int, steps: int) -> Callable[[], int]:
    """Drawing random actions, alone (what :class:`ActionPool` keeps out of the loops)."""
    params, generator = ShipParams(), torch.Generator().manual_seed(0)

    def run() -> int:
        for _ in range(steps):
            _random_actions(n, params, generator)
        return n * steps

    return run


def bare_runner(n: int, steps: int, transition_fn=transition) -> Callable[[], int]:
    """``transition_fn`` (the eager ``transition`` by default) on the state tensor alone."""
    params = ShipParams()
    pool = ActionPool(n, params)
    state = _env(n).reset()["observation"]

    def run() -> int:
        nonlocal state
        for _ in range(steps):
            state = transition_fn(state, pool(), params, check_action=False).next_state
        return n * steps

    return run


def rollout_runner(n: int, steps: int) -> Callable[[], int]:
    env = _env(n)
    policy = pool_policy(ActionPool(n, env.params))

    def run() -> int:
        data = env.rollout(steps, policy, break_when_any_done=False)
        return data.numel()

    return run


def collector_runner(n: int, steps: int, batches: int) -> tuple[Callable[[], int], object]:
    """A runner yielding one collector batch of ``n * steps`` frames per call, ``batches``
    calls at most, and the collector (to shut down)."""
    from torchrl.collectors import Collector

    frames = n * steps
    env = _env(n)
    collector = Collector(
        env, policy=pool_policy(ActionPool(n, env.params)), trust_policy=True,
        frames_per_batch=frames, total_frames=frames * batches,
        track_traj_ids=False,  # as the trainer's collector
    )
    iterator = iter(collector)

    def run() -> int:
        return next(iterator).numel()

    return run, collector


def _quiet_dynamo() -> None:
    """torch.compile warns once per graph break (the transition's non-finite action check is
    one, on purpose); keep the tables readable."""
    import logging

    logging.getLogger("torch._dynamo").setLevel(logging.ERROR)


@section("env")
def env_section(args: argparse.Namespace) -> None:
    from shiprl.training.compile import compiled_transition

    _quiet_dynamo()
    print("## env: frames/s (ship-steps per second), median of "
          f"{args.repeats} repeats, torch threads {torch.get_num_threads()}")
    compiled = compiled_transition()
    rows = []
    for n in args.sizes:
        steps = steps_for(n)
        big = n > MAX_COLLECTED
        collect = collector = None
        if not big:
            collect, collector = collector_runner(n, steps, args.repeats + 1)
        runners = {"step": step_runner(n, steps)}
        if not big:
            runners.update(rollout=rollout_runner(n, steps), collector=collect)
        start = time.perf_counter()
        if n >= MIN_COMPILED:
            runners["compiled step"] = step_runner(n, steps, compile_step=True)
        runners["bare"] = bare_runner(n, steps)
        if n >= MIN_COMPILED:
            runners["compiled bare"] = bare_runner(n, steps, compiled)
        runners["actions"] = actions_runner(n, steps)
        try:
            rate = median_rates(runners, args.repeats)
        finally:
            if collector is not None:
                collector.shutdown()
        elapsed = time.perf_counter() - start

        def cell(key, rate=rate):
            return si(rate[key]) if key in rate else "-"

        rows.append([str(n), str(steps), cell("step"), cell("rollout"), cell("collector"),
                     f"{rate['collector'] / rate['step']:.0%}" if "collector" in rate else "-",
                     cell("compiled step"), cell("bare"), cell("compiled bare"),
                     cell("actions"), f"{rate['bare'] / rate['step']:.2f}"])
        print(f"  N={n} done ({elapsed:.0f} s with compiling)", flush=True)
    print()
    print_table(["N", "T", "env.step", "env.rollout", "Collector", "Collector/step",
                 "env.step, compiled", "bare transition", "compiled transition",
                 "random actions", "step/bare time"], rows)
    print(f"\nRollout and Collector are left out above N = {MAX_COLLECTED} (their batch of "
          f"N x T frames would take gigabytes), the compiled runs below N = {MIN_COMPILED}.")
    print()


# ----------------------------------------------------------------------------- learning
BATCH = 256
BOUND = "FLOP bound, DDPG (its sgemms only)"  # the optim table's row of gemm_runner
SB3_MISSING = "not installed (pip install .[bench])"


def _learning_setup(algo: str, overrides: tuple[str, ...] = (), all_keys: bool = False):
    """The pipeline's learner, replay buffer (51,200 transitions from random-action
    rollouts; as the trainer stores them, only the loss's keys, or with ``all_keys`` every
    key the collector writes, as the pipeline did before), Adam and soft update, at the
    paper's sizes and batch 256."""
    from hydra.utils import instantiate
    from torchrl.objectives import SoftUpdate

    from shiprl.configs import compose_config
    from shiprl.training.trainer import (
        make_env,
        make_learner,
        make_replay_buffer,
        replay_transitions,
    )
    from shiprl.validation import reward_params, ship_params

    cfg = compose_config([f"algo={algo}", "env.num_ships=256", *overrides])
    params = ship_params(cfg)
    torch.manual_seed(0)
    env = make_env(cfg, params, reward_params(cfg))
    learner = make_learner(cfg, params)
    buffer = make_replay_buffer(cfg)
    buffer.extend(replay_transitions(env.rollout(200, break_when_any_done=False),
                                     None if all_keys else learner.loss.in_keys))
    optimizer = instantiate(cfg.optimizer)(learner.param_groups())
    return learner, buffer, optimizer, SoftUpdate(learner.loss, tau=cfg.algo.tau), cfg


def eager_update_runner(algo: str, updates: int) -> Callable[[], int]:
    """The update as the pipeline ran it before :mod:`shiprl.training.compile`: TorchRL's loss
    module, the optimiser config's Adam (torch's for-loop Adam on the CPU) and TorchRL's
    ``SoftUpdate`` (one ``lerp_`` per tensor)."""
    learner, buffer, optimizer, target_update, cfg = _learning_setup(algo, all_keys=True)
    learner._fused = None  # DDPG: TorchRL's DDPGLoss, not the fused losses
    clip = cfg.algo.clip_grad_norm

    params = [p for g in optimizer.param_groups for p in g["params"]]
    count = 0

    def run() -> int:
        nonlocal count
        for _ in range(updates):
            count += 1  # the learner's own schedule (TD3: actor and targets every 2nd step)
            losses = learner.loss(buffer.sample())
            applied = learner.applied_losses(count)
            sum(v for k, v in losses.items()
                if k.startswith("loss") and (applied is None or k in applied)).backward()
            if clip is not None:
                torch.nn.utils.clip_grad_norm_(params, clip)
            optimizer.step()
            optimizer.zero_grad()
            if learner.updates_targets(count):
                target_update.step()
        return updates

    return run


def pipeline_update_runner(algo: str, updates: int, compile_cfg=None,
                           overrides: tuple[str, ...] = ("optimizer.fused=true",),
                           torchrl_sample: bool = False) -> Callable[[], int]:
    """The update as the trainer runs it now: :class:`shiprl.training.compile.UpdateStep` (the
    learner's losses, DDPG's fused; the guard's one host check; foreach soft update) with
    fused Adam, on a replay sample per step drawn as the trainer draws it
    (:class:`shiprl.training.replay.DirectSampler`; ``torchrl_sample``: by TorchRL's
    ``TensorDictReplayBuffer.sample``, the same batch); under prioritised replay the new
    priorities are stored after each update, as the trainer stores them."""
    from shiprl.training.compile import make_update
    from shiprl.training.prioritized import is_prioritized
    from shiprl.training.replay import direct_sampler

    learner, buffer, optimizer, target_update, cfg = _learning_setup(algo, overrides)
    update = make_update(learner, optimizer, target_update, compile_cfg,
                         clip_norm=cfg.algo.clip_grad_norm)
    batch_size = cfg.replay_buffer.batch_size
    sample = (buffer.sample if torchrl_sample
              else partial(direct_sampler(buffer).sample, batch_size))
    prioritized = is_prioritized(buffer)
    count = 0

    def run() -> int:
        nonlocal count
        for _ in range(updates):
            count += 1
            batch = sample()
            update(batch, count)
            if prioritized:
                buffer.update_priority(batch.get("index"), batch.get(buffer.priority_key))
        return updates

    return run


def prioritized_update_runner(algo: str, updates: int, alpha: float = 0.3) -> Callable[[], int]:
    """:func:`pipeline_update_runner` under prioritised replay (``prioritized_replay.alpha``):
    the sample drawn by :class:`shiprl.training.prioritized.PrioritizedSampler`, the
    weighted losses, and the new priorities stored after each update."""
    return pipeline_update_runner(
        algo, updates, overrides=("optimizer.fused=true", f"prioritized_replay.alpha={alpha}"))


def plain_ddpg_runner(updates: int, batch: int = BATCH) -> Callable[[], int]:
    """The same DDPG update written as plain PyTorch (no tensordict, no TorchRL)."""
    import copy

    from shiprl.models import DDPGActor, DDPGCritic

    params = ShipParams()
    actor, critic = DDPGActor(params), DDPGCritic(params)
    actor_t, critic_t = copy.deepcopy(actor), copy.deepcopy(critic)
    opt_a = torch.optim.Adam(actor.parameters(), lr=1e-4)
    opt_c = torch.optim.Adam(critic.parameters(), lr=1e-3)
    n = 50_000
    g = torch.Generator().manual_seed(0)
    s, s2 = torch.rand(n, 4, generator=g) * 1000, torch.rand(n, 4, generator=g) * 1000
    a, r = torch.rand(n, 1, generator=g) * 0.5 - 0.25, torch.rand(n, 1, generator=g)
    term = torch.zeros(n, 1)
    online = list(actor.parameters()) + list(critic.parameters())
    target = list(actor_t.parameters()) + list(critic_t.parameters())

    def run() -> int:
        for _ in range(updates):
            i = torch.randint(n, (batch,))
            with torch.no_grad():
                y = r[i] + 0.99 * (1 - term[i]) * critic_t(s2[i], actor_t(s2[i]))
            critic_loss = (critic(s[i], a[i]) - y).pow(2).mean()
            opt_c.zero_grad()
            critic_loss.backward()
            opt_c.step()
            actor_loss = -critic(s[i], actor(s[i])).mean()
            opt_a.zero_grad()
            actor_loss.backward()
            opt_a.step()
            with torch.no_grad():
                torch._foreach_lerp_(target, online, 0.001)
        return updates

    return run


def sb3_update_runner(kind: str, updates: int, batch: int = BATCH,
                      size: int = 51_200) -> Callable[[], int] | None:
    """Stable-Baselines3's DDPG, TD3 or SAC (``kind``) at the paper's sizes (actor 200, 200;
    critic 400, 300), timed as ``model.train(gradient_steps=updates, batch_size=batch)`` on
    a replay buffer filled with ``size`` transitions of the ship environment (random
    actions); None when stable-baselines3 is not installed."""
    try:
        import gymnasium as gym
        import stable_baselines3 as sb3
        from stable_baselines3.common.logger import Logger
    except ImportError:
        return None
    params = ShipParams()
    env = ShipSteeringEnv(num_ships=256, init="random", params=params, seed=0)
    data = env.rollout(size // 256, break_when_any_done=False).reshape(-1)
    obs_dim = data["observation"].shape[-1]

    class Spaces(gym.Env):  # the spaces SB3 builds its networks from; never stepped
        observation_space = gym.spaces.Box(-1e4, 1e4, (obs_dim,), dtype="float32")
        action_space = gym.spaces.Box(-params.max_rate, params.max_rate, (1,),
                                      dtype="float32")

    cls = {"ddpg": sb3.DDPG, "td3": sb3.TD3, "sac": sb3.SAC}[kind]
    model = cls("MlpPolicy", Spaces(), buffer_size=size, learning_starts=0, batch_size=batch,
                policy_kwargs={"net_arch": {"pi": [200, 200], "qf": [400, 300]}},
                device="cpu", seed=0, verbose=0)
    # a logger with no outputs: SB3's configure() would leave an empty SB3-<time> folder in
    # the temp directory on every call
    model.set_logger(Logger(folder=None, output_formats=[]))
    rb = model.replay_buffer
    n = data.numel()
    rb.observations[:n, 0] = data["observation"].numpy()
    rb.next_observations[:n, 0] = data["next", "observation"].numpy()
    rb.actions[:n, 0] = (data["action"] / params.max_rate).numpy()  # SB3 stores [-1, 1]
    rb.rewards[:n, 0] = data["next", "reward"].squeeze(-1).numpy()
    rb.dones[:n, 0] = data["next", "terminated"].squeeze(-1).numpy()
    rb.pos, rb.full = 0, True

    def run() -> int:
        model.train(gradient_steps=updates, batch_size=batch)
        return updates

    return run


# ----------------------------------------------------------------------------- FLOP bound
def _linear_gemms(batch: int, layers: list[tuple[int, int]], forward: bool = True,
                  weight_grad: bool = False, input_grad: tuple[bool, ...] = ()) -> list:
    """The matrix products of a stack of ``nn.Linear`` layers (in, out) at ``batch``:
    ("fwd", B, K, N) for y = x W^T, ("dx", B, N, K) for dx = dy W, ("dw", N, B, K) for
    dW = dy^T x. ``input_grad[i]``: whether layer i's input needs a gradient."""
    out = []
    for i, (k, n) in enumerate(layers):
        if forward:
            out.append(("fwd", batch, k, n))
        if weight_grad:
            out.append(("dw", n, batch, k))
        if i < len(input_grad) and input_grad[i]:
            out.append(("dx", batch, n, k))
    return out


def ddpg_update_gemms(batch: int = BATCH, features: int = 8, actor=(200, 200),
                      critic=(400, 300)) -> list[tuple[str, int, int, int]]:
    """Every matrix product of one DDPG update as TorchRL's ``DDPGLoss`` computes it:
    critic on (s, a), target actor and target critic on s', actor on s, critic on (s, mu(s));
    the backward passes of the value loss (critic weights) and of the actor loss (through
    the critic's inputs, into the actor's weights)."""
    a_layers = [(features, actor[0]), (actor[0], actor[1]), (actor[1], 1)]
    c_layers = [(features, critic[0]), (critic[0] + 1, critic[1]), (critic[1], 1)]
    gemms = []
    gemms += _linear_gemms(batch, c_layers)  # Q(s, a)
    gemms += _linear_gemms(batch, a_layers)  # mu'(s')
    gemms += _linear_gemms(batch, c_layers)  # Q'(s', mu'(s'))
    gemms += _linear_gemms(batch, a_layers)  # mu(s)
    gemms += _linear_gemms(batch, c_layers)  # Q(s, mu(s))
    # value loss backward: critic weights, inputs of layers 2 and 3
    gemms += _linear_gemms(batch, c_layers, False, True, (False, True, True))
    # actor loss backward: through the critic's layers 3 and 2 (detached weights), then the
    # actor's weights and the inputs of its layers 2 and 3
    gemms += _linear_gemms(batch, c_layers, False, False, (False, True, True))
    gemms += _linear_gemms(batch, a_layers, False, True, (False, True, True))
    return gemms


def gemm_op(kind: str, m: int, k: int, n: int,
            generator: torch.Generator | None = None) -> Callable[[], torch.Tensor]:
    """One torch sgemm of the shape and layout the update uses, on operands drawn once:
    ``addmm(b, x, W.t())`` (fwd), ``mm(dy, W)`` (dx), ``mm(dy.t(), x)`` (dw)."""
    g = generator if generator is not None else torch.Generator().manual_seed(0)
    if kind == "fwd":  # x [m, k], W [n, k]
        x, w, b = torch.randn(m, k, generator=g), torch.randn(n, k, generator=g), torch.randn(n)
        return lambda: torch.addmm(b, x, w.t())
    if kind == "dx":  # dy [m, k] @ W [k, n]
        dy, w = torch.randn(m, k, generator=g), torch.randn(k, n, generator=g)
        return lambda: torch.mm(dy, w)
    if kind == "dw":  # dy^T [m, k] (dy [k, m]) @ x [k, n]
        dy, x = torch.randn(k, m, generator=g), torch.randn(k, n, generator=g)
        return lambda: torch.mm(dy.t(), x)
    raise ValueError(f"kind={kind!r} is invalid: expected 'fwd', 'dx' or 'dw'")


def gemm_flops(gemms) -> int:
    """FLOPs of the matrix products ``gemms`` (2 m k n each)."""
    return sum(2 * m * k * n for _, m, k, n in gemms)


def gemm_runner(gemms, updates: int) -> Callable[[], int]:
    """The FLOP bound as a runner: every matrix product of ``gemms``, in order, ``updates``
    times per call, and nothing else. Its rate is the updates/s of an update that did only
    its sgemms, at the speed torch's sgemm has on this machine at that moment; timed
    round-robin beside the updates it bounds, since this machine's speed moves by up to 1.7x
    within seconds (docs/speed.md), and a bound timed apart from them makes their ratio one of
    two moments."""
    generator = torch.Generator().manual_seed(0)
    ops = {gemm: gemm_op(*gemm, generator=generator) for gemm in dict.fromkeys(gemms)}
    sequence = [ops[gemm] for gemm in gemms]

    def run() -> int:
        for _ in range(updates):
            for op in sequence:
                op()
        return updates

    return run


@section("optim")
def optim_section(args: argparse.Namespace) -> None:
    """Optimisation steps per second at the paper's sizes (batch 256): replay sampling,
    loss, backward, Adam and the soft target update; the pipeline's learners, its DDPG as
    run before (eager), plain PyTorch and Stable-Baselines3, round-robin in one process, for
    each thread count; and the FLOP bound of the DDPG update measured on this machine."""
    steps = 50
    print(f"## optim: optimisation steps/s (batch {BATCH}, paper sizes), median of "
          f"{args.repeats} repeats of {steps} steps, round-robin in one process")
    gemms = ddpg_update_gemms()  # the bound's products, run and counted
    runners: dict[str, Callable[[], int] | None] = {
        "DDPG (pipeline)": pipeline_update_runner("ddpg", steps),
        "DDPG (before)": eager_update_runner("ddpg", steps),
        "DDPG (pipeline, prioritised replay)": prioritized_update_runner("ddpg", steps),
        "SB3 DDPG": sb3_update_runner("ddpg", steps),
        "TD3 (pipeline)": pipeline_update_runner("td3", steps),
        "SB3 TD3": sb3_update_runner("td3", steps),
        "NAF (pipeline)": pipeline_update_runner("naf", steps),
        "NAF (NAFLoss)": pipeline_update_runner(
            "naf", steps, overrides=("optimizer.fused=true", "algo.fused_loss=false")),
        "NAF (TorchRL's replay sample)": pipeline_update_runner("naf", steps,
                                                                torchrl_sample=True),
        "SAC (pipeline)": pipeline_update_runner("sac", steps),
        "SAC (TorchRL's SACLoss)": pipeline_update_runner(
            "sac", steps, overrides=("optimizer.fused=true", "algo.fused_loss=false")),
        "SB3 SAC": sb3_update_runner("sac", steps),
        "DDPG (plain PyTorch)": plain_ddpg_runner(steps),
        BOUND: gemm_runner(gemms, steps),
    }
    compile_seconds = {}
    if args.compile:
        _quiet_dynamo()
        for algo in ("ddpg", "naf"):
            run = pipeline_update_runner(algo, steps, {"enabled": True})
            start = time.perf_counter()
            run()  # compiles
            compile_seconds[algo] = time.perf_counter() - start
            runners[f"{algo.upper()} (pipeline, compiled)"] = run
    present = {k: v for k, v in runners.items() if v is not None}
    before = torch.get_num_threads()
    flops = gemm_flops(gemms)
    table: dict[int, dict[str, float]] = {}
    for threads in args.optim_threads:
        torch.set_num_threads(threads)
        table[threads] = median_rates(present, args.repeats)
    torch.set_num_threads(before)
    header = ["", *(f"{t} thread{'s' if t > 1 else ''}" for t in args.optim_threads)]
    rows = []
    for name in runners:
        rows.append([name] + [SB3_MISSING if name not in present else
                              f"{table[t][name]:.0f}" for t in args.optim_threads])
    prioritized = "DDPG (pipeline, prioritised replay)"
    rows.append(["DDPG prioritised / uniform replay"]
                + [f"{table[t][prioritized] / table[t]['DDPG (pipeline)']:.2f}"
                   for t in args.optim_threads])
    for name, base in (("DDPG pipeline / SB3 DDPG", "SB3 DDPG"),
                       ("DDPG pipeline / before", "DDPG (before)"),
                       ("TD3 pipeline / SB3 TD3", "SB3 TD3"),
                       ("NAF pipeline / NAFLoss", "NAF (NAFLoss)"),
                       ("NAF pipeline / TorchRL's replay sample",
                        "NAF (TorchRL's replay sample)"),
                       ("SAC pipeline / SB3 SAC", "SB3 SAC")):
        rows.append([name] + ["-" if base not in present else
                              f"{table[t][name.split()[0] + ' (pipeline)'] / table[t][base]:.2f}"
                              for t in args.optim_threads])
    rows.append([f"sgemm GFLOP/s (the bound's {flops / 1e6:.0f} MFLOP per update)"]
                + [f"{table[t][BOUND] * flops / 1e9:.1f}" for t in args.optim_threads])
    rows.append(["DDPG pipeline / FLOP bound"]
                + [f"{table[t]['DDPG (pipeline)'] / table[t][BOUND]:.0%}"
                   for t in args.optim_threads])
    print_table(header, rows)
    for algo, seconds in compile_seconds.items():
        print(f"\n{algo.upper()} (pipeline, compiled): torch.compile of the update took "
              f"{seconds:.0f} s (first 50 steps, one thread)", end="")
    print("\n\nDDPG, TD3 and SAC (pipeline) compute their losses with one critic pass on the "
          "replay states\n(shiprl.algorithms.fused): fewer FLOPs than the bound's DDPGLoss "
          "update counts.")
    print()


def _train_once(algo: str, threads: int) -> tuple[float, float]:
    """(frames/s, optimisation steps/s) of one short run of the whole graph on ``threads``."""
    import tempfile

    from shiprl.configs import compose_config
    from shiprl.training.trainer import build

    cfg = compose_config([
        f"algo={algo}", "collector.total_frames=6144", "collector.init_random_frames=1024",
        "eval.every_frames=0", "trainer.progress_bar=false", f"threads={threads}",
    ])
    with tempfile.TemporaryDirectory() as run_dir:
        graph = build(cfg, run_dir)  # sets torch's threads to cfg.threads
        start = time.perf_counter()
        graph.trainer.train()
        elapsed = time.perf_counter() - start
    return graph.trainer.collected_frames / elapsed, graph.trainer._optim_count / elapsed


@section("train")
def train_section(args: argparse.Namespace) -> None:
    """End-to-end training throughput: the whole trainer graph (collector, replay, updates,
    soft updates, hooks) on 5120 frames after 1024 warm-up frames, defaults otherwise, for
    each ``--train-threads``: the runs round-robin (every learner at every thread count, then
    again), so that each thread count sees the same machine load."""
    counts, repeats = args.train_threads, min(args.repeats, 3)
    before = torch.get_num_threads()
    print(f"## train: end-to-end training throughput (defaults, threads "
          f"{', '.join(map(str, counts))}), median of {repeats} runs, round-robin")
    algos = ("ddpg", "naf", "td3", "sac")
    rates = {(a, t): [] for a in algos for t in counts}
    for _ in range(repeats):
        for algo in algos:
            for threads in counts:
                rates[algo, threads].append(_train_once(algo, threads))
    torch.set_num_threads(before)
    header, rows = ["algo"], []
    for t in counts:
        header += [f"frames/s, {t} thr.", f"optimisation steps/s, {t} thr."]
    if len(counts) > 1:
        header.append(f"{counts[-1]} / {counts[0]} thr.")
    for algo in algos:
        row, fps = [algo], {}
        for t in counts:
            fps[t] = statistics.median(r[0] for r in rates[algo, t])
            row += [f"{fps[t]:.0f}", f"{statistics.median(r[1] for r in rates[algo, t]):.0f}"]
        if len(counts) > 1:
            row.append(f"{fps[counts[-1]] / fps[counts[0]]:.2f}")
        rows.append(row)
    print_table(header, rows)
    print()


# ----------------------------------------------------------------------------- entry point
def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m shiprl.bench", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--section", action="append", choices=sorted(SECTIONS),
                        help="section(s) to run; repeat the option for several (default: all)")
    parser.add_argument("--sizes", default=",".join(map(str, DEFAULT_SIZES)),
                        type=lambda s: [int(v) for v in s.split(",") if v],
                        help="comma-separated numbers of ships N (default: %(default)s)")
    parser.add_argument("--repeats", type=int, default=5,
                        help="timed repeats per measurement, the median is shown (default 5)")
    parser.add_argument("--optim-threads", default="1,2",
                        type=lambda s: [int(v) for v in s.split(",") if v],
                        help="thread counts compared by the optim section (default: %(default)s)")
    parser.add_argument("--train-threads", default=None,
                        type=lambda s: [int(v) for v in s.split(",") if v],
                        help="thread counts compared by the train section, round-robin "
                             "(default: --threads)")
    parser.add_argument("--compile", action="store_true",
                        help="optim section: also time the torch.compile'd DDPG and NAF "
                             "updates (about a minute of compiling each)")
    parser.add_argument("--threads", type=int, default=1,
                        help="torch.set_num_threads (default 1)")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error(f"--repeats={args.repeats} is invalid: expected >= 1")
    if args.threads < 1:
        parser.error(f"--threads={args.threads} is invalid: expected >= 1")
    if args.train_threads is None:
        args.train_threads = [args.threads]
    if not args.train_threads or min(args.train_threads) < 1:
        parser.error(f"--train-threads={args.train_threads} is invalid: expected integers "
                     ">= 1")
    if not args.sizes or min(args.sizes) < 1:
        parser.error(f"--sizes={args.sizes} is invalid: expected positive integers")
    return args


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    print(f"# shiprl.bench: {describe()}")
    print(f"# torch threads: {torch.get_num_threads()} (--threads), sizes {args.sizes}, "
          f"repeats {args.repeats}")
    print()
    for name in args.section or list(SECTIONS):
        SECTIONS[name](args)

