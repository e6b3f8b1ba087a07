"""Rollouts in a second process, so that validation runs on a spare core while training goes on.

A validation rolls the greedy policy from 500 starts for up to thousands of steps: seconds of
work every ``eval.every_frames`` frames, during which the training process would otherwise
wait. :class:`RolloutWorker` runs those rollouts in a child process (``spawn``: no thread
pool is forked) on the run's device (an exported policy under test on the CPU, where the
training process tests policy.pt) and on one thread, as the training process rolls them
(``shiprl.evaluation.rollout.one_cpu_thread``), so that its results are those of the same
rollout in the training process bit for bit. The child keeps a copy of the greedy
policy; each request sends the weights to roll (or the path of an exported ``policy.pt``)
and gets the :class:`~shiprl.evaluation.rollout.RolloutResult` back.

One request is in flight at a time; :meth:`RolloutWorker.result` waits for it. A request that
fails in the child raises :class:`BackgroundRolloutError` in the parent with the child's
traceback; a child that died (killed, out of memory) raises it with its exit code.
"""

from __future__ import annotations

import contextlib
import copy
import multiprocessing
import signal
import sys
import traceback
from pathlib import Path

import numpy as np
import torch

__all__ = ["BackgroundRolloutError", "RolloutWorker"]

POLL_SECONDS = 0.5  # how often a wait for a result checks that the child is still alive


class BackgroundRolloutError(RuntimeError):
    """A rollout of the background process failed, or the process is gone."""


@contextlib.contextmanager
def _clean_spawn():
    """Start a ``spawn`` child that runs nothing of the parent but what it is sent.

    - ``spawn`` imports the parent's ``__main__`` (by name, or from its file) in the child
      before the child runs anything. That re-runs a user's script that calls ``run(cfg)``
      without an ``if __name__ == "__main__"`` guard, and costs ``python -m shiprl`` Hydra's
      imports. The child needs nothing from it: what it receives are shiprl's objects.
    - The child also sets the parent's global start method, which fails for one only the
      parent knows: a job of Hydra's joblib launcher runs in a loky worker, whose method is
      "loky". For the start, the global method is spawn's."""
    main = sys.modules.get("__main__")
    saved = {name: main.__dict__[name] for name in ("__spec__", "__file__")
             if main is not None and name in main.__dict__}
    default = multiprocessing.context._default_context
    method = default._actual_context
    try:
        for name in saved:
            if name == "__spec__":
                main.__spec__ = None
            else:
                del main.__dict__[name]
        default._actual_context = default.get_context("spawn")
        yield
    finally:
        default._actual_context = method
        for name, value in saved.items():
            setattr(main, name, value)


def _to_numpy(state: dict) -> dict:
    return {k: v.detach().cpu().numpy() for k, v in state.items()}


def _serve(conn, policy, params, reward, device: str, threads: int) -> None:
    """The child: answer ``("rollout", weights or path, starts, seed)`` and
    ``("call", function, args, kwargs)`` requests until ``None`` (or the parent is gone).

    Ctrl-C and SIGTERM reach the whole process group; the parent stops training cleanly on
    them (``Trainer.stop_on_signal``) and still needs this process's answers, so it ignores
    both and leaves when the parent says so or closes the pipe."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    torch.set_num_threads(threads)
    from shiprl.evaluation.rollout import rollout

    device = torch.device(device)
    policy = policy.to(device).eval()
    while True:
        try:
            request = conn.recv()
        except EOFError:  # the parent is gone
            break
        if request is None:
            break
        try:
            if request[0] == "call":
                _, function, args, kwargs = request
                reply = ("ok", function(*args, **kwargs))
            else:
                _, source, starts, seed = request
                if isinstance(source, str):
                    # an exported policy under test: rolled on the CPU, as the training
                    # process tests policy.pt, so that both see the same random courses
                    controller, where = torch.jit.load(source, map_location="cpu"), "cpu"
                else:
                    policy.load_state_dict({k: torch.from_numpy(v) for k, v in source.items()})
                    controller, where = policy, device
                reply = ("ok", rollout(controller, torch.from_numpy(starts), params, reward,
                                       seed=seed, device=where))
        except Exception:  # sent to the parent, which raises it
            reply = ("error", traceback.format_exc())
        conn.send(reply)
    conn.close()


class RolloutWorker:
    """A child process rolling ``policy`` (a copy; only its weights change per request) with
    ``params`` and ``reward`` on ``device``, ``threads`` torch threads.

    ``lend_core``: this process's torch threads take every core (``threads=auto`` alone), so
    it runs on one thread fewer while the child works: from the child's start to the first
    result taken, and from each request's sending to the taking of its result. A caller
    that sends and takes at points fixed by its own progress (the frames) switches at the
    same points every time."""

    def __init__(self, policy: torch.nn.Module, params, reward, device="cpu", threads: int = 1,
                 lend_core: bool = False):
        # this process's torch threads, and those while the child works (lend_core)
        self.own_threads = torch.get_num_threads()
        self.lent_threads = max(1, self.own_threads - 1) if lend_core else self.own_threads
        context = multiprocessing.get_context("spawn")
        self._conn, child = context.Pipe()
        self._process = context.Process(
            target=_serve, name="shiprl-rollouts", daemon=True,
            args=(child, copy.deepcopy(policy).to("cpu"), params, reward, str(device),
                  int(threads)),
        )
        with _clean_spawn():
            self._process.start()
        child.close()
        self._busy = False
        torch.set_num_threads(self.lent_threads)  # while it starts: until a first result

    @property
    def busy(self) -> bool:
        """Whether a request is in flight (its result not yet taken)."""
        return self._busy

    def submit(self, source, starts: torch.Tensor, seed: int) -> None:
        """Start one rollout: ``source`` is the policy's ``state_dict`` or the path of an
        exported policy; ``starts`` and ``seed`` as :func:`shiprl.evaluation.rollout.rollout`
        takes them."""
        payload = str(source) if isinstance(source, str | Path) else _to_numpy(source)
        self._send(("rollout", payload, np.ascontiguousarray(starts.detach().cpu().numpy()),
                    int(seed)))

    def submit_call(self, function, *args, **kwargs) -> None:
        """Start ``function(*args, **kwargs)`` there (a module-level function; the arguments
        and the result pickled), e.g. a figure drawn while this process draws the others."""
        self._send(("call", function, args, kwargs))

    def _send(self, request) -> None:
        if self._busy:
            raise RuntimeError("a background request is already in flight: take its result "
                               "first")
        try:
            self._conn.send(request)
        except OSError as err:  # the child is gone: its end of the pipe is closed
            raise self._gone() from err
        self._busy = True
        torch.set_num_threads(self.lent_threads)

    def _gone(self) -> BackgroundRolloutError:
        self._process.join(timeout=1)
        code = self._process.exitcode
        why = (f"killed by signal {-code}" if code is not None and code < 0
               else "its error, if any, is printed above")
        return BackgroundRolloutError(
            f"the background rollout process is gone (exit code {code}: {why}); "
            "eval.background=false validates in the training process")

    def result(self):
        """Wait for the request in flight and return its result (a rollout's
        ``RolloutResult``)."""
        if not self._busy:
            raise RuntimeError("no background rollout in flight")
        try:
            while not self._conn.poll(POLL_SECONDS):
                if not self._process.is_alive():
                    raise self._gone()
            status, value = self._conn.recv()
        except (EOFError, OSError):  # the child died while the parent waited
            raise self._gone() from None
        finally:
            self._busy = False
            torch.set_num_threads(self.own_threads)
        if status != "ok":
            raise BackgroundRolloutError(f"the background request failed:\n{value}")
        return value

    def close(self) -> None:
        """Stop the child (waiting for nothing in flight); this process has its own threads
        back."""
        torch.set_num_threads(self.own_threads)
        if self._process.is_alive():
            try:
                self._conn.send(None)
            except OSError:
                pass
            self._process.join(timeout=5)
            if self._process.is_alive():  # busy with a long request; it ignores SIGTERM
                self._process.kill()
                self._process.join(timeout=5)
        self._conn.close()
        self._busy = False
