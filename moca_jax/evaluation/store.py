"""Per-episode results as JSON lines: appended, flushed and fsynced as episodes finish.

One line per episode, keyed by (task, repeat_idx) (plus subgoal_idx for subgoal evaluation).
Each file has one writer (the evaluation's parent process), so a kill can only leave a
half-written *last* line: on load it is cut off (and that episode is run again). Any other
unreadable line, or a key written twice, is a clear error naming the file and line: the log was
edited or mixed, and guessing would silently lose or duplicate episodes.

A split's results may be spread over several files, one per process of a multi-process
evaluation: `<name>.jsonl` (process 0, or the only one) and `<name>.part<i>.jsonl` (process i).
`SplitLogs` reads them as one log; a key found in two files is the same error.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Iterable


class ResultsLogError(RuntimeError):
    """A results file that cannot be resumed safely."""


def task_key(record: dict) -> tuple:
    key = (record["task"], int(record["repeat_idx"]))
    if "subgoal_idx" in record:
        key += (int(record["subgoal_idx"]),)
    return key


class ResultsLog:
    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)

    def load(self) -> dict[tuple, dict]:
        """Records written so far, keyed; cuts off a half-written last line in place."""
        if not self.path.exists():
            return {}
        data = self.path.read_bytes()
        *complete, partial = data.split(b"\n")  # text after the last newline was cut mid-write
        records: dict[tuple, dict] = {}
        for n, raw in enumerate(complete, start=1):
            if not raw.strip():
                continue
            try:
                record = json.loads(raw)
                key = task_key(record)
            except (json.JSONDecodeError, KeyError, TypeError, ValueError):
                raise ResultsLogError(
                    f"{self.path}: line {n} is not an episode record; the file was edited or "
                    "written by two evaluations at once (delete it or choose another --out)") from None
            if key in records:
                raise ResultsLogError(f"{self.path}: line {n} repeats episode {key}; the file was "
                                      "written by two evaluations at once")
            records[key] = record
        if partial:
            with open(self.path, "r+b") as f:
                f.truncate(len(data) - len(partial))
                f.flush()
                os.fsync(f.fileno())
        return records

    def append(self, records: Iterable[dict]) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path, "a", encoding="utf-8") as f:
            for record in records:
                f.write(json.dumps(record, sort_keys=True) + "\n")
            f.flush()
            os.fsync(f.fileno())


def log_names(eval_dir: str | os.PathLike) -> list[str]:
    """The logs an evaluation folder holds: `valid_seen`, `valid_seen.subgoals`, ... (the
    `.part<i>` files of a multi-process evaluation belong to their log)."""
    names = {p.name[: -len(".jsonl")] for p in Path(eval_dir).glob("*.jsonl")}
    return sorted(n for n in names if ".part" not in n)


def load_finished(eval_dir: str | os.PathLike, name: str) -> dict[tuple, dict]:
    """The records of log `name` of a finished evaluation, for the tools that read one (compare,
    failures): ResultsLogError when its files cannot be read or hold no episode."""
    records = SplitLogs(eval_dir, name).load()
    if not records:
        raise ResultsLogError(f"{eval_dir}: no episodes in {name}.jsonl (name a split this evaluation ran)")
    return records


class SplitLogs:
    """The result files of one split (`name` = `<split>` or `<split>.subgoals`) in `out_dir`:
    `<name>.jsonl` and any `<name>.part<i>.jsonl`; `writer(i)` is process i's file."""

    def __init__(self, out_dir: str | os.PathLike, name: str):
        self.out_dir, self.name = Path(out_dir), name

    def writer(self, process: int = 0) -> ResultsLog:
        suffix = "" if process == 0 else f".part{process}"
        return ResultsLog(self.out_dir / f"{self.name}{suffix}.jsonl")

    def files(self) -> list[Path]:
        part = re.compile(re.escape(self.name) + r"\.part[0-9]+\.jsonl")
        parts = sorted(p for p in self.out_dir.glob(f"{self.name}.part*.jsonl") if part.fullmatch(p.name))
        main = self.out_dir / f"{self.name}.jsonl"
        return ([main] if main.exists() else []) + parts

    def load(self) -> dict[tuple, dict]:
        """Every file's records, keyed (each file's half-written last line cut off). Call it only
        while no process writes (the runner's processes load between two barriers)."""
        records: dict[tuple, dict] = {}
        first_file: dict[tuple, Path] = {}
        for path in self.files():
            for key, record in ResultsLog(path).load().items():
                if key in records:
                    raise ResultsLogError(f"{path} and {first_file[key]} both hold episode {key}; they were written "
                                          "by two evaluations at once (delete the folder or choose another --out)")
                records[key], first_file[key] = record, path
        return records
