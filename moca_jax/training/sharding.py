"""Data parallelism over every device: a 1-D mesh, the batch split along its first axis, the
train state replicated.

The same code runs on one CPU, on N forced CPU devices
(`XLA_FLAGS=--xla_force_host_platform_device_count=N`) and on several hosts: there every
process builds the same global batch (data order is a pure function of the seed and the epoch)
and hands JAX only its own rows, so shapes agree across hosts without any communication.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

DATA_AXIS = "data"

# Environment variables that turn on `jax.distributed.initialize` without `--distributed`.
_DIST_ENV = ("JAX_COORDINATOR_ADDRESS", "JAX_NUM_PROCESSES", "JAX_PROCESS_ID")


def distributed_requested() -> bool:
    """True where the environment describes a multi-process run (our variables, or SLURM with
    several tasks, which `jax.distributed.initialize` detects on its own)."""
    if os.environ.get("JAX_COORDINATOR_ADDRESS"):
        return True
    return int(os.environ.get("SLURM_NTASKS", "1") or 1) > 1


def initialize_distributed(enabled: bool | None = None) -> bool:
    """Join the multi-host run (before any other JAX call). `enabled=None` detects it from the
    environment. Explicit coordinates come from JAX_COORDINATOR_ADDRESS (host:port),
    JAX_NUM_PROCESSES and JAX_PROCESS_ID; without them JAX auto-detects SLURM, Open MPI or TPU."""
    if enabled is None:
        enabled = distributed_requested()
    if not enabled:
        return False
    kwargs: dict[str, Any] = {}
    if os.environ.get("JAX_COORDINATOR_ADDRESS"):
        missing = [k for k in _DIST_ENV[1:] if not os.environ.get(k)]
        if missing:
            raise ValueError(
                f"JAX_COORDINATOR_ADDRESS is set but {', '.join(missing)} is not: set all of "
                f"{', '.join(_DIST_ENV)} (or none, to let JAX detect SLURM / Open MPI / TPU)")
        kwargs = dict(coordinator_address=os.environ["JAX_COORDINATOR_ADDRESS"],
                      num_processes=int(os.environ["JAX_NUM_PROCESSES"]),
                      process_id=int(os.environ["JAX_PROCESS_ID"]))
    jax.distributed.initialize(**kwargs)
    return True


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
    return jax.device_put(tree, replicated(mesh))


def abstract_like(tree: Any, mesh: Mesh) -> Any:
    """ShapeDtypeStructs of `tree`, replicated on `mesh` (a restore target for orbax)."""
    sh = replicated(mesh)
    return jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=sh), tree)


__all__ = [
    "DATA_AXIS", "distributed_requested", "initialize_distributed", "enable_compilation_cache",
    "make_mesh", "replicated", "batch_sharding", "check_batch_size", "shard_batch", "replicate",
    "abstract_like",
]
