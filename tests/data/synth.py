"""Small, schema-valid ALFRED-format trajectories and data roots built in code (no simulator)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from moca_jax.alfred_spec import API_ACTION, has_interaction
from moca_jax.data import rle

SIZE = 300


def _make_low_action(action: str, high_idx: int, object_id: str = "Apple|+01.00|+00.90|-01.00",
                     receptacle: str = "CounterTop|+01.00|+00.90|-01.00", box=(10, 20, 14, 23)) -> dict:
    api = {"action": API_ACTION[action], "forceAction": True}
    args: dict = {}
    if has_interaction(action):
        x1, y1, x2, y2 = box
        mask = np.zeros((SIZE, SIZE), bool)
        mask[y1:y2 + 1, x1:x2 + 1] = True
        args = {"bbox": [x1, y1, x2, y2], "mask": rle.encode(mask), "point": [(x1 + x2) // 2, (y1 + y2) // 2]}
        api = {"action": action, "objectId": object_id}
        if action == "PutObject":
            api.update(receptacleObjectId=receptacle, forceAction=True, placeStationary=True)
    return {"high_idx": high_idx, "api_action": api, "discrete_action": {"action": action, "args": args}}


def make_traj(segments: list[list[str]], *, n_descs: int | None = None, with_end: bool = True,
              task_desc: str = "Put the apple on the counter.", n_anns: int = 1, seed: int = 0) -> dict:
    """A trajectory whose subgoal i has the low actions `segments[i]`."""
    rng = np.random.default_rng(seed)
    high = [{"high_idx": i, "discrete_action": {"action": "GotoLocation", "args": ["countertop"]},
             "planner_action": {"action": "GotoLocation", "location": "loc|1|2|3|30"}}
            for i in range(len(segments))]
    if with_end:
        high.append({"high_idx": len(high), "discrete_action": {"action": "NoOp", "args": []},
                     "planner_action": {"action": "End", "value": 1}})
    low = [_make_low_action(a, i) for i, seg in enumerate(segments) for a in seg]
    n_descs = len(segments) if n_descs is None else n_descs
    words = ["walk", "to", "the", "counter", "pick", "up", "apple", "turn", "left", "right"]
    anns = [{"assignment_id": f"A{r}", "task_desc": task_desc, "votes": [1],
             "high_descs": [" ".join(rng.choice(words, size=int(rng.integers(2, 7)))) + "." for _ in range(n_descs)]}
            for r in range(n_anns)]
    return {
        "task_id": f"trial_T20190101_000000_{seed:06d}",
        "task_type": "pick_and_place_simple",
        "pddl_params": {"object_target": "Apple", "parent_target": "CounterTop", "mrecep_target": "",
                        "toggle_target": "", "object_sliced": False},
        "scene": {"floor_plan": "FloorPlan1", "scene_num": 1, "random_seed": seed, "dirty_and_empty": False,
                  "init_action": {"action": "TeleportFull", "x": 0.0, "y": 0.9, "z": 0.0, "rotation": 0,
                                  "horizon": 30, "rotateOnTeleport": True},
                  "object_poses": [], "object_toggles": []},
        "plan": {"high_pddl": high, "low_actions": low},
        "turk_annotations": {"anns": anns},
        "images": [{"low_idx": t, "high_idx": a["high_idx"], "image_name": f"{t:09d}.png"} for t, a in enumerate(low)],
    }


def make_images(counts: list[int]) -> list[dict]:
    """traj_data['images'] with `counts[k]` images for low action k (smooth navigation, delays),
    as ALFRED's full release lists them."""
    out = []
    for low_idx, n in enumerate(counts):
        out += [{"low_idx": low_idx, "high_idx": 0, "image_name": f"{len(out):09d}.png"} for _ in range(n)]
    return out


NAV = ["MoveAhead_25", "RotateLeft_90", "LookDown_15", "RotateRight_90"]


def make_random_segments(rng: np.random.Generator, max_len: int = 12) -> list[list[str]]:
    """Goto (nav actions), Pickup, Goto, Put: lengths vary with the generator."""
    def nav():
        return [NAV[int(i)] for i in rng.integers(0, len(NAV), size=int(rng.integers(1, max_len)))]
    return [nav(), ["PickupObject"], nav(), ["PutObject"]]


def write_root(root: Path, trajs: dict[str, list[dict]]) -> Path:
    """Write `<root>/<split>/<task>/traj_data.json` and `<root>/splits.json` (one entry per annotation)."""
    splits: dict[str, list] = {}
    for split, items in trajs.items():
        splits[split] = []
        for k, traj in enumerate(items):
            task = f"pick_and_place_simple-Apple-None-CounterTop-1/trial_{split}_{k:04d}"
            path = root / split / task / "traj_data.json"
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(traj))
            splits[split] += [{"repeat_idx": r, "task": task} for r in range(len(traj["turk_annotations"]["anns"]))]
    (root / "splits.json").write_text(json.dumps(splits))
    return root
