"""Tasks, goal conditions (ALFRED's `goal_conditions_met`) and subgoal criteria (ALFRED's rewards).

The goal-condition counts follow ALFRED's `env/tasks.py` line by line: objects are
found by **substring** of their objectId (`get_objects_with_name_and_prop`), so a target
'Pen' also matches Pencils and 'Pot' matches Potatoes, exactly as ALFRED counts; a sliced
target becomes '<Class>Sliced'. Where ALFRED's code would crash (np.max over an empty list in
pick_two_obj_and_place when the scene has no parent receptacle) the count is 0 instead.
"""

from __future__ import annotations

from dataclasses import dataclass

from moca_jax import alfred_spec
from moca_jax.env.world import World


class TaskError(ValueError):
    """A task description that ALFRED's schema does not allow."""


@dataclass(frozen=True)
class Task:
    """ALFRED's task: type and pddl_params."""

    task_type: str
    object_target: str
    parent_target: str = ""
    mrecep_target: str = ""
    toggle_target: str = ""
    object_sliced: bool = False

    def __post_init__(self):
        if self.task_type not in alfred_spec.TASK_TYPES:
            raise TaskError(f"task_type {self.task_type!r}: expected one of {', '.join(alfred_spec.TASK_TYPES)}")

    @classmethod
    def from_traj(cls, traj: dict, where: str = "traj_data") -> "Task":
        """From a traj_data dict's `task_type` and `pddl_params`; a clear error for bad fields."""
        if not isinstance(traj, dict) or "task_type" not in traj:
            raise TaskError(f"{where}: missing key 'task_type'")
        p = traj.get("pddl_params")
        if not isinstance(p, dict):
            raise TaskError(f"{where}: missing or invalid 'pddl_params' (expected a dict)")
        return cls.from_pddl(traj["task_type"], p, where + ".pddl_params")

    @classmethod
    def from_pddl(cls, task_type: str, pddl: dict, where: str = "pddl_params") -> "Task":
        def s(key):
            v = pddl.get(key, "")
            if v is None:
                return ""
            if not isinstance(v, str):
                raise TaskError(f"{where}.{key}: expected a string, got {type(v).__name__}")
            return v
        sliced = pddl.get("object_sliced", False)
        if not isinstance(sliced, bool):
            raise TaskError(f"{where}.object_sliced: expected a boolean")
        if not s("object_target"):
            raise TaskError(f"{where}.object_target: must name an object class")
        return cls(task_type, s("object_target"), s("parent_target"), s("mrecep_target"), s("toggle_target"), sliced)

    def pddl_params(self) -> dict:
        return {"object_target": self.object_target, "parent_target": self.parent_target,
                "mrecep_target": self.mrecep_target, "toggle_target": self.toggle_target,
                "object_sliced": self.object_sliced}

    def targets(self) -> dict:
        """ALFRED's get_targets: the object target gets 'Sliced' appended when sliced."""
        obj = self.object_target + ("Sliced" if self.object_sliced else "")
        return {"object": obj, "parent": self.parent_target, "mrecep": self.mrecep_target,
                "toggle": self.toggle_target}


def objects_with(world: World, name: str, prop: str) -> list[str]:
    """ALFRED's get_objects_with_name_and_prop: objectId contains `name` and `prop` holds."""
    if not name:
        return []
    return [k for k, o in world.objects.items() if name in k and getattr(o.cls, prop)]


def _in(world: World, obj: str, recep: str) -> bool:
    return world.objects[obj].parent == recep


def goal_conditions_met(world: World, task: Task) -> tuple[int, int]:
    """(conditions met, total) exactly as ALFRED's goal_conditions_met for the task type."""
    t = task.targets()
    tt = task.task_type
    recs = objects_with(world, t["parent"], "receptacle")
    picks = objects_with(world, t["object"], "pickupable")
    s, ts = 0, 0
    sliced = "Sliced" in t["object"]
    n_sliced = len([p for p in picks if "Sliced" in p])
    if tt == "pick_two_obj_and_place":
        ts = 2
        if sliced:
            ts += 2
            s += min(n_sliced, 2)
        counts = [sum(1 for p in picks if _in(world, p, r)) for r in recs]
        s += min(max(counts) if counts else 0, 2)
        return s, ts
    if sliced:
        ts += 1
        if n_sliced >= 1:
            s += 1
    if tt == "pick_and_place_simple":
        ts += 1
        if any(_in(world, p, r) for p in picks for r in recs):
            s += 1
    elif tt == "look_at_obj_in_light":
        ts += 2
        toggles = objects_with(world, t["toggle"], "toggleable")
        if world.held is not None and world.held in picks:
            s += 1
        if any(world.objects[k].is_toggled and world.is_visible(k) for k in toggles):
            s += 1
    elif tt in ("pick_heat_then_place_in_recep", "pick_cool_then_place_in_recep",
                "pick_clean_then_place_in_recep"):
        ts += 3
        state = {"pick_heat_then_place_in_recep": world.heated, "pick_cool_then_place_in_recep": world.cooled,
                 "pick_clean_then_place_in_recep": world.cleaned}[tt]
        in_place = [p for p in picks for r in recs if _in(world, p, r)]
        changed = [p for p in picks if p in state]
        s += bool(in_place) + bool(changed) + any(p in changed for p in in_place)
    elif tt == "pick_and_place_with_movable_recep":
        ts += 3
        movables = objects_with(world, t["mrecep"], "pickupable")
        pick_in_m = [p for p in picks for m in movables if _in(world, p, m)]
        m_in_r = [m for m in movables for r in recs if _in(world, m, r)]
        s += bool(pick_in_m) + bool(m_in_r)
        # ALFRED: some mrecep holds an object AND has a parent among its parentReceptacles
        if any(any(_in(world, p, m) for p in picks) and any(r in world.parent_receptacles(m) for r in recs)
               for m in movables):
            s += 1
    return s, ts


def goal_satisfied(world: World, task: Task) -> bool:
    s, ts = goal_conditions_met(world, task)
    return s == ts


# ---------------------------------------------------------------------------------------------
# subgoals (ALFRED's dense-reward criteria, env/reward.py)

MIN_REACH_DISTANCE = 5  # MOCA's models/config/rewards.json (ALFRED HEAD: 3)


def _matches(world: World, oid: str, target: str) -> bool:
    """`oid` is the target object or one of its slices (ALFRED HEAD's slice-postfix handling)."""
    return oid == target or world.sliced_from.get(oid) == target or oid.startswith(target + "|")


def _objects_for(world: World, target: str) -> list[str]:
    return [k for k in world.objects if _matches(world, k, target)]


def pose_distance(world: World, location: str) -> int:
    """Actions from the agent pose to a planner location `loc|x|z|rot|horizon` (grid units).

    Breadth-first over (cell, rotation) on the navigable grid plus horizon steps; a large
    number when unreachable. ALFRED uses the expert's navigation graph the same way.
    """
    try:
        _, gx, gz, grot, ghor = location.split("|")
        ox, oz = world.scene.grid_origin  # ALFRED's grid cell of the scene's (0, 0)
        goal = (int(gx) - ox, int(gz) - oz, int(grot) % 4)
        ghor = int(ghor)
    except (ValueError, AttributeError):
        return 10 ** 6
    a = world.agent
    start = (a.cell[0], a.cell[1], (a.rotation // 90) % 4)
    look = abs(a.horizon - ghor) // 15
    if start == goal:
        return look
    from collections import deque
    seen = {start: 0}
    q = deque([start])
    steps = {0: (0, 1), 1: (1, 0), 2: (0, -1), 3: (-1, 0)}
    while q:
        s = q.popleft()
        d = seen[s]
        if d > 60:
            break
        i, j, r = s
        di, dj = steps[r]
        nxt = [(i, j, (r + 1) % 4), (i, j, (r - 1) % 4)]
        if world.can_stand((i + di, j + dj)):
            nxt.append((i + di, j + dj, r))
        for n in nxt:
            if n not in seen:
                seen[n] = d + 1
                if n == goal:
                    return d + 1 + look
                q.append(n)
    return 10 ** 6


def subgoal_satisfied(world: World, entry: dict, next_entry: dict | None = None, *,
                      min_reach_distance: int = MIN_REACH_DISTANCE) -> bool:
    """ALFRED's reward criterion for one `plan.high_pddl` entry on the current state.

    GotoLocation: the next subgoal's target (a Put's receptacle) is visible and the agent is within
    `min_reach_distance` actions of the planned location (MOCA's criterion; with no next target,
    the distance alone). PickupObject: holding it. PutObject: it is in the receptacle. Heat /
    Cool / Clean: an object of the subgoal is in the heated / cooled / cleaned set. SliceObject:
    a slice of the target exists. ToggleObject: the target is on. NoOp: always.
    """
    da = entry.get("discrete_action", {}) if isinstance(entry, dict) else {}
    pa = entry.get("planner_action", {}) if isinstance(entry, dict) else {}
    action = da.get("action", "")
    args = [str(a).lower() for a in da.get("args", [])]
    oid = pa.get("objectId", "")
    if action == "GotoLocation":
        near = pose_distance(world, pa.get("location", "")) < min_reach_distance
        nxt = (next_entry or {}).get("planner_action", {}) if isinstance(next_entry, dict) else {}
        # the place the next subgoal acts on: a Put's receptacle, otherwise its object
        target = nxt.get("receptacleObjectId") or nxt.get("objectId")
        if target:
            return near and any(world.is_visible(k) for k in _objects_for(world, target))
        return near
    if action == "PickupObject":
        return world.held is not None and bool(oid) and _matches(world, world.held, oid)
    if action == "PutObject":
        recep = pa.get("receptacleObjectId", "")
        return any(world.objects[k].parent == recep for k in _objects_for(world, oid)) if oid else False
    if action in ("HeatObject", "CoolObject", "CleanObject"):
        state = {"HeatObject": world.heated, "CoolObject": world.cooled, "CleanObject": world.cleaned}[action]
        obj_id = pa.get("cleanObjectId") or pa.get("heatObjectId") or pa.get("coolObjectId")
        if obj_id:
            return any(k in state for k in _objects_for(world, obj_id))
        name = args[0] if args else ""
        return any(world.objects[k].object_type.lower().startswith(name) for k in state if k in world.objects) \
            if name else False
    if action == "SliceObject":
        return any(world.sliced_from.get(k) == oid for k in world.objects) if oid else False
    if action == "ToggleObject":
        o = world.objects.get(oid)
        return bool(o and o.is_toggled)
    if action == "NoOp":
        return True
    return False


__all__ = ["Task", "TaskError", "goal_conditions_met", "goal_satisfied", "subgoal_satisfied",
           "objects_with", "pose_distance", "MIN_REACH_DISTANCE"]
