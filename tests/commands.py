"""Run ``python -m MODULE ARGS`` for a test without paying Python's and torch's start-up each time.

A command-line test needs what a user gets: a fresh process with its own argv, working
directory, environment, stdout, stderr and exit status. Starting one costs several seconds of
imports (torch, TorchRL, Hydra and the configs TorchRL registers) before the command does any
work, and the suite runs dozens of commands. Here each command runs in a child forked from a
server process (``multiprocessing``'s forkserver) that imported the package once: the child
starts with those modules imported and nothing run, executes the module afresh as
``__main__`` as ``python -m`` does, and exits with the command's status. Its stdout and
stderr are those of the command, captured through files.

The server imports modules only and runs no tensor operation, so the children fork before any
thread pool exists. Commands that need a different interpreter set-up (another ``sys.path``,
an installed copy of the package, a module patched before ``main``) keep using
``subprocess``.
"""

from __future__ import annotations

import multiprocessing
import os
import subprocess
import sys
import tempfile
from pathlib import Path

# imported by the server before it forks the first command
PRELOAD = ["shiprl.__main__", "shiprl.evaluation.evaluate", "shiprl.training.resume",
           "shiprl.training.trainer"]
# what every command of the suite runs with: TorchRL's and Python's warnings off, since tests
# read stderr for the one-line refusals
QUIET = {"RL_WARNINGS": "False", "PYTHONWARNINGS": "ignore"}

_context: multiprocessing.context.ForkServerContext | None = None


def _server() -> multiprocessing.context.ForkServerContext:
    """The forkserver context, started on first use with the quiet environment and the preloads
    (the server inherits this process's environment when it starts)."""
    global _context
    if _context is None:
        os.environ.update(QUIET)
        context = multiprocessing.get_context("forkserver")
        context.set_forkserver_preload(PRELOAD)
        _context = context
    return _context


def _command(module: str, args: list[str], cwd: str, env: dict[str, str], out: str,
             err: str) -> None:
    """The child: become ``python -m module *args`` in ``cwd`` with ``env`` and exit with the
    command's status, its stdout and stderr going to the files ``out`` and ``err``."""
    import runpy
    import traceback
    import warnings

    for fd, path in ((1, out), (2, err)):
        target = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
        os.dup2(target, fd)
        os.close(target)
    sys.stdout = open(1, "w", closefd=False, buffering=1)  # noqa: SIM115
    sys.stderr = open(2, "w", closefd=False, buffering=1)  # noqa: SIM115
    os.environ.clear()
    os.environ.update(env)
    if env.get("PYTHONWARNINGS") == "ignore":
        warnings.simplefilter("ignore")
    os.chdir(cwd)
    sys.argv = [module, *args]
    # executed afresh as __main__, as `python -m` does, not as the copy the server imported
    for name in (module, f"{module}.__main__"):
        sys.modules.pop(name, None)
    code: int | str | None = 0
    try:
        runpy.run_module(module, run_name="__main__", alter_sys=True)
    except SystemExit as stop:
        code = stop.code
    except BaseException:  # what the interpreter prints for an uncaught exception
        traceback.print_exc()
        code = 1
    if isinstance(code, str):  # sys.exit("message"): the message on stderr, status 1
        print(code, file=sys.stderr)
        code = 1
    import atexit

    atexit._run_exitfuncs()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code or 0)


class Command:
    """A started ``python -m module *args``: ``poll()``, ``kill()`` (SIGKILL, as a user's
    ``kill -9``) and ``wait(timeout)``, which returns the ``subprocess.CompletedProcess``."""

    def __init__(self, module: str, args: tuple[str, ...], cwd: Path | str,
                 env: dict[str, str] | None):
        env = {**os.environ, **QUIET} if env is None else dict(env)
        self.argv = [sys.executable, "-m", module, *args]
        self._tmp = tempfile.TemporaryDirectory()
        self._out = os.path.join(self._tmp.name, "stdout")
        self._err = os.path.join(self._tmp.name, "stderr")
        Path(self._out).touch()
        Path(self._err).touch()
        self._child = _server().Process(
            target=_command, args=(module, list(args), str(cwd), env, self._out, self._err))
        self._child.start()

    def poll(self) -> int | None:
        return self._child.exitcode

    def kill(self) -> None:
        self._child.kill()

    def wait(self, timeout: float | None = None) -> subprocess.CompletedProcess:
        try:
            self._child.join(timeout)
            if self._child.exitcode is None:
                self._child.kill()
                self._child.join()
                raise subprocess.TimeoutExpired(self.argv, timeout)
            return subprocess.CompletedProcess(self.argv, self._child.exitcode,
                                               Path(self._out).read_text(),
                                               Path(self._err).read_text())
        finally:
            self._tmp.cleanup()


def start_module(module: str, *args: str, cwd: Path | str,
                 env: dict[str, str] | None = None) -> Command:
    """Start ``python -m module *args`` in ``cwd`` (forked from the preloaded server) and
    return at once. ``env`` defaults to this process's environment with warnings off."""
    return Command(module, args, cwd, env)


def run_module(module: str, *args: str, cwd: Path | str, env: dict[str, str] | None = None,
               timeout: float = 600) -> subprocess.CompletedProcess:
    """``subprocess.run([python, "-m", module, *args], capture_output=True, text=True)``, the
    command forked from the preloaded server; raises ``subprocess.TimeoutExpired`` past
    ``timeout`` seconds."""
    return start_module(module, *args, cwd=cwd, env=env).wait(timeout)
