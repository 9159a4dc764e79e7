"""Keep XLA's compiled code within the kernel's limit on a process's memory mappings.

XLA's CPU backend loads every compiled kernel into memory mappings of its own (about three per
kernel: code, read-only data, data). A run that compiles many batch shapes (the train and eval
steps once per time and language bucket) accumulates tens of thousands of them, and Linux refuses
a process more than `vm.max_map_count` (65,530 by default): LLVM then aborts the process with
"Cannot allocate memory" however much memory is free. `MapGuard.check()` drops JAX's in-memory
caches of compiled executables (which unmaps their code) once the process holds more than a
share of that limit. A shape seen again is compiled again, or read back from the persistent
compilation cache (`train.compilation_cache`), which costs seconds, not the run.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import jax

MAX_MAP_COUNT = Path("/proc/sys/vm/max_map_count")
SELF_MAPS = Path("/proc/self/maps")


def map_limit() -> int | None:
    """The kernel's per-process mapping limit, None where it cannot be read (not Linux)."""
    try:
        return int(MAX_MAP_COUNT.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return None


def mappings() -> int | None:
    """How many memory mappings this process holds, None where it cannot be read."""
    try:
        return SELF_MAPS.read_bytes().count(b"\n")
    except OSError:
        return None


class MapGuard:
    """Call `check()` often (every step): it reads the process's mappings at most once every
    `interval_s` seconds and clears JAX's compiled executables above `share` of the limit."""

    def __init__(self, share: float = 0.6, interval_s: float = 2.0, *, limit: int | None = None,
                 verbose: bool = True):
        if not 0.0 < share < 1.0:
            raise ValueError(f"MapGuard share must lie in (0, 1), got {share!r}")
        self.limit = map_limit() if limit is None else limit
        self.threshold = None if self.limit is None else int(share * self.limit)
        self.interval_s, self.verbose = interval_s, verbose
        self.releases = 0
        self._next = 0.0

    def check(self) -> bool:
        """True when it released the compiled code now."""
        if self.threshold is None:
            return False
        now = time.monotonic()
        if now < self._next:
            return False
        self._next = now + self.interval_s
        held = mappings()
        if held is None or held < self.threshold:
            return False
        jax.clear_caches()
        self.releases += 1
        if self.verbose:
            print(f"note: {held:,} memory mappings of the {self.limit:,} the kernel allows this process "
                  f"(vm.max_map_count), mostly compiled XLA kernels: released JAX's compiled code "
                  f"({mappings() or 0:,} left); shapes seen again are recompiled", file=sys.stderr)
        return True


__all__ = ["MapGuard", "map_limit", "mappings"]
