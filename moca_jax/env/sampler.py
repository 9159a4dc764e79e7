"""The task sampler: feasible ALFRED tasks for the simulator's scenes.

A task is ALFRED's `(task_type, pddl_params)` in one scene (floor plan + object seed + start
pose). Types are balanced: trajectory `index` of a split gets type `TASK_TYPES[(index + k) % 7]`
for a split-dependent offset `k`. Feasibility is checked on the scene's objects and the
catalogue's affordances (is there an instance of the object, a receptacle that can hold it, a
microwave / fridge / sink with a faucet / lamp / knife where the type needs one, and is the goal
not already met). The expert then plans it; `candidates(split, index, seed)` yields a fresh task
per attempt so a task the expert cannot do is replaced deterministically.

Splits: train and valid_seen draw from the seen scenes (valid_seen with other object seeds,
i.e. new task instances); valid_unseen from the held-out scenes.
"""

from __future__ import annotations

import hashlib
import math
import random
from dataclasses import dataclass, field

from moca_jax import alfred_spec as spec
from moca_jax.env import objects as cat
from moca_jax.env import scene as scenelib
from moca_jax.env.trajectory import task_dir_name, trial_id

# The probability that a task whose object is sliceable asks for its slices (ALFRED: ~14 % of
# all tasks are sliced; only kitchen tasks on food can be, so this gives ~10 % overall).
P_SLICED = 0.6
# Room kinds each task type can happen in (where its fixtures and objects exist).
TYPE_ROOMS = {
    "pick_and_place_simple": tuple(spec.ROOM_KINDS),
    "pick_two_obj_and_place": tuple(spec.ROOM_KINDS),
    "look_at_obj_in_light": ("living_room", "bedroom"),
    "pick_clean_then_place_in_recep": ("kitchen", "bathroom"),
    "pick_heat_then_place_in_recep": ("kitchen",),
    "pick_cool_then_place_in_recep": ("kitchen",),
    "pick_and_place_with_movable_recep": ("kitchen", "living_room", "bedroom"),
}
_STATE_RECEP = {
    "pick_clean_then_place_in_recep": (cat.CLEAN_RECEPTACLE, "cleanable"),
    "pick_heat_then_place_in_recep": (cat.HEAT_RECEPTACLE, "heatable"),
    "pick_cool_then_place_in_recep": (cat.COOL_RECEPTACLE, "coolable"),
}
# Seeds of the object placements: train and valid_seen share floor plans but never a seed.
_SEED_RANGES = {"train": (0, 500_000), "valid_seen": (500_000, 1_000_000), "valid_unseen": (0, 1_000_000)}
MAX_ATTEMPTS = 200
# Start cells drawn per task; the one farthest from the first object is used.
START_DRAWS = 4


class SamplerError(ValueError):
    """No feasible task could be found (should not happen with the procedural scenes)."""


def _h(*key) -> int:
    return int.from_bytes(hashlib.sha256(repr(key).encode()).digest()[:8], "little")


@dataclass(frozen=True)
class Task:
    """One sampled task. `scene` (not compared) is the generated Scene it was sampled in."""

    split: str
    index: int
    seed: int
    attempt: int
    task_type: str
    object_target: str
    parent_target: str
    mrecep_target: str
    toggle_target: str
    object_sliced: bool
    scene_num: int
    scene_seed: int
    start_pose: scenelib.AgentPose
    scene: scenelib.Scene = field(compare=False, repr=False, default=None)

    @property
    def pddl_params(self) -> dict:
        return {"mrecep_target": self.mrecep_target, "object_sliced": self.object_sliced,
                "object_target": self.object_target, "parent_target": self.parent_target,
                "toggle_target": self.toggle_target}

    @property
    def task_dir(self) -> str:
        return task_dir_name(self.task_type, self.pddl_params, self.scene_num)

    @property
    def trial(self) -> str:
        return trial_id("sim", self.split, self.index, self.seed)

    @property
    def target_class(self) -> str:
        """The class the goal checks count (`AppleSliced` for a sliced apple)."""
        o = cat.get(self.object_target)
        return o.slice_class if self.object_sliced else self.object_target


def split_scenes(split: str) -> tuple[int, ...]:
    if split not in _SEED_RANGES:
        raise SamplerError(f"unknown split {split!r}: expected one of {', '.join(_SEED_RANGES)}")
    return scenelib.UNSEEN_SCENES if split == "valid_unseen" else scenelib.SEEN_SCENES


def task_type_for(split: str, index: int, seed: int) -> str:
    """Balanced task types: consecutive indices cycle through the 7 types."""
    k = _h("type-offset", split, seed) % len(spec.TASK_TYPES)
    return spec.TASK_TYPES[(index + k) % len(spec.TASK_TYPES)]


# ----------------------------------------------------------------------------------------------
# feasibility on a scene


def _instances(scene: scenelib.Scene, cls: str):
    return [o for o in scene.objects if o.object_type == cls]


def _in_closed_container_of_type(scene, obj, cls) -> bool:
    return False if obj.parent is None else scene.object(obj.parent).object_type == cls


def _object_classes(scene: scenelib.Scene) -> list[str]:
    """Pickupable classes present, each once, in a stable order."""
    seen = []
    for o in scene.objects:
        if o.cls.pickupable and not o.object_type.endswith("Sliced") and o.object_type != "EggCracked" \
                and o.object_type not in seen:
            seen.append(o.object_type)
    return seen


def _fixture_present(scene, cls) -> bool:
    return any(o.object_type == cls for o in scene.objects)


def feasible_options(scene: scenelib.Scene, task_type: str) -> list[dict]:
    """Every (object, parent, mrecep, toggle, sliced) combination of `task_type` the scene allows."""
    if scene.room_kind not in TYPE_ROOMS[task_type]:
        return []
    present = {o.object_type for o in scene.objects}
    knife = any(k in present for k in ("Knife",))  # ALFRED's sliced tasks use a Knife
    need = 2 if task_type == "pick_two_obj_and_place" else 1
    receps = sorted({o.object_type for o in scene.objects if o.cls.receptacle and not o.cls.pickupable
                     and _room(scene, o) >= need})
    # movable receptacles the expert can fill and carry: open ones (not a closed Box) with room
    movable = sorted({o.object_type for o in scene.objects if o.object_type in cat.MOVABLE_RECEPTACLES
                      and not o.cls.openable and _room(scene, o) >= 1})
    out = []
    for obj in _object_classes(scene):
        c = cat.get(obj)
        if obj in cat.MOVABLE_RECEPTACLES and task_type == "pick_and_place_with_movable_recep":
            continue
        n_inst = len(_instances(scene, obj))
        slice_opts = [False]
        if c.sliceable and knife and task_type != "look_at_obj_in_light" and obj != "Egg":
            slice_opts.append(True)
        for sliced in slice_opts:
            tcls = c.slice_class if sliced else obj
            tc = cat.get(tcls)
            if task_type == "look_at_obj_in_light":
                for lamp in cat.LAMPS:
                    lamps = _instances(scene, lamp)
                    if lamps and not any(la.is_toggled for la in lamps):
                        out.append(dict(object_target=obj, parent_target="", mrecep_target="",
                                        toggle_target=lamp, object_sliced=False))
                continue
            if task_type == "pick_two_obj_and_place" and not sliced and n_inst < 2:
                continue
            if task_type in _STATE_RECEP:
                fixture, prop = _STATE_RECEP[task_type]
                if not getattr(tc, prop) or fixture not in present:
                    continue
                if fixture == "SinkBasin" and "Faucet" not in present:
                    continue
                if not _fits(scene, tcls, fixture):
                    continue
            if task_type == "pick_and_place_with_movable_recep":
                for m in movable:
                    if not cat.can_hold(m, tcls) or not _fits(scene, tcls, m):
                        continue
                    for p in receps:
                        if cat.can_hold(p, m) and _fits(scene, m, p) and not _goal_started(scene, tcls, p, mrecep=m):
                            out.append(dict(object_target=obj, parent_target=p, mrecep_target=m,
                                            toggle_target="", object_sliced=sliced))
                continue
            for p in receps:
                if not cat.can_hold(p, tcls) or not _fits(scene, tcls, p):
                    continue
                if task_type in _STATE_RECEP and p == _STATE_RECEP[task_type][0]:
                    continue  # "put a chilled apple in the fridge" would be met by cooling alone
                if _goal_started(scene, tcls, p):
                    continue
                out.append(dict(object_target=obj, parent_target=p, mrecep_target="", toggle_target="",
                                object_sliced=sliced))
    return out


def _fits(scene, cls: str, recep_type: str) -> bool:
    """Some `recep_type` instance has a free spot for an object of class `cls` (either way round)."""
    size = cat.get(cls).size
    for r in scene.objects:
        if r.object_type != recep_type or _room(scene, r) < 1:
            continue
        others = [o for o in scene.objects if o.parent == r.object_id or o.support == r.object_id]
        for sz in (size, (size[2], size[1], size[0])):
            if scenelib.find_place(r, sz, others, near=(r.position[0], r.position[2])) is not None:
                return True
    return False


def _room(scene, recep) -> float:
    """How many more objects a receptacle takes by the scene's capacity rule (`Scene.room`)."""
    return scene.room(recep, sum(1 for o in scene.objects if o.parent == recep.object_id))


def _goal_started(scene, tcls: str, parent: str, mrecep: str = "") -> bool:
    """True if some target object already rests in a `parent` (the goal would be half met)."""
    for o in scene.objects:
        if o.object_type == tcls and o.parent is not None:
            holder = scene.object(o.parent)
            if holder.object_type == parent or (mrecep and holder.object_type == mrecep):
                return True
        if mrecep and o.object_type == mrecep and o.parent is not None \
                and scene.object(o.parent).object_type == parent:
            return True
    return False


# ----------------------------------------------------------------------------------------------
# sampling


def _start_pose(scene, choice: dict, rng: random.Random) -> scenelib.AgentPose:
    """A random start cell, the farthest of a few draws from the first thing to fetch (the
    object, or the knife of a sliced task), so that episodes begin with a walk as ALFRED's do."""
    first = "Knife" if choice["object_sliced"] else choice["object_target"]
    targets = [o.position for o in scene.objects if o.object_type == first]
    cells = scene.navigable_cells()
    draws = [rng.choice(cells) for _ in range(START_DRAWS)]

    def dist(c):
        x, z = c[0] * scenelib.GRID, c[1] * scenelib.GRID
        return min((math.hypot(x - t[0], z - t[2]) for t in targets), default=0.0)
    i, j = max(draws, key=dist)
    return scenelib.AgentPose(i * scenelib.GRID, j * scenelib.GRID, rng.choice(scenelib.ROTATIONS), 30)


def sample_task(split: str, index: int, seed: int, attempt: int = 0) -> Task:
    """The task of trajectory `index` of `split`, attempt `attempt` (deterministic)."""
    scenes = split_scenes(split)
    task_type = task_type_for(split, index, seed)
    rng = random.Random(_h("task", split, index, seed, attempt))
    lo, hi = _SEED_RANGES[split]
    for _ in range(MAX_ATTEMPTS):
        num = rng.choice([n for n in scenes if scenelib.room_kind(n) in TYPE_ROOMS[task_type]])
        scene_seed = rng.randrange(lo, hi)
        scene = scenelib.generate_scene(num, scene_seed)
        options = feasible_options(scene, task_type)
        if not options:
            continue
        # Choose the object class first, uniformly, so that classes with many possible parents
        # are not over-represented; then sliced-or-not, then the rest.
        obj = rng.choice(sorted({o["object_target"] for o in options}))
        options = [o for o in options if o["object_target"] == obj]
        sl = [o for o in options if o["object_sliced"]]
        if sl and rng.random() < P_SLICED:
            options = sl
        else:
            options = [o for o in options if not o["object_sliced"]] or options
        choice = rng.choice(options)
        start = _start_pose(scene, choice, rng)
        return Task(split=split, index=index, seed=seed, attempt=attempt, task_type=task_type,
                    scene_num=num, scene_seed=scene_seed, start_pose=start, scene=scene, **choice)
    raise SamplerError(f"no feasible {task_type} task found for {split}[{index}] (seed {seed}) "
                       f"after {MAX_ATTEMPTS} scenes")


def candidates(split: str, index: int, seed: int, max_attempts: int = 50):
    """Tasks for trajectory `index` of `split`, one per attempt, for the expert to try in turn."""
    for attempt in range(max_attempts):
        yield sample_task(split, index, seed, attempt)


__all__ = ["Task", "sample_task", "candidates", "feasible_options", "split_scenes", "task_type_for",
           "SamplerError", "TYPE_ROOMS", "P_SLICED"]
