"""Trainer hooks: episode bookkeeping, greedy evaluation, exploration annealing, loss guards.

Each hook is a :class:`torchrl.trainers.TrainerHookBase` with a ``state_dict``, registered as
a trainer module so that TorchRL's ``Checkpoint`` saves it and a resumed run continues its
metrics files without lost or repeated rows.
"""

from __future__ import annotations

import copy
import csv
import hashlib
import logging
import math
import time
from collections import deque
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.trainers import DefaultOptimizationStepper, Trainer, TrainerHookBase

from shiprl.envs.dynamics import check_action
from shiprl.evaluation.rollout import one_cpu_thread, rollout, summarize
from shiprl.training.compile import CompileOptions, ForeachSoftUpdate, make_update

log = logging.getLogger(__name__)

EPISODE_COLUMNS = ["episode", "frames", "return", "length", "success", "out_of_bounds",
                   "timed_out"]
EVAL_COLUMNS = ["frames", "episodes", "wall_time_s", "success_rate", "out_of_bounds_rate",
                "timeout_rate", "mean_steps_to_gate", "mean_return"]


class CsvTable:
    """An append-only CSV file whose rows can be cut back to a checkpointed count. Every line
    ends in ``\n``, the header's, the rows' and those kept by a cut alike."""

    def __init__(self, path: Path, columns: list[str]):
        self.path, self.columns = Path(path), columns

    def append(self, rows: list[list]) -> None:
        """Append rows, writing the header first if the file is new (so a run that never
        starts leaves no file behind)."""
        if not self.path.exists():
            self.path.write_text(",".join(self.columns) + "\n")
        if rows:
            with self.path.open("a", newline="") as f:
                csv.writer(f, lineterminator="\n").writerows(rows)

    def truncate(self, n_rows: int) -> None:
        if not self.path.exists():
            self.append([])
        lines = self.path.read_text().splitlines(keepends=True)
        self.path.write_text("".join(lines[: n_rows + 1]))

    def last_row(self) -> dict | None:
        """The last row, by column name (None: no row)."""
        if not self.path.exists():
            return None
        with self.path.open(newline="") as f:
            rows = list(csv.DictReader(f))
        return rows[-1] if rows else None


class EpisodeRecorder(TrainerHookBase):
    """Turns collected batches into per-episode rows (``episodes.csv``), logger scalars, the
    progress-bar summary, and the subsampled paths of all training episodes
    (``train_trajectories.npz``: ``xy`` [M, 2] and ``offsets`` [E + 1])."""

    def __init__(self, run_dir: Path, stride: int = 10, window: int = 100):
        self.table = CsvTable(Path(run_dir) / "episodes.csv", EPISODE_COLUMNS)
        self.trajectory_file = Path(run_dir) / "train_trajectories.npz"
        self.stride = stride
        self.episodes = 0
        self.recent_success: deque[float] = deque(maxlen=window)
        self.recent_return: deque[float] = deque(maxlen=window)
        self.paths: list[np.ndarray] = []
        self._pending: dict[int, list[np.ndarray]] = {}
        self.trainer: Trainer | None = None

    def register(self, trainer: Trainer, name: str = "episode_recorder") -> None:
        self.trainer = trainer
        trainer.register_op("batch_process", self)
        trainer.register_module(name, self)

    def __call__(self, batch: TensorDictBase) -> TensorDictBase:
        time_dim = batch.ndim - 1
        flat = batch.reshape(-1, batch.shape[time_dim])  # [ships, T]
        obs = flat["observation"][..., :2].cpu().numpy()
        steps = flat["step_count"].squeeze(-1).cpu().numpy()
        nxt = flat["next"]
        done = nxt["done"].squeeze(-1).cpu().numpy()
        frames = (self.trainer.collected_frames if self.trainer else 0) + batch.numel()
        rows = []
        for ship in range(flat.shape[0]):
            keep = steps[ship] % self.stride == 0
            start = 0
            for t in np.nonzero(done[ship])[0]:
                piece = obs[ship, start : t + 1][keep[start : t + 1]]
                final = nxt["observation"][ship, t, :2].cpu().numpy()[None]
                path = np.concatenate([*self._pending.pop(ship, []), piece, final])
                self.paths.append(path.astype(np.float32))
                success = bool(nxt["success"][ship, t])
                out = bool(nxt["out_of_bounds"][ship, t])
                ret = float(nxt["episode_reward"][ship, t])
                length = int(nxt["step_count"][ship, t])
                rows.append([self.episodes, frames, ret, length, int(success), int(out),
                             int(not (success or out))])
                self.recent_success.append(float(success))
                self.recent_return.append(ret)
                self.episodes += 1
                start = t + 1
            rest = obs[ship, start:][keep[start:]]
            if len(rest):
                self._pending.setdefault(ship, []).append(rest)
        self.table.append(rows)
        if rows and self.trainer is not None:
            self.trainer._log(
                log_pbar=True,
                episodes=self.episodes,
                success=float(np.mean(self.recent_success)),
                episode_return=float(np.mean(self.recent_return)),
            )
        return batch

    def save_trajectories(self) -> None:
        lengths = [len(p) for p in self.paths]
        offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
        xy = np.concatenate(self.paths) if self.paths else np.zeros((0, 2), np.float32)
        np.savez_compressed(self.trajectory_file, xy=xy.astype(np.float32), offsets=offsets)

    def state_dict(self) -> dict:
        lengths = torch.tensor([len(p) for p in self.paths], dtype=torch.int64)
        xy = torch.from_numpy(np.concatenate(self.paths)) if self.paths else torch.zeros(0, 2)
        pending = {str(ship): torch.from_numpy(np.concatenate(parts))
                   for ship, parts in self._pending.items() if parts}
        return {
            "episodes": self.episodes,
            "pending": pending,  # paths of the episodes in flight, by ship
            "recent_success": torch.tensor(list(self.recent_success)),
            "recent_return": torch.tensor(list(self.recent_return)),
            "path_lengths": lengths,
            "path_xy": xy,
        }

    def load_state_dict(self, state: dict) -> None:
        self.episodes = int(state["episodes"])
        self.recent_success.extend(state["recent_success"].tolist())
        self.recent_return.extend(state["recent_return"].tolist())
        # .cpu(): a checkpoint loaded with map_location=cuda holds these on the GPU
        xy = state["path_xy"].cpu().numpy()
        bounds = np.concatenate([[0], np.cumsum(state["path_lengths"].cpu().numpy())])
        self.paths = [xy[a:b] for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        self._pending = {int(ship): [path.cpu().numpy()]
                         for ship, path in state.get("pending", {}).items()}
        self.table.truncate(self.episodes)


def _better(summary: dict, best: dict | None) -> bool:
    """Higher validation success wins; at equal success, fewer mean steps to the gate."""
    if best is None:
        return True
    if summary["success_rate"] != best["success_rate"]:
        return summary["success_rate"] > best["success_rate"]

    def steps(s: dict) -> float:
        value = s["mean_steps_to_gate"]
        return math.inf if value is None or math.isnan(value) else value

    return steps(summary) < steps(best)


class GreedyEvaluator(TrainerHookBase):
    """Validation and model selection.

    Every ``every_frames`` frames, roll the noise-free policy from the validation starts (their
    own seed, never the test starts of ``summary.json``); rows go to ``evaluations.csv`` and
    the logger. The evaluator keeps:

    - ``best``: the best evaluation so far (validation success, ties broken by mean steps to
      the gate) and ``best_state``, the greedy policy's weights then; both are checkpointed, so
      a resumed run selects exactly as an uninterrupted one;
    - ``first_target``: the first evaluation reaching ``target`` success (episodes, frames and
      wall time it took);
    - early stopping: when ``stop_at`` success is reached, or ``patience`` evaluations passed
      without a better one once the best has reached ``patience_from`` success, it asks the
      trainer to stop and records ``stop_reason``. The floor keeps a run that has not learned
      yet from being stopped: before learning, validations of a few per cent rank by noise.

    With a ``worker`` (:class:`shiprl.training.background.RolloutWorker`, ``eval.background``)
    the rollout of the validation at frame F runs in that process while training goes on,
    and its result is taken, recorded and acted on (selection, early stop) once
    ``lag_frames`` more frames were trained, or earlier when the next validation or the end
    of training comes first: points fixed by the frames, so a run is the same every time and
    its rows are those of validating in-process (wall times aside); an early stop comes
    ``lag_frames`` later. The request in flight is checkpointed with the weights it rolls,
    and a resumed run sends it again.
    """

    def __init__(self, policy, starts: torch.Tensor, params, reward, run_dir: Path,
                 every_frames: int, recorder: EpisodeRecorder, clock: RunClock,
                 target: float = 0.97, stop_at: float | None = None,
                 patience: int | None = None, patience_from: float | None = None,
                 seed: int = 0, device="cpu",
                 lag_frames: int = 0, save_policy=None):
        self.policy, self.starts, self.params, self.reward = policy, starts, params, reward
        # called with (weights, frames) for every validated policy (eval.save_policies)
        self.save_policy = save_policy
        self.lag_frames = lag_frames
        self.worker = None  # set by start_worker (eval.background)
        # the validation whose rollout runs in the worker: frames, episodes, due, weights
        self.pending: dict | None = None
        # work for the worker between validations (when_idle) and its result
        self._idle_call: tuple | None = None
        self._idle_running = False
        self.idle_result = None
        self.seed = seed  # what the validation episodes draw (random courses)
        self.device = device  # where the validation ships sail (the policy's device)
        self.every_frames = every_frames
        self.recorder, self.clock = recorder, clock
        self.target, self.stop_at, self.patience = target, stop_at, patience
        self.patience_from = patience_from
        self.table = CsvTable(Path(run_dir) / "evaluations.csv", EVAL_COLUMNS)
        self.rows = 0
        self.last_frames = 0
        self.first_target: dict = {"episode": None, "frames": None, "wall_time_s": None}
        self.best: dict | None = None
        self.best_state: dict | None = None
        self.since_best = 0
        self.stop_reason: str | None = None
        self._stop_lifted = False  # a checkpoint's early stop lifted by the resumed rules
        self.trainer: Trainer | None = None

    def register(self, trainer: Trainer, name: str = "greedy_evaluator") -> None:
        self.trainer = trainer
        trainer.register_op("post_steps_log", self)
        trainer.register_module(name, self)

    def __call__(self, batch=None) -> None:
        frames = self.trainer.collected_frames
        due = self.every_frames and frames - self.last_frames >= self.every_frames
        if self.pending is not None and (frames >= self.pending["due"] or due):
            self.take_pending()
        if due and self.stop_reason is None:
            if self.worker is not None:
                self._submit(frames)
            else:
                self.evaluate(frames)
        if self.stop_reason is not None:
            self.trainer.request_stop(self.stop_reason)
        self._start_idle()

    # ------------------------------------------------------------ background validation
    def start_worker(self, lend_core: bool = False) -> None:
        """Validate in a :class:`~shiprl.training.background.RolloutWorker` from now on (and
        send it the request a resumed checkpoint holds). It rolls on one thread, as the
        in-process validation does (``one_cpu_thread``), so the rows are the same either way.

        ``lend_core``: this process's torch threads take every core (``threads=auto`` alone),
        so while the process starts and while a validation (or the :meth:`when_idle` work) is
        in flight, training runs on one thread fewer (the worker's ``lend_core``). Requests
        are sent and taken at points fixed by the frames, so a run switches at the same
        batches every time."""
        from shiprl.training.background import RolloutWorker

        if self.worker is None:
            self.worker = RolloutWorker(self.policy, self.params, self.reward, self.device,
                                        threads=1, lend_core=lend_core)
        if self.pending is not None and not self.worker.busy:
            self.worker.submit(self.pending["state"], self.starts, self.seed)

    def when_idle(self, function, *args) -> None:
        """Have the worker run ``function(*args)`` (a module-level function) once, when it
        first has nothing to do after a validation was recorded: between two validations it
        waits for seconds. Its result is :meth:`finish_idle`'s. Without a worker, nothing
        runs."""
        self._idle_call = (function, args)

    def _start_idle(self) -> None:
        # only while no validation is in flight, so that a result taken for a validation is
        # always its rollout's; after the first row, so that it never delays the first one
        if (self._idle_call is None or self.worker is None or self.worker.busy
                or self.pending is not None or self.rows == 0):
            return
        function, args = self._idle_call
        self._idle_call = None
        self.worker.submit_call(function, *args)
        self._idle_running = True

    def finish_idle(self):
        """The result of the :meth:`when_idle` call, waiting for it if it runs (None if it
        never started)."""
        if self._idle_running:
            self._idle_running = False
            self.idle_result = self.worker.result()
        return self.idle_result

    def close_worker(self) -> None:
        if self.worker is not None:
            self.worker.close()
            self.worker = None

    def _submit(self, frames: int) -> None:
        self.finish_idle()  # the worker's idle work, if any, is done first
        self.last_frames = frames
        state = {k: v.detach().clone() for k, v in self.policy.state_dict().items()}
        self.pending = {"frames": frames, "episodes": self.recorder.episodes,
                        "due": frames + self.lag_frames, "state": state}
        self.worker.submit(state, self.starts, self.seed)

    def take_pending(self) -> None:
        """Record the validation in flight (waiting for its rollout), if there is one; without
        a worker (a resume with ``eval.background=false``) it is rolled here."""
        pending = self.pending
        if pending is None:
            return
        if self.worker is not None and self.worker.busy:
            result = self.worker.result()
        else:
            policy = copy.deepcopy(self.policy)
            policy.load_state_dict(pending["state"])
            with one_cpu_thread():
                result = rollout(policy, self.starts, self.params, self.reward, seed=self.seed,
                                 device=self.device)
        self.pending = None
        self._record(pending["frames"], pending["episodes"], summarize(result),
                     pending["state"])

    # ------------------------------------------------------------ validation
    def evaluate(self, frames: int) -> dict:
        """Validate the policy now, in this process, and record it."""
        self.take_pending()
        self.last_frames = frames
        with one_cpu_thread():
            summary = summarize(rollout(self.policy, self.starts, self.params, self.reward,
                                        seed=self.seed, device=self.device))
        self._record(frames, self.recorder.episodes, summary, None)
        return summary

    def _record(self, frames: int, episodes: int, summary: dict, state: dict | None) -> None:
        """One validation's row, selection and early stop (and the policy's file, with
        ``save_policy``); ``state``: the weights it rolled (None: the policy's own, now)."""
        wall = self.clock.elapsed()
        self.table.append([[frames, episodes, wall] + [summary[k] for k in EVAL_COLUMNS[3:]]])
        self.rows += 1
        if state is None:
            state = {k: v.detach().clone() for k, v in self.policy.state_dict().items()}
        if self.save_policy is not None:
            self.save_policy(state, frames)
        success = summary["success_rate"]
        if success >= self.target and self.first_target["frames"] is None:
            self.first_target = {"episode": episodes, "frames": frames, "wall_time_s": wall}
        if _better(summary, self.best):
            self.best = {"evaluation": self.rows, "frames": frames, "episode": episodes,
                         "wall_time_s": wall, "success_rate": success,
                         "mean_steps_to_gate": summary["mean_steps_to_gate"]}
            self.best_state = state
            self.since_best = 0
        else:
            self.since_best += 1
        reason = self._stop_rule(success, frames)
        if reason is not None:
            self.stop_reason = reason
        if self.trainer is not None:
            self.trainer._log(**{f"eval/{k}": summary[k] for k in EVAL_COLUMNS[3:]
                                 if not math.isnan(summary[k])})
            self.trainer._log(log_pbar=True, eval_success=success)

    def _stop_rule(self, success: float, frames: int) -> str | None:
        """Why training stops after a validation of ``success`` at ``frames`` (None: it
        goes on), by this evaluator's target and patience."""
        if self.stop_at is not None and success >= self.stop_at:
            return (f"validation success {success:.3f} reached the target "
                    f"{self.stop_at} at {frames} frames")
        if (self.patience is not None and self.since_best >= self.patience
                and (self.patience_from is None
                     or self.best["success_rate"] >= self.patience_from)):
            return (f"no better validation success for {self.since_best} "
                    f"evaluations at {frames} frames")
        return None

    def state_dict(self) -> dict:
        return {"rows": self.rows, "last_frames": self.last_frames,
                "first_target": dict(self.first_target), "best": self.best,
                "best_state": self.best_state, "since_best": self.since_best,
                "stop_reason": self.stop_reason, "pending": self.pending}

    def load_state_dict(self, state: dict) -> None:
        """Restore the evaluator of a checkpoint. An early stop is judged again by this
        evaluator's rules: stopping changes nothing before it, so a run stopped on its
        target or patience and resumed with a higher target or a longer patience goes on as
        a run with those settings from the start would have (and stays stopped under the
        same ones). The validation the stop judged is the last row of ``evaluations.csv``
        the checkpoint covers."""
        self.rows, self.last_frames = int(state["rows"]), int(state["last_frames"])
        self.first_target = dict(state["first_target"])
        self.best, self.best_state = state["best"], state["best_state"]
        self.since_best, self.stop_reason = int(state["since_best"]), state["stop_reason"]
        self.pending = state.get("pending")  # a checkpoint of before eval.background: none
        self.table.truncate(self.rows)
        last = self.table.last_row() if self.stop_reason is not None else None
        if last is not None:
            self.stop_reason = self._stop_rule(float(last["success_rate"]), int(last["frames"]))
            self._stop_lifted = self.stop_reason is None

    def validate_if_due(self) -> None:
        """Once, as a resumed run whose early stop was lifted starts: validate now if a
        validation is due at the checkpoint's frames. A background result taken at a due
        validation stops the run before that validation is sent, so the run with the
        resumed settings from the start would have sent it there."""
        if self._stop_lifted:
            self._stop_lifted = False
            self()


class StatelessHook(TrainerHookBase):
    """A hook with nothing to checkpoint."""

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state: dict) -> None:
        pass


class ActionCheck(StatelessHook):
    """The environment's non-finite action check, once per collected batch instead of once
    per step (one host synchronisation per batch; the training environment is built with
    ``check_actions=False``). Register it first: a batch with a NaN or Inf action is refused
    before any other hook, the replay buffer included, sees it."""

    def __init__(self, params):
        self.params = params

    def register(self, trainer: Trainer, name: str = "action_check") -> None:
        trainer.register_op("batch_process", self)

    def __call__(self, batch: TensorDictBase) -> TensorDictBase:
        check_action(batch.get("action"), self.params)
        return batch


class ExplorationAnnealer(StatelessHook):
    """Advances an exploration module's noise schedule (TorchRL's OU or additive Gaussian
    module, ``step(frames)``) by the frames of each collected batch and logs its noise
    multiplier.

    The frames are the batch's ``numel()`` (ships x steps), as TorchRL's own training scripts
    count them. The collector's ``frames_per_batch`` attribute is not: TorchRL stores the
    steps per environment there (``frames_per_batch // num_ships``)."""

    def __init__(self, module):
        self.module = module
        self.frames = 0

    def register(self, trainer: Trainer, name: str = "exploration_annealer") -> None:
        self.trainer = trainer
        trainer.register_op("batch_process", self.count)
        trainer.register_op("post_steps", self)

    def count(self, batch: TensorDictBase) -> TensorDictBase:
        self.frames = batch.numel()
        return batch

    def __call__(self) -> None:
        self.module.step(self.frames)
        scale = getattr(self.module, "eps", None)  # OU: eps; additive Gaussian: sigma
        self.trainer._log(exploration_eps=float(scale if scale is not None
                                                else self.module.sigma))


LR_SCHEDULES = ("constant", "linear")


class LearningRateSchedule(StatelessHook):
    """Stable-Baselines3's linear learning-rate schedule, on frames: before each batch's
    optimisation steps every parameter group's rate is set to its configured value times
    ``1 - (1 - end_fraction) * min(1, frames / total_frames)``, ``frames`` the frames
    collected so far (this batch's included). So the rates fall from the configured ones to
    ``end_fraction`` of them at ``collector.total_frames``.

    It keeps no state: the rates follow from the frames, which the checkpoint holds, so a
    resumed run sets the rates an uninterrupted one did (a resume that raises
    ``collector.total_frames`` stretches the rest of the schedule, as SB3's does)."""

    def __init__(self, optimizer: torch.optim.Optimizer, total_frames: int,
                 end_fraction: float):
        self.optimizer = optimizer
        self.initial = [group["lr"] for group in optimizer.param_groups]
        self.total_frames, self.end_fraction = int(total_frames), float(end_fraction)

    def register(self, trainer: Trainer, name: str = "lr_schedule") -> None:
        self.trainer = trainer
        trainer.register_op("pre_optim_steps", self)

    def factor(self, frames: int) -> float:
        """The rates' multiplier after ``frames`` collected frames."""
        return 1.0 - (1.0 - self.end_fraction) * min(1.0, frames / self.total_frames)

    def __call__(self) -> None:
        factor = self.factor(self.trainer.collected_frames)
        for group, lr in zip(self.optimizer.param_groups, self.initial, strict=True):
            group["lr"] = lr * factor
        self.trainer._log(lr_factor=factor)


class PolicyAverage(TrainerHookBase):
    """An exponential moving average of the greedy policy's weights, updated after every
    optimisation step: ``average = decay * average + (1 - decay) * weights``
    (:class:`torch.optim.swa_utils.AveragedModel` with its EMA rule; the first update copies
    the weights). With ``trainer.policy_average`` set, the average, not the online policy, is
    what the periodic validation rolls, the selection keeps and ``policy.pt`` and
    ``policy_last.pt`` export; the collector still explores with the online policy, and the
    loss never reads the average.

    Why: an off-policy learner's greedy policy moves with every update, and a validation
    every few thousand updates samples it wherever the last steps left it (DDPG's and SAC's
    late collapses, README "Results"). Averaging the weights over the last ``1 / (1 - decay)``
    updates is Polyak averaging of the iterates, the smoothing the target networks already
    apply to the learner's own targets. The average is checkpointed, so a resumed run
    validates the same policies as an uninterrupted one."""

    def __init__(self, policy: torch.nn.Module, decay: float):
        from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

        self.policy = policy
        self.averaged = AveragedModel(policy, multi_avg_fn=get_ema_multi_avg_fn(float(decay)))
        self.averaged.requires_grad_(False)

    @property
    def module(self) -> torch.nn.Module:
        """The averaged policy, a module of the policy's own class (what is validated)."""
        return self.averaged.module

    def register(self, trainer: Trainer, name: str = "policy_average") -> None:
        trainer.register_op("post_optim", self)
        trainer.register_module(name, self)

    @torch.no_grad()
    def __call__(self) -> None:
        self.averaged.update_parameters(self.policy)

    def state_dict(self) -> dict:
        return {k: v.detach().clone() for k, v in self.averaged.state_dict().items()}

    def load_state_dict(self, state: dict) -> None:
        self.averaged.load_state_dict(state)


class RunClock(TrainerHookBase):
    """Wall time of the run, accumulated across resumes."""

    def __init__(self):
        self.previous = 0.0
        self.started = time.perf_counter()

    def elapsed(self) -> float:
        return self.previous + time.perf_counter() - self.started

    def register(self, trainer: Trainer, name: str = "run_clock") -> None:
        trainer.register_module(name, self)

    def state_dict(self) -> dict:
        return {"elapsed": self.elapsed()}

    def load_state_dict(self, state: dict) -> None:
        self.previous = float(state["elapsed"])
        self.started = time.perf_counter()


class RandomStreams(TrainerHookBase):
    """Every random stream of a run, and the episodes in flight, for checkpoints.

    Holds torch's global generator (network noise, TD3's smoothing, SAC's sampling, the
    exploration noise, the replay sampler), each environment's start-state generator, and the
    collector's carried tensordict (the ships' states, step counts, returns and the OU noise
    of the episodes in flight). Loading them makes a resumed run continue exactly as the
    uninterrupted one would on the CPU. Register it after the collector, so that it is
    restored after the collector's own state.
    """

    def __init__(self, collector, generators):
        """``generators``: a callable giving the environments' generators (a SerialEnv
        builds its environments lazily)."""
        self.collector, self.generators = collector, generators

    def register(self, trainer: Trainer, name: str = "random_streams") -> None:
        trainer.register_module(name, self)

    def state_dict(self) -> dict:
        cuda = torch.cuda.get_rng_state_all() if torch.cuda.is_initialized() else []
        return {
            "torch": torch.get_rng_state(),
            "cuda": cuda,  # the CUDA generators' states, when the run uses CUDA
            "envs": [g.get_state() for g in self.generators()],
            "carrier": self.collector._carrier.to_dict(),
            "carrier_batch": list(self.collector._carrier.batch_size),
        }

    def load_state_dict(self, state: dict) -> None:
        # torch takes generator states as CPU byte tensors only, and a checkpoint loaded
        # with map_location=cuda holds them on the GPU
        torch.set_rng_state(state["torch"].cpu())
        cuda = state.get("cuda") or []
        if cuda and torch.cuda.is_available() and len(cuda) == torch.cuda.device_count():
            torch.cuda.set_rng_state_all([s.cpu() for s in cuda])
        generators = self.generators()
        reseeded = [restore_generator(generator, saved.cpu())
                    for generator, saved in zip(generators, state["envs"], strict=True)]
        if any(reseeded):
            log.warning(
                "the environments' start-state generators were saved on another kind of "
                "device (%s here): their streams restart from seeds derived from the saved "
                "states, so this resume draws other training starts than an uninterrupted "
                "run would", generators[0].device)
        self.collector._carrier = TensorDict.from_dict(
            state["carrier"], batch_size=list(state["carrier_batch"]))


def restore_generator(generator: torch.Generator, saved: torch.Tensor) -> bool:
    """Give ``generator`` its saved state; returns whether it had to be reseeded instead.

    A CUDA generator's state (Philox: seed and offset, 16 bytes) and a CPU one's (Mersenne
    Twister, 5056 bytes) cannot be loaded into each other, which is what a run trained on a
    GPU and resumed on the CPU (or the reverse) asks. Such a generator is seeded from a hash
    of the saved state instead: not the uninterrupted run's stream, but the same stream each
    time that checkpoint is resumed on that kind of device.
    """
    if saved.numel() == generator.get_state().numel():
        generator.set_state(saved)
        return False
    digest = hashlib.sha256(saved.numpy().tobytes()).digest()
    generator.manual_seed(int.from_bytes(digest[:8], "little") >> 1)
    return True


class NonFiniteLossError(FloatingPointError):
    """A loss or gradient norm became NaN or Inf."""


class GuardedOptimizationStepper(DefaultOptimizationStepper):
    """TorchRL's default stepper, refusing to apply a step whose loss is NaN or Inf.

    The algorithm computes the losses and says which of them this step back-propagates
    (TD3's delayed actor). Every term is still returned, for the trainer's per-batch means:
    a term whose work the step left out (TD3's actor on a critic-only step) takes its value
    from the batch's latest step that computed it, and the first step of each collected
    batch computes every term, so the log does not depend on where a run was resumed.
    The step runs as :class:`shiprl.training.compile.UpdateStep` (built at the first step, over the
    trainer's optimiser): losses, backward, gradient norm (clipped with the trainer's
    ``clip_norm``), one host check of the loss and the norm, the optimiser step, and, when a
    ``target_update`` (TorchRL ``SoftUpdate``) is given, the soft update the algorithm asks
    for, as one foreach operation (register no :class:`TargetUpdater` then). The callables
    of ``after_step`` then get the replay batch (prioritised replay stores its priorities;
    TorchRL's trainer runs its ``post_loss`` ops only without a stepper).
    ``compile_cfg``: the ``compile`` options (:class:`shiprl.training.compile.CompileOptions`).
    """

    def __init__(self, algorithm, target_update=None, compile_cfg=None):
        super().__init__()
        self.algorithm, self.target_update = algorithm, target_update
        self.after_step: list = []  # batch -> None after each applied step (priority updates)
        self.options = CompileOptions.from_config(compile_cfg)
        self._update = None
        self._optimizer = None
        self._latest = None  # this batch's latest losses (the values of terms left out)
        self._latest_batch = None  # the trainer's collected_frames at that step (None: none yet)

    def update_step(self, trainer: Trainer):
        """The :class:`shiprl.training.compile.UpdateStep` over ``trainer.optimizer``."""
        if self._update is None or self._optimizer is not trainer.optimizer:
            clip = trainer.clip_norm if trainer.clip_grad_norm else None
            self._update = make_update(self.algorithm, trainer.optimizer, self.target_update,
                                       self.options, clip_norm=clip)
            self._optimizer = trainer.optimizer
        return self._update

    def step(self, trainer: Trainer, sub_batch: TensorDictBase) -> TensorDictBase:
        batch = trainer.collected_frames
        first = self._latest_batch != batch  # also the run's (or resume's) first step
        losses = self.update_step(trainer).step(sub_batch, trainer._optim_count,
                                                f"(frame {batch})", every_term=first)
        if not first:  # the terms this step left out: their latest values in this batch
            losses.update(self._latest.exclude(*losses.keys()))
        # a copy: the trainer averages a batch's later steps into its first step's TensorDict
        self._latest, self._latest_batch = losses.copy(), batch
        for hook in self.after_step:  # the replay batch, with what the loss wrote into it
            hook(sub_batch)
        return losses


class TargetUpdater(StatelessHook):
    """The soft target update after each optimisation step the algorithm asks it for
    (TorchRL's ``TargetNetUpdaterHook.register`` would attach it once per batch), as one
    ``torch._foreach_lerp_`` over the targets
    (:class:`shiprl.training.compile.ForeachSoftUpdate`)."""

    def __init__(self, updater, algorithm):
        self.updater, self.algorithm = updater, algorithm
        self.foreach = None  # gathered at the first step, after any checkpoint was loaded

    def register(self, trainer: Trainer, name: str = "target_updater") -> None:
        self.trainer = trainer
        trainer.register_op("post_optim", self)

    def __call__(self) -> None:
        if self.algorithm.updates_targets(self.trainer._optim_count):
            if self.foreach is None:
                self.foreach = ForeachSoftUpdate(self.updater)
            self.foreach.step()
