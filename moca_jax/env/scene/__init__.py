"""Scenes: plain data descriptions of one room and its objects, and the builders that make them.

A `Scene` is what a generator *or* a loader produces: room kind and number, the room's extent,
the navigable cells of ALFRED's 0.25 m grid, unnamed structure (stove bodies), the objects with
ALFRED objectIds, class, axis-aligned box, parent receptacle and state flags, and the room's
appearance. The renderer, world rules and task checks read a Scene and never ask how it was
made.

The package:
  data.py        the Scene data types (Scene, SceneObject, AgentPose, Appearance), the grid and
                 pose conventions, the scene numbers, object ids
  geometry.py    shared by the builders and the world rules: surfaces, free places, footprints,
                 navigable cells
  procedural.py  the procedural layout generator: generate_scene(scene_num, seed)
  handbuilt.py   a Scene from a list of objects (tests, and loaders that know their objects)
  alfred.py      ALFRED's traj_data `scene` dict, both ways (scene_to_alfred, scene_from_alfred)
  grounded.py    ALFRED's own floor plans rebuilt from its trajectory files, and each trajectory's
                 initial state on them (build_floor_plan, initial_state)
"""

from moca_jax.env.scene.alfred import AGENT_Y, agent_pose_from_alfred, scene_from_alfred, scene_to_alfred
from moca_jax.env.scene.data import (AGENT_RADIUS, ALL_SCENES, CAMERA_HEIGHT, GRID, HORIZONS, ROTATIONS, SEEN_SCENES,
                                     UNSEEN_SCENES, AgentPose, Appearance, Scene, SceneError, SceneObject,
                                     check_pose, check_pose_angles, format_object_id, is_unseen, key_seed,
                                     object_id_xyz, room_kind, sliced_object_id)
from moca_jax.env.scene.geometry import compute_navigable, find_place, footprint, overlap, surface
from moca_jax.env.scene.handbuilt import build_scene, new_object
from moca_jax.env.scene.procedural import generate_scene, scene_appearance

__all__ = [
    "GRID", "AGENT_RADIUS", "AGENT_Y", "CAMERA_HEIGHT", "HORIZONS", "ROTATIONS", "UNSEEN_SCENES", "SEEN_SCENES",
    "ALL_SCENES", "SceneError", "is_unseen", "room_kind", "AgentPose", "SceneObject", "Appearance",
    "Scene", "format_object_id", "object_id_xyz", "sliced_object_id", "key_seed", "surface", "find_place",
    "footprint", "overlap",
    "compute_navigable", "generate_scene", "scene_appearance", "scene_to_alfred", "scene_from_alfred",
    "agent_pose_from_alfred", "check_pose", "check_pose_angles", "new_object", "build_scene",
]
