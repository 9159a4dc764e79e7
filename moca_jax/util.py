"""Small helpers every package may use: atomic file writes, plain-text tables, progress bars.

A ground-floor module like `alfred_spec`: it imports nothing of the project, so the simulator,
the data, perception, training, evaluation, the sweeps and the benchmarks all share it.

- Atomic writes: `atomic_path(path)` is the one way a file gets its final name (written under
  a temporary name beside it, then renamed: a reader never sees half a file, and a crash leaves
  at most a `<name>.tmp<pid>...` file that the next write ignores); `write_text`, `write_bytes`
  and `write_json` are built on it.
- `format_table(rows)`: a Markdown-style table of dict rows (benchmarks, reports, sweeps);
  `plural(n, word)`: "1 trajectory", "2 trajectories" in messages.
- `progress_bar(...)`: tqdm, live in a terminal; where stderr is not one (CI, a log file, a
  sweep's worker), at most one plain line every `LOG_INTERVAL_S` seconds, and the final state.
- `exit_with_parent()`: called in a worker process (a pool's initializer), ends it as soon as its
  parent dies, so a parent killed with SIGKILL leaves no worker behind.
- `reexec_with_huge_pages()`: called first by the command-line scripts; restarts the process once
  with glibc's malloc asked for transparent huge pages (see there why).
"""

from __future__ import annotations

import contextlib
import hashlib
import itertools
import json
import os
import re
import sys
import time
from pathlib import Path
from typing import Any, Callable, Iterator

from tqdm import tqdm

# ----------------------------------------------------------------------------------------------
# atomic writes

_TMP_COUNTER = itertools.count()


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path beside `path` to write; on success it is renamed to `path`, on an
    exception removed. `suffix` ends the temporary name, for writers that pick the format by the
    extension or append their own (`np.savez` -> '.npz', OpenCV's video writers -> '.gif')."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.tmp{os.getpid()}-{next(_TMP_COUNTER)}{suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_bytes(path: str | os.PathLike, data: bytes, *, fsync: bool = False) -> Path:
    """Write `data` to `path` atomically; `fsync` also flushes it to the disk before the rename."""
    path = Path(path)
    with atomic_path(path) as tmp, open(tmp, "xb") as f:
        f.write(data)
        if fsync:
            f.flush()
            os.fsync(f.fileno())
    return path


def write_text(path: str | os.PathLike, text: str, *, fsync: bool = False) -> Path:
    """Write `text` (UTF-8) to `path` atomically."""
    return write_bytes(path, text.encode("utf-8"), fsync=fsync)


def write_json(path: str | os.PathLike, obj: Any, *, indent: int | None = 2, sort_keys: bool = True,
               ensure_ascii: bool = True, default: Callable | None = None, fsync: bool = False) -> Path:
    """Write `obj` as JSON (with a final newline) to `path` atomically."""
    text = json.dumps(obj, indent=indent, sort_keys=sort_keys, ensure_ascii=ensure_ascii, default=default)
    return write_text(path, text + "\n", fsync=fsync)


def copy_file(src: str | os.PathLike, dst: str | os.PathLike) -> Path:
    """Copy `src` to `dst` atomically."""
    return write_bytes(dst, Path(src).read_bytes())


def file_digest(path: str | os.PathLike, length: int = 16) -> str:
    """The first `length` hex digits of the file's SHA-256."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()[:length]


# ----------------------------------------------------------------------------------------------
# tables


def _fmt(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        if value != 0 and (abs(value) >= 1e5 or abs(value) < 1e-3):
            return f"{value:.3g}"
        return f"{value:,.2f}" if abs(value) < 1000 else f"{value:,.0f}"
    if isinstance(value, int) and not isinstance(value, bool):
        return f"{value:,}"
    return str(value)


def plural(n: int, word: str, words: str | None = None) -> str:
    """`n` and the noun that goes with it: plural(1, "trajectory", "trajectories") is "1
    trajectory", plural(2, "file") "2 files" (default plural: `word` + "s")."""
    return f"{n} {word if n == 1 else words or word + 's'}"


def format_table(rows: list[dict]) -> str:
    """A Markdown-style table of dict rows (columns in first-seen order)."""
    if not rows:
        return "(no rows)"
    columns: list[str] = []
    for row in rows:
        columns += [k for k in row if k not in columns]
    cells = [[_fmt(row.get(c, "")) for c in columns] for row in rows]
    widths = [max(len(c), *(len(r[i]) for r in cells)) for i, c in enumerate(columns)]

    def line(vals):
        return "| " + " | ".join(v.ljust(w) for v, w in zip(vals, widths)) + " |"

    out = [line(columns), "|" + "|".join("-" * (w + 2) for w in widths) + "|"]
    out += [line(r) for r in cells]
    return "\n".join(out)


# ----------------------------------------------------------------------------------------------
# progress bars

LOG_INTERVAL_S = 10.0  # where no terminal shows the bar: one line at most this often
_CONTROL = re.compile(r"\x1b\[[0-9;]*[A-Za-z]|[\r\n]")


class _Lines:
    """The file a bar writes to where no terminal is: cursor moves, carriage returns and blank
    refreshes are dropped; what is left is written as one line."""

    def __init__(self, stream):
        self.stream = stream

    def write(self, s: str) -> None:
        text = _CONTROL.sub("", s).strip()
        if text:
            self.stream.write(text + "\n")

    def flush(self) -> None:
        self.stream.flush()

    def isatty(self) -> bool:
        return False

    @property
    def encoding(self):
        return getattr(self.stream, "encoding", None)


class _LogBar(tqdm):
    """A tqdm bar for logs: a line when it starts, at most one every `LOG_INTERVAL_S` seconds
    (`set_postfix` and tqdm's monitor included), and one when it closes."""

    def __init__(self, *args, **kwargs):
        self._last_line, self._last_n = -float("inf"), None
        self._closing = False
        super().__init__(*args, **kwargs)

    def display(self, msg=None, pos=None):
        if msg == "":  # tqdm clears a bar that does not stay: nothing to say in a log
            return True
        now = time.monotonic()
        if not self._closing and now - self._last_line < LOG_INTERVAL_S:
            return True
        if self._closing and self.n == self._last_n and msg is None:
            return True  # the final state is the last line already
        self._last_line, self._last_n = now, self.n
        self.fp.write(self.__str__() if msg is None else msg)
        self.fp.flush()
        return True

    def close(self):
        self._closing = True
        super().close()


def _is_terminal(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


def progress_bar(iterable=None, **kwargs) -> tqdm:
    """A tqdm bar (same arguments) that suits where its output goes: live in a terminal, plain
    lines at most every `LOG_INTERVAL_S` seconds elsewhere. The project's bars all come from here."""
    stream = kwargs.pop("file", None) or sys.stderr
    if _is_terminal(stream) or kwargs.get("disable"):
        return tqdm(iterable, file=stream, **kwargs)
    kwargs.setdefault("mininterval", LOG_INTERVAL_S)
    kwargs.setdefault("maxinterval", max(LOG_INTERVAL_S, kwargs["mininterval"]))
    kwargs.pop("dynamic_ncols", None)  # no terminal to measure
    kwargs.setdefault("ascii", True)
    return _LogBar(iterable, file=_Lines(stream), **kwargs)


# ----------------------------------------------------------------------------------------------
# worker processes


def exit_with_parent() -> None:
    """End this process as soon as its parent dies (call it in a worker's initializer).

    A pool's workers wait on a queue whose other end their parent holds, and a parent killed with
    SIGKILL never closes it: they would wait forever (and with them multiprocessing's resource
    tracker, which lives while any of them does). A daemon thread waits on the parent's sentinel
    (`multiprocessing.parent_process()`, readable once the parent is gone) and exits at once.
    Outside a multiprocessing child (the main process) it does nothing."""
    import multiprocessing
    import threading
    from multiprocessing.connection import wait

    parent = multiprocessing.parent_process()
    if parent is None or any(t.name == "exit-with-parent" for t in threading.enumerate()):
        return  # the main process, or one already watching (an initializer may run more than once)

    def watch() -> None:
        wait([parent.sentinel])
        os._exit(1)  # no cleanup to wait for: the parent that would collect the results is gone

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


# ----------------------------------------------------------------------------------------------
# process setup

HUGE_PAGES_ENV = "MOCA_JAX_HUGE_PAGES"  # "0": keep glibc's default allocator
HUGE_PAGES_TUNABLE = "glibc.malloc.hugetlb=1"
_THP_SETTING = Path("/sys/kernel/mm/transparent_hugepage/enabled")


def huge_pages_wanted(environ=os.environ, thp_setting: Path = _THP_SETTING) -> bool:
    """Whether `reexec_with_huge_pages` would restart: on Linux with glibc, transparent huge pages
    not switched off, the tunable not already set, and `MOCA_JAX_HUGE_PAGES` not "0"."""
    if environ.get(HUGE_PAGES_ENV, "1") == "0" or not sys.platform.startswith("linux"):
        return False
    if "glibc.malloc.hugetlb" in environ.get("GLIBC_TUNABLES", ""):
        return False  # already set (by us before the restart, or by the user)
    import platform

    if platform.libc_ver()[0] != "glibc":
        return False
    try:
        return "[never]" not in thp_setting.read_text()
    except OSError:
        return False


def reexec_with_huge_pages() -> None:
    """Restart this process once with `GLIBC_TUNABLES=glibc.malloc.hugetlb=1`, if it is wanted.

    XLA on the CPU allocates every execution's temporary buffers afresh (about 100 MB for
    cpu.py's train step), and glibc serves blocks that large with a new mmap each time, so
    every step faults in some 25,000 zeroed 4 KiB pages: half a core spent in the kernel, and
    the core the batch-preparing thread needs. With the tunable, glibc asks for transparent
    huge pages (2 MiB) instead: 400 faults per step, and the training loop runs about 1.3x
    faster (`python -m moca_jax.bench loop`). glibc reads tunables only when a process starts,
    hence the restart; older glibc ignores the tunable. `MOCA_JAX_HUGE_PAGES=0` turns it off."""
    if not huge_pages_wanted():
        return
    tunables = os.environ.get("GLIBC_TUNABLES", "")
    os.environ["GLIBC_TUNABLES"] = f"{tunables}:{HUGE_PAGES_TUNABLE}" if tunables else HUGE_PAGES_TUNABLE
    sys.stdout.flush()
    sys.stderr.flush()
    os.execv(sys.executable, [sys.executable, *sys.orig_argv[1:]])


__all__ = ["atomic_path", "write_bytes", "write_text", "write_json", "copy_file", "file_digest", "format_table",
           "plural", "progress_bar", "exit_with_parent", "LOG_INTERVAL_S",
           "reexec_with_huge_pages", "huge_pages_wanted", "HUGE_PAGES_ENV"]
