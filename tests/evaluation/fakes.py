"""Small stand-ins for the evaluation tests: a schema-valid trajectory builder and a fake env.

FakeEnv follows the Env API (docs/contracts.md §2) on a toy world: the plan's low actions must
be executed in order (an interaction also needs a mask covering its target); anything else is a
failed step that leaves the frame unchanged. Each interaction of the plan is one goal condition.
A trajectory can ask the env to raise (`sim.raise_at_step`) to test error handling.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from moca_jax.alfred_spec import API_ACTION, has_interaction

SIZE = 16


@dataclass
class Obs:
    rgb: np.ndarray
    instances: np.ndarray
    objects: dict


@dataclass
class Info:
    success: bool
    error: str = ""
    object_id: str | None = None


def make_traj(task_id: str, actions: list[tuple[str, int]], task_type: str = "pick_and_place_simple",
              high: list[str] | None = None, raise_at_step: int | None = None) -> dict:
    """actions: (discrete action, high_idx); every interaction targets 'Obj|0' (an Apple)."""
    n_high = max(h for _, h in actions) + 1
    high = high or ["GotoLocation"] * n_high
    low = []
    for a, h in actions:
        entry = {"high_idx": h, "discrete_action": {"action": a, "args": {}},
                 "api_action": {"action": API_ACTION[a]}}
        if has_interaction(a):
            entry["discrete_action"]["args"] = {"mask": [[0, 1]], "bbox": [0, 0, 1, 1], "point": [0, 0]}
            entry["api_action"]["objectId"] = "Obj|0"
            if a == "PutObject":
                entry["api_action"]["receptacleObjectId"] = "Obj|0"
        low.append(entry)
    return {
        "task_id": task_id, "task_type": task_type, "pddl_params": {},
        "scene": {"floor_plan": "FloorPlan1", "scene_num": 1},
        "turk_annotations": {"anns": [{"task_desc": "do it", "high_descs": ["go"] * n_high}] * 2},
        "plan": {"high_pddl": [{"high_idx": i, "discrete_action": {"action": a, "args": []},
                                "planner_action": {"action": a}} for i, a in enumerate(high)],
                 "low_actions": low},
        "images": [],
        "sim": {"raise_at_step": raise_at_step},
    }


class FakeEnv:
    def __init__(self, frame_size: int = SIZE):
        self.size = frame_size

    def reset(self, traj):
        self.traj, self.progress, self.n_steps = traj, 0, 0
        return self._obs()

    def _obs(self) -> Obs:
        rgb = np.full((self.size, self.size, 3), self.progress * 7 % 256, np.uint8)
        inst = np.zeros((self.size, self.size), np.int32)
        inst[:4, :4] = 1
        inst[-4:, -4:] = 2
        return Obs(rgb, inst, {1: ("Obj|0", "Apple"), 2: ("Obj|1", "Mug")})

    @property
    def plan(self):
        return self.traj.get("plan", {}).get("low_actions", [])

    def step(self, action, mask):
        self.n_steps += 1
        if self.traj.get("sim", {}).get("raise_at_step") == self.n_steps:
            raise RuntimeError("fake env exploded")
        ok, target = False, None
        if self.progress < len(self.plan) and action == self.plan[self.progress]["discrete_action"]["action"]:
            ok = True
            if has_interaction(action):
                api = self.plan[self.progress]["api_action"]
                target = api.get("receptacleObjectId", api.get("objectId"))
                inst = [i for i, (oid, _) in self._obs().objects.items() if oid == target][0]
                ok = mask is not None and bool(np.asarray(mask)[self._obs().instances == inst].all())
        if ok:
            self.progress += 1
        return self._obs(), Info(ok, "" if ok else "bad", target if ok else None)

    def goal_conditions(self):
        inter = [i for i, a in enumerate(self.plan) if has_interaction(a["discrete_action"]["action"])]
        return sum(1 for i in inter if i < self.progress), max(1, len(inter))

    def goal_satisfied(self):
        met, total = self.goal_conditions()
        return met == total and self.progress == len(self.plan)

    def subgoal_satisfied(self, high_idx):
        return self.progress >= sum(1 for a in self.plan if a["high_idx"] <= high_idx)


def write_dataset(root: Path, trajs: dict[str, list[dict]]) -> Path:
    """<root>/<split>/<task>/traj_data.json and <root>/splits.json (two annotations each)."""
    splits = {}
    for split, items in trajs.items():
        entries = []
        for traj in items:
            task = f"{traj.get('task_type', 'test')}-X-None-Y-1/trial_{traj['task_id']}"
            path = root / split / task / "traj_data.json"
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(traj))
            entries += [{"repeat_idx": r, "task": task} for r in range(2)]
        splits[split] = entries
    (root / "splits.json").write_text(json.dumps(splits))
    return root
