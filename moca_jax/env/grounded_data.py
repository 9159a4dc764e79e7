"""ALFRED's own splits as a dataset root on the rebuilt floor plans (`data.source=alfred_grounded`).

`prepare_grounded_root(alfred_root, out_root, counts, frame_size=...)` is the generation stage of
that source. From the user's ALFRED folder (json_2.1.0: `<split>/<task>/<trial>/traj_data.json`)
it writes, under `out_root`:

- `scenes/FloorPlan<n>.json` (+ `index.json`): the floor plans the chosen trajectories need,
  rebuilt once (scene/grounded.py: seen ones from train + valid_seen, valid_unseen's from
  valid_unseen alone) and cached under a key of the builder's code and of the ALFRED folder;
- `<split>/<task>/<trial>/traj_data.json` for every chosen trajectory whose expert, replayed from
  its own initial state at `frame_size`, reaches all its goal conditions without a failed step:
  ALFRED's file with its interaction masks (`discrete_action.args`) replaced by the target's
  pixels in the rebuilt frames and a `sim` key (`frame_size`, `simulator`, `grounded`: floor plan,
  scene digest, source), so that `Env.reset` starts it on its floor plan and
  `iter_trajectory_frames` re-renders its T+1 frames, as for the simulator's own trajectories;
- `splits.json`: the kept trajectories, one entry per human annotation (ALFRED's language as it
  is), in the order they were chosen;
- `grounding.json`: every chosen trajectory kept or dropped, dropped ones under the category of
  their first failing step (`grounded.replay_trajectory`), each with its `annotations` and
  `path_len_weight` (len(plan.low_actions)), with the times. `dropped_annotations(root)` counts
  the dropped trajectories' episodes, which the evaluation scores as failures (`with_dropped`).

The trajectories of a split are chosen in a fixed pseudo-random order (a hash of each one's
`<task>/<trial>`), so that the first N mix task types and floor plans and a larger N extends a
smaller one. A rerun replays only what is new or stale (another builder, simulator version,
frame size or source file); a dropped trajectory is remembered, not replayed again.
"""

from __future__ import annotations

import copy
import hashlib
import json
import time
from collections import Counter
from pathlib import Path
from typing import Mapping

from moca_jax.env.env import Env
from moca_jax.env.grounded import ALL_SPLITS, build_scenes, choose, present_splits, replay_trajectory, resolve_layouts
from moca_jax.env.scene import grounded as gs
from moca_jax.env.scene.data import SceneError
from moca_jax.env.trajectory import SIMULATOR_VERSION, mask_args
from moca_jax.util import progress_bar, write_json

FORMAT = "moca_jax.grounded_data.v1"
SCENES_DIR = "scenes"
REPORT_FILE = "grounding.json"
SPLITS_FILE = "splits.json"


class GroundingError(ValueError):
    """An ALFRED folder or a request that cannot become a grounded dataset."""


def scenes_dir(data_root) -> Path:
    """Where a grounded data root keeps its rebuilt floor plans."""
    return Path(data_root) / SCENES_DIR


def builder_key() -> str:
    """What the rebuilt scenes and their replays depend on: the builder's, the catalogue's, the
    world rules' and the renderer's code, and the simulator's version."""
    from moca_jax.env import objects, render, world

    h = hashlib.sha256(SIMULATOR_VERSION.encode())
    for module in (gs, objects, world, render):
        h.update(Path(module.__file__).read_bytes())
    return h.hexdigest()[:12]


def _digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()[:12]


def _check_request(alfred_root: Path, counts: Mapping[str, int]) -> None:
    if not alfred_root.is_dir():
        raise GroundingError(f"config key 'data.alfred_root' is {str(alfred_root)!r}, which is not a folder; "
                             "expected ALFRED's json_2.1.0 (<root>/train/<task>/<trial>/traj_data.json, "
                             "valid_seen/, valid_unseen/), e.g. extracted from json_2.1.0.tar.xz")
    for split, n in counts.items():
        if split not in ALL_SPLITS:
            raise GroundingError(f"split {split!r}: only {', '.join(ALL_SPLITS)} have expert plans to replay "
                                 "(ALFRED's test splits have none)")
        if not isinstance(n, int) or n < 0:
            raise GroundingError(f"config key 'data.alfred_trajectories': {split}={n!r}, expected a count >= 0 "
                                 "(0 = every trajectory of the split)")
        if not (alfred_root / split).is_dir():
            raise GroundingError(f"{alfred_root / split}: no such split folder in the ALFRED folder "
                                 "(config key 'data.alfred_root')")


def _layouts_key(layouts: Path | None) -> str:
    """The layouts folder and a digest of its layout files ("none" without)."""
    if layouts is None:
        return "none"
    h = hashlib.sha256()
    for path in sorted(layouts.glob(gs.LAYOUT_FILE.format(n="*"))):
        h.update(path.name.encode() + path.read_bytes())
    return f"{layouts}:{h.hexdigest()[:12]}"


def ensure_scenes(alfred_root: Path, folder: Path, needed, *, layouts: Path | None = None,
                  progress: bool = True) -> dict[int, tuple]:
    """{n: (Scene, digest)} of the floor plans `needed`, built where missing or stale (another builder,
    ALFRED folder, set of its split folders or layouts) and kept in `folder`. `layouts`: ALFRED's
    gen/layouts folder, or None for navigable cells from the expert paths."""
    index_path = folder / "index.json"
    key = f"{builder_key()}/{_layouts_key(layouts)}"
    try:
        index = json.loads(index_path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        index = {}
    splits = list(present_splits(alfred_root))  # a split folder added since: more evidence, rebuilt
    if index.get("format") != gs.FORMAT or index.get("builder") != key or index.get("root") != str(alfred_root) \
            or index.get("splits") != splits:
        index = {"format": gs.FORMAT, "builder": key, "root": str(alfred_root), "splits": splits, "floor_plans": {}}
    plans = index["floor_plans"]
    missing = sorted(n for n in needed if f"FloorPlan{n}" not in plans or not gs.scene_file(folder, n).is_file())
    if missing:
        built = build_scenes(alfred_root, scene_nums=missing, layouts=layouts or "none", progress=progress)
        for n in missing:
            if n not in built:
                raise SceneError(f"FloorPlan{n}: no trajectory in {', '.join(gs.splits_for(n))} of {alfred_root} "
                                 "to rebuild it from")
            data = json.dumps(gs.scene_to_json(built[n])).encode()
            write_json(gs.scene_file(folder, n), gs.scene_to_json(built[n]), indent=None)
            plans[f"FloorPlan{n}"] = {"digest": _digest(data), "splits": list(gs.splits_for(n))}
        write_json(index_path, index)
    out = {}
    for n in sorted(needed):
        path = gs.scene_file(folder, n)
        out[n] = (gs.scene_from_json(json.loads(path.read_text()), str(path)), plans[f"FloorPlan{n}"]["digest"])
    return out


def grounded_copy(traj: dict, masks: dict, *, frame_size: int, floor_plan: int, scene_digest: str,
                  source: str, key: str) -> dict:
    """ALFRED's trajectory with the rebuilt frames' interaction masks and the `sim` key of a grounded one."""
    out = copy.deepcopy(traj)
    lows = out["plan"]["low_actions"]
    for k, mask in masks.items():
        lows[k]["discrete_action"]["args"] = mask_args(mask)
    out["sim"] = {"simulator": SIMULATOR_VERSION, "frame_size": int(frame_size),
                  "grounded": {"format": FORMAT, "floor_plan": int(floor_plan), "scene_digest": scene_digest,
                               "source": source, "key": key}}
    return out


def prepare_grounded_root(alfred_root, out_root, counts: Mapping[str, int], *, frame_size: int = 300,
                          layouts="", progress: bool = True) -> dict:
    """Write (or complete) the grounded dataset of `counts` ({split: trajectories, 0 = all}); returns
    the report also written to `<out_root>/grounding.json` (see the module docstring). `layouts`:
    ALFRED's gen/layouts folder ("" = beside the ALFRED folder, `grounded.default_layouts`; "none"
    = navigable cells from the expert paths)."""
    t0 = time.perf_counter()
    if not str(alfred_root or ""):
        raise GroundingError("config key 'data.alfred_root' is empty; with data.source=alfred_grounded it names "
                             "ALFRED's json_2.1.0 folder (<root>/train/<task>/<trial>/traj_data.json, ...)")
    alfred_root, out = Path(alfred_root).expanduser().resolve(), Path(out_root)
    counts = dict(counts)
    _check_request(alfred_root, counts)
    try:
        layouts_dir = resolve_layouts(alfred_root, layouts)
    except FileNotFoundError as e:
        raise GroundingError(str(e)) from None
    chosen = {split: choose(alfred_root, split, n) for split, n in counts.items()}
    trajs = {split: [(p, gs.read_traj(p)) for p in paths] for split, paths in chosen.items()}
    needed = {t["scene"]["scene_num"] for items in trajs.values() for _, t in items}
    t_read = time.perf_counter() - t0
    floors = ensure_scenes(alfred_root, scenes_dir(out), needed, layouts=layouts_dir, progress=progress)
    t_scenes = time.perf_counter() - t0 - t_read

    try:
        old = json.loads((out / REPORT_FILE).read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        old = {}
    old_records = old.get("trajectories", {}) if old.get("format") == FORMAT else {}
    env = Env(frame_size)
    records: dict[str, dict] = {}
    splits_json: dict[str, list] = {}
    summary: dict[str, dict] = {}
    replayed = 0
    t1 = time.perf_counter()
    total = sum(len(v) for v in trajs.values())
    with progress_bar(total=total, desc="ground ALFRED trajectories", unit="traj", disable=not progress) as bar:
        for split, items in trajs.items():
            recs = records[split] = {}
            entries = splits_json[split] = []
            cats: Counter = Counter()
            for path, traj in items:
                task = f"{path.parent.parent.name}/{path.parent.name}"
                num = traj["scene"]["scene_num"]
                floor, digest = floors[num]
                key = _digest(json.dumps([digest, frame_size, SIMULATOR_VERSION,
                                          _digest(path.read_bytes())]).encode())
                dest = out / split / task / gs.TRAJ_FILE
                prev = old_records.get(split, {}).get(task)
                if prev and prev.get("key") == key and (not prev["kept"] or dest.is_file()):
                    rec = prev
                else:
                    masks: dict = {}
                    r = replay_trajectory(env, floor, traj, str(path), masks=masks)
                    replayed += 1
                    kept = r["success"] and r["clean"]
                    rec = {"key": key, "kept": kept, "floor_plan": num,
                           "category": "" if kept else (r["category"] or "a step failed, the goal was met anyway"),
                           "failure": r["failure"]}
                    if kept:
                        write_json(dest, grounded_copy(traj, masks, frame_size=frame_size, floor_plan=num,
                                                       scene_digest=digest, source=f"{split}/{task}", key=key),
                                   indent=None)
                    elif dest.is_file():
                        dest.unlink()  # kept before, stale now
                n_anns = len(traj["turk_annotations"]["anns"])
                # its episodes and their L* (what dropped_annotations counts without the ALFRED folder)
                rec = recs[task] = {**rec, "annotations": n_anns, "path_len_weight": len(traj["plan"]["low_actions"])}
                if rec["kept"]:
                    entries += [{"repeat_idx": i, "task": task} for i in range(n_anns)]
                else:
                    cats[rec["category"]] += 1
                bar.update(1)
            kept = sum(r["kept"] for r in recs.values())
            summary[split] = {"chosen": len(items), "kept": kept, "dropped": len(items) - kept,
                              "annotations": len(entries), "dropped_by_category": dict(cats.most_common())}
    t_replay = time.perf_counter() - t1
    write_json(out / SPLITS_FILE, splits_json)
    report = {"format": FORMAT, "alfred_root": str(alfred_root), "layouts": str(layouts_dir or "none"),
              "frame_size": frame_size, "splits": summary,
              "floor_plans": len(floors), "replayed_now": replayed,
              "seconds": {"read": round(t_read, 2), "scenes": round(t_scenes, 2), "replay": round(t_replay, 2),
                          "total": round(time.perf_counter() - t0, 2)},
              "trajectories": records}
    write_json(out / REPORT_FILE, report)
    return report


def dropped_annotations(data_root) -> dict[str, dict]:
    """{split: {"trajectories", "annotations", "path_len_weight"}} of the trajectories the replay
    dropped from the grounded root `data_root`: how many, their annotations (= the episodes that
    ALFRED's evaluation scores and this root's splits.json leaves out) and the sum of those
    episodes' L* (len(plan.low_actions), for path-length-weighted rates). From each record's
    `annotations` / `path_len_weight`, or, in reports written before records had them, from its
    source `<alfred_root>/<split>/<task>/traj_data.json`. A missing or unreadable grounding.json
    or source file is a GroundingError naming it."""
    path = Path(data_root) / REPORT_FILE
    try:
        report = json.loads(path.read_text())
        records = report["trajectories"]
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as e:
        raise GroundingError(f"{path}: cannot read the grounding report of this data.source=alfred_grounded "
                             f"root ({type(e).__name__}: {e}); expected the file prepare_grounded_root writes "
                             "(rerun the preparation, e.g. python train.py --config configs/alfred_cpu.py)") from None
    out = {}
    for split, recs in records.items():
        n = {"trajectories": 0, "annotations": 0, "path_len_weight": 0}
        for task, rec in recs.items():
            if rec["kept"]:
                continue
            if "annotations" in rec and "path_len_weight" in rec:
                anns, length = rec["annotations"], rec["path_len_weight"]
            else:
                src = Path(report.get("alfred_root", "")) / split / task / gs.TRAJ_FILE
                try:
                    traj = json.loads(src.read_text())
                    anns, length = len(traj["turk_annotations"]["anns"]), len(traj["plan"]["low_actions"])
                except (OSError, json.JSONDecodeError, KeyError, TypeError) as e:
                    raise GroundingError(f"{src}: the source of dropped trajectory {split}/{task} in {path} cannot "
                                         f"be read ({type(e).__name__}: {e}); its annotations are counted from it "
                                         "(the report's alfred_root is ALFRED's json folder)") from None
            n["trajectories"] += 1
            n["annotations"] += anns
            n["path_len_weight"] += anns * length
        out[split] = n
    return out


def format_report(report: dict) -> str:
    """The grounding report as a few lines: kept and dropped per split, dropped by category."""
    lines = []
    for split, s in report["splits"].items():
        lines.append(f"{split}: {s['kept']}/{s['chosen']} ALFRED trajectories kept ({s['annotations']} annotations), "
                     f"{s['dropped']} dropped")
        lines += [f"  dropped, {k}: {v}" for k, v in s["dropped_by_category"].items()]
    sec = report["seconds"]
    lines.append(f"{report['floor_plans']} floor plans; {report['replayed_now']} replayed now; "
                 f"{sec['total']:.1f} s (scenes {sec['scenes']:.1f} s, replay {sec['replay']:.1f} s)")
    return "\n".join(lines)


__all__ = ["prepare_grounded_root", "dropped_annotations", "ensure_scenes", "grounded_copy", "choose", "scenes_dir",
           "builder_key", "format_report", "GroundingError", "SCENES_DIR", "REPORT_FILE", "FORMAT"]
