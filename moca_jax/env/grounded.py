"""ALFRED's own expert trajectories replayed on the ALFRED-grounded floor plans (scene/grounded.py).

`build_scenes(root, out)` writes every floor plan's Scene (`alfred-scenes`); `replay_split(root,
split)` replays each trajectory of a split from its own initial state (`alfred-replay`): the
navigation actions on the grid, each interaction through the Env's mask path with the target's
pixels in the rendered frame (so the target must be in view, in reach and valid for the action),
and the goal conditions of `task_type` / `pddl_params` checked at the end. A trajectory that does
not reach them is counted under the category of its first failing step (`failure_category`).
"""

from __future__ import annotations

import hashlib
import re
import time
from collections import Counter
from pathlib import Path

import numpy as np

from moca_jax import alfred_spec as spec
from moca_jax.env.env import Env, EnvError
from moca_jax.env.scene import grounded as gs
from moca_jax.env.trajectory import rle_decode
from moca_jax.util import progress_bar, write_json

ALL_SPLITS = ("train", "valid_seen", "valid_unseen")


def choose(alfred_root, split: str, n: int) -> list[Path]:
    """The first `n` (0 = all) trajectory files of a split in a fixed pseudo-random order (a hash
    of each one's `<task>/<trial>`): the first n mix task types and floor plans, and a larger n
    extends a smaller one."""
    paths = list(gs.iter_split_files(alfred_root, split))
    paths.sort(key=lambda p: hashlib.sha1(f"{p.parent.parent.name}/{p.parent.name}".encode()).hexdigest())
    return paths[:n] if n > 0 else paths


def present_splits(root) -> tuple[str, ...]:
    """The splits of ALL_SPLITS whose folder `root` holds (part of a release may hold only some);
    FileNotFoundError for a root that holds none."""
    root = Path(root)
    present = tuple(s for s in ALL_SPLITS if (root / s).is_dir())
    if not present:
        raise FileNotFoundError(f"{root}: no split folder {', '.join(ALL_SPLITS)} (expected ALFRED's json_2.1.0 "
                                f"layout <root>/<split>/<task>/<trial>/{gs.TRAJ_FILE})")
    return present


def default_layouts(root) -> Path:
    """Where ALFRED's repository keeps its layouts beside json_2.1.0: `<root>/../../gen/layouts`
    (alfred/data/json_2.1.0 and alfred/gen/layouts)."""
    return Path(root).resolve().parent.parent / "gen" / "layouts"


def resolve_layouts(root, layouts) -> Path | None:
    """The layouts folder to build with: `layouts` (a folder), "" for `default_layouts(root)`, or
    "none" for none (the earlier builder, whose navigable cells are the expert paths)."""
    if str(layouts) == "none":
        return None
    folder = Path(layouts) if str(layouts or "") else default_layouts(root)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such folder; expected ALFRED's gen/layouts (FloorPlan<n>-layout.npy, "
                                "from ALFRED's repository; config key 'data.alfred_layouts', option --layouts), or "
                                "'none' for navigable cells from the expert paths, which lets evaluated paths "
                                "carve the map")
    return folder


def build_scenes(root, out_dir=None, *, scene_nums=None, layouts="", progress: bool = True) -> dict[int, "gs.Scene"]:
    """Every floor plan of `root` (train + valid_seen for the seen ones, valid_unseen alone for its
    four) as a Scene, from the split folders `root` holds (`present_splits`) and ALFRED's layouts
    (`resolve_layouts`); with `out_dir`, written as FloorPlan<n>.json plus index.json (a summary,
    with the splits and layouts it read and each plan's blocked moves)."""
    wanted = None if scene_nums is None else set(int(n) for n in scene_nums)
    present = present_splits(root)
    folder = resolve_layouts(root, layouts)
    splits = [s for s in present if wanted is None or any(s in gs.splits_for(n) for n in wanted)]
    files = sum(1 for s in splits for _ in gs.iter_split_files(root, s))
    with progress_bar(total=files, desc="read trajectories", unit="traj", disable=not progress) as bar:
        evidence = gs.collect_evidence(root, splits, wanted, progress=bar)
    scenes, index = {}, {}
    for num in sorted(evidence):
        ev = evidence[num]
        reachable = gs.read_reachable(folder, num) if folder is not None else None
        scene = gs.build_floor_plan(ev, reachable)
        scenes[num] = scene
        index[f"FloorPlan{num}"] = {"splits": list(gs.splits_for(num)), "trajectories": ev.trajectories,
                                    "navigable_cells": int(scene.navigable.sum()),
                                    "layout_cells": len(reachable) if reachable is not None else None,
                                    "fixtures": len(scene.objects), "blocks": len(scene.structure),
                                    "fixtures_dropped": len(ev.fixtures) - len(scene.objects),
                                    **gs.blocked_moves(scene), "unmodelled_classes": dict(ev.skipped_classes)}
        if out_dir is not None:
            write_json(gs.scene_file(out_dir, num), gs.scene_to_json(scene), indent=None)
    if out_dir is not None:
        write_json(Path(out_dir) / "index.json", {"format": gs.FORMAT, "root": str(root), "splits": list(present),
                                                  "layouts": str(folder) if folder else "none",
                                                  "floor_plans": index})
    return scenes


def blocked_share(index: dict) -> tuple[int, int]:
    """(blocked moves, those into empty-looking cells) over an index's floor plans."""
    plans = index.values()
    return sum(p["blocked"] for p in plans), sum(p["empty_looking"] for p in plans)


def failure_category(error: str) -> str:
    """A named failure category of a step's error string (for the replay's table)."""
    e = error or ""
    if "the way ahead is blocked" in e:
        return "way ahead blocked"
    if "horizon must stay" in e:
        return "camera horizon limit"
    for what in ("not pickupable", "not a receptacle", "not openable", "not toggleable", "not sliceable"):
        if f"is {what}" in e:
            return f"wrong object: {what}"
    verb = re.search(r"cannot be (opened|closed|toggled|sliced|cleaned|heated|cooled)", e)
    if verb:
        return f"wrong object: cannot be {verb.group(1)}"
    if "out of reach" in e:
        return "out of reach"
    if "is full" in e:
        return "receptacle full"
    if "no valid positions" in e:
        return "no place fits on receptacle"
    if "has room for" in e:
        return "receptacle full (slices)"
    if "cannot be put in" in e:
        return "receptacle refuses class"
    if "is closed" in e:
        return "receptacle closed"
    if "inside a closed receptacle" in e:
        return "target inside a closed receptacle"
    if "already" in e and "holds" not in e:
        return "object already in that state"
    if "already holds" in e:
        return "hands full"
    if "holds nothing" in e:
        return "nothing held"
    if "must hold a Knife" in e:
        return "no knife held"
    if "close" in e and "before" in e:
        return "microwave open"
    if "in the agent's hand" in e:
        return "target held"
    if "hidden behind" in e:
        return "target not visible: hidden behind other objects"
    if "outside the field" in e:
        return "target not visible: outside the field of view"
    if "not visible" in e or "Bad interact mask" in e:
        return "target not visible"
    return "other: " + e.split(":")[0][:60]


def replay_trajectory(env: Env, floor: "gs.Scene", traj: dict, where: str = "traj_data", *,
                      masks: dict | None = None) -> dict:
    """Replay one ALFRED expert trajectory; {success, met, total, category, failure, interactions,
    mask_agree, clean} where `clean` says no step failed and `mask_agree` counts interactions whose
    own ALFRED RLE mask picks the same object in the rebuilt frame (a measure of how close the
    geometry is, not needed to succeed).
    `masks`, a dict, receives {low action index: the target's (H, W) mask in the rebuilt frame}."""
    try:
        env.reset_floor_plan(floor, traj, where)
    except EnvError as e:
        return {"success": False, "met": 0, "total": 0, "category": "reset refused", "failure": str(e),
                "interactions": 0, "mask_agree": 0, "clean": False}
    failure, category, n_inter, agree = "", "", 0, 0
    for k, low in enumerate(traj["plan"]["low_actions"]):
        action = low["discrete_action"]["action"]
        if not spec.has_interaction(action):
            r = env.world.apply(action)  # what Env.step does for navigation, without its frame
            ok, err, target = r.success, r.error, None
        else:
            n_inter += 1
            target = gs.interaction_target(low)
            obs = env.observation()
            rle = (low["discrete_action"].get("args") or {}).get("mask")
            if rle and obs.instances.shape == (spec.FRAME_SIZE, spec.FRAME_SIZE):
                oid, _ = env.world.target_from_mask(rle_decode(rle, spec.FRAME_SIZE), obs.instances)
                agree += int(oid == target)
            mask = obs.mask_of(target)
            if not mask.any():
                ok, err = False, _why_unseen(env, target)
            else:
                if masks is not None:
                    masks[k] = mask
                _, info = env.step(action, mask)
                ok, err = info.success, info.error
                if ok and info.object_id != target:
                    ok, err = False, f"the mask selected {info.object_id}, not {target}"
        if not ok and not failure:
            failure = f"low_actions[{k}] {action} {target or ''}: {err}".strip()
            category = _category(err)
    met, total = env.goal_conditions()
    success = met == total
    if not success and not category:
        category, failure = "goal not met after a clean replay", f"{met}/{total} goal conditions"
    return {"success": success, "met": met, "total": total, "category": "" if success else category,
            "failure": failure, "interactions": n_inter, "mask_agree": agree,
            "clean": not failure}


def _why_unseen(env: Env, target: str) -> str:
    w = env.world
    if target not in w.objects:
        return f"target not in the rebuilt scene: {target}"
    if w.is_hidden(target):
        return f"{target} is inside a closed receptacle"
    if w.is_held(target):
        return f"{target} is in the agent's hand"
    where = "hidden behind other objects" if _in_view(env, target) else "outside the field of view"
    return f"{target} is not visible ({where}; {w.distance(target):.2f} m away)"


def _in_view(env: Env, target: str) -> bool:
    """Does any corner of the target's box project into the frame (then something hides it)?"""
    o = env.world.objects[target]
    C, R = env.renderer.camera(env.world.agent)
    x0, y0, z0, x1, y1, z1 = o.box
    corners = np.array([[x, y, z] for x in (x0, x1) for y in (y0, y1) for z in (z0, z1)])
    p = (corners - C) @ R.T
    half = np.tan(np.radians(env.fov) / 2)
    ok = (p[:, 2] > 0.05) & (np.abs(p[:, 0]) <= half * p[:, 2]) & (np.abs(p[:, 1]) <= half * p[:, 2])
    return bool(ok.any())


def _category(err: str) -> str:
    if err.startswith("target not in the rebuilt scene"):
        return "target not in scene"
    if err.startswith("the mask selected"):
        return "mask selects another object"
    return failure_category(err)


def replay_split(root, split: str, *, scenes_dir=None, limit: int | None = None, progress: bool = True,
                 frame_size: int = spec.FRAME_SIZE, layouts="") -> dict:
    """Replay every expert trajectory of `split` on its rebuilt floor plan: success rate, goal-
    condition rate, failures by category (and a few examples each), mask agreement, wall time."""
    t0 = time.perf_counter()
    paths = sorted(choose(root, split, limit or 0))  # chosen pseudo-randomly, replayed in folder order
    trajs = [(p, gs.read_traj(p)) for p in paths]
    nums = sorted({t["scene"]["scene_num"] for _, t in trajs})
    if scenes_dir is not None:
        floors = {n: gs.load_floor_plan(scenes_dir, n) for n in nums}
    else:
        floors = build_scenes(root, scene_nums=nums, layouts=layouts, progress=progress)
    t_scenes = time.perf_counter() - t0
    env = Env(frame_size)
    cats, examples, per_type = Counter(), {}, {}
    n_ok = met = total = inter = agree = 0
    for path, traj in progress_bar(trajs, desc=f"replay {split}", unit="traj", disable=not progress):
        num = traj["scene"]["scene_num"]
        if num not in floors:
            r = {"success": False, "met": 0, "total": 0, "category": "no floor plan",
                 "failure": f"FloorPlan{num} has no trajectory in {', '.join(gs.splits_for(num))}",
                 "interactions": 0, "mask_agree": 0}
        else:
            r = replay_trajectory(env, floors[num], traj, str(path))
        n_ok += r["success"]
        met, total = met + r["met"], total + r["total"]
        inter, agree = inter + r["interactions"], agree + r["mask_agree"]
        tt = per_type.setdefault(traj.get("task_type", "?"), [0, 0])
        tt[0] += 1
        tt[1] += r["success"]
        if not r["success"]:
            cats[r["category"]] += 1
            examples.setdefault(r["category"], []).append(f"{Path(path).parent.relative_to(root)}: {r['failure']}")
    n = len(trajs)
    return {"split": split, "trajectories": n, "success_rate": n_ok / max(n, 1), "successes": n_ok,
            "goal_condition_rate": met / max(total, 1), "failures": dict(cats.most_common()),
            "examples": {k: v[:5] for k, v in examples.items()},
            "task_types": {k: {"trajectories": v[0], "success_rate": v[1] / v[0]} for k, v in sorted(per_type.items())},
            "mask_agreement": agree / max(inter, 1), "interactions": inter,
            "wall_s": {"scenes": round(t_scenes, 1), "total": round(time.perf_counter() - t0, 1)},
            "floor_plans": len(floors)}


__all__ = ["build_scenes", "blocked_share", "default_layouts", "resolve_layouts", "choose",
           "replay_split", "replay_trajectory", "failure_category"]
