"""The dataset generator: expert trajectories in ALFRED's layout, and their replay.

`generate_dataset` writes `<out>/<split>/<task_dir>/<trial>/traj_data.json` and `<out>/splits.json`
(ALFRED's oct21 format: one entry per annotation). Trajectory `index` of `split` is a pure
function of `(split, index, seed)`: its scene, task, expert plan, language and trial id. So a
rerun after a crash regenerates exactly the missing files and leaves the others alone; a file
is written under a temporary name and renamed, so no half-written trajectory ever carries the
final name (leftover `*.tmp*` files are ignored and replaced). A trajectory made by a different
version of the simulator's code (`sim.simulator`, a hash of its sources) is regenerated too:
it may no longer replay in the current simulator.

Frames are not stored: the simulator re-renders them deterministically from the trajectory
(`moca_jax.env.iter_trajectory_frames`), which keeps a dataset of 280 trajectories at a few MB.
"""

from __future__ import annotations

import json
import multiprocessing
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from moca_jax import alfred_spec as spec
from moca_jax.env import env as envlib
from moca_jax.env import expert
from moca_jax.env import trajectory as trajlib
from moca_jax.util import exit_with_parent, progress_bar, write_json

SPLITS = ("train", "valid_seen", "valid_unseen")
TRAJ_FILE = "traj_data.json"


class GenerateError(ValueError):
    """Bad generator input (an unknown split, a negative count, a corrupt output folder)."""


def make_trajectory(split: str, index: int, seed: int, frame_size: int = spec.FRAME_SIZE,
                    env=None) -> tuple[str, dict]:
    """Trajectory `index` of `split`: (relative folder `<task_dir>/<trial>`, traj dict)."""
    try:
        traj = expert.expert_trajectory(split, index, seed, frame_size=frame_size, env=env)
    except expert.ExpertFailure as e:  # (has not happened with the procedural scenes)
        raise GenerateError(f"trajectory {split}[{index}] (seed {seed}): {e}") from None
    return f"{traj['sim']['task_dir']}/{traj['task_id']}", traj


def trial_name(split: str, index: int, seed: int) -> str:
    """The trial folder name of trajectory `index` of `split` (known before planning it)."""
    return trajlib.trial_id("sim", split, index, seed)


def existing_trials(out: Path, split: str) -> dict[str, list[Path]]:
    """Every `<task_dir>/<trial>/traj_data.json` of `split` on disk, by trial folder name: one
    listing of the split (a glob per trajectory would list every task folder again)."""
    found: dict[str, list[Path]] = {}
    for f in sorted((out / split).glob(f"*/*/{TRAJ_FILE}")):
        found.setdefault(f.parent.name, []).append(f)
    return found


def find_existing(out: Path, split: str, index: int, seed: int,
                  frame_size: int = spec.FRAME_SIZE,
                  on_disk: dict[str, list[Path]] | None = None) -> str | None:
    """`<task_dir>/<trial>` of a complete, valid trajectory already on disk, else None.
    `on_disk`: `existing_trials(out, split)`, when many trajectories are looked up."""
    trial = trial_name(split, index, seed)
    if on_disk is None:
        on_disk = {trial: sorted((out / split).glob(f"*/{trial}/{TRAJ_FILE}"))}
    found = None
    for f in on_disk.get(trial, []):
        if found is None and _valid_existing(f, frame_size):
            found = f"{f.parent.parent.name}/{trial}"
        else:  # broken, or made by another simulator version: it is replaced
            f.unlink()
    return found


def _valid_existing(path: Path, frame_size: int) -> bool:
    """An existing trajectory counts as done only if it parses, passes the schema check and was
    made by this version of the simulator (its scenes, rules, renderer and expert) at this frame
    size (its masks are drawn on that frame)."""
    try:
        traj = json.loads(path.read_text())
        trajlib.check_traj(traj, str(path))
    except (OSError, ValueError, KeyError, TypeError):
        return False
    sim = traj.get("sim", {})
    return sim.get("simulator") == trajlib.SIMULATOR_VERSION and sim.get("frame_size") == frame_size


_WORKER_ENV = None  # one Env per process, reused across its jobs


def _job(args):
    out_dir, split, index, seed, frame_size = args
    global _WORKER_ENV
    env = _WORKER_ENV
    if env is None or env.frame_size != frame_size:
        env = _WORKER_ENV = envlib.Env(frame_size=frame_size)
    rel, traj = make_trajectory(split, index, seed, frame_size, env=env)
    target = Path(out_dir) / split / rel / TRAJ_FILE
    for stale in target.parent.glob(f"{TRAJ_FILE}.tmp*"):  # left by a crashed earlier run
        stale.unlink(missing_ok=True)
    write_json(target, traj, indent=1)
    return split, index, rel


def _parse_counts(counts: dict[str, int]) -> dict[str, int]:
    out = {}
    for split, n in counts.items():
        if split not in SPLITS:
            raise GenerateError(f"unknown split {split!r}: expected one of {', '.join(SPLITS)}")
        if not isinstance(n, int) or n < 0:
            raise GenerateError(f"split {split!r}: trajectory count must be a non-negative integer, got {n!r}")
        out[split] = n
    return out


def generate_dataset(out_dir, counts: dict[str, int], seed: int, workers: int = 1,
                     frame_size: int = 300, progress: bool = True) -> Path:
    """Write `counts[split]` expert trajectories per split under `out_dir`; returns `out_dir`.

    Idempotent: existing valid trajectories are kept, missing or broken ones are (re)made.
    `splits.json` lists every annotation of the requested trajectories.
    """
    out = Path(out_dir)
    counts = _parse_counts(dict(counts))
    if workers < 1:
        raise GenerateError(f"workers must be >= 1, got {workers}")
    out.mkdir(parents=True, exist_ok=True)
    locations: dict[tuple[str, int], str] = {}
    todo = []
    for split, n in counts.items():
        on_disk = existing_trials(out, split)
        for i in range(n):
            rel = find_existing(out, split, i, seed, frame_size, on_disk)
            if rel is None:
                todo.append((str(out), split, i, seed, frame_size))
            else:
                locations[split, i] = rel
    bar = progress_bar(total=sum(counts.values()), initial=sum(counts.values()) - len(todo),
               desc="expert trajectories", unit="traj", disable=not progress)
    with bar:
        if workers == 1 or len(todo) <= 1:
            for job in todo:
                split, i, rel = _job(job)
                locations[split, i] = rel
                bar.update(1)
        else:
            # spawn, not fork: the caller may have started JAX's threads (the training pipeline)
            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=exit_with_parent) as pool:
                for split, i, rel in pool.map(_job, todo, chunksize=max(1, len(todo) // (8 * workers))):
                    locations[split, i] = rel
                    bar.update(1)
    write_splits(out, counts, locations)
    return out


def write_splits(out: Path, counts: dict[str, int], locations: dict[tuple[str, int], str]) -> Path:
    """`splits.json` in oct21 format; splits not generated now but listed before are kept."""
    path = out / "splits.json"
    splits: dict[str, list] = {}
    if path.exists():
        try:
            splits = json.loads(path.read_text())
        except json.JSONDecodeError:
            splits = {}  # a corrupt split file is rebuilt
    for split, n in counts.items():
        entries = []
        for i in range(n):
            rel = locations[split, i]
            traj = json.loads((out / split / rel / TRAJ_FILE).read_text())
            for r in range(len(traj["turk_annotations"]["anns"])):
                entries.append({"repeat_idx": r, "task": rel})
        splits[split] = entries
    write_json(path, splits, indent=1)
    return path


# ----------------------------------------------------------------------------------------------
# replay


def iter_split_trajs(root, split: str):
    """(relative folder, traj dict) of every trajectory of `split` listed in `<root>/splits.json`
    (or, without one, found on disk), each once."""
    root = Path(root)
    path = root / "splits.json"
    if path.exists():
        splits = json.loads(path.read_text())
        if split not in splits:
            raise GenerateError(f"{path}: has no split {split!r} (it has {', '.join(splits)})")
        rels = list(dict.fromkeys(e["task"] for e in splits[split]))
    else:
        if not (root / split).is_dir():
            raise GenerateError(f"{root}: no splits.json and no {split}/ folder")
        rels = sorted(str(p.parent.relative_to(root / split)) for p in (root / split).glob(f"*/*/{TRAJ_FILE}"))
    for rel in rels:
        f = root / split / rel / TRAJ_FILE
        try:
            traj = json.loads(f.read_text())
        except FileNotFoundError:
            raise GenerateError(f"{f}: listed in splits.json but missing (rerun generate)") from None
        except json.JSONDecodeError as e:
            raise GenerateError(f"{f}: not valid JSON ({e})") from None
        yield rel, traj


def replay_traj(env, traj: dict, render_nav: bool = True) -> dict:
    """Replay a trajectory's expert low actions from its initial state, with its own masks.

    Also checks ALFRED's subgoal criterion (`Env.subgoal_satisfied`) right after the last low
    action of every manipulation subgoal (GotoLocation is MOCA's visibility-dependent
    criterion, not a property of the plan, so it is not checked here).
    `render_nav=False` applies navigation actions to the world directly, which is what
    Env.step does for them, without rendering the frame in between (a faster check; the next
    interaction renders its frame as usual).
    """
    env.reset(traj)
    size = env.frame_size
    low = traj["plan"]["low_actions"]
    high = traj["plan"]["high_pddl"]
    failures, subgoal_failures = [], []
    stored = int(traj.get("sim", {}).get("frame_size", spec.FRAME_SIZE))
    for t, la in enumerate(low):
        action = la["discrete_action"]["action"]
        mask = None
        if spec.has_interaction(action):
            # Masks are RLE over the frame the expert saw (ALFRED: 300x300; `sim.frame_size`).
            mask = trajlib.rle_decode(la["discrete_action"]["args"]["mask"], stored)
            if size != stored:
                mask = _resize_mask(mask, size)
        if render_nav or mask is not None:
            _, info = env.step(action, mask)
            ok, err = info.success, info.error
        else:
            r = env.world.apply(action)
            ok, err = r.success, r.error
        if not ok:
            failures.append((t, action, err))
        hi = la["high_idx"]
        last_of_subgoal = t + 1 == len(low) or low[t + 1]["high_idx"] != hi
        if last_of_subgoal and high[hi]["discrete_action"]["action"] != "GotoLocation" \
                and not env.subgoal_satisfied(hi):
            subgoal_failures.append(hi)
    met, total = env.goal_conditions()
    return {"success": bool(env.goal_satisfied()), "met": met, "total": total, "failures": failures,
            "subgoal_failures": subgoal_failures, "steps": len(low)}


def _resize_mask(mask, size):
    import cv2
    import numpy as np

    return cv2.resize(mask.astype(np.uint8), (size, size), interpolation=cv2.INTER_NEAREST).astype(bool)


_REPLAY_ENV = None


def _replay_job(args):
    global _REPLAY_ENV
    root, split, rel, frame_size, render_nav = args
    if _REPLAY_ENV is None or _REPLAY_ENV.frame_size != frame_size:
        _REPLAY_ENV = envlib.Env(frame_size=frame_size)
    traj = json.loads((Path(root) / split / rel / TRAJ_FILE).read_text())
    return rel, traj["task_type"], replay_traj(_REPLAY_ENV, traj, render_nav)


def replay_dataset(root, split: str, frame_size: int = spec.FRAME_SIZE, progress: bool = True,
                   workers: int = 1, render_nav: bool = True) -> dict:
    """Replay every expert of a split: {task_type | 'all': {episodes, success_rate,
    goal_condition_rate, failed}}. An episode fails if any low action or subgoal check fails
    or the goal is not met at the end."""
    rels = [rel for rel, _ in iter_split_trajs(root, split)]
    jobs = [(str(root), split, rel, frame_size, render_nav) for rel in rels]
    per = defaultdict(lambda: {"episodes": 0, "successes": 0, "met": 0, "total": 0, "failed": []})
    bar = progress_bar(total=len(jobs), desc=f"replay {split}", unit="traj", disable=not progress)

    def add(rel, task_type, r):
        ok = r["success"] and not r["failures"] and not r["subgoal_failures"]
        for key in ("all", task_type):
            p = per[key]
            p["episodes"] += 1
            p["successes"] += int(ok)
            p["met"] += r["met"]
            p["total"] += r["total"]
            if not ok:
                p["failed"].append(rel)
        bar.update(1)
    with bar:
        if workers <= 1:
            for job in jobs:
                add(*_replay_job(job))
        else:
            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=exit_with_parent) as pool:
                for res in pool.map(_replay_job, jobs, chunksize=max(1, len(jobs) // (8 * workers))):
                    add(*res)
    out = {}
    for key, p in per.items():
        out[key] = {"episodes": p["episodes"], "success_rate": p["successes"] / max(p["episodes"], 1),
                    "goal_condition_rate": p["met"] / max(p["total"], 1), "failed": p["failed"]}
    return out


__all__ = ["generate_dataset", "make_trajectory", "trial_name", "find_existing", "write_splits",
           "iter_split_trajs", "replay_traj", "replay_dataset", "GenerateError", "SPLITS"]
