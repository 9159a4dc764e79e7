"""ALFRED's `traj_data.json`: validated reading and atomic writing, split files, data roots.

The same reader loads ALFRED's own files and the simulator's. Every problem a user's file can
have (corrupt JSON, a missing field, a wrong type, an unknown action) is one `DataError` that
names the file, the field path (`plan.low_actions[12].discrete_action.action`) and what was
expected.

Layout: `<root>/<split>/<task>/traj_data.json`, where `task` is the split file's entry
(`<task_type>-<obj>-<mrecep>-<parent>-<scene>/trial_T...` for train/valid, a bare
`trial_T...` for ALFRED's test splits). Split files use ALFRED's `oct21.json` format:
`{split: [{"repeat_idx": r, "task": task}, ...]}`, one entry per language annotation.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from moca_jax.alfred_spec import (
    API_ACTION,
    HIGH_ACTIONS,
    LOW_ACTIONS,
    TASK_TYPES,
    has_interaction,
)
from moca_jax.util import write_json

TRAJ_FILE = "traj_data.json"


class DataError(ValueError):
    """A data file that cannot be used; the message names the file, the field and the expectation."""


# ----------------------------------------------------------------------------------------------
# writing and reading JSON


def atomic_write_json(path: Path, data: Any, indent: int | None = None) -> None:
    """The data's JSON files (trajectories, pp records, indexes): keys in their order and text
    as it is (no ASCII escapes), written atomically by `moca_jax.util.write_json`."""
    write_json(path, data, indent=indent, sort_keys=False, ensure_ascii=False)


def read_json(path: str | os.PathLike, what: str = "JSON file") -> Any:
    """Parse a JSON file; a missing, truncated or corrupt file is a `DataError` naming it."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DataError(f"{path}: {what} does not exist") from None
    except UnicodeDecodeError as e:
        raise DataError(f"{path}: not UTF-8 text ({e}); expected a {what}") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        # A JSON document ends by closing its top-level object or list; a cut-off file does not.
        hint = " (the file looks truncated)" if not text.rstrip().endswith(("}", "]")) else ""
        raise DataError(
            f"{path}: invalid JSON at line {e.lineno} column {e.colno}{hint}: {e.msg}; expected a {what}"
        ) from None


# ----------------------------------------------------------------------------------------------
# validation


_TYPE_NAMES = {dict: "an object", list: "a list", str: "a string", int: "an integer",
               bool: "a boolean", float: "a number"}


def _type_desc(tp) -> str:
    if isinstance(tp, tuple):
        return " or ".join(_type_desc(t) for t in tp)
    return _TYPE_NAMES.get(tp, tp.__name__)


class _Checker:
    """Field access with errors that say `<file>: <field path>: <problem>; expected <what>`."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, path: str, problem: str, expected: str) -> DataError:
        return DataError(f"{self.source}: {path or '<top level>'}: {problem}; expected {expected}")

    def is_type(self, value, tp) -> bool:
        # JSON has no int/bool distinction in Python's eyes: True is an int, so exclude it.
        if isinstance(value, bool) and bool not in (tp if isinstance(tp, tuple) else (tp,)):
            return False
        return isinstance(value, tp)

    def typed(self, value, path: str, tp, expected: str | None = None):
        if not self.is_type(value, tp):
            raise self.fail(path, f"has type {type(value).__name__} ({_short(value)})", expected or _type_desc(tp))
        return value

    def req(self, obj: dict, key: str, path: str, tp, expected: str | None = None):
        full = f"{path}.{key}" if path else key
        if key not in obj:
            raise self.fail(full, "missing required field", expected or _type_desc(tp))
        return self.typed(obj[key], full, tp, expected)

    def opt(self, obj: dict, key: str, path: str, tp, expected: str | None = None):
        if key not in obj:
            return None
        return self.req(obj, key, path, tp, expected)

    def numbers(self, value, path: str, n: int):
        self.typed(value, path, list, f"a list of {n} numbers")
        if len(value) != n or not all(self.is_type(v, (int, float)) for v in value):
            raise self.fail(path, f"is {_short(value)}", f"a list of {n} numbers")


def _short(value, limit: int = 60) -> str:
    text = json.dumps(value) if not isinstance(value, str) else repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def validate_rle_structure(chk: _Checker, rle, path: str) -> None:
    """`[[start, length], ...]` of non-negative integers (bounds are checked by `rle.decode`)."""
    chk.typed(rle, path, list, "an RLE mask [[start, length], ...]")
    for j, run in enumerate(rle):
        if (not isinstance(run, list) or len(run) != 2 or not all(chk.is_type(v, int) for v in run)
                or run[0] < 0 or run[1] < 0):
            raise chk.fail(f"{path}[{j}]", f"is {_short(run)}", "a run [start, length] of two non-negative integers")


def is_test_format(traj: Mapping) -> bool:
    """ALFRED's test files have no `plan` and no `task_type` (only scene, task_id, annotations)."""
    return "plan" not in traj and "task_type" not in traj


def validate_traj(traj: Any, source: str = "<traj>", *, test: bool | None = None) -> dict:
    """Check a trajectory dict against ALFRED's schema; returns it unchanged.

    `test=None` infers the format: a file with neither `plan` nor `task_type` is a test file
    (language and scene only); one with just one of them is an error naming the other.
    """
    chk = _Checker(source)
    chk.typed(traj, "", dict, "a trajectory object (ALFRED's traj_data.json)")
    if test is None:
        test = is_test_format(traj)
    chk.req(traj, "task_id", "", str)
    scene = chk.req(traj, "scene", "", dict)
    chk.req(scene, "floor_plan", "scene", str, "a string such as 'FloorPlan2'")
    chk.req(scene, "scene_num", "scene", int)
    turk = chk.req(traj, "turk_annotations", "", dict)
    anns = chk.req(turk, "anns", "turk_annotations", list, "a list of language annotations")
    if not anns:
        raise chk.fail("turk_annotations.anns", "is empty", "at least one annotation")
    for r, ann in enumerate(anns):
        p = f"turk_annotations.anns[{r}]"
        chk.typed(ann, p, dict)
        chk.req(ann, "task_desc", p, str)
        descs = chk.req(ann, "high_descs", p, list, "a list of strings")
        for k, d in enumerate(descs):
            chk.typed(d, f"{p}.high_descs[{k}]", str)
    if test:
        return traj

    task_type = chk.req(traj, "task_type", "", str)
    if task_type not in TASK_TYPES:
        raise chk.fail("task_type", f"unknown task type {task_type!r}", f"one of {', '.join(TASK_TYPES)}")
    chk.req(traj, "pddl_params", "", dict)
    plan = chk.req(traj, "plan", "", dict)
    high = chk.req(plan, "high_pddl", "plan", list, "a list of subgoals")
    if not high:
        raise chk.fail("plan.high_pddl", "is empty", "at least one subgoal")
    for i, h in enumerate(high):
        p = f"plan.high_pddl[{i}]"
        chk.typed(h, p, dict)
        idx = chk.req(h, "high_idx", p, int)
        if idx != i:
            raise chk.fail(f"{p}.high_idx", f"is {idx}", f"{i} (subgoals numbered in order)")
        da = chk.req(h, "discrete_action", p, dict)
        action = chk.req(da, "action", f"{p}.discrete_action", str)
        if action not in HIGH_ACTIONS:
            raise chk.fail(f"{p}.discrete_action.action", f"unknown high-level action {action!r}",
                           f"one of {', '.join(HIGH_ACTIONS)}")
        chk.req(da, "args", f"{p}.discrete_action", list)
        pa = chk.req(h, "planner_action", p, dict)
        chk.req(pa, "action", f"{p}.planner_action", str)

    low = chk.req(plan, "low_actions", "plan", list, "a list of low-level actions")
    if not low:
        raise chk.fail("plan.low_actions", "is empty", "at least one low-level action")
    prev_high = 0
    for t, a in enumerate(low):
        p = f"plan.low_actions[{t}]"
        chk.typed(a, p, dict)
        hi = chk.req(a, "high_idx", p, int)
        if not prev_high <= hi < len(high):
            raise chk.fail(f"{p}.high_idx", f"is {hi}",
                           f"a subgoal index in [{prev_high}, {len(high) - 1}] (non-decreasing, within plan.high_pddl)")
        prev_high = hi
        da = chk.req(a, "discrete_action", p, dict)
        action = chk.req(da, "action", f"{p}.discrete_action", str)
        if action not in LOW_ACTIONS:
            raise chk.fail(f"{p}.discrete_action.action", f"unknown action {action!r}",
                           f"one of {', '.join(LOW_ACTIONS)}")
        args = chk.req(da, "args", f"{p}.discrete_action", dict)
        api = chk.req(a, "api_action", p, dict)
        api_name = chk.req(api, "action", f"{p}.api_action", str)
        if api_name != API_ACTION[action]:
            raise chk.fail(f"{p}.api_action.action", f"is {api_name!r} but discrete_action.action is {action!r}",
                           repr(API_ACTION[action]))
        if has_interaction(action):
            pa = f"{p}.discrete_action.args"
            validate_rle_structure(chk, chk.req(args, "mask", pa, list, "an RLE mask [[start, length], ...]"),
                                   f"{pa}.mask")
            chk.numbers(chk.req(args, "bbox", pa, list, "a list of 4 numbers"), f"{pa}.bbox", 4)
            chk.numbers(chk.req(args, "point", pa, list, "a list of 2 numbers"), f"{pa}.point", 2)
            chk.req(api, "objectId", f"{p}.api_action", str)
            if action == "PutObject":
                chk.req(api, "receptacleObjectId", f"{p}.api_action", str)

    images = chk.req(traj, "images", "", list, "a list of {low_idx, high_idx, image_name}")
    for k, im in enumerate(images):
        p = f"images[{k}]"
        chk.typed(im, p, dict)
        chk.req(im, "low_idx", p, int)
        chk.req(im, "high_idx", p, int)
        chk.req(im, "image_name", p, str)
    return traj


def load_traj(path: str | os.PathLike, *, test: bool | None = None) -> dict:
    """Read and validate one `traj_data.json` (see `validate_traj` for `test`)."""
    return validate_traj(read_json(path, "trajectory file (traj_data.json)"), str(path), test=test)


def save_traj(path: str | os.PathLike, traj: dict, *, test: bool | None = None) -> None:
    """Validate, then write atomically (a failed write leaves any old file intact)."""
    validate_traj(traj, str(path), test=test)
    atomic_write_json(Path(path), traj)


# ----------------------------------------------------------------------------------------------
# split files and data roots


@dataclass(frozen=True)
class SplitEntry:
    task: str
    repeat_idx: int


def parse_splits(data: Any, source: str) -> dict[str, list[SplitEntry]]:
    chk = _Checker(source)
    chk.typed(data, "", dict, "a split file {split: [{repeat_idx, task}, ...]} (ALFRED's oct21.json format)")
    out: dict[str, list[SplitEntry]] = {}
    for split, entries in data.items():
        chk.typed(entries, split, list, "a list of {repeat_idx, task} entries")
        parsed = []
        for k, e in enumerate(entries):
            p = f"{split}[{k}]"
            chk.typed(e, p, dict, "an entry {repeat_idx, task}")
            task = chk.req(e, "task", p, str, "a task path such as '<task_dir>/trial_T...'")
            r = chk.req(e, "repeat_idx", p, int)
            if r < 0 or not task or task.startswith("/") or ".." in task.split("/"):
                raise chk.fail(p, f"is {_short(e)}", "a relative task path and a non-negative repeat_idx")
            parsed.append(SplitEntry(task, r))
        out[split] = parsed
    return out


def load_splits(path: str | os.PathLike) -> dict[str, list[SplitEntry]]:
    """Read a split file (`oct21.json` format), validated."""
    return parse_splits(read_json(path, "split file (oct21.json format)"), str(path))


def resolve_splits_file(root: str | os.PathLike, splits_file: str | os.PathLike | None = None) -> Path:
    """The split file of a data root: the given one, else `<root>/splits.json` (the simulator's),
    else ALFRED's `<root>/../splits/oct21.json` (beside `data/json_2.1.0/`)."""
    if splits_file:
        path = Path(splits_file)
        if not path.is_file():
            raise DataError(f"{path}: split file does not exist")
        return path
    root = Path(root)
    candidates = [root / "splits.json", root.parent / "splits" / "oct21.json"]
    for path in candidates:
        if path.is_file():
            return path
    raise DataError(f"{root}: no split file found (tried {', '.join(map(str, candidates))}); "
                    "pass one explicitly (ALFRED's data/splits/oct21.json)")


def is_test_split(split: str) -> bool:
    return split.startswith("tests")


@dataclass
class TrajRef:
    """One trajectory of a split and the annotations (repeat_idx) the split file lists for it."""

    root: Path
    split: str
    task: str
    repeat_idxs: list[int] = field(default_factory=list)

    @property
    def dir(self) -> Path:
        return self.root / self.split / self.task

    @property
    def path(self) -> Path:
        return self.dir / TRAJ_FILE

    def missing(self) -> DataError:
        """The error for a trajectory the split file lists and the root lacks (part of a release)."""
        return DataError(f"{self.path}: trajectory file does not exist (listed in the split file as {self.split}: "
                         f"{self.task!r}); for the part of a release under {self.root}, write the split file of "
                         f"the trajectories present with `python -m moca_jax.data subset-splits --root "
                         f"{self.root}` (<root>/splits.json, read before ALFRED's splits/oct21.json)")

    def load(self) -> dict:
        if not self.path.is_file():
            raise self.missing()
        traj = load_traj(self.path, test=True if is_test_split(self.split) else None)
        anns = traj["turk_annotations"]["anns"]
        for r in self.repeat_idxs:
            if r >= len(anns):
                raise DataError(f"{self.path}: turk_annotations.anns: the split file lists repeat_idx {r} "
                                f"but the file has {len(anns)} annotations; expected repeat_idx < {len(anns)}")
        return traj


def iter_split(root: str | os.PathLike, splits: Mapping[str, list[SplitEntry]] | str | os.PathLike,
               split: str) -> Iterator[TrajRef]:
    """The trajectories of one split in split-file order, each with its annotations' repeat_idx."""
    if not isinstance(splits, Mapping):
        splits = load_splits(splits)
    if split not in splits:
        raise DataError(f"split {split!r} is not in the split file; it has {', '.join(splits) or 'no splits'}")
    root = Path(root)
    refs: dict[str, TrajRef] = {}
    for e in splits[split]:
        ref = refs.get(e.task)
        if ref is None:
            ref = refs[e.task] = TrajRef(root, split, e.task)
        ref.repeat_idxs.append(e.repeat_idx)
    yield from refs.values()


__all__ = [
    "DataError", "TRAJ_FILE", "load_traj", "save_traj", "validate_traj", "is_test_format",
    "load_splits", "parse_splits", "resolve_splits_file", "iter_split", "SplitEntry", "TrajRef",
    "is_test_split", "read_json", "atomic_write_json",
]
