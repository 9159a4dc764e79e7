"""Benchmarks that print tables: `python -m moca_jax.bench [NAME ...]`.

Each benchmark is a module `moca_jax/bench/<name>.py` with
    add_arguments(parser)  -- optional; its own options, named `--<name>-...` so that the whole
                              suite can share one parser
    run(args) -> list[dict] -- the rows it measured (each a flat dict of label -> value)
and is listed in BENCHMARKS. The common options (`--config`, `--batch`, `--repeats`,
`--warmup`) are defined once in `__main__`. Figures are medians over repeated runs after a
warm-up (`measure` below does exactly that); nothing here is asserted by tests.
"""

from __future__ import annotations

import resource
import statistics
import sys
import time
from typing import Callable

# name -> one-line description; order = order of the full suite
BENCHMARKS: dict[str, str] = {
    "env": "simulator step / render time and frames per second",
    "train": "full train step (forward, loss, backward, Adam): median time, compile time, peak memory",
    "features": "frozen encoder and instance segmenter frames per second",
    "agent": "agent step latency (encoder + decoder + OCL)",
    "eval": "evaluation episodes per minute, 1 and N episodes in lockstep",
    "data": "pp numericalisation (cold, cached), batch collation, distinct batch shapes per epoch",
    "loop": "training loop on a config's own data (built if missing): steps/s, cores, page faults, "
            "glibc's allocator against huge pages",
}


def measure(fn: Callable[[], object], *, repeats: int, warmup: int) -> dict[str, float]:
    """Call `fn` `warmup` times untimed, then `repeats` times timed; seconds per call.

    `fn` must block until its work is done (e.g. `jax.block_until_ready` on its outputs), or the
    times measure dispatch only. Returns median, min and max over the timed calls; the first
    warm-up call's time is reported as `first_s` (for jitted code: compile + one run).
    """
    if repeats < 1:
        raise ValueError(f"--repeats must be at least 1, got {repeats}")
    first_s = None
    for i in range(max(0, warmup)):
        t0 = time.perf_counter()
        fn()
        if i == 0:
            first_s = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return {"median_s": statistics.median(times), "min_s": min(times), "max_s": max(times),
            "first_s": first_s if first_s is not None else times[0], "repeats": repeats}


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far, in MiB (monotone: it never goes down)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 2**20 if sys.platform == "darwin" else peak / 2**10  # bytes on macOS, KiB on Linux
