"""ALFRED's traj_data `scene` dict, both ways: `scene_to_alfred(scene)` writes one, and
`scene_from_alfred(dict)` rebuilds the exact initial Scene from it (the procedural floor plan of
`scene_num` and `random_seed`, then `object_poses`, `object_toggles`, `dirty_and_empty` and
`init_action`). ALFRED's own scene dicts go to the grounded floor plans instead (grounded.py)."""

from __future__ import annotations

from moca_jax.env.scene.data import AgentPose, Scene, SceneError, SceneObject, check_pose
from moca_jax.env.scene.geometry import surface
from moca_jax.env.scene.procedural import generate_scene

AGENT_Y = 0.9009995  # THOR's agent y in ALFRED's init_action


def scene_to_alfred(scene: Scene, agent_pose: AgentPose | None = None) -> dict:
    """ALFRED's traj_data `scene` dict: enough for `scene_from_alfred` to rebuild the scene.

    object_poses lists every pickupable object (objectName, bottom-centre position, yaw);
    object_toggles the on/off state per toggleable type; init_action teleports the agent.
    """
    pose = agent_pose or scene.start_pose
    poses = [{"objectName": o.name,
              "position": {"x": round(o.position[0], 6), "y": round(o.position[1], 6), "z": round(o.position[2], 6)},
              "rotation": {"x": 0.0, "y": float(o.facing), "z": 0.0}}
             for o in scene.objects if o.cls.pickupable]
    toggles = {}
    for o in scene.objects:
        if o.cls.toggleable:
            toggles[o.object_type] = toggles.get(o.object_type, False) or o.is_toggled
    return {
        "floor_plan": scene.floor_plan,
        "scene_num": scene.scene_num,
        "random_seed": scene.random_seed,
        "dirty_and_empty": bool(scene.dirty_and_empty),
        "init_action": {"action": "TeleportFull", "x": float(pose.x), "y": AGENT_Y, "z": float(pose.z),
                        "rotation": int(pose.rotation), "horizon": int(pose.horizon), "rotateOnTeleport": True},
        "object_poses": poses,
        "object_toggles": [{"objectType": t, "isOn": bool(v)} for t, v in sorted(toggles.items())],
    }


def apply_toggles_and_dirt(scene, scene_dict: dict, where: str) -> None:
    """A trajectory's `object_toggles` (every toggleable of the type) and `dirty_and_empty`
    (every dirtyable dirty) applied to a scene's objects."""
    toggles = scene_dict.get("object_toggles") or []
    if not isinstance(toggles, list):
        raise SceneError(f"{where}.object_toggles: expected a list")
    for k, t in enumerate(toggles):
        typ = _need(t, "objectType", str, f"{where}.object_toggles[{k}]")
        on = _need(t, "isOn", bool, f"{where}.object_toggles[{k}]")
        for o in scene.objects:
            if o.object_type == typ and o.cls.toggleable:
                o.is_toggled = on
    scene.dirty_and_empty = bool(scene_dict.get("dirty_and_empty", False))
    if scene.dirty_and_empty:
        for o in scene.objects:
            if o.cls.dirtyable:
                o.is_dirty = True


def _need(d: dict, key: str, tp, where: str):
    if not isinstance(d, dict) or key not in d:
        raise SceneError(f"{where}: missing key {key!r}")
    v = d[key]
    if tp is float and isinstance(v, int) and not isinstance(v, bool):
        v = float(v)
    if not isinstance(v, tp) or (tp is int and isinstance(v, bool)):
        raise SceneError(f"{where}.{key}: expected {getattr(tp, '__name__', tp)}, got {type(v).__name__}")
    return v


def agent_pose_from_alfred(scene_dict: dict, where: str = "scene") -> AgentPose:
    """The AgentPose of an ALFRED `init_action` (TeleportFull), snapped to the grid."""
    ia = _need(scene_dict, "init_action", dict, where)
    for key in ("x", "z", "rotation", "horizon"):
        _need(ia, key, float, where + ".init_action")
    return check_pose(ia["x"], ia["z"], ia["rotation"], ia["horizon"], where + ".init_action")


def scene_from_alfred(scene_dict: dict, where: str = "scene") -> Scene:
    """Rebuild the exact initial Scene of a traj_data `scene` dict.

    The floor plan comes from `scene_num` (generator layout); the objects from `random_seed`,
    then `object_poses` moves them (and drops pickupables it does not list, as THOR's
    SetObjectPoses does), `object_toggles` sets on/off per type, `dirty_and_empty` makes the
    dirtyable objects dirty. The agent pose is `agent_pose_from_alfred`.
    """
    num = _need(scene_dict, "scene_num", int, where)
    seed = _need(scene_dict, "random_seed", int, where)
    try:
        scene = generate_scene(num, seed)
    except SceneError as e:
        raise SceneError(f"{where}.scene_num: {e}") from None
    poses = _need(scene_dict, "object_poses", list, where)
    by_name = {o.name: o for o in scene.objects if o.cls.pickupable}
    names = [p.get("objectName") for p in poses if isinstance(p, dict)]
    if names and not any(n in by_name for n in names):
        raise SceneError(f"{where}.object_poses: none of its {len(names)} objects (e.g. {names[0]!r}) exist in "
                         f"the simulator's {scene.floor_plan} with random_seed {seed}; this scene dict was not "
                         f"written by this simulator (ALFRED's own trajectories run on the rebuilt floor plans: "
                         f"Env(grounded_scenes=DIR) with DIR from `python -m moca_jax.env alfred-scenes`; "
                         f"training and evaluation with data.source=alfred_grounded)")
    listed = set()
    moved = []
    for k, p in enumerate(poses):
        w = f"{where}.object_poses[{k}]"
        name = _need(p, "objectName", str, w)
        pos = _need(p, "position", dict, w)
        xyz = tuple(float(_need(pos, a, float, w + ".position")) for a in "xyz")
        if name not in by_name:
            raise SceneError(f"{w}: no pickupable object named {name!r} in {scene.floor_plan} "
                             f"(seed {seed})")
        listed.add(name)
        o = by_name[name]
        if any(abs(a - b) > 1e-4 for a, b in zip(xyz, o.position)):
            o.position = xyz
            moved.append(o)
        rot = p.get("rotation", {})
        if isinstance(rot, dict) and "y" in rot:
            o.facing = int(round(float(rot["y"]) / 90.0)) * 90 % 360
    scene.objects = [o for o in scene.objects if not (o.cls.pickupable and o.name not in listed)]
    for o in moved:  # a moved object rests on whichever receptacle surface is under it
        o.parent = _receptacle_under(scene, o)
    ids = {o.object_id for o in scene.objects}
    for o in scene.objects:
        if o.parent is not None and o.parent not in ids:
            o.parent = _receptacle_under(scene, o)
    apply_toggles_and_dirt(scene, scene_dict, where)
    if "init_action" in scene_dict:
        scene.start_pose = agent_pose_from_alfred(scene_dict, where)
    return scene


def _receptacle_under(scene: Scene, obj: SceneObject) -> str | None:
    """The receptacle whose surface holds the object's bottom centre (closest in height)."""
    x, y, z = obj.position
    best, best_d = None, 0.06
    for r in scene.objects:
        if r is obj or not r.cls.receptacle:
            continue
        s = surface(r)
        if s is None:
            continue
        x0, z0, x1, z1, sy, _ = s
        if x0 - 0.05 <= x <= x1 + 0.05 and z0 - 0.05 <= z <= z1 + 0.05:
            d = abs(y - sy)
            if d < best_d:
                best, best_d = r.object_id, d
    return best

