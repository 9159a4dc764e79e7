"""Renderer and Env frames: determinism, obstruction, hidden contents, instance ids, replay."""

from __future__ import annotations

import numpy as np
import pytest

from moca_jax import alfred_spec
from moca_jax.env import Env, ReplayError, generate_scene, iter_trajectory_frames, scene_to_alfred
from moca_jax.env.scene import AgentPose
from moca_jax.env.trajectory import rle_encode

S = 96  # small frames keep these tests fast


def _make_env(num, seed=0, size=S):
    env = Env(size)
    env.reset_scene(generate_scene(num, seed))
    return env


def test_same_seed_same_frames_byte_for_byte():
    frames = []
    for _ in range(2):
        env = _make_env(12, 2)
        seq = [env.observation()]
        for a in ("RotateLeft_90", "MoveAhead_25", "LookDown_15", "RotateRight_90", "MoveAhead_25"):
            seq.append(env.step(a)[0])
        frames.append(seq)
    for a, b in zip(*frames):
        assert a.rgb.tobytes() == b.rgb.tobytes() and a.instances.tobytes() == b.instances.tobytes()
    other = _make_env(12, 3).observation()
    assert other.rgb.dtype == np.uint8 and other.rgb.shape == (S, S, 3) and other.instances.dtype == np.int32


def test_blocked_move_ahead_leaves_the_frame_pixel_identical():
    env = _make_env(305)
    before = None
    for _ in range(40):  # walk until something blocks
        before = env.observation()
        obs, info = env.step("MoveAhead_25")
        if not info.success:
            break
    assert not info.success and "blocked" in info.error
    assert np.array_equal(obs.rgb, before.rgb) and np.array_equal(obs.instances, before.instances)
    obs2, info2 = env.step("MoveAhead_25")
    assert not info2.success and np.array_equal(obs2.rgb, before.rgb)
    obs3, _ = env.step("RotateLeft_90")
    assert not np.array_equal(obs3.rgb, before.rgb)


def test_instances_name_objects_and_classes():
    env = _make_env(2, 0, 160)
    seen = set()
    cells = env.scene.navigable_cells()
    for k in range(0, len(cells), max(1, len(cells) // 12)):
        i, j = cells[k]
        obs = env.teleport(AgentPose(i * 0.25, j * 0.25, (k * 90) % 360, 30))
        ids = set(np.unique(obs.instances)) - {0}
        assert ids == set(obs.objects)
        for iid, (oid, cls) in obs.objects.items():
            assert env.world.instance_of[oid] == iid
            assert cls in alfred_spec.CLASS_TO_ID and alfred_spec.class_label_from_object_id(oid) == cls
            seen.add(cls)
    assert len(seen) >= 8


def test_closed_containers_hide_their_contents():
    env = _make_env(2, 0, 128)
    w = env.world
    fridge = next(k for k, o in w.objects.items() if o.object_type == "Fridge")
    inside = w.contents(fridge)
    assert inside
    env.teleport(env.interaction_poses(fridge)[0])
    obs = env.observation()
    assert not set(inside) & {oid for oid, _ in obs.objects.values()}
    obs, info = env.step_object("OpenObject", fridge)
    assert info.success
    # with the door open some content shows from one of the poses that see the fridge
    shown = set()
    for pose in env.interaction_poses(fridge, max_renders=12):
        shown |= {oid for oid, _ in env.teleport(pose).objects.values()}
    assert shown & set(inside)
    env.step_object("CloseObject", fridge)
    obs = env.observation()
    assert not set(inside) & {oid for oid, _ in obs.objects.values()}


def test_draw_order_breaks_a_cycle_without_drawing_contents_before_their_container():
    from moca_jax.env.render import Renderer

    # a, b, c occlude each other in a cycle (a behind b along x, b behind c along y, c behind a
    # along z, seen from the low corner); d, far behind them all, is forced to follow b, as an
    # object in a basin follows the basin
    boxes = np.array([[1, 0, 0, 2, 2, 1], [0, 1, 0, 1, 2, 2], [0, 0, 1, 2, 1, 2], [5, 5, 5, 6, 6, 6]], float)
    order = Renderer._order(None, boxes, np.array([-5.0, -5.0, -5.0]), np.array([[1, 3]]))
    assert sorted(order) == [0, 1, 2, 3]
    assert order.index(1) < order.index(3)


def test_frame_size_and_appearance_vary():
    env = _make_env(2, 0, 64)
    assert env.observation().rgb.shape == (64, 64, 3)
    # the same class gets different colours in different scenes: colour is not a class key
    colours = {generate_scene(n, 0).objects[0].colour for n in (1, 2, 3, 4)}
    apples = {o.colour for n in (1, 2, 3, 4, 5) for o in generate_scene(n, 0).objects if o.object_type == "Apple"}
    assert len(apples) > 3 and len(colours) > 1


def test_lamp_light_changes_the_frame():
    s = generate_scene(301, 0)
    env = Env(S)
    env.reset_scene(s)
    lamp = next(o.object_id for o in s.objects if o.object_type in ("DeskLamp", "FloorLamp"))
    poses = env.interaction_poses(lamp)
    assert poses
    before = env.teleport(poses[0]).rgb
    obs, info = env.step_object("ToggleObjectOn", lamp)
    assert info.success and obs.rgb.mean() > before.mean()
    assert env.world.is_visible(lamp)


def _make_replay_traj(env: Env):
    """A small trajectory: from a pose that sees an apple, pick it up and walk off."""
    w = env.world
    apple = next(k for k in w.objects if k.startswith("Apple|") and not w.is_hidden(k))
    pose = env.interaction_poses(apple)[0]
    env.teleport(pose)
    frames, lows = [env.observation()], []
    for a in ("LookDown_15", "PickupObject", "RotateLeft_90", "MoveAhead_25", "LookUp_15"):
        mask = frames[-1].mask_of(apple) if a == "PickupObject" else None
        obs, info = env.step(a, mask)
        assert info.success, info.error
        args = {"mask": rle_encode(mask)} if mask is not None else {}
        lows.append({"api_action": {"action": alfred_spec.API_ACTION[a]}, "high_idx": 0,
                     "discrete_action": {"action": a, "args": args}})
        frames.append(obs)
    traj = {"task_id": "t", "task_type": "pick_and_place_simple",
            "pddl_params": {"object_target": "Apple", "parent_target": "CounterTop", "mrecep_target": "",
                            "toggle_target": "", "object_sliced": False},
            "scene": scene_to_alfred(env.scene, pose), "plan": {"high_pddl": [], "low_actions": lows},
            "sim": {"frame_size": env.frame_size}}
    return traj, frames


def test_iter_trajectory_frames_replays_the_same_frames():
    env = _make_env(2, 0)
    traj, frames = _make_replay_traj(env)
    replay = list(iter_trajectory_frames(traj, S))
    assert len(replay) == len(traj["plan"]["low_actions"]) + 1
    for a, b in zip(replay, frames):
        assert np.array_equal(a.rgb, b.rgb)
    # a different frame size rescales the masks
    assert len(list(iter_trajectory_frames(traj, 64))) == len(frames)
    # a trajectory that does not replay says which low action failed
    bad = dict(traj, plan={"high_pddl": [], "low_actions": traj["plan"]["low_actions"][1:2]})
    bad["plan"]["low_actions"] = [dict(bad["plan"]["low_actions"][0])]
    bad["plan"]["low_actions"][0]["discrete_action"] = {"action": "PickupObject", "args": {"mask": [[0, 5]]}}
    with pytest.raises(ReplayError, match=r"low_actions\[0\]"):
        list(iter_trajectory_frames(bad, S))


def test_env_task_queries_after_replay():
    env = _make_env(2, 0)
    traj, _ = _make_replay_traj(env)
    apple = traj["plan"]["low_actions"][1]["discrete_action"]  # the PickupObject step
    assert apple["action"] == "PickupObject"
    target = env.world.held
    traj["plan"]["high_pddl"] = [
        {"high_idx": 0, "discrete_action": {"action": "PickupObject", "args": ["apple"]},
         "planner_action": {"action": "PickupObject", "objectId": target}},
        {"high_idx": 1, "discrete_action": {"action": "NoOp", "args": []}, "planner_action": {"action": "End"}}]
    replay = Env(S)
    frames = iter_trajectory_frames(traj, S, env=replay)
    next(frames)
    assert not replay.subgoal_satisfied(0)
    for _ in frames:
        pass
    assert replay.subgoal_satisfied(0) and replay.subgoal_satisfied(1)
    assert replay.goal_conditions() == (0, 1) and not replay.goal_satisfied()  # held, not on a counter
    with pytest.raises(IndexError):
        replay.subgoal_satisfied(2)


def test_depth_is_where_each_pixel_ray_meets_its_surface():
    """Env(depth=True): on a hand-built room the depth of the far wall, the side wall, the floor
    and a counter's front face equal the ray-plane distances worked out by hand; RGB and
    instances are the same pixels as without depth."""
    import math

    from moca_jax.env.scene import CAMERA_HEIGHT, build_scene, new_object

    size = 120
    f, c = (size / 2) / math.tan(math.radians(45)), (size - 1) / 2  # THOR's 90 degree view
    room = build_scene([], width=6.0, depth=6.0, scene_num=1, start=AgentPose(3.0, 0.5, 0, 0))
    obs = Env(size, depth=True).reset_scene(room)
    d = obs.depth
    assert d.dtype == np.float32 and d.shape == (size, size) and not d.flags.writeable
    assert d[size // 2, size // 2] == pytest.approx(5.5, rel=1e-5)  # the far wall, 5.5 m ahead
    assert d[size // 2, 0] == pytest.approx(3.0 / (c / f), rel=1e-5)  # the left wall, 3 m aside
    for row in (80, 100, size - 1):  # the floor, CAMERA_HEIGHT below the eye
        assert d[row, size // 2] == pytest.approx(CAMERA_HEIGHT * f / (row - c), rel=1e-5)
    assert Env(size).reset_scene(room).depth is None  # only when asked

    counter = new_object("CounterTop", 3.0, 0.0, 2.0, size=(2.0, 0.92, 0.62))  # front face at z = 1.69
    scene = build_scene([counter], width=6.0, depth=6.0, scene_num=1, start=AgentPose(3.0, 0.5, 0, 0))
    with_depth, plain = Env(size, depth=True).reset_scene(scene), Env(size).reset_scene(scene)
    assert with_depth.rgb.tobytes() == plain.rgb.tobytes()
    assert with_depth.instances.tobytes() == plain.instances.tobytes()
    iid = next(i for i, (oid, _) in with_depth.objects.items() if oid == counter.object_id)
    mine = with_depth.instances == iid
    assert with_depth.depth[mine].min() == pytest.approx(1.19, rel=1e-5)
    # below the counter top's edge, the centre column sees the front face only
    np.testing.assert_allclose(with_depth.depth[100:, size // 2], 1.19, rtol=1e-5)
    assert mine[100:, size // 2].all()


def test_depth_follows_the_camera():
    """A step ahead towards the far wall brings it 0.25 m nearer; looking down brings the floor at
    the bottom of the view nearer."""
    from moca_jax.env.scene import build_scene

    room = build_scene([], width=6.0, depth=6.0, scene_num=1, start=AgentPose(3.0, 0.5, 0, 0))
    env = Env(S, depth=True)
    centre = env.reset_scene(room).depth[S // 2, S // 2]
    ahead = env.step("MoveAhead_25")[0].depth
    assert ahead[S // 2, S // 2] == pytest.approx(centre - 0.25, rel=1e-5)
    down = env.step("LookDown_15")[0].depth
    assert down[-1, S // 2] < ahead[-1, S // 2] and down.min() >= 0.08 and down.max() <= 30.0


def test_nodes_shared_across_renderers_change_no_frame():
    """Renderers share compiled nodes across scenes and trajectories: frames rendered after other
    scenes filled the cache (other floor plans, and this one's objects in another light) are a
    cold cache's."""
    import dataclasses

    from moca_jax.env import render

    def frames(scene):
        env = Env(S)
        env.reset_scene(scene)
        seq = [env.observation()]
        for a in ("RotateLeft_90", "MoveAhead_25", "LookDown_15", "RotateRight_90"):
            seq.append(env.step(a)[0])
        return [(o.rgb.tobytes(), o.instances.tobytes()) for o in seq]

    def scenes():
        kitchen = generate_scene(5, 1)
        dim = dataclasses.replace(kitchen.appearance, ambient=kitchen.appearance.ambient * 0.5)
        return [kitchen, dataclasses.replace(generate_scene(5, 1), appearance=dim), generate_scene(205, 1)]

    render._SHARED_NODES.clear()
    cold = []
    for scene in scenes():
        render._SHARED_NODES.clear()
        cold.append(frames(scene))
    assert cold[0] != cold[1]  # the light is seen
    render._SHARED_NODES.clear()
    for n in (5, 205, 305, 12):
        _make_env(n, 4).observation()
    assert [frames(scene) for scene in scenes()] == cold and render._SHARED_NODES


def test_reads_world_names_every_shape_that_reads_the_world():
    import inspect

    from moca_jax.env.shapes import BY_TYPE, READS_WORLD

    assert {t for t, fn in BY_TYPE.items() if "world." in inspect.getsource(fn)} == set(READS_WORLD)
