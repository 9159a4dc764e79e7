"""Training-loop benchmark: a config's own batches through the loop's path, allocator against allocator.

What `train.py` does per step, on the config's prepared data (built first if missing): the
epoch's batches collated in the prefetch thread, placed with `shard_batch`, the jitted train
step, its metrics fetched one step late. A warm pass over the same batches compiles every
shape first (with the config's compilation cache, later processes load them), then
`--loop-steps` steps are timed. Reported per process: steps per second, cores used (user +
system CPU time over wall time), the kernel's share of them, minor page faults per step, and
the mean loss of the timed steps (equal in every row: the same computation).

Each measurement runs in a fresh process, rounds alternating between the allocators, because
glibc reads its tunables only at process start: `default` (glibc's malloc as it comes) and
`huge` (`GLIBC_TUNABLES=glibc.malloc.hugetlb=1`, what `train.py` sets for itself;
`moca_jax.util.reexec_with_huge_pages`).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from moca_jax.util import HUGE_PAGES_ENV, HUGE_PAGES_TUNABLE

REPO = Path(__file__).resolve().parents[2]
DEFAULT_CONFIG = "configs/cpu.py"
ALLOCATORS = {"default": "", "huge": HUGE_PAGES_TUNABLE}


def add_arguments(parser) -> None:
    g = parser.add_argument_group("loop benchmark")
    g.add_argument("--loop-steps", type=int, default=150, help="timed steps per process (default 150)")
    g.add_argument("--loop-rounds", type=int, default=2,
                   help="processes per allocator, alternating (default 2)")
    g.add_argument("--loop-allocator", choices=["both", *ALLOCATORS], default="both",
                   help="which allocators to measure (default both)")


def measure_loop(config: str, steps: int, batch: int | None = None) -> dict:
    """One process's figures for `steps` timed steps of `config` (see the module's docstring)."""
    import resource
    import time

    import jax
    import numpy as np

    from moca_jax import pipeline
    from moca_jax.config import load_config
    from moca_jax.training import loop, sharding

    cfg = load_config(config)
    sharding.enable_compilation_cache(cfg.train.compilation_cache)
    B = batch or cfg.train.batch_size
    prepared = pipeline.prepare(cfg, progress=False)
    mesh = sharding.make_mesh()
    steps_per_epoch = prepared.num_train_batches(B)
    if steps_per_epoch < 2 * steps:
        raise ValueError(f"{config}: {steps_per_epoch} batches per epoch, fewer than the 2 x {steps} "
                         "this benchmark reads; lower --loop-steps")
    comp = loop.build_components(cfg, prepared.vocab_size, steps_per_epoch, prepared.example_batch(B), mesh)
    key = sharding.replicate(jax.random.key(cfg.train.seed + 1), mesh)
    state = comp.state

    def run(start: int) -> list[float]:
        nonlocal state
        losses, pending = [], None
        for batch in prepared.train_batches(0, B, start=start, limit=start + steps):
            batch = sharding.shard_batch({k: batch[k] for k in comp.batch_keys}, mesh)
            state, metrics = comp.train_step(state, batch, key)
            if pending is not None:  # as the loop: the previous step's metrics, once it is done
                losses.append(float(jax.device_get(pending["loss"])))
            pending = metrics
        losses.append(float(jax.device_get(pending["loss"])))
        return losses

    t0 = time.perf_counter()
    run(steps)  # the timed batches' shapes, compiled (or loaded from the cache)
    warm_s = time.perf_counter() - t0
    r0, t0 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
    losses = run(steps)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    user, system = r1.ru_utime - r0.ru_utime, r1.ru_stime - r0.ru_stime
    return {"steps_per_s": steps / wall, "cores": (user + system) / wall, "kernel_cores": system / wall,
            "faults_per_step": (r1.ru_minflt - r0.ru_minflt) / steps, "loss_mean": float(np.mean(losses)),
            "warm_s": warm_s}


def _child(config: str, steps: int, batch: int | None, allocator: str) -> dict:
    env = dict(os.environ)
    env[HUGE_PAGES_ENV] = "0"  # the child runs as it is started: no restart of its own
    tunables = [t for t in env.get("GLIBC_TUNABLES", "").split(":") if t and "malloc.hugetlb" not in t]
    if ALLOCATORS[allocator]:
        tunables.append(ALLOCATORS[allocator])
    env["GLIBC_TUNABLES"] = ":".join(tunables)
    code = ("import json, sys; from moca_jax.bench.loop import measure_loop; "
            f"print('ROW ' + json.dumps(measure_loop({config!r}, {steps}, {batch!r})))")
    proc = subprocess.run([sys.executable, "-c", code], env=env, cwd=REPO, capture_output=True, text=True)
    rows = [line[4:] for line in proc.stdout.splitlines() if line.startswith("ROW ")]
    if proc.returncode or not rows:
        tail = "\n".join((proc.stderr or proc.stdout).strip().splitlines()[-5:])
        raise RuntimeError(f"the {allocator} allocator's process failed (exit {proc.returncode}): {tail}")
    return json.loads(rows[-1])


def run(args) -> list[dict]:
    config = (args.config or [DEFAULT_CONFIG])[0]
    batch = (args.batch or [None])[0]
    allocators = list(ALLOCATORS) if args.loop_allocator == "both" else [args.loop_allocator]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"{config}: {args.loop_steps} timed steps per process, {os.cpu_count()} CPUs, "
          f"load average {load:.1f} at start", flush=True)
    rows = []
    for r in range(args.loop_rounds):
        for allocator in allocators:
            row = {"round": r + 1, "allocator": allocator,
                   **_child(config, args.loop_steps, batch, allocator)}
            rows.append(row)
            print("  ", row, flush=True)
    return rows
