"""World rules: each action's preconditions and failure strings, ALFRED's hooks, va_interact,
scenes (determinism, seen/unseen, ALFRED's scene dict)."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from moca_jax import alfred_spec
from moca_jax.config import Config
from moca_jax.env import (Env, EnvError, SEEN_SCENES, UNSEEN_SCENES, World, generate_scene, is_unseen,
                          room_kind, scene_from_alfred, scene_to_alfred)
from moca_jax.env import objects as cat
from moca_jax.env.scene import AgentPose, SceneError, build_scene, footprint, new_object
from moca_jax.env.grounded import failure_category
from moca_jax.env.world import BAD_MASK

from tests.env.conftest import make_kitchen_scene, the


@pytest.fixture
def env():
    e = Env(120)  # small frames keep the test quick; geometry is resolution independent
    e.reset_scene(make_kitchen_scene())
    return e


def _face(env, cls):
    """Teleport to the best pose seeing the object of this class."""
    oid = the(env.world, cls)
    poses = env.interaction_poses(oid)
    assert poses, f"no pose sees {oid}"
    env.teleport(poses[0])
    return oid


def _act(env, action, oid=None):
    return env.step_object(action, oid)[1]


def test_navigation_and_camera_limits(env):
    w = env.world
    start = w.agent
    assert _act(env, "RotateLeft_90").success and w.agent.rotation == 90
    assert _act(env, "RotateRight_90").success and w.agent.rotation == 180
    for _ in range(2):
        assert _act(env, "LookDown_15").success
    assert w.agent.horizon == 60
    info = _act(env, "LookDown_15")
    assert not info.success and "horizon" in info.error and w.agent.horizon == 60
    for _ in range(6):
        assert _act(env, "LookUp_15").success
    assert w.agent.horizon == -30
    info = _act(env, "LookUp_15")
    assert not info.success and failure_category(info.error) == "camera horizon limit"
    # walk into the counter: MoveAhead fails once blocked, and the pose does not change
    for _ in range(10):
        info = _act(env, "MoveAhead_25")
        if not info.success:
            break
    assert not info.success and "blocked" in info.error and failure_category(info.error) == "way ahead blocked"
    assert w.agent.x == start.x


def test_pickup_put_preconditions(env):
    w = env.world
    counter = the(w, "CounterTop")
    apple = _face(env, "Apple")
    info = _act(env, "PickupObject", counter)
    assert not info.success and failure_category(info.error) == "wrong object: not pickupable"
    info = _act(env, "PutObject", counter)
    assert not info.success and "holds nothing" in info.error
    assert _act(env, "PickupObject", apple).success and w.held == apple and w.objects[apple].parent is None
    mug = the(w, "Mug")
    info = _act(env, "PickupObject", mug)
    assert not info.success and "already holds" in info.error
    info = _act(env, "PutObject", the(w, "Knife"))
    assert not info.success and failure_category(info.error) == "wrong object: not a receptacle"
    fridge = _face(env, "Fridge")
    info = _act(env, "PutObject", fridge)
    assert not info.success and "closed" in info.error
    assert _act(env, "OpenObject", fridge).success
    assert _act(env, "PutObject", fridge).success and w.objects[apple].parent == fridge and w.held is None
    # a Mug cannot go on a StoveBurner-like receptacle it is not allowed in: Mug in a Mug
    assert _act(env, "PickupObject", apple).success
    _face(env, "Mug")
    info = _act(env, "PutObject", the(w, "Mug"))
    assert not info.success and "cannot be put in" in info.error


def test_open_close_toggle_slice_preconditions(env):
    w = env.world
    apple = _face(env, "Apple")
    for action, target, words in [("OpenObject", apple, "cannot be opened"),
                                  ("CloseObject", apple, "cannot be closed"),
                                  ("ToggleObjectOn", apple, "cannot be toggled"),
                                  ("SliceObject", the(w, "Mug"), "cannot be sliced"),
                                  ("SliceObject", apple, "Knife or ButterKnife")]:
        info = _act(env, action, target)
        assert not info.success and words in info.error, (action, info.error)
        if words.startswith("cannot be"):  # the failure tables' name for it
            assert failure_category(info.error) == f"wrong object: {words}", info.error
    micro = _face(env, "Microwave")
    info = _act(env, "CloseObject", micro)
    assert not info.success and "already closed" in info.error
    assert _act(env, "OpenObject", micro).success
    info = _act(env, "OpenObject", micro)
    assert not info.success and "already open" in info.error
    info = _act(env, "ToggleObjectOn", micro)
    assert not info.success and "close" in info.error
    assert _act(env, "CloseObject", micro).success and _act(env, "ToggleObjectOn", micro).success
    info = _act(env, "ToggleObjectOn", micro)
    assert not info.success and "already on" in info.error
    assert _act(env, "ToggleObjectOff", micro).success
    # slicing with a knife in hand: the apple becomes AppleSliced pieces with ALFRED's ids
    knife = _face(env, "Knife")
    assert _act(env, "PickupObject", knife).success
    apple = _face(env, "Apple")
    n_before = len(w.objects)
    assert _act(env, "SliceObject", apple).success
    assert apple not in w.objects
    pieces = [k for k in w.objects if k.startswith(apple + "|AppleSliced_")]
    assert len(pieces) == 3 and len(w.objects) == n_before + 2
    assert {alfred_spec.class_label_from_object_id(p) for p in pieces} == {"AppleSliced"}
    assert all(w.objects[p].parent == the(w, "CounterTop") for p in pieces)


def _make_pan_scene(*, counter: bool):
    """A Pan holding a Tomato and an Apple, on a CounterTop or alone on a StoveBurner; the
    agent holds a Knife."""
    base = (new_object("CounterTop", 1.0, 0.0, 0.31, size=(2.0, 0.92, 0.62)) if counter
            else new_object("StoveBurner", 1.0, 0.9, 0.31))
    y = base.box[4]
    pan = new_object("Pan", 1.0, y, 0.31, parent=base.object_id)
    objs = [base, pan, new_object("Tomato", 0.92, y + 0.015, 0.31, parent=pan.object_id),
            new_object("Apple", 1.08, y + 0.015, 0.31, parent=pan.object_id),
            new_object("Knife", 1.0, 1.0, 1.0)]
    w = World(build_scene(objs, width=3.0, depth=3.0, scene_num=1, start=AgentPose(1.0, 1.25, 180, 30)))
    w.held = the(w, "Knife")
    return w, pan.object_id


def _assert_capacities_hold(w):
    for k, o in w.objects.items():
        assert o.cls.room(len(w.contents(k))) >= 0, (k, w.contents(k))


def test_slicing_in_a_full_container_puts_the_pieces_it_has_no_room_for_next_to_it():
    w, pan = _make_pan_scene(counter=True)
    tomato, counter = the(w, "Tomato"), the(w, "CounterTop")
    assert w.apply("SliceObject", tomato).success
    pieces = [k for k in w.objects if w.sliced_from.get(k) == tomato]
    inside = [k for k in pieces if w.objects[k].parent == pan]
    beside = [k for k in pieces if w.objects[k].parent == counter]
    assert len(pieces) == 3 and len(inside) == 1 and len(beside) == 2  # the Pan holds 2: the Apple and 1 piece
    _assert_capacities_hold(w)
    px0, pz0, px1, pz1 = footprint(w.objects[pan])
    for k in beside:  # on the counter, clear of the pan, right next to it
        x0, z0, x1, z1 = footprint(w.objects[k])
        assert x1 <= px0 or x0 >= px1 or z1 <= pz0 or z0 >= pz1, k
        assert math.dist(w.objects[k].position[::2], w.objects[pan].position[::2]) < 0.35
        assert w.objects[k].position[1] == pytest.approx(w.objects[counter].box[4])
    # the full pan refuses one more thing, as it would have before the slice, and says it is full
    w.held = None
    assert w.apply("PickupObject", beside[0]).success
    info = w.apply("PutObject", pan)
    assert not info.success
    assert info.error == (f"PutObject failed: {pan} is full (a Pan holds at most 2: "
                          f"{', '.join(w.contents(pan))})"), info.error
    assert w.room(pan) == 0 and w.contents(pan) == [the(w, "Apple"), inside[0]]


def test_a_slice_with_nowhere_to_put_its_pieces_fails_and_changes_nothing():
    w, pan = _make_pan_scene(counter=False)  # a pan on a burner, and nothing else around to take pieces
    tomato = the(w, "Tomato")
    objects, version = {k: dataclasses.replace(o) for k, o in w.objects.items()}, w.version
    info = w.apply("SliceObject", tomato)
    assert not info.success
    assert info.error == (f"SliceObject failed: {pan} has room for 1 of the 3 pieces of {tomato} and nothing "
                          f"next to it takes the rest")
    assert w.objects == objects and w.version == version and not w.sliced_from


@pytest.mark.parametrize("rotation,horizon,key", [(45, 30, "rotation"), (0, 90, "horizon"), (0, 37, "horizon")])
def test_teleport_refuses_the_poses_reset_refuses(rotation, horizon, key):
    env = Env(32)
    scene = scene_to_alfred(generate_scene(1, 0))
    bad = dict(scene, init_action=dict(scene["init_action"], rotation=rotation, horizon=horizon))
    with pytest.raises(EnvError) as by_reset:
        env.reset({"scene": bad})
    obs = env.reset({"scene": scene})
    pose = env.world.agent
    with pytest.raises(EnvError) as by_teleport:
        env.teleport(AgentPose(pose.x, pose.z, rotation, horizon))
    got = f"{rotation if key == 'rotation' else horizon}"
    assert str(by_reset.value).startswith(f"traj_data.scene.init_action.{key}: expected ")
    assert str(by_teleport.value) == f"teleport{str(by_reset.value)[len('traj_data.scene.init_action'):]}"
    assert str(by_teleport.value).endswith(f"got {got}")
    assert env.world.agent == pose and env.observation() is obs  # nothing moved
    # what reset accepts, teleport accepts: the yaw modulo 360, a pose off the grid snapped to it
    env.teleport(AgentPose(pose.x + 0.05, pose.z, -90, 15))
    assert env.world.agent == AgentPose(pose.x, pose.z, 270, 15)
    blocked = next((i, j) for i in range(env.scene.navigable.shape[0]) for j in range(env.scene.navigable.shape[1])
                   if not env.scene.navigable[i, j])
    with pytest.raises(EnvError, match=rf"teleport: cell \({blocked[0]}, {blocked[1]}\) is not navigable"):
        env.teleport(AgentPose(blocked[0] * 0.25, blocked[1] * 0.25, 0, 30))


@pytest.mark.parametrize("key,value", [("x", math.inf), ("z", -math.inf), ("x", math.nan), ("z", None),
                                       ("x", "1.0"), ("z", True)])
def test_a_position_that_is_not_a_finite_number_is_one_env_error_naming_the_field(key, value):
    # json.load reads Infinity and NaN: reset and teleport refuse them, and None or text, alike
    env = Env(32)
    scene = scene_to_alfred(generate_scene(1, 0))
    obs = env.reset({"scene": scene})
    pose = env.world.agent
    with pytest.raises(EnvError) as by_teleport:
        env.teleport(dataclasses.replace(pose, **{key: value}))
    assert str(by_teleport.value).startswith(f"teleport.{key}: expected a"), by_teleport.value
    assert env.world.agent == pose and env.observation() is obs  # nothing moved
    bad = json.loads(json.dumps(dict(scene, init_action=dict(scene["init_action"], **{key: value}))))
    with pytest.raises(EnvError, match=rf"^traj_data\.scene\.init_action\.{key}: expected "):
        env.reset({"scene": bad})
    if isinstance(value, float):  # the same message from both
        with pytest.raises(EnvError) as by_reset:
            env.reset({"scene": bad})
        assert str(by_teleport.value) == f"teleport{str(by_reset.value)[len('traj_data.scene.init_action'):]}"


def test_out_of_reach_and_hidden_targets(env):
    w = env.world
    egg = the(w, "Egg")
    fridge = _face(env, "Fridge")
    info = _act(env, "PickupObject", egg)
    assert not info.success and "closed receptacle" in info.error
    assert _act(env, "OpenObject", fridge).success
    w.agent = AgentPose(0.5, 3.5, 90, 30)  # far corner
    w._bump()
    info = _act(env, "CloseObject", fridge)
    assert not info.success and "out of reach" in info.error


def test_state_hooks(env):
    w = env.world
    apple, mug = the(w, "Apple"), the(w, "Mug")
    # heated: inside a Microwave when it is toggled on
    micro = _face(env, "Microwave")
    assert _act(env, "OpenObject", micro).success
    _face(env, "Apple")
    assert _act(env, "PickupObject", apple).success
    _face(env, "Microwave")
    assert _act(env, "PutObject", micro).success
    assert apple not in w.heated
    assert _act(env, "CloseObject", micro).success and _act(env, "ToggleObjectOn", micro).success
    assert apple in w.heated
    # cooled: inside a Fridge when it is closed
    assert _act(env, "OpenObject", micro).success and _act(env, "PickupObject", apple).success
    fridge = _face(env, "Fridge")
    assert _act(env, "OpenObject", fridge).success and _act(env, "PutObject", fridge).success
    assert apple not in w.cooled
    assert _act(env, "CloseObject", fridge).success
    assert apple in w.cooled and the(w, "Egg") in w.cooled
    # cleaned: in the SinkBasin when its Faucet is turned on; dirt comes off
    _face(env, "Mug")
    assert _act(env, "PickupObject", mug).success
    basin = _face(env, "SinkBasin")
    assert _act(env, "PutObject", basin).success and w.objects[mug].is_dirty
    faucet = _face(env, "Faucet")
    assert _act(env, "ToggleObjectOn", faucet).success
    assert mug in w.cleaned and not w.objects[mug].is_dirty


def test_a_faucet_cleans_the_basin_nearest_by_thor_positions():
    # a rebuilt floor plan's basin box may sit away from where THOR had it (its objectId's
    # position): ALFRED's rule, the basin nearest the faucet, reads the objectIds
    counter = new_object("CounterTop", 1.0, 0.0, 0.31, size=(2.0, 0.92, 0.62))
    faucet = new_object("Faucet", 0.5, 0.92, 0.1, object_id="Faucet|+00.50|+00.92|+00.10")
    near_id = new_object("SinkBasin", 1.6, 0.76, 0.35, object_id="Sink|+00.50|+00.76|+00.30|SinkBasin")
    near_box = new_object("SinkBasin", 0.6, 0.76, 0.35, object_id="Sink|+01.60|+00.76|+00.30|SinkBasin")
    w = World(build_scene([counter, faucet, near_id, near_box], width=3.0, depth=2.0, scene_num=1,
                          start=AgentPose(1.0, 1.25, 180, 30)))
    assert w._basin_of(w.objects[faucet.object_id]) == near_id.object_id


@pytest.mark.parametrize("thor_rules", [False, True])
def test_a_put_into_an_open_container_in_a_rebuilt_scene_aims_at_the_middle_of_its_front(thor_rules):
    # from an agent off to one side, the free spot nearest it lies in the corner that the
    # container's side wall and swung door hide from where it stands; the procedural scenes
    # keep that rule (their data is pinned by the simulator version)
    fridge = new_object("Fridge", 1.0, 0.0, 0.4, facing=0, is_open=True)
    apple = new_object("Apple", 1.8, 0.0, 1.0)
    scene = build_scene([fridge, apple], width=3.0, depth=2.0, scene_num=1, start=AgentPose(1.75, 1.25, 180, 30))
    w = World(dataclasses.replace(scene, any_receptacle=thor_rules))
    assert w.apply("PickupObject", apple.object_id).success
    assert w.apply("PutObject", fridge.object_id).success
    x, _, z = w.objects[apple.object_id].position
    x0, _, z0, x1, _, z1 = fridge.box
    middle = abs(x - (x0 + x1) / 2) < 0.05 and z > (z0 + z1) / 2  # in the middle, at the front (+z)
    assert middle == thor_rules


def test_alfred_state_reset_quirk_is_a_switch():
    for quirk, expected in ((False, True), (True, False)):
        w = World(make_kitchen_scene(), alfred_state_reset=quirk)
        apple = the(w, "Apple")
        w.heated.add(apple)
        micro = the(w, "Microwave")
        w._hooks("ToggleObjectOn", micro)  # an empty microwave is turned on
        assert (apple in w.heated) is expected


def test_target_from_mask_is_alfreds_iou_rule():
    w = World(make_kitchen_scene())
    apple, mug, counter, window = the(w, "Apple"), the(w, "Mug"), the(w, "CounterTop"), the(w, "Window")
    inst = np.zeros((10, 10), np.int32)
    inst[0:4, 0:4] = w.instance_of[apple]  # 16 px
    inst[0:4, 4:10] = w.instance_of[counter]  # 24 px
    inst[6:10, 0:10] = w.instance_of[window]  # 40 px, not interactable
    m = np.zeros((10, 10), bool)
    m[0:4, 2:6] = True  # 8 px apple, 8 px counter: IoU 8/16 vs 8/32 -> apple
    assert w.target_from_mask(m, inst) == (apple, "")
    m2 = np.zeros((10, 10), bool)
    m2[0:4, 3:10] = True  # 4 apple, 24 counter: 4/28 vs 24/28 -> counter
    assert w.target_from_mask(m2, inst)[0] == counter
    # ALFRED reads np.nonzero(mask): numbers count where they are non-zero (a soft mask)
    soft = np.where(m, 0.3, 0.0)
    assert w.target_from_mask(soft, inst) == (apple, "")
    assert w.target_from_mask(m.astype(np.uint8) * 255, inst) == (apple, "")
    assert w.target_from_mask(m.tolist(), inst) == (apple, "")
    w.held = apple  # the held object is never the target
    assert w.target_from_mask(m, inst)[0] == counter
    assert mug  # several instances of other classes do not matter
    # no target: ALFRED's error, and why
    held_only = inst == w.instance_of[apple]
    window_only = np.zeros((10, 10), bool)
    window_only[6:10] = True
    background = np.zeros((10, 10), bool)
    background[5] = True
    for mask, why in [(np.zeros((10, 10), bool), "the mask selects no pixel"),
                      (background, "the mask covers only background"),
                      (held_only, f"the mask covers only the held object ({apple})"),
                      (window_only, "the mask covers only objects that cannot be interacted with (Window)"),
                      (held_only | window_only, "only the held object (" + apple + ") and objects that cannot")]:
        oid, err = w.target_from_mask(mask, inst)
        assert oid is None and err.startswith(BAD_MASK + ": ") and why in err, err


@pytest.mark.parametrize("mask,received", [
    ("a mask", "a value of type str"), ({"mask": 1}, "a value of type dict"), (1, "a value of type int"),
    (np.float32(1), "a value of type float32"), ([[True, False], [True]], "a list whose rows differ in length"),
    (np.zeros((5, 10), bool), "an array of shape (5, 10)"), ([[1, 0]] * 10, "a list of shape (10, 2)"),
    (np.zeros((10, 10), "U1"), "an array of dtype <U1, which is not numbers"),
    (np.full((10, 10), None), "an array of dtype object, which is not numbers")])
def test_malformed_masks_name_what_was_received(mask, received):
    w = World(make_kitchen_scene())
    oid, err = w.target_from_mask(mask, np.zeros((10, 10), np.int32))
    assert oid is None
    assert err == ("Bad interact mask: expected a (10, 10) array of bool or numbers (non-zero = selected), "
                   f"got {received}")


def test_env_step_bad_input_is_a_failed_step(env):
    obs, info = env.step("Jump", None)
    assert not info.success and "unknown action" in info.error
    obs, info = env.step("<<stop>>", None)
    assert not info.success
    obs, info = env.step("PickupObject", np.zeros((7, 7), bool))
    assert not info.success and "mask" in info.error
    obs, info = env.step("PickupObject", None)
    assert not info.success and "mask" in info.error
    obs, info = env.step("PickupObject", "not a mask")
    assert not info.success and info.error.endswith("got a value of type str")
    obs, info = env.step("PickupObject", np.zeros((120, 120), bool))
    assert not info.success and info.error == BAD_MASK + ": the mask selects no pixel"
    # a mask over an object in view picks it up
    apple = _face(env, "Apple")
    obs = env.observation()
    obs, info = env.step("PickupObject", obs.mask_of(apple))
    assert info.success and info.object_id == apple and env.world.held == apple


def test_scene_generation_is_deterministic_and_numbered_like_alfred():
    a, b = generate_scene(7, 3), generate_scene(7, 3)
    assert [o.__dict__ for o in a.objects] == [o.__dict__ for o in b.objects]
    assert (a.navigable == b.navigable).all() and a.start_pose == b.start_pose
    c = generate_scene(7, 4)
    fixtures = lambda s: [(o.object_id, o.box) for o in s.objects if o.cls.fixture]
    assert fixtures(a) == fixtures(c)  # the floor plan is the scene number's
    assert [o.object_id for o in a.objects if o.cls.pickupable] != [o.object_id for o in c.objects if o.cls.pickupable]
    assert room_kind(5) == "kitchen" and room_kind(215) == "living_room"
    assert room_kind(330) == "bedroom" and room_kind(401) == "bathroom"
    with pytest.raises(SceneError, match="not an ALFRED floor plan"):
        generate_scene(100)
    assert set(UNSEEN_SCENES).isdisjoint(SEEN_SCENES) and is_unseen(10) and not is_unseen(11)
    assert len(SEEN_SCENES) + len(UNSEEN_SCENES) == 120


def test_unseen_scenes_look_new():
    seen = {(generate_scene(n).appearance.floor_pattern, generate_scene(n).appearance.wall_pattern)
            for n in (1, 2, 3, 201, 202, 301, 302, 401, 402, 405)}
    for n in UNSEEN_SCENES:
        ap = generate_scene(n).appearance
        assert all(ap.floor_pattern != f and ap.wall_pattern != wpat for f, wpat in seen)


@pytest.mark.parametrize("num", [3, 210, 312, 420])
def test_generated_scenes_have_what_tasks_need(num):
    s = generate_scene(num, 1)
    types = {o.object_type for o in s.objects}
    assert len(types & set(cat.PICKUPABLE)) >= 5
    ids = [o.object_id for o in s.objects]
    assert len(ids) == len(set(ids))
    assert all(o.object_type in alfred_spec.CLASS_TO_ID for o in s.objects)
    assert all(alfred_spec.class_label_from_object_id(o.object_id) == o.object_type for o in s.objects)
    assert s.navigable[s.start_pose.cell]
    if room_kind(num) == "kitchen":
        assert {"Fridge", "Microwave", "SinkBasin", "Faucet", "Knife", "CounterTop"} <= types
    if room_kind(num) in ("bedroom", "living_room"):
        assert types & set(cat.LAMPS)


def test_scene_dict_round_trip_rebuilds_the_exact_initial_state():
    s = generate_scene(22, 5)
    d = json.loads(json.dumps(scene_to_alfred(s, AgentPose(s.start_pose.x, s.start_pose.z, 90, 15))))
    assert d["floor_plan"] == "FloorPlan22" and d["init_action"]["action"] == "TeleportFull"
    r = scene_from_alfred(d)
    assert [o.__dict__ for o in r.objects] == [o.__dict__ for o in s.objects]
    assert r.start_pose == AgentPose(s.start_pose.x, s.start_pose.z, 90, 15)
    # the poses decide: dropping an object from object_poses removes it, moving one re-parents it
    d2 = json.loads(json.dumps(d))
    gone = d2["object_poses"].pop(0)["objectName"]
    r2 = scene_from_alfred(d2)
    assert gone not in {o.name for o in r2.objects}
    d2["object_poses"][0]["objectName"] = "Nothing_123"
    with pytest.raises(SceneError, match=r"object_poses\[0\].*Nothing_123"):
        scene_from_alfred(d2)
    with pytest.raises(SceneError, match="random_seed"):
        scene_from_alfred({k: v for k, v in d.items() if k != "random_seed"})
    bad = dict(d, init_action=dict(d["init_action"], horizon=20))
    with pytest.raises(SceneError, match="horizon"):
        scene_from_alfred(bad)
    with pytest.raises(EnvError, match="scene"):
        Env(60).reset({"task_id": "x"})


def test_env_from_config():
    cfg = Config()
    cfg.env.frame_size, cfg.env.reach, cfg.env.alfred_state_reset = 48, 1.25, True
    env = Env.from_config(cfg.env)
    assert (env.frame_size, env.reach, env.alfred_state_reset) == (48, 1.25, True)
    cfg.env.unseen_scenes = (10,)
    with pytest.raises(EnvError, match="env.unseen_scenes"):
        Env.from_config(cfg.env)


def test_real_alfred_scene_dict_gives_one_clear_error(alfred_valid_root):
    path = next(alfred_valid_root.glob("valid_seen/*/*/traj_data.json"))
    traj = json.loads(path.read_text())
    with pytest.raises(EnvError, match=r"object_poses: none of its .* not written by this simulator"):
        Env(32).reset(traj)


@pytest.mark.parametrize("kw,key", [({"frame_size": 0}, "env.frame_size"), ({"fov": 200}, "env.fov"),
                                    ({"reach": -1}, "env.reach"),
                                    ({"min_reach_distance": -2}, "env.min_reach_distance")])
def test_env_arguments_are_checked(kw, key):
    args = {"frame_size": 32, **kw}
    size = args.pop("frame_size")
    with pytest.raises(EnvError, match=key):
        Env(size, **args)
