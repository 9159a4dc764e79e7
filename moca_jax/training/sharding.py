"""Data parallelism over every device: a 1-D mesh, the batch split along its first axis, the
train state replicated.

The same code runs on one CPU, on N forced CPU devices
(`XLA_FLAGS=--xla_force_host_platform_device_count=N`) and on several hosts: there every
process builds the same global batch (data order is a pure function of the seed and the epoch)
and hands JAX only its own rows, so shapes agree across hosts without any communication.
"""

from __future__ import annotations

import itertools
import os
import sys
import threading
from pathlib import Path
from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

DATA_AXIS = "data"

# Environment variables that turn on `jax.distributed.initialize` without `--distributed`.
_DIST_ENV = ("JAX_COORDINATOR_ADDRESS", "JAX_NUM_PROCESSES", "JAX_PROCESS_ID")
# How long joining the run, a barrier or the shutdown may wait for the other processes (JAX's
# own default for joining); a process that cannot reach its peers fails after it, never hangs.
DEFAULT_TIMEOUT_S = 300
_JAX_TIMEOUT_MARGIN_S = 30  # JAX's own joining timeout is this much later than ours


class DistributedError(RuntimeError):
    """A multi-process run that cannot start or go on: a coordinator out of reach, processes that
    disagree on their number, a peer that did not reach a barrier in time."""


def distributed_requested() -> bool:
    """True where the environment describes a multi-process run (our variables, or SLURM with
    several tasks, which `jax.distributed.initialize` detects on its own)."""
    if os.environ.get("JAX_COORDINATOR_ADDRESS"):
        return True
    return int(os.environ.get("SLURM_NTASKS", "1") or 1) > 1


def _env_int(name: str) -> int:
    value = os.environ[name]
    try:
        return int(value)
    except ValueError:
        raise DistributedError(f"{name}={value!r}: expected a whole number") from None


def _choose_cpu_collectives() -> None:
    """Cross-process collectives on CPU devices need an implementation (gloo, over TCP); older JAX
    versions have none by default and fail at the first collective. The option only concerns the
    CPU backend, so setting it is harmless where the devices are GPUs or TPUs. A choice the user
    made (e.g. JAX_CPU_COLLECTIVES_IMPLEMENTATION=mpi) is kept."""
    if jax.config.jax_cpu_collectives_implementation in (None, "none"):
        jax.config.update("jax_cpu_collectives_implementation", "gloo")


def initialize_distributed(enabled: bool | None = None, *, timeout_s: int = DEFAULT_TIMEOUT_S) -> bool:
    """Join the multi-process run (before any other JAX call). `enabled=None` detects it from the
    environment. Explicit coordinates come from JAX_COORDINATOR_ADDRESS (host:port),
    JAX_NUM_PROCESSES and JAX_PROCESS_ID; without them JAX auto-detects SLURM, Open MPI or TPU.

    Every process must reach the coordinator within `timeout_s` seconds, and all must agree on
    the number of processes: otherwise each ends with one `DistributedError` (no hang)."""
    if enabled is None:
        enabled = distributed_requested()
    if not enabled:
        return False
    kwargs: dict[str, Any] = {}
    where = "the coordinator JAX detects (SLURM, Open MPI or TPU)"
    if os.environ.get("JAX_COORDINATOR_ADDRESS"):
        missing = [k for k in _DIST_ENV[1:] if not os.environ.get(k)]
        if missing:
            raise DistributedError(
                f"JAX_COORDINATOR_ADDRESS is set but {', '.join(missing)} is not: set all of "
                f"{', '.join(_DIST_ENV)} (or none, to let JAX detect SLURM / Open MPI / TPU)")
        kwargs = dict(coordinator_address=os.environ["JAX_COORDINATOR_ADDRESS"],
                      num_processes=_env_int("JAX_NUM_PROCESSES"), process_id=_env_int("JAX_PROCESS_ID"))
        where = (f"coordinator {kwargs['coordinator_address']} (JAX_COORDINATOR_ADDRESS) as process "
                 f"{kwargs['process_id']} of {kwargs['num_processes']}")
    _choose_cpu_collectives()
    advice = ("Start every process with the same JAX_COORDINATOR_ADDRESS and JAX_NUM_PROCESSES, each with its "
              "own JAX_PROCESS_ID in 0..N-1, process 0 on the coordinator's host")
    # JAX ends the process with a fatal log (SIGABRT, a C++ stack trace) when the coordinator cannot
    # be reached or a peer never registers; the watchdog says so in one line first, and exits 2.
    watchdog = threading.Timer(timeout_s, _give_up, args=(
        f"could not join the multi-process run at {where} within {timeout_s} s (no answer from the "
        f"coordinator, or not every process came). {advice}",))
    watchdog.daemon = True
    watchdog.start()
    try:
        # JAX's timeout a little later than the watchdog's. Its heartbeat (100 s) stays: a killed
        # peer makes JAX end the others within it. shutdown: the exit waits no longer for the peers.
        jax.distributed.initialize(**kwargs, initialization_timeout=timeout_s + _JAX_TIMEOUT_MARGIN_S,
                                   shutdown_timeout_seconds=timeout_s)
    except Exception as e:  # noqa: BLE001 - JAX raises ValueError or RuntimeError for bad arguments
        raise DistributedError(f"could not join the multi-process run at {where}: {_first_line(e)}. {advice}") from None
    finally:
        watchdog.cancel()
    _check_process_count(kwargs.get("num_processes"))
    return True


def _give_up(message: str) -> None:
    print(f"{Path(sys.argv[0]).name}: error: {message}", file=sys.stderr, flush=True)
    os._exit(2)


def _first_line(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    return f"{type(e).__name__}: {text[0].rstrip('.') if text else ''}"


def _check_process_count(requested: int | None) -> None:
    """The coordinator counts the processes that process 0 asked for; a process started with
    another JAX_NUM_PROCESSES can still join it, so every process compares all the numbers asked
    for (one small all-gather) and all of them stop with the same error."""
    from jax.experimental import multihost_utils

    count = jax.process_count()
    asked = np.asarray(multihost_utils.process_allgather(np.int32(requested or count))).reshape(-1)
    if (asked != count).any():
        listing = ", ".join(f"process {i}: {int(n)}" for i, n in enumerate(asked))
        raise DistributedError(
            f"the processes disagree on JAX_NUM_PROCESSES ({listing}); the coordinator runs {count}: "
            f"start every process with JAX_NUM_PROCESSES={count} or restart all with the same number")


def is_primary() -> bool:
    """True in process 0, the one that writes files and reports (always true with one process)."""
    return jax.process_index() == 0


def barrier(name: str, timeout_s: int = DEFAULT_TIMEOUT_S) -> None:
    """Wait until every process has reached the barrier `name` (a no-op with one process). A
    coordination-service barrier, not a device collective: it may wait long (process 0 building
    the data) and ends with a `DistributedError` after `timeout_s`. Names are made unique here,
    so a name may be used again."""
    if jax.process_count() == 1:
        return
    import orbax.checkpoint as ocp  # the maintained wrapper of JAX's barrier with a timeout

    key = f"moca_jax.{name}.{next(_BARRIER_COUNT)}"
    try:
        ocp.multihost.get_barrier_sync_fn()(key=key, timeout_ms=int(timeout_s * 1000))
    except Exception as e:  # noqa: BLE001 - XlaRuntimeError (DEADLINE_EXCEEDED, a peer gone)
        raise DistributedError(f"process {jax.process_index()} of {jax.process_count()}: not every process "
                               f"reached {name!r} within {timeout_s} s ({_first_line(e)})") from None


_BARRIER_COUNT = itertools.count()


def enable_compilation_cache(path: str) -> None:
    """Persistent XLA compilation cache (empty path = off): a rerun skips most compiles."""
    if not path:
        return
    path = str(Path(path).expanduser().resolve())
    Path(path).mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", path)
    # Cache even quick compiles: CPU-sized models compile in about a second.
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


def make_mesh(devices: list | None = None) -> Mesh:
    """A 1-D mesh over all (global) devices, axis `data`."""
    devices = jax.devices() if devices is None else devices
    return Mesh(np.asarray(devices), (DATA_AXIS,))


def replicated(mesh: Mesh) -> NamedSharding:
    return NamedSharding(mesh, P())


def batch_sharding(mesh: Mesh) -> NamedSharding:
    return NamedSharding(mesh, P(DATA_AXIS))


def check_batch_size(batch_size: int, mesh: Mesh, key: str = "train.batch_size") -> None:
    """The batch is split evenly over the devices: refuse sizes that do not divide."""
    n = mesh.devices.size
    if batch_size % n:
        raise ValueError(
            f"config key {key!r} is {batch_size}, which does not divide over the {n} devices of "
            f"this run; use a multiple of {n} (e.g. --set {key}={max(n, batch_size - batch_size % n)})")


def shard_batch(batch: dict[str, np.ndarray], mesh: Mesh) -> dict[str, jax.Array]:
    """Place a global host batch on the mesh, split along axis 0.

    Single process: a plain device_put. Several processes: each passes only its contiguous
    share of the rows (every process holds the same global batch)."""
    sharding = batch_sharding(mesh)
    if jax.process_count() == 1:
        return jax.device_put(batch, sharding)
    n, i = jax.process_count(), jax.process_index()

    def local(x):
        rows = x.shape[0] // n
        return jax.make_array_from_process_local_data(sharding, x[i * rows:(i + 1) * rows], x.shape)

    return {k: local(v) for k, v in batch.items()}


def replicate(tree: Any, mesh: Mesh) -> Any:
    """`tree` (the same value in every process) replicated over the mesh. With several processes
    device_put cannot place on other processes' devices; a jitted identity can, as each process
    holds the whole value."""
    if jax.process_count() == 1:
        return jax.device_put(tree, replicated(mesh))
    return jax.jit(lambda t: t, out_shardings=replicated(mesh))(tree)


def abstract_like(tree: Any, mesh: Mesh) -> Any:
    """ShapeDtypeStructs of `tree`, replicated on `mesh` (a restore target for orbax)."""
    sh = replicated(mesh)
    return jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=sh), tree)


__all__ = [
    "DATA_AXIS", "DEFAULT_TIMEOUT_S", "DistributedError", "distributed_requested", "initialize_distributed",
    "is_primary", "barrier", "enable_compilation_cache",
    "make_mesh", "replicated", "batch_sharding", "check_batch_size", "shard_batch", "replicate",
    "abstract_like",
]
