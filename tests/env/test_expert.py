"""The expert: 100+ generated tasks over all 7 types, seen and unseen scenes, replay to 100 %;
the trajectories follow ALFRED's schema (checked against ALFRED's own files where present)."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from moca_jax import alfred_spec as spec
from moca_jax.env import Env, expert_trajectory, iter_trajectory_frames, sample_task
from moca_jax.env import objects as cat
from moca_jax.env import scene as scenelib
from moca_jax.env.objects import CATALOGUE
from moca_jax.env.generate import generate_dataset, iter_split_trajs, replay_dataset
from moca_jax.alfred_spec import interaction_object_id
from moca_jax.env.trajectory import check_traj, rle_decode, rle_encode

COUNTS = {"train": 70, "valid_seen": 20, "valid_unseen": 20}  # 110 tasks


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("sim_data")
    return generate_dataset(root, COUNTS, seed=3, workers=2, progress=False)


def _trajs(root):
    return [(split, rel, traj) for split in COUNTS for rel, traj in iter_split_trajs(root, split)]


def test_expert_replays_to_success_on_every_task(dataset):
    trajs = _trajs(dataset)
    assert len(trajs) == sum(COUNTS.values()) >= 100
    assert set(Counter(t["task_type"] for _, _, t in trajs)) == set(spec.TASK_TYPES)
    # seen scenes for train / valid_seen, the held-out ones for valid_unseen
    for split, _, t in trajs:
        assert scenelib.is_unseen(t["scene"]["scene_num"]) == (split == "valid_unseen")
        assert t["sim"]["unseen"] == (split == "valid_unseen")
    assert any(t["pddl_params"]["object_sliced"] for _, _, t in trajs)
    for split in COUNTS:
        # nav steps straight on the world (Env.step minus the render); test_generate replays
        # some trajectories fully through Env.step
        res = replay_dataset(dataset, split, progress=False, workers=2, render_nav=False)
        assert res["all"]["episodes"] == COUNTS[split]
        assert res["all"]["failed"] == [], f"{split}: {res['all']['failed'][:3]}"
        assert res["all"]["success_rate"] == 1.0 and res["all"]["goal_condition_rate"] == 1.0


def test_valid_seen_tasks_are_new_instances_of_training_scenes(dataset):
    trajs = _trajs(dataset)
    key = lambda t: (t["scene"]["scene_num"], t["scene"]["random_seed"])  # noqa: E731
    train = {key(t) for s, _, t in trajs if s == "train"}
    seen = {key(t) for s, _, t in trajs if s == "valid_seen"}
    assert not train & seen
    train_scenes = {k[0] for k in train}
    assert {k[0] for k in seen} & train_scenes  # the same floor plans recur


def test_trajectories_follow_alfreds_schema(dataset):
    for split, rel, t in _trajs(dataset):
        check_traj(t, f"{split}/{rel}")
        assert rel == f"{t['sim']['task_dir']}/{t['task_id']}"
        low, high = t["plan"]["low_actions"], t["plan"]["high_pddl"]
        assert high[-1]["planner_action"] == {"action": "End", "value": 1}
        assert len(low) >= len(high) - 1
        for a in t["turk_annotations"]["anns"]:
            assert len(a["high_descs"]) == len(high) - 1
        assert len(t["turk_annotations"]["anns"]) >= 3
        size = t["sim"]["frame_size"]
        for la in low:
            act = la["discrete_action"]["action"]
            if not spec.has_interaction(act):
                assert la["discrete_action"]["args"] == {}
                continue
            args = la["discrete_action"]["args"]
            m = rle_decode(args["mask"], size)
            ys, xs = np.nonzero(m)
            assert args["bbox"] == [xs.min(), ys.min(), xs.max(), ys.max()]
            assert rle_encode(m) == args["mask"]
            # MOCA's class label, from receptacleObjectId for Put, names a class it knows
            label = spec.class_label_from_object_id(interaction_object_id(la))
            assert label in spec.CLASS_TO_ID
            if act == "PutObject":  # the receptacle's class, not the held object's
                assert CATALOGUE[label].receptacle, la["api_action"]
        if t["pddl_params"]["object_sliced"]:
            picked = [spec.class_label_from_object_id(la["api_action"]["objectId"]) for la in low
                      if la["api_action"]["action"] == "PickupObject"]
            assert t["pddl_params"]["object_target"] + "Sliced" in picked or \
                t["pddl_params"]["object_target"] == "Egg"


def test_interaction_classes_are_diverse(dataset):
    labels = Counter()
    for _, _, t in _trajs(dataset):
        for la in t["plan"]["low_actions"]:
            if spec.has_interaction(la["discrete_action"]["action"]):
                labels[spec.class_label_from_object_id(interaction_object_id(la))] += 1
    assert len(labels) >= 30, labels


def _shape(d, depth=0):
    """Key structure of a JSON value (dict keys recursively, lists by their first element)."""
    if isinstance(d, dict):
        return {k: _shape(v, depth + 1) for k, v in d.items()}
    if isinstance(d, list):
        return [_shape(d[0], depth + 1)] if d and depth < 3 else []
    return type(d).__name__


def test_schema_matches_alfreds_own_files(dataset, alfred_valid_root):
    ours = next(t for _, _, t in _trajs(dataset) if t["task_type"] == "pick_heat_then_place_in_recep")
    real = None
    for f in sorted((alfred_valid_root / "valid_seen").glob("pick_heat_then_place_in_recep-*/*/traj_data.json")):
        real = json.loads(f.read_text())
        break
    assert real is not None
    assert set(ours) - {"sim"} == set(real)
    assert set(ours["scene"]) == set(real["scene"])
    assert set(ours["pddl_params"]) == set(real["pddl_params"])
    assert set(ours["scene"]["init_action"]) == set(real["scene"]["init_action"])
    assert set(ours["scene"]["object_poses"][0]) == set(real["scene"]["object_poses"][0])
    assert set(ours["images"][0]) == set(real["images"][0])
    assert set(ours["turk_annotations"]["anns"][0]) == set(real["turk_annotations"]["anns"][0])

    def api_keys(traj):
        out = {}
        for la in traj["plan"]["low_actions"]:
            out.setdefault(la["api_action"]["action"], set()).update(la["api_action"])
            assert set(la) == {"api_action", "discrete_action", "high_idx"}
        return out
    real_api = api_keys(real)
    for action, keys in api_keys(ours).items():
        if action in real_api:
            assert keys == real_api[action], action
    real_planner = {h["discrete_action"]["action"]: set(h["planner_action"]) for h in real["plan"]["high_pddl"]}
    for h in ours["plan"]["high_pddl"]:
        a = h["discrete_action"]["action"]
        assert set(h) == {"discrete_action", "high_idx", "planner_action"}
        if a in real_planner and a != "PickupObject":  # ALFRED's Pickup sometimes lacks a recep
            assert set(h["planner_action"]) == real_planner[a], a


def _subgoal_actions(t):
    out = {}
    for la in t["plan"]["low_actions"]:
        out.setdefault(la["high_idx"], []).append(la["discrete_action"]["action"])
    return out


def test_plans_have_alfreds_shape(dataset):
    """Heat/cool/clean as ALFRED's expert does them; containers opened and closed around
    pickups and puts; sliced tasks fetch a knife, slice, put the knife down first."""
    want = {"HeatObject": ["OpenObject", "PutObject", "CloseObject", "ToggleObjectOn", "ToggleObjectOff",
                           "OpenObject", "PickupObject", "CloseObject"],
            "CoolObject": ["OpenObject", "PutObject", "CloseObject", "OpenObject", "PickupObject", "CloseObject"],
            "CleanObject": ["PutObject", "ToggleObjectOn", "ToggleObjectOff", "PickupObject"]}
    seen = Counter()
    for _, _, t in _trajs(dataset):
        acts = _subgoal_actions(t)
        high = t["plan"]["high_pddl"]
        for h in high[:-1]:
            a, low = h["discrete_action"]["action"], acts[h["high_idx"]]
            seen[a] += 1
            if a in want:
                assert low == want[a], (a, low)
            elif a == "GotoLocation":
                assert set(low) <= set(spec.NAV_ACTIONS) and low
            elif a in ("PickupObject", "PutObject"):
                assert low in ([a], ["OpenObject", a, "CloseObject"]), (a, low)
            elif a == "SliceObject":
                assert low == ["SliceObject"]
            elif a == "ToggleObject":
                assert low == ["ToggleObjectOn"]
        manip = [h["discrete_action"] for h in high if h["discrete_action"]["action"] != "GotoLocation"]
        if t["pddl_params"]["object_sliced"]:
            assert [m["action"] for m in manip[:3]] == ["PickupObject", "SliceObject", "PutObject"]
            assert manip[0]["args"] == ["knife"] and manip[2]["args"][0] == "knife"
        assert manip[-1]["action"] == "NoOp"
    assert set(seen) == set(spec.HIGH_ACTIONS) - {"NoOp"}


def test_sampler_balances_types_and_respects_affordances():
    tasks = [sample_task("train", i, 5) for i in range(35)] + [sample_task("valid_unseen", i, 5) for i in range(14)]
    by_type = Counter(t.task_type for t in tasks)
    assert set(by_type.values()) <= {5, 7} and set(by_type) == set(spec.TASK_TYPES)  # 5 train + 2 unseen each
    for t in tasks:
        assert scenelib.is_unseen(t.scene_num) == (t.split == "valid_unseen")
        p = t.pddl_params
        obj = cat.get(t.target_class)
        assert obj.pickupable
        if t.object_sliced:
            assert cat.get(t.object_target).sliceable
        if t.task_type == "look_at_obj_in_light":
            assert p["toggle_target"] in cat.LAMPS and not p["parent_target"] and not t.object_sliced
            continue
        assert p["parent_target"] and not p["toggle_target"]
        if t.task_type == "pick_and_place_with_movable_recep":
            assert cat.can_hold(p["mrecep_target"], t.target_class)
            assert cat.can_hold(p["parent_target"], p["mrecep_target"])
        else:
            assert not p["mrecep_target"] and cat.can_hold(p["parent_target"], t.target_class)
        prop = {"pick_heat_then_place_in_recep": "heatable", "pick_cool_then_place_in_recep": "coolable",
                "pick_clean_then_place_in_recep": "cleanable"}.get(t.task_type)
        if prop:
            assert getattr(obj, prop)
        present = {o.object_type for o in t.scene.objects}
        assert t.object_target in present and p["parent_target"] in present
    assert sample_task("train", 3, 5) == sample_task("train", 3, 5)


def test_the_expert_slices_inside_a_full_container_and_every_capacity_holds():
    """Where the object to slice lies in a Pan, Bowl, Plate or Pot, the pieces that container has
    no room for go next to it: the expert plans with that rule and its trajectory replays with
    no receptacle ever over its capacity."""
    for index in range(40):  # the first sliced training task (seed 0) that slices in a container
        if not sample_task("train", index, 0).object_sliced:
            continue
        traj = expert_trajectory("train", index, 0, frame_size=64)
        scene = scenelib.scene_from_alfred(traj["scene"])
        whole = next(h["planner_action"]["objectId"] for h in traj["plan"]["high_pddl"]
                     if h["discrete_action"]["action"] == "SliceObject")
        box = scene.object(whole).parent
        if box is not None and scene.object(box).cls.capacity:
            break
    else:
        pytest.fail("no sliced task in train[0:40] (seed 0) slices inside a capacity-limited container")
    env = Env(64)
    beside = None
    for _ in iter_trajectory_frames(traj, 64, env=env):
        w = env.world
        for k, o in w.objects.items():
            assert o.cls.room(len(w.contents(k))) >= 0, (k, w.contents(k))
        if beside is None and whole not in w.objects:  # just sliced
            beside = [k for k in w.objects if w.sliced_from.get(k) == whole and w.objects[k].parent != box]
    assert beside and env.goal_satisfied()
