"""Several JAX processes on this machine, joined over the loopback interface (`jax.distributed`,
gloo CPU collectives): what the multi-process tests start and wait for. Every wait is bounded;
a process still running at the end is killed (SIGKILL: JAX's preemption notifier swallows
SIGTERM) and the test fails with the tails of every process's output."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.conftest import xla_flags

REPO = Path(__file__).resolve().parents[1]


def gloo_available() -> bool:
    try:
        from jax._src.lib import _jax  # no public test for it: jaxlib builds without gloo lack this
    except ImportError:
        return False
    return hasattr(_jax, "make_gloo_tcp_collectives")


needs_gloo = pytest.mark.skipif(not gloo_available(), reason="this jaxlib has no gloo CPU collectives")


def _free_port() -> int:
    """A port nothing listens on now (the OS picks it; the coordinator binds it a moment later)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Finished:
    returncode: int
    stdout: str
    stderr: str
    late: bool = False  # still running at the deadline (then killed)


class Process:
    """A started process whose output goes to temporary files (a pipe nobody reads while it runs
    in the background could fill up and stall it)."""

    def __init__(self, argv: list[str], env: dict):
        self.stdout, self.stderr = tempfile.TemporaryFile("w+"), tempfile.TemporaryFile("w+")
        self.popen = subprocess.Popen([sys.executable, *argv], stdout=self.stdout, stderr=self.stderr,
                                      text=True, env=env, cwd=REPO)

    def wait(self, timeout: float) -> Finished:
        """The finished process (killed, `late`, when it still runs after `timeout` s)."""
        try:
            self.popen.wait(timeout=max(0.1, timeout))
            late = False
        except subprocess.TimeoutExpired:
            self.kill()
            late = True
        self.stdout.seek(0)
        self.stderr.seek(0)
        return Finished(self.popen.returncode, self.stdout.read(), self.stderr.read(), late)

    def kill(self) -> None:
        if self.popen.poll() is None:
            self.popen.kill()
            self.popen.wait()


def _env(extra: dict | None) -> dict:
    env = dict(os.environ, **(extra or {}))
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    for key in ("JAX_COORDINATOR_ADDRESS", "JAX_NUM_PROCESSES", "JAX_PROCESS_ID"):
        env.pop(key, None)
    return env


def start(argv: list[str], processes: int, *, num_processes: list[int] | None = None, port: int | None = None,
          env: dict | None = None, ids: list[int] | None = None) -> list[Process]:
    """Start `python argv...` as processes 0..N-1 of one run (`num_processes`: what each is told
    JAX_NUM_PROCESSES is, default N; `ids`: their JAX_PROCESS_ID, default 0..N-1)."""
    port = port or _free_port()
    procs = []
    for i in range(processes):
        proc_env = _env(env)
        proc_env["XLA_FLAGS"] = xla_flags()  # one CPU device per process
        proc_env.update(JAX_COORDINATOR_ADDRESS=f"127.0.0.1:{port}",
                        JAX_NUM_PROCESSES=str((num_processes or [processes] * processes)[i]),
                        JAX_PROCESS_ID=str((ids or list(range(processes)))[i]))
        procs.append(Process(argv, proc_env))
    return procs


def start_one(argv: list[str], env: dict | None = None) -> Process:
    """One plain process (no JAX_* coordinates), e.g. the reference run with forced devices."""
    return Process(argv, _env(env))


def finish(procs: list[Process], timeout: float) -> list[Finished]:
    """Wait for all (at most `timeout` seconds in all); kill the rest and fail if any is left."""
    deadline = time.monotonic() + timeout
    out = [p.wait(deadline - time.monotonic()) for p in procs]
    late = [i for i, f in enumerate(out) if f.late]
    if late:
        raise AssertionError(f"processes {late} still ran after {timeout:.0f} s (killed them)\n" + _tails(out))
    return out


def check_ok(finished: list[Finished]) -> list[Finished]:
    """Every process exited 0, else an AssertionError with their stderr tails."""
    bad = [i for i, f in enumerate(finished) if f.returncode != 0]
    if bad:
        raise AssertionError(f"processes {bad} failed\n" + _tails(finished))
    return finished


def _tails(finished: list[Finished]) -> str:
    return "\n".join(f"--- process {i} (rc {f.returncode}):\n{f.stderr[-3000:]}" for i, f in enumerate(finished))
