"""The Env API (docs/contracts.md §2): reset from a traj_data dict, step with action + mask.

    env = Env(frame_size=300)
    obs = env.reset(traj)                 # the traj_data.json dict
    obs, info = env.step("PickupObject", mask)
    env.goal_conditions(), env.goal_satisfied(), env.subgoal_satisfied(high_idx)

An unknown action or a bad mask is a failed step with an error string, never an exception.
A step that changes nothing (a blocked MoveAhead, any failure) returns the previous frame
object unchanged, so the next frame is pixel-identical (what obstruction evasion detects).
`iter_trajectory_frames` replays a trajectory's low actions with their RLE masks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterator

import cv2
import numpy as np

from moca_jax import alfred_spec
from moca_jax.env.render import DEFAULT_FOV, Renderer
from moca_jax.env.scene import grounded as gs
from moca_jax.env.scene import (CAMERA_HEIGHT, GRID, HORIZONS, UNSEEN_SCENES, AgentPose, Scene, SceneError,
                                agent_pose_from_alfred, check_pose, footprint, scene_from_alfred)
from moca_jax.env.tasks import Task, TaskError, goal_conditions_met, subgoal_satisfied
from moca_jax.env.trajectory import rle_decode
from moca_jax.env.world import VISIBILITY_DISTANCE, World


class EnvError(ValueError):
    """A trajectory the simulator cannot set up (bad `scene`, `task_type`, `pddl_params`)."""


@dataclass
class Observation:
    """One frame: RGB, instance ids (0 = background), what each id is and, from an Env made with
    `depth=True`, per-pixel z-depth. The arrays are read-only (copy before drawing on them)."""

    rgb: np.ndarray  # (H, W, 3) uint8
    instances: np.ndarray  # (H, W) int32
    objects: dict[int, tuple[str, str]] = field(default_factory=dict)  # id -> (objectId, class)
    depth: np.ndarray | None = None  # (H, W) float32 metres along the camera's axis

    def mask_of(self, object_id: str) -> np.ndarray:
        """The object's pixels in this frame (empty when it is not in view)."""
        for iid, (oid, _) in self.objects.items():
            if oid == object_id:
                return self.instances == iid
        return np.zeros(self.instances.shape, bool)


@dataclass
class StepInfo:
    success: bool
    error: str = ""
    object_id: str | None = None
    action: str = ""


class Env:
    """ALFRED-like environment over the simulator.

    Args:
      frame_size: rendered frame size (square; ALFRED: 300).
      fov: horizontal field of view in degrees (THOR: 90).
      reach: interaction/visibility distance in metres (ALFRED: 1.5).
      alfred_state_reset: replicate ALFRED's reset-to-empty quirk of the heated/cooled/cleaned
        sets (see World); default False.
      min_reach_distance: GotoLocation subgoal criterion in actions (MOCA: 5, ALFRED HEAD: 3).
      grounded_scenes: where ALFRED's own trajectories find their rebuilt floor plans: a folder
        of `alfred-scenes` files (FloorPlan<n>.json), a `scene.grounded.FloorPlans` or a
        {scene_num: Scene} mapping. With it, `reset` starts an ALFRED trajectory (one whose
        `sim` key is absent or names a grounded floor plan) from its own initial state on its
        floor plan; without it such a trajectory is one EnvError saying so.
      depth: also render each frame's depth (`Observation.depth`), for perception that reads it
        (`perception.semantic_depth`); it costs a fill more per drawn shape.
    """

    def __init__(self, frame_size: int = alfred_spec.FRAME_SIZE, *, fov: float = DEFAULT_FOV,
                 reach: float = VISIBILITY_DISTANCE, alfred_state_reset: bool = False,
                 min_reach_distance: int = 5, grounded_scenes=None, depth: bool = False):
        if int(frame_size) <= 0:
            raise EnvError(f"frame_size (config key env.frame_size) must be positive, got {frame_size!r}")
        if not 10.0 <= float(fov) <= 170.0:
            raise EnvError(f"fov (config key env.fov) must be within 10..170 degrees, got {fov!r}")
        if float(reach) <= 0:
            raise EnvError(f"reach (config key env.reach) must be positive metres, got {reach!r}")
        if int(min_reach_distance) < 0:
            raise EnvError(f"min_reach_distance (config key env.min_reach_distance) must be >= 0, "
                           f"got {min_reach_distance!r}")
        self.frame_size = int(frame_size)
        self.fov = float(fov)
        self.reach = float(reach)
        self.alfred_state_reset = bool(alfred_state_reset)
        self.min_reach_distance = int(min_reach_distance)
        self.grounded_scenes = _floor_plans(grounded_scenes)
        self.depth = bool(depth)
        self.world: World | None = None
        self.scene: Scene | None = None
        self.task: Task | None = None
        self.high_pddl: list[dict] = []
        self.renderer: Renderer | None = None
        self._obs: Observation | None = None
        self._obs_counts: np.ndarray | None = None
        self._obs_version = -1
        self._renderers: dict[tuple[int, int], Renderer] = {}

    @classmethod
    def from_config(cls, env_cfg, *, grounded_scenes=None, depth: bool = False) -> "Env":
        """An Env from a config's `env` section (moca_jax.config.EnvConfig, duck-typed: this
        package does not import the config module)."""
        unseen = tuple(getattr(env_cfg, "unseen_scenes", UNSEEN_SCENES))
        if tuple(sorted(unseen)) != tuple(sorted(UNSEEN_SCENES)):
            raise EnvError(f"config key 'env.unseen_scenes' is {unseen}; the simulator's held-out floor plans "
                           f"are {UNSEEN_SCENES} (moca_jax/env/scene/data.py), expected those")
        return cls(int(env_cfg.frame_size), fov=float(getattr(env_cfg, "fov", DEFAULT_FOV)),
                   reach=float(getattr(env_cfg, "reach", VISIBILITY_DISTANCE)),
                   alfred_state_reset=bool(getattr(env_cfg, "alfred_state_reset", False)),
                   min_reach_distance=int(getattr(env_cfg, "min_reach_distance", 5)),
                   grounded_scenes=grounded_scenes, depth=depth)

    # -- setup ------------------------------------------------------------------------------------
    def reset(self, traj: dict) -> Observation:
        """Rebuild the initial state of a traj_data dict (its `scene`, task and plan)."""
        if not isinstance(traj, dict):
            raise EnvError(f"traj_data: expected a dict, got {type(traj).__name__}")
        sd = traj.get("scene")
        if not isinstance(sd, dict):
            raise EnvError("traj_data: missing key 'scene' (a dict with scene_num, random_seed, object_poses, ...)")
        if is_grounded(traj) or (self.grounded_scenes is not None and "sim" not in traj):
            return self._reset_grounded(traj, sd)
        try:
            scene = scene_from_alfred(sd, "traj_data.scene")
            pose = agent_pose_from_alfred(sd, "traj_data.scene")
        except SceneError as e:
            raise EnvError(str(e)) from None
        pose = _checked_pose(scene, pose, "traj_data.scene.init_action")
        task = None
        if "task_type" in traj:
            try:
                task = Task.from_traj(traj)
            except TaskError as e:
                raise EnvError(str(e)) from None
        plan = traj.get("plan", {})
        high = plan.get("high_pddl", []) if isinstance(plan, dict) else []
        return self.reset_scene(scene, pose, task=task, high_pddl=high)

    def _reset_grounded(self, traj: dict, sd: dict) -> Observation:
        num = sd.get("scene_num")
        if self.grounded_scenes is None:
            raise EnvError(f"traj_data: an ALFRED trajectory of FloorPlan{num}, which runs on ALFRED's rebuilt floor "
                           "plans: give the Env their folder (Env(grounded_scenes=DIR), written by `python -m "
                           "moca_jax.env alfred-scenes --root ALFRED_ROOT --out DIR`; training and evaluation "
                           "do this with data.source=alfred_grounded)")
        try:
            floor = self.grounded_scenes.get(num)
        except (SceneError, FileNotFoundError, KeyError, TypeError, ValueError) as e:
            raise EnvError(f"traj_data (FloorPlan{num}, grounded): {e}") from None
        return self.reset_floor_plan(floor, traj)

    def reset_floor_plan(self, floor: Scene, traj: dict, where: str = "traj_data") -> Observation:
        """Start an ALFRED trajectory on its rebuilt floor plan (scene/grounded.py): its initial
        state (object_poses, toggles, dirt, init pose) and the task of its `task_type` /
        `pddl_params`."""
        try:
            scene, pose = gs.initial_state(floor, traj, where)
            task = Task.from_traj(traj, where) if "task_type" in traj else None
        except (SceneError, TaskError, KeyError, TypeError, ValueError) as e:
            raise EnvError(f"{where} (FloorPlan{floor.scene_num}, grounded): {e}") from None
        pose = _checked_pose(scene, pose, f"{where}.scene.init_action")
        plan = traj.get("plan", {})
        high = plan.get("high_pddl", []) if isinstance(plan, dict) else []
        return self.reset_scene(scene, pose, task=task, high_pddl=high)

    def reset_scene(self, scene: Scene, agent: AgentPose | None = None, *, task: Task | None = None,
                    high_pddl: list[dict] | None = None) -> Observation:
        """Start an episode on a Scene directly (the expert and tests use this)."""
        agent = _checked_pose(scene, agent or scene.start_pose, f"scene {scene.scene_num} start pose")
        self.scene = scene
        self.world = World(scene, agent=agent, reach=self.reach, alfred_state_reset=self.alfred_state_reset)
        self.task = task
        self.high_pddl = list(high_pddl or [])
        key = (id(scene), scene.scene_num)
        r = self._renderers.get(key)
        if r is None or r.scene is not scene:
            r = Renderer(scene, self.frame_size, self.fov)
            self._renderers = {key: r}  # one scene at a time: keep the cache bounded
        self.renderer = r
        self._obs_version = -1
        return self.observation()

    # -- observation ------------------------------------------------------------------------------
    def observation(self) -> Observation:
        """The current frame (rendered only when the state changed since the last one)."""
        w = self._require()
        if self._obs is not None and self._obs_version == w.version:
            return self._obs
        rgb, inst, depth = self.renderer.render(w, depth=self.depth)
        present = np.bincount(inst.ravel(), minlength=len(w.id_to_object))
        w.set_frame(present)
        objs = {}
        for iid in np.flatnonzero(present):
            if iid == 0 or iid >= len(w.id_to_object):
                continue
            oid = w.id_to_object[iid]
            if oid is not None and oid in w.objects:
                objs[int(iid)] = (oid, w.objects[oid].object_type)
        # read-only: a failed step hands back this very frame, so nobody may draw on it
        rgb.setflags(write=False)
        inst.setflags(write=False)
        if depth is not None:
            depth.setflags(write=False)
        self._obs = Observation(rgb, inst, objs, depth)
        self._obs_counts = present
        self._obs_version = w.version
        return self._obs

    def _require(self) -> World:
        if self.world is None:
            raise RuntimeError("Env.step/observation before Env.reset")
        return self.world

    # -- stepping ---------------------------------------------------------------------------------
    def step(self, action: str, mask: np.ndarray | None = None) -> tuple[Observation, StepInfo]:
        """Execute one low action; interactions pick their target from `mask` (va_interact)."""
        w = self._require()
        if not isinstance(action, str) or action not in alfred_spec.LOW_ACTIONS:
            info = StepInfo(False, f"unknown action {action!r}: expected one of {', '.join(alfred_spec.LOW_ACTIONS)}",
                            None, str(action))
            w.last_action_success, w.last_error = False, info.error
            return self.observation(), info
        if not alfred_spec.has_interaction(action):
            r = w.apply(action)
            return self.observation(), StepInfo(r.success, r.error, None, action)
        obs = self.observation()
        if mask is None:
            info = StepInfo(False, f"{action} needs an interaction mask", None, action)
            w.last_action_success, w.last_error = False, info.error
            return obs, info
        oid, err = w.target_from_mask(mask, obs.instances, self._obs_counts)
        if oid is None:
            w.last_action_success, w.last_error = False, err
            return obs, StepInfo(False, err, None, action)
        return self.step_object(action, oid)

    def step_object(self, action: str, object_id: str | None = None) -> tuple[Observation, StepInfo]:
        """Execute an action on a known objectId (no mask): for the expert planner.

        The target must still be visible in the current frame, as with a mask.
        """
        w = self._require()
        if alfred_spec.has_interaction(action) and object_id is not None:
            self.observation()
            if not w.is_visible(object_id) and object_id in w.objects and not w.is_hidden(object_id) \
                    and w.in_reach(object_id):
                err = f"{action} failed: {object_id} is not visible"
                w.last_action_success, w.last_error = False, err
                return self.observation(), StepInfo(False, err, object_id, action)
        r = w.apply(action, object_id)
        return self.observation(), StepInfo(r.success, r.error, r.object_id, action)

    def teleport(self, pose: AgentPose) -> Observation:
        """Put the agent at a pose (tests, planners): EnvError for a pose `reset` would refuse
        (not on a navigable cell, a yaw other than 0/90/180/270, a horizon not in HORIZONS)."""
        w = self._require()
        w.agent = _checked_pose(w.scene, pose, "teleport")
        w._bump()
        return self.observation()

    def interaction_poses(self, object_id: str, *, max_renders: int = 24, min_pixels: int = 10) -> list[AgentPose]:
        """Poses from which `object_id` is visible and in reach, best (most pixels) first.

        Candidates are the navigable cells within reach, the rotation that faces the object and
        the horizon nearest its direction (and its neighbours); at most `max_renders` are
        rendered to confirm. The agent is put back where it was.
        """
        w = self._require()
        o = w.obj(object_id)
        saved = w.agent
        x0, z0, x1, z1 = footprint(o)
        cx, cy, cz = o.centre
        cands = []
        for i, j in w.scene.navigable_cells():
            ax, az = i * GRID, j * GRID
            dx = max(x0 - ax, 0.0, ax - x1)
            dz = max(z0 - az, 0.0, az - z1)
            d = math.hypot(dx, dz)
            if d > self.reach - 0.05:
                continue
            yaw = math.degrees(math.atan2(cx - ax, cz - az)) % 360
            rot = int(round(yaw / 90)) % 4 * 90
            off = abs((yaw - rot + 180) % 360 - 180)
            if off > 50:
                continue
            flat = max(math.hypot(cx - ax, cz - az), 0.05)
            pitch = math.degrees(math.atan2(CAMERA_HEIGHT - cy, flat))
            hor = int(min(HORIZONS, key=lambda h: abs(h - pitch)))
            cands.append((abs(d - 0.6) + off / 90, AgentPose(ax, az, rot, hor)))
        cands.sort(key=lambda t: t[0])
        found = []
        for _, pose in cands[:max_renders]:
            w.agent = pose
            w._bump()
            obs = self.observation()
            n = int((obs.instances == w.instance_of[object_id]).sum()) if object_id in w.instance_of else 0
            if n >= min_pixels and w.is_visible(object_id):
                found.append((n, pose))
        w.agent = saved
        w._bump()
        self.observation()
        return [p for _, p in sorted(found, key=lambda t: -t[0])]

    # -- task -------------------------------------------------------------------------------------
    def goal_conditions(self) -> tuple[int, int]:
        """(met, total) of ALFRED's goal conditions for the current task on the current state."""
        if self.task is None:
            raise RuntimeError("Env.goal_conditions: the episode has no task (reset with a traj that has task_type)")
        self.observation()  # visibility of the current frame
        return goal_conditions_met(self._require(), self.task)

    def goal_satisfied(self) -> bool:
        s, ts = self.goal_conditions()
        return s == ts

    def subgoal_satisfied(self, high_idx: int) -> bool:
        """ALFRED's reward criterion for plan.high_pddl[high_idx] on the current state."""
        if not 0 <= high_idx < len(self.high_pddl):
            raise IndexError(f"high_idx {high_idx} out of range: the plan has {len(self.high_pddl)} subgoals")
        self.observation()
        nxt = self.high_pddl[high_idx + 1] if high_idx + 1 < len(self.high_pddl) else None
        return subgoal_satisfied(self._require(), self.high_pddl[high_idx], nxt,
                                 min_reach_distance=self.min_reach_distance)


def is_grounded(traj: dict) -> bool:
    """Does this trajectory run on an ALFRED-grounded floor plan (its `sim.grounded` says so)?"""
    sim = traj.get("sim") if isinstance(traj, dict) else None
    return isinstance(sim, dict) and isinstance(sim.get("grounded"), dict)


def _floor_plans(scenes) -> "gs.FloorPlans | None":
    """`grounded_scenes` as a FloorPlans (or None)."""
    return scenes if scenes is None or isinstance(scenes, gs.FloorPlans) else gs.FloorPlans(scenes)


def _checked_pose(scene: Scene, pose: AgentPose, where: str) -> AgentPose:
    """`pose` snapped to the grid, as `reset` reads an init_action, or EnvError for a pose the
    agent cannot take (every action afterwards assumes ALFRED's yaws and horizons)."""
    try:
        pose = check_pose(pose.x, pose.z, pose.rotation, pose.horizon, where)
    except SceneError as e:
        raise EnvError(str(e)) from None
    i, j = pose.cell
    nav = scene.navigable
    if not (0 <= i < nav.shape[0] and 0 <= j < nav.shape[1] and nav[i, j]):
        raise EnvError(f"{where}: cell {pose.cell} is not navigable")
    return pose


class ReplayError(RuntimeError):
    """A trajectory's low actions do not replay (the trajectory does not match the simulator)."""


def iter_trajectory_frames(traj: dict, frame_size: int = alfred_spec.FRAME_SIZE, *,
                           env: Env | None = None, check: bool = True) -> Iterator[Observation]:
    """Replay plan.low_actions from the initial state: the T+1 observations (before each action,
    then the final one). Interactions use the trajectory's RLE masks (drawn over frames of
    `traj['sim']['frame_size']`, default 300; rescaled to `frame_size` when they differ).
    With `check`, a low action that fails raises ReplayError naming its index.
    """
    env = env or Env(frame_size)
    if env.frame_size != frame_size:
        raise ValueError(f"env renders {env.frame_size}px frames, asked for {frame_size}")
    obs = env.reset(traj)
    yield obs
    mask_size = int((traj.get("sim") or {}).get("frame_size", alfred_spec.FRAME_SIZE))
    for k, low in enumerate(traj.get("plan", {}).get("low_actions", [])):
        da = low.get("discrete_action", {})
        action = da.get("action")
        mask = None
        if alfred_spec.has_interaction(str(action)):
            rle = (da.get("args") or {}).get("mask")
            if rle is None:
                raise ReplayError(f"low_actions[{k}] ({action}): no mask in discrete_action.args")
            mask = rle_decode(rle, mask_size)  # the one RLE codec of the simulator
            if mask_size != frame_size:
                mask = cv2.resize(mask.astype(np.uint8), (frame_size, frame_size),
                                  interpolation=cv2.INTER_NEAREST).astype(bool)
        obs, info = env.step(action, mask)
        if check and not info.success:
            raise ReplayError(f"low_actions[{k}] ({action}) failed on replay: {info.error}")
        yield obs


__all__ = ["Env", "EnvError", "Observation", "StepInfo", "iter_trajectory_frames", "ReplayError", "is_grounded"]
