"""ALFRED's `traj_data.json` schema, written by the simulator.

The pieces here are pure functions of plain data: RLE masks, `low_actions` / `high_pddl`
entries with THOR's API names and objectIds, the whole trajectory dict, ALFRED's folder names,
and a schema check of the required fields (the same check the tests and `replay` use).
"""

from __future__ import annotations

import hashlib

import numpy as np

from moca_jax import alfred_spec as spec

GENERATOR_VERSION = 1
# The version of what the simulator generates and renders, stored in every trajectory's
# `sim.simulator`: a dataset made by another version is regenerated rather than trusted (it might
# no longer replay). Bump it with any change to scenes, rules, rendering, the expert or the
# language; tests/env/test_simulator_version.py holds a digest of the output and fails until you do.
SIMULATOR_VERSION = "2026.12.18"


class TrajectoryError(ValueError):
    """A trajectory dict that does not follow ALFRED's schema."""


# ----------------------------------------------------------------------------------------------
# masks


def rle_encode(mask: np.ndarray) -> list[list[int]]:
    """ALFRED's mask RLE: [[start, run_len], ...] of True pixels over the row-major frame."""
    flat = np.asarray(mask, dtype=bool).reshape(-1)
    padded = np.concatenate([[False], flat, [False]])
    edges = np.flatnonzero(padded[1:] != padded[:-1])
    starts, ends = edges[0::2], edges[1::2]
    return [[int(s), int(e - s)] for s, e in zip(starts, ends)]


def rle_decode(rle: list[list[int]], size: int) -> np.ndarray:
    """Inverse of `rle_encode` for a (size, size) frame (ALFRED's decompress_mask)."""
    flat = np.zeros(size * size, dtype=bool)
    for start, length in rle:
        flat[start:start + length] = True
    return flat.reshape(size, size)


def mask_args(mask: np.ndarray) -> dict:
    """`discrete_action.args` of an interaction: bbox [x1, y1, x2, y2], RLE mask, point [x, y]."""
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        raise TrajectoryError("an interaction mask must have at least one pixel")
    return {
        "bbox": [int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max())],
        "mask": rle_encode(mask),
        "point": [int(xs.mean()), int(ys.mean())],
    }


# ----------------------------------------------------------------------------------------------
# actions


def nav_low_action(action: str, high_idx: int) -> dict:
    """A navigation entry of `plan.low_actions` (THOR's api_action as ALFRED records it)."""
    api = {"action": spec.API_ACTION[action], "forceAction": True}
    if action == "MoveAhead_25":
        api["moveMagnitude"] = 0.25
    return {"api_action": api, "discrete_action": {"action": action, "args": {}}, "high_idx": high_idx}


def interact_low_action(action: str, object_id: str, mask: np.ndarray, high_idx: int, *,
                        held_object_id: str | None = None, extra_api: dict | None = None) -> dict:
    """An interaction entry. For PutObject ALFRED records the held object as `objectId` and the
    target as `receptacleObjectId` (MOCA's class label is taken from the latter)."""
    if action == "PutObject":
        if held_object_id is None:
            raise TrajectoryError("PutObject needs the held object's id")
        api = {"action": "PutObject", "forceAction": True, "objectId": held_object_id,
               "placeStationary": True, "receptacleObjectId": object_id}
    else:
        api = {"action": spec.API_ACTION[action], "objectId": object_id}
    if extra_api:
        api.update(extra_api)
    return {"api_action": api, "discrete_action": {"action": action, "args": mask_args(mask)},
            "high_idx": high_idx}


def high_pddl_entry(high_idx: int, action: str, args: list[str], planner_action: dict) -> dict:
    return {"discrete_action": {"action": action, "args": list(args)}, "high_idx": high_idx,
            "planner_action": planner_action}


def end_entry(high_idx: int) -> dict:
    return high_pddl_entry(high_idx, "NoOp", [], {"action": "End", "value": 1})


def location_string(cell_x: int, cell_z: int, rotation: int, horizon: int) -> str:
    """ALFRED's GotoLocation target `loc|x|z|rot|horizon` (grid units, rotation in quarters)."""
    return f"loc|{cell_x}|{cell_z}|{(rotation // 90) % 4}|{horizon}"


# ----------------------------------------------------------------------------------------------
# names


def task_dir_name(task_type: str, pddl: dict, scene_num: int) -> str:
    """`<task_type>-<object>-<mrecep>-<parent>-<scene>` as ALFRED names its folders."""
    obj = pddl["object_target"] + ("Sliced" if pddl.get("object_sliced") else "")
    mrecep = pddl.get("mrecep_target") or "None"
    parent = pddl.get("parent_target") or pddl.get("toggle_target") or "None"
    return f"{task_type}-{obj}-{mrecep}-{parent}-{scene_num}"


def trial_id(*key) -> str:
    """A deterministic ALFRED-style trial id `trial_TYYYYMMDD_HHMMSS_uuuuuu` from a key."""
    h = int.from_bytes(hashlib.sha256(repr(key).encode()).digest()[:8], "big")
    day = 1 + h % 28
    h //= 28
    month = 1 + h % 12
    h //= 12
    secs = h % 86400
    h //= 86400
    micro = h % 1_000_000
    return (f"trial_T2026{month:02d}{day:02d}_{secs // 3600:02d}{secs // 60 % 60:02d}{secs % 60:02d}"
            f"_{micro:06d}")


# ----------------------------------------------------------------------------------------------
# the whole trajectory


def build_traj(*, task_id: str, task_type: str, pddl_params: dict, scene: dict,
               high_pddl: list[dict], low_actions: list[dict], anns: list[dict],
               sim: dict) -> dict:
    """Assemble a traj_data.json dict. `images` has one entry per low action (the frame before
    it), as ALFRED's has (without smooth-navigation fillers); the frames themselves are not
    stored but re-rendered (`iter_trajectory_frames`, which also gives the final frame)."""
    images = [{"high_idx": la["high_idx"], "image_name": f"{i:09d}.png", "low_idx": i}
              for i, la in enumerate(low_actions)]
    traj = {
        "images": images,
        "pddl_params": dict(pddl_params),
        "plan": {"high_pddl": high_pddl, "low_actions": low_actions},
        "scene": scene,
        "sim": {"generator_version": GENERATOR_VERSION, "simulator": SIMULATOR_VERSION, **sim},
        "task_id": task_id,
        "task_type": task_type,
        "turk_annotations": {"anns": anns},
    }
    check_traj(traj)
    return traj


_PDDL_KEYS = ("object_target", "parent_target", "mrecep_target", "toggle_target", "object_sliced")
_SCENE_KEYS = ("floor_plan", "scene_num", "random_seed", "object_poses", "object_toggles",
               "dirty_and_empty", "init_action")


def _require(d, key, where, tp=None):
    if not isinstance(d, dict) or key not in d:
        raise TrajectoryError(f"{where}: missing required field {key!r}")
    if tp is not None and not isinstance(d[key], tp):
        raise TrajectoryError(f"{where}.{key}: expected {getattr(tp, '__name__', tp)}, got {type(d[key]).__name__}")
    return d[key]


def check_traj(traj: dict, where: str = "traj_data") -> None:
    """Raise TrajectoryError naming the first field that breaks ALFRED's train/valid schema."""
    _require(traj, "task_id", where, str)
    task_type = _require(traj, "task_type", where, str)
    if task_type not in spec.TASK_TYPES:
        raise TrajectoryError(f"{where}.task_type: {task_type!r} is not one of ALFRED's 7 task types")
    pddl = _require(traj, "pddl_params", where, dict)
    for k in _PDDL_KEYS:
        _require(pddl, k, f"{where}.pddl_params")
    scene = _require(traj, "scene", where, dict)
    for k in _SCENE_KEYS:
        _require(scene, k, f"{where}.scene")
    init = scene["init_action"]
    for k in ("action", "x", "y", "z", "rotation", "horizon"):
        _require(init, k, f"{where}.scene.init_action")
    if init["action"] != "TeleportFull":
        raise TrajectoryError(f"{where}.scene.init_action.action: expected 'TeleportFull'")
    for i, p in enumerate(scene["object_poses"]):
        for k in ("objectName", "position", "rotation"):
            _require(p, k, f"{where}.scene.object_poses[{i}]")
    plan = _require(traj, "plan", where, dict)
    high = _require(plan, "high_pddl", f"{where}.plan", list)
    low = _require(plan, "low_actions", f"{where}.plan", list)
    if not high or high[-1]["discrete_action"]["action"] != "NoOp":
        raise TrajectoryError(f"{where}.plan.high_pddl: must end with the NoOp/End entry")
    for i, h in enumerate(high):
        w = f"{where}.plan.high_pddl[{i}]"
        if _require(h, "high_idx", w, int) != i:
            raise TrajectoryError(f"{w}.high_idx: expected {i}")
        da = _require(h, "discrete_action", w, dict)
        if _require(da, "action", w + ".discrete_action") not in spec.HIGH_ACTIONS:
            raise TrajectoryError(f"{w}.discrete_action.action: {da['action']!r} is not a high-level action")
        _require(da, "args", w + ".discrete_action", list)
        _require(_require(h, "planner_action", w, dict), "action", w + ".planner_action")
    prev = 0
    for i, la in enumerate(low):
        w = f"{where}.plan.low_actions[{i}]"
        hi = _require(la, "high_idx", w, int)
        if not prev <= hi < len(high) - 1:
            raise TrajectoryError(f"{w}.high_idx: {hi} is not a non-decreasing subgoal index")
        prev = hi
        da = _require(la, "discrete_action", w, dict)
        act = _require(da, "action", w + ".discrete_action")
        if act not in spec.LOW_ACTIONS:
            raise TrajectoryError(f"{w}.discrete_action.action: {act!r} is not one of ALFRED's 12 actions")
        api = _require(la, "api_action", w, dict)
        if _require(api, "action", w + ".api_action") != spec.API_ACTION[act]:
            raise TrajectoryError(f"{w}.api_action.action: expected {spec.API_ACTION[act]!r} for {act}")
        args = _require(da, "args", w + ".discrete_action", dict)
        if spec.has_interaction(act):
            for k in ("bbox", "mask", "point"):
                _require(args, k, w + ".discrete_action.args")
            _require(api, "objectId", w + ".api_action", str)
            if act == "PutObject":
                _require(api, "receptacleObjectId", w + ".api_action", str)
    if low and {la["high_idx"] for la in low} != set(range(len(high) - 1)):
        raise TrajectoryError(f"{where}.plan.low_actions: every subgoal but NoOp needs low actions")
    anns = _require(_require(traj, "turk_annotations", where, dict), "anns", f"{where}.turk_annotations", list)
    if not anns:
        raise TrajectoryError(f"{where}.turk_annotations.anns: no annotations")
    for r, a in enumerate(anns):
        w = f"{where}.turk_annotations.anns[{r}]"
        _require(a, "task_desc", w, str)
        descs = _require(a, "high_descs", w, list)
        if len(descs) != len(high) - 1:
            raise TrajectoryError(f"{w}.high_descs: {len(descs)} sentences for {len(high) - 1} subgoals")
    images = _require(traj, "images", where, list)
    if len(images) != len(low):
        raise TrajectoryError(f"{where}.images: expected {len(low)} entries (one per low action)")


__all__ = ["TrajectoryError", "rle_encode", "rle_decode", "mask_args", "nav_low_action",
           "interact_low_action", "high_pddl_entry", "end_entry",
           "location_string", "task_dir_name", "trial_id", "build_traj", "check_traj",
           "GENERATOR_VERSION", "SIMULATOR_VERSION"]
