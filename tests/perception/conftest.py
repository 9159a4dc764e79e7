"""A tiny ALFRED-layout data root with synthetic frames, so perception tests need no simulator."""

from __future__ import annotations

import json
import zlib
from pathlib import Path

import numpy as np
import pytest

from moca_jax.config import Config
from moca_jax.perception.frames import synthetic_frame


def _make_traj(task_id: str, n_actions: int) -> dict:
    """A minimal valid trajectory: `n_actions` navigation steps and an End subgoal."""
    low = [{"high_idx": 0, "discrete_action": {"action": "MoveAhead_25", "args": {}},
            "api_action": {"action": "MoveAhead"}} for _ in range(n_actions)]
    return {
        "task_id": task_id, "task_type": "pick_and_place_simple", "pddl_params": {},
        "scene": {"floor_plan": "FloorPlan1", "scene_num": 1},
        "turk_annotations": {"anns": [{"task_desc": "go", "high_descs": ["walk"]}]},
        "plan": {"high_pddl": [{"high_idx": 0, "discrete_action": {"action": "GotoLocation", "args": []},
                                "planner_action": {"action": "GotoLocation"}},
                               {"high_idx": 1, "discrete_action": {"action": "NoOp", "args": []},
                                "planner_action": {"action": "End"}}],
                 "low_actions": low},
        "images": [],
    }


def make_root(root: Path, counts: dict[str, int], seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    splits = {}
    for split, n in counts.items():
        splits[split] = []
        for i in range(n):
            task = f"pick_and_place_simple-Apple-None-Fridge-1/trial_{split}_{i:03d}"
            d = root / split / task
            d.mkdir(parents=True)
            (d / "traj_data.json").write_text(json.dumps(_make_traj(f"{split}_{i}", int(rng.integers(3, 7)))))
            splits[split].append({"repeat_idx": 0, "task": task})
    (root / "splits.json").write_text(json.dumps(splits))
    return root


def synthetic_source(traj: dict, frame_size: int) -> list:
    """T+1 deterministic synthetic frames for a trajectory (stands in for the simulator's replay)."""
    rng = np.random.default_rng(zlib.crc32(traj["task_id"].encode()))
    return [synthetic_frame(rng, frame_size) for _ in range(len(traj["plan"]["low_actions"]) + 1)]


@pytest.fixture
def tiny_root(tmp_path) -> Path:
    return make_root(tmp_path / "data", {"train": 3, "valid_seen": 1, "valid_unseen": 1})


@pytest.fixture
def tiny_cfg(tmp_path) -> Config:
    cfg = Config(name="perception-test")
    return cfg.replace(f"data.root={tmp_path / 'data'}", "data.feature_variants=orig,colorswap1,autoaug1",
                       "env.frame_size=48", "perception.image_size=32", "perception.encoder_width=4",
                       "perception.feature_batch_size=8", "perception.feature_dtype=float32")
