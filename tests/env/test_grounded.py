"""ALFRED-grounded floor plans (moca_jax/env/scene/grounded.py) and the replay of ALFRED's experts
on them (moca_jax/env/grounded.py): a hand-written trajectory for the pose replay and the fixture
fitting, then ALFRED's own files (../shared/alfred, skipped without the archive)."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from moca_jax.env import Env, EnvError, World
from moca_jax.env.__main__ import main as env_main
from moca_jax.env.grounded import build_scenes, replay_trajectory
from moca_jax.env.scene import GRID, AgentPose, SceneError, footprint, new_object
from moca_jax.env.scene import grounded as gs


def _make_low(action, high_idx=0, **api):
    discrete = {"MoveAhead": "MoveAhead_25", "RotateLeft": "RotateLeft_90", "RotateRight": "RotateRight_90",
                "LookDown": "LookDown_15", "LookUp": "LookUp_15"}.get(action, action)
    return {"high_idx": high_idx, "api_action": {"action": action, **api}, "discrete_action": {"action": discrete}}


COUNTER = "CounterTop|+00.00|+00.95|+02.00"  # its objectId stands 2 m west of where it is used
APPLE = "Apple|+01.50|+00.95|+01.60"


def _make_hand_traj() -> dict:
    """Start at (1.0, 0.5) facing +z; walk 3 cells north, turn left (to -x), turn back right, look
    down, pick up an apple from the counter, put it back."""
    lows = [_make_low("MoveAhead"), _make_low("MoveAhead"), _make_low("MoveAhead"), _make_low("RotateLeft"),
            _make_low("RotateRight"), _make_low("LookDown"), _make_low("PickupObject", 1, objectId=APPLE),
            _make_low("PutObject", 2, objectId=APPLE, receptacleObjectId=COUNTER)]
    pickup = {"action": "PickupObject", "objectId": APPLE,
              "coordinateObjectId": ["Apple", [6.0, 6.0, 6.4, 6.4, 3.8, 3.8]],
              "coordinateReceptacleObjectId": ["CounterTop", [0.0, 0.0, 8.0, 8.0, 3.8, 3.8]]}
    return {
        "task_type": "pick_and_place_simple",
        "pddl_params": {"object_target": "Apple", "parent_target": "CounterTop", "mrecep_target": "",
                        "toggle_target": "", "object_sliced": False},
        "scene": {"scene_num": 1, "floor_plan": "FloorPlan1", "random_seed": 0, "dirty_and_empty": False,
                  "init_action": {"action": "TeleportFull", "x": 1.0, "y": 0.9, "z": 0.5, "rotation": 0,
                                  "horizon": 30},
                  "object_poses": [{"objectName": "Apple_0a1b2c3d", "position": {"x": 1.5, "y": 0.95, "z": 1.6},
                                    "rotation": {"x": 0, "y": 0, "z": 0}}],
                  "object_toggles": []},
        "plan": {"high_pddl": [{"high_idx": 0, "discrete_action": {"action": "GotoLocation", "args": []},
                                "planner_action": {"action": "GotoLocation", "location": "loc|4|5|0|45"}},
                               {"high_idx": 1, "discrete_action": {"action": "PickupObject", "args": ["apple"]},
                                "planner_action": pickup},
                               {"high_idx": 2, "discrete_action": {"action": "PutObject", "args": []},
                                "planner_action": {"action": "PutObject", "objectId": APPLE,
                                                   "receptacleObjectId": COUNTER}}],
                 "low_actions": lows},
    }


def test_replay_poses_walk_the_grid_from_init_action():
    poses = gs.replay_poses(_make_hand_traj())
    assert len(poses) == 9  # before each of the 8 low actions, then after the last
    assert [(p.x, p.z) for p in poses[:4]] == [(1.0, 0.5), (1.0, 0.75), (1.0, 1.0), (1.0, 1.25)]  # 0 = +z
    assert [p.rotation for p in poses[3:6]] == [0, 270, 0]
    assert poses[6].horizon == 45 and poses[8] == poses[6]  # interactions leave the pose alone
    bad = _make_hand_traj()
    bad["scene"]["init_action"]["horizon"] = 20
    with pytest.raises(SceneError, match="horizon"):
        gs.replay_poses(bad)


def test_fixtures_fit_the_poses_that_use_them():
    ev = gs.FloorPlanEvidence(1)
    ev.add(_make_hand_traj())
    assert ev.cells == {(4, 2), (4, 3), (4, 4), (4, 5)}  # x = 1.0 m; z = 0.5 .. 1.25 m
    scene = gs.build_floor_plan(ev)
    counter = scene.object(COUNTER)
    ox, oz = scene.grid_origin
    x0, z0, x1, z1 = footprint(counter)
    # grown from the class prior at x = 0 to hold the apple picked up from it (x 1.5, z 1.6) and
    # to the point the agent looked at from (1.0, 1.25), 0.6 m ahead at 45 degrees down ...
    assert x0 <= 0.0 - ox * GRID and x1 >= 1.5 - ox * GRID and z0 <= 1.6 - oz * GRID
    # ... but never over a navigable cell (the agent stands there)
    cells = np.argwhere(scene.navigable) * GRID
    dx = np.maximum(np.maximum(x0 - cells[:, 0], cells[:, 0] - x1), 0)
    dz = np.maximum(np.maximum(z0 - cells[:, 1], cells[:, 1] - z1), 0)
    assert np.hypot(dx, dz).min() >= gs.CLEARANCE - 1e-9
    assert scene.navigable.sum() == 4 and counter.size[1] == pytest.approx(0.95)  # top = what it held


def test_a_fixture_faces_against_the_way_the_agent_looked_at_it():
    from moca_jax.env.scene import AgentPose
    # FloorPlan417's under-sink cabinet: opened from diagonally in front of its objectId's
    # position, always looking along -x, so its front faces +x (90), not +z
    looks = [(AgentPose(-2.25, -1.0, 270, 60), "OpenObject"), (AgentPose(-2.25, -0.75, 270, 60), "CloseObject")]
    assert gs._facing(-2.50, -1.24, looks) == 90
    # looks split two ways: the side the agent stood on decides
    split = [(AgentPose(1.0, 0.0, 270, 30), "OpenObject"), (AgentPose(1.0, 0.0, 180, 30), "OpenObject")]
    assert gs._facing(0.0, 0.1, split) == 90
    assert gs._facing(0.0, 0.0, []) == 0


def test_an_appliance_stands_on_the_counter_under_it():
    from moca_jax.env.scene import new_object
    # FloorPlan4: the microwave's objectId puts its base at 1.11 m, the counter's top (from what
    # rested on it) is 1.16 m; sunk into it, the counter's top hid an egg put in the microwave
    counter = new_object("CounterTop", 0.0, 0.0, 0.0, size=(1.0, 1.16, 0.7))
    microwave = new_object("Microwave", 0.1, 1.11, 0.0)
    far = new_object("Toaster", 3.0, 0.9, 0.0)  # over no counter: left where it is
    gs._stand_on_counters([counter, microwave, far])
    assert microwave.position[1] == pytest.approx(1.16) and far.position[1] == pytest.approx(0.9)


def test_a_pickup_from_a_basin_finds_the_basin_its_objectid_names():
    # a `Sink|..|SinkBasin` objectId carries the sink's height (0), the planner's coordinate the
    # basin's (0.91): matched in 3-D they made a second basin, whose box hid the sink's faucet
    ev = gs.FloorPlanEvidence(420)
    basin = "Sink|-02.27|+00.00|-01.52|SinkBasin"
    ev.fixture(basin, "SinkBasin", gs.parse_object_id(basin, "test")[1])
    ev.sources.append(("SinkBasin", (-2.22, 0.91, -1.50), (-2.3, 0.85, -1.5), "SoapBar|-02.30|+00.85|-01.50"))
    ev.resolve_sources()
    assert list(ev.fixtures) == [basin] and ev.fixtures[basin].holds == [(-2.3, 0.85, -1.5)]


@pytest.mark.parametrize("others", [("PepperShaker",), ("PepperShaker", "Apple")])
def test_in_a_rebuilt_floor_plan_neither_put_nor_slice_has_a_capacity(others):
    # THOR's rules, one for both actions: PutObject fills a Pan past the catalogue's 2, and a
    # Potato sliced in it leaves all 9 pieces where it was (the procedural rule: tests/env/test_world.py)
    ev = gs.FloorPlanEvidence(1)
    ev.add(_make_hand_traj())
    floor = gs.build_floor_plan(ev)
    counter = next(o for o in floor.objects if o.object_type == "CounterTop")
    y = counter.box[4]
    pan = new_object("Pan", 1.6, y, 2.4, parent=counter.object_id)
    loose = [new_object(c, 2.2 + 0.25 * k, y, 2.3, parent=counter.object_id) for k, c in enumerate(("Potato", *others))]
    knife = new_object("Knife", 2.2, y, 2.65, parent=counter.object_id)
    w = World(dataclasses.replace(floor, objects=[*floor.objects, pan, *loose, knife]),
              agent=AgentPose(2.5, 1.75, 0, 30))
    assert w.room(pan.object_id) == math.inf
    for o in loose:
        assert w.apply("PickupObject", o.object_id).success
        put = w.apply("PutObject", pan.object_id)
        assert put.success, put.error
    assert w.apply("PickupObject", knife.object_id).success
    potato = loose[0].object_id
    res = w.apply("SliceObject", potato)
    assert res.success, res.error
    pieces = [k for k, src in w.sliced_from.items() if src == potato]
    assert len(pieces) == 9 and all(w.objects[k].parent == pan.object_id for k in pieces)
    assert sorted(w.contents(pan.object_id)) == sorted(pieces + [o.object_id for o in loose[1:]])


def test_a_rebuilt_floor_plans_init_action_refuses_an_infinite_position():
    # json.load reads Infinity: one EnvError naming the field (tests/env/test_world.py: the procedural scenes)
    ev = gs.FloorPlanEvidence(1)
    ev.add(_make_hand_traj())
    floor = gs.build_floor_plan(ev)
    traj = json.loads(json.dumps(_make_hand_traj()).replace('"x": 1.0', '"x": Infinity'))
    assert math.isinf(traj["scene"]["init_action"]["x"])
    with pytest.raises(EnvError, match=r"traj_data \(FloorPlan1, grounded\): traj_data\.scene\.init_action\.x: "
                                       r"expected a finite number of metres, got inf"):
        Env(32).reset_floor_plan(floor, traj)


def test_hand_written_trajectory_replays_to_its_goal_and_scene_files_round_trip(tmp_path):
    ev = gs.FloorPlanEvidence(1)
    ev.add(_make_hand_traj())
    floor = gs.build_floor_plan(ev)
    path = tmp_path / "FloorPlan1.json"
    path.write_text(json.dumps(gs.scene_to_json(floor)))
    again = gs.load_floor_plan(tmp_path, 1)
    assert again.objects == floor.objects and (again.navigable == floor.navigable).all()
    r = replay_trajectory(Env(300), again, _make_hand_traj())
    assert r["success"] and (r["met"], r["total"]) == (1, 1), r


def test_alfred_scenes_builds_from_the_split_folders_present_and_says_which(tmp_path, capsys):
    root = tmp_path / "json_2.1.0"
    trial = root / "valid_seen" / "pick_and_place_simple-Apple-None-CounterTop-1" / "trial_T0"
    trial.mkdir(parents=True)
    (trial / "traj_data.json").write_text(json.dumps(_make_hand_traj()))
    out = tmp_path / "scenes"
    # no layouts beside a hand-made root: one clear error naming the folder it looked for
    assert env_main(["alfred-scenes", "--root", str(root), "--out", str(out), "--quiet"]) == 2
    assert f"{tmp_path.parent / 'gen' / 'layouts'}: no such folder; expected ALFRED's gen/layouts" in \
        capsys.readouterr().err
    assert env_main(["alfred-scenes", "--root", str(root), "--out", str(out), "--quiet", "--layouts", "none"]) == 0
    text = capsys.readouterr().out
    assert f"reading valid_seen (no train, valid_unseen folder under {root}" in text
    assert f"1 floor plan rebuilt in {out} from valid_seen" in text
    assert json.loads((out / "index.json").read_text())["splits"] == ["valid_seen"]
    assert gs.load_floor_plan(out, 1).any_receptacle
    # a root with no split folder at all: one line, exit code 2
    assert env_main(["alfred-scenes", "--root", str(tmp_path / "scenes"), "--out", str(tmp_path / "o")]) == 2
    assert "no split folder train, valid_seen, valid_unseen" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------
# ALFRED's own files


def _alfred_cells(scene) -> set:
    """A rebuilt floor plan's navigable cells on ALFRED's grid."""
    ox, oz = scene.grid_origin
    return {(i + ox, j + oz) for i, j in scene.navigable_cells()}


def test_valid_unseen_floor_plans_are_built_from_valid_unseen_alone(alfred_valid_root, alfred_layouts, tmp_path):
    # the fixture's root holds no train/ folder: reading it would fail
    assert not (alfred_valid_root / "train").exists()
    scenes = build_scenes(alfred_valid_root, tmp_path, scene_nums=[424], progress=False)
    scene = scenes[424]
    assert scene.unseen and scene.room_kind == "bathroom"
    assert {o.object_type for o in scene.objects} >= {"CounterTop", "SinkBasin", "Faucet", "Toilet"}
    index = json.loads((tmp_path / "index.json").read_text())
    assert index["floor_plans"]["FloorPlan424"]["splits"] == ["valid_unseen"]
    assert index["layouts"] == str(alfred_layouts)
    assert gs.load_floor_plan(tmp_path, 424).objects == scene.objects


def test_every_support_and_parent_of_a_rebuilt_floor_plan_is_an_object_of_it(alfred_valid_root, alfred_layouts):
    # a SinkBasin's objectId names its Sink (`Sink|...|SinkBasin`), which no plan touches and no
    # floor plan builds: it named a support that was not in the world. 1, 16: kitchens; 423: a
    # bathroom with two basins
    ev = gs.collect_evidence(alfred_valid_root, ["valid_seen"], [1, 16, 423])
    for num in (1, 16, 423):
        floor = gs.build_floor_plan(ev[num], gs.read_reachable(alfred_layouts, num))
        ids = {o.object_id for o in floor.objects}
        assert any(o.object_type == "SinkBasin" for o in floor.objects)
        dangling = [(o.object_id, o.support, o.parent) for o in floor.objects
                    if {o.support, o.parent} - {None} - ids]
        assert dangling == [], (num, dangling)


@pytest.mark.parametrize("scene_num", [16, 207, 1, 8, 20, 224, 415, 423])
def test_real_valid_seen_trajectories_replay_to_their_goal_conditions(alfred_valid_root, alfred_layouts, scene_num):
    # built from valid_seen's own files (train is not in the fixture): every trajectory of these
    # floor plans succeeds. 16: a kitchen (heat, cool, clean, movable receptacle); 207: a living
    # room; 1, 8, 20: kitchens that failed before the start state and basin fixes (a knife picked
    # up twice, the second time from the fridge; a knife on a counter above a drawer; a pickup far
    # from a sink basin counted as one of its contents); 224, 415: a dresser's drawers, 423: a
    # bathroom counter's drawers and a faucet, which the rebuilt boxes hid before they were mounted
    ev = gs.collect_evidence(alfred_valid_root, ["valid_seen"], [scene_num])[scene_num]
    # the fixture holds no train/: valid_seen's paths stand in for the training split's (which the
    # builder adds to the layout's cells), so that this checks the fixtures, not the layout
    ev.walked["train"] |= ev.walked.pop("valid_seen")
    floor = gs.build_floor_plan(ev, gs.read_reachable(alfred_layouts, scene_num))
    env = Env(300)
    done = 0
    for path in gs.iter_split_files(alfred_valid_root, "valid_seen"):
        traj = gs.read_traj(path)
        if traj["scene"]["scene_num"] != scene_num:
            continue
        r = replay_trajectory(env, floor, traj, str(path))
        assert r["success"], (path, r)
        done += 1
    assert done == ev.trajectories >= 3


def test_navigable_cells_come_from_alfreds_layout_not_from_the_evaluated_paths(alfred_valid_root, alfred_layouts):
    # every reachable position of ALFRED's layout is navigable, and every navigable cell is one of
    # them or a free cell beside them: valid_seen's own paths add none (the training split's would)
    num = 16
    reachable = gs.read_reachable(alfred_layouts, num)
    ev = gs.collect_evidence(alfred_valid_root, ["valid_seen"], [num])[num]
    cells = _alfred_cells(gs.build_floor_plan(ev, reachable))
    assert reachable <= cells <= reachable | gs.near_reachable(reachable)
    # a valid_seen expert that walks off through a wall changes no cell; the earlier builder, whose
    # cells are the paths, opens its way
    path = next(p for p in gs.iter_split_files(alfred_valid_root, "valid_seen") if p.parent.parent.name.endswith("-16"))
    traj = gs.read_traj(path)
    walk = [{"high_idx": 0, "api_action": {"action": "MoveAhead"}, "discrete_action": {"action": "MoveAhead_25"}}]
    traj["plan"]["low_actions"] = walk * 40 + traj["plan"]["low_actions"]
    wanderer = gs.collect_evidence(alfred_valid_root, ["valid_seen"], [num])[num]
    wanderer.add(traj, "wanderer", "valid_seen")
    assert _alfred_cells(gs.build_floor_plan(wanderer, reachable)) == cells
    assert not _alfred_cells(gs.build_floor_plan(wanderer)) <= reachable | gs.near_reachable(reachable)
    # as training evidence, the same walk is ALFRED's word that those cells are reachable
    trained = gs.collect_evidence(alfred_valid_root, ["valid_seen"], [num])[num]
    trained.add(traj, "wanderer", "train")
    assert _alfred_cells(gs.build_floor_plan(trained, reachable)) - cells


def test_every_blocked_move_runs_into_something_drawn(alfred_valid_root, alfred_layouts):
    # the earlier builder's walls stood a metre beyond its cells: most refused moves ran into empty
    # floor. Now a block stands on every cell the agent may not enter that nothing else covers
    ev = gs.collect_evidence(alfred_valid_root, ["valid_seen"], [1, 207])
    for num in (1, 207):
        floor = gs.build_floor_plan(ev[num], gs.read_reachable(alfred_layouts, num))
        moves = gs.blocked_moves(floor)
        assert moves["blocked"] > 50 and moves["empty_looking"] <= 0.05 * moves["blocked"], (num, moves)
        bare = dataclasses.replace(floor, structure=[])
        assert gs.blocked_moves(bare)["empty_looking"] > 0.2 * moves["blocked"], num
        for x0, _, z0, x1, _, z1, _ in floor.structure:  # no block on a cell the agent may enter
            i0, i1 = math.ceil(x0 / GRID), math.floor(x1 / GRID)
            j0, j1 = math.ceil(z0 / GRID), math.floor(z1 / GRID)
            assert not floor.navigable[i0:i1 + 1, j0:j1 + 1].any()


def test_a_missing_or_malformed_layout_is_one_clear_error(tmp_path):
    with pytest.raises(SceneError, match=r"FloorPlan7-layout\.npy: no such file; expected ALFRED's layout of "
                                         r"FloorPlan7 \(ALFRED's gen/layouts folder, config key "
                                         r"'data.alfred_layouts'\)"):
        gs.read_reachable(tmp_path, 7)
    np.save(tmp_path / "FloorPlan7-layout.npy", np.zeros((4, 3)))
    with pytest.raises(SceneError, match=r"expected an \(N, 2\) array of finite reachable \(x, z\) positions, "
                                         r"got shape \(4, 3\)"):
        gs.read_reachable(tmp_path, 7)
    np.save(tmp_path / "FloorPlan7-layout.npy", np.array([[0.25, -0.5], [0.5, -0.5]]))
    assert gs.read_reachable(tmp_path, 7) == {(1, -2), (2, -2)}
