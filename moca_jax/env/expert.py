"""The expert planner: a sampled task -> ALFRED's high_pddl, low-level actions and language.

The expert plays the task in the simulator itself (so every recorded action is one the Env
accepted and every mask is the target's pixels in the frame the agent saw), subgoal by
subgoal, in ALFRED's order:

- GotoLocation: breadth-first search over (cell, rotation) on the navigable grid to the
  cheapest pose from which the next target is in range (1.5 m) and visible: candidate poses
  face the target and look up/down to frame it; the cheapest are checked by rendering the
  instance frame of that pose; the search counts LookUp/LookDown as actions too.
- PickupObject / PutObject: open the closed container first and close it afterwards.
- HeatObject: open microwave, put, close, on, off, open, pick up, close (ALFRED's expert).
  CoolObject: open fridge, put, close, open, pick up, close. CleanObject: put in the sink
  basin, faucet on, faucet off, pick up.
- Sliced variants: pick up a knife, slice the object, put the knife down, pick up a slice.

If a step fails (an object out of view after opening a drawer, no room on a receptacle), the
task is dropped and the sampler's next candidate is planned instead (`ExpertFailure`), so every
trajectory that is written replays to success.
"""

from __future__ import annotations

import hashlib
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from moca_jax import alfred_spec as spec
from moca_jax.env import objects as cat
from moca_jax.env import sampler
from moca_jax.env import scene as scenelib
from moca_jax.env import trajectory as trajlib
from moca_jax.env.env import Env
from moca_jax.env.language import StepInfo, annotate
from moca_jax.env.tasks import Task

N_ANNOTATIONS = 3
# Candidate poses the expert renders to check visibility before it gives up on a target.
MAX_VERIFY = 40
# The smallest visible part of a target the expert acts on, as a fraction of the frame.
MIN_PIXEL_FRAC = 1.5e-4
# Poses are pre-filtered to those that put each target's centre inside this fraction of the
# half-frame (the renderer's 90-degree field of view); the rendered check is the real test.
FRAME_MARGIN = 0.9
_STEPS = {0: (0, 1), 1: (1, 0), 2: (0, -1), 3: (-1, 0)}  # rotation quarter -> cell step
LANDMARK_RADIUS = 0.6  # m: how near a neighbour must be to name it in an instruction
_KEEPS_VIEW = ("OpenObject", "CloseObject", "ToggleObjectOn", "ToggleObjectOff", "PutObject")


class ExpertFailure(RuntimeError):
    """The expert could not complete this task instance (the sampler moves on to another)."""


@dataclass
class ExpertResult:
    high_pddl: list[dict]
    low_actions: list[dict]
    steps: list[StepInfo]
    scene: dict
    goal_conditions: tuple[int, int]
    extra: dict = field(default_factory=dict)


# ----------------------------------------------------------------------------------------------
# grid search


def bfs(world, start: tuple[int, int, int]):
    """Shortest (cell_i, cell_j, quarter) paths: {state: (dist, prev_state, action)}."""
    tree = {start: (0, None, None)}
    q = deque([start])
    while q:
        s = q.popleft()
        d = tree[s][0]
        i, j, r = s
        di, dj = _STEPS[r]
        nxt = []
        if world.can_stand((i + di, j + dj)):
            nxt.append(((i + di, j + dj, r), "MoveAhead_25"))
        nxt.append(((i, j, (r - 1) % 4), "RotateLeft_90"))
        nxt.append(((i, j, (r + 1) % 4), "RotateRight_90"))
        for n, a in nxt:
            if n not in tree:
                tree[n] = (d + 1, s, a)
                q.append(n)
    return tree


def path_actions(tree, goal) -> list[str]:
    out = []
    s = goal
    while tree[s][1] is not None:
        _, prev, a = tree[s]
        out.append(a)
        s = prev
    return out[::-1]


def _camera_basis() -> np.ndarray:
    """(4 rotations, 7 horizons, [forward, right, up], 3): the renderer's camera axes."""
    out = np.zeros((4, len(scenelib.HORIZONS), 3, 3))
    for r in range(4):
        th = math.radians(r * 90)
        for k, h in enumerate(scenelib.HORIZONS):
            hr = math.radians(h)
            fwd = np.array([math.sin(th) * math.cos(hr), -math.sin(hr), math.cos(th) * math.cos(hr)])
            right = np.array([math.cos(th), 0.0, -math.sin(th)])
            out[r, k] = (fwd, right, np.cross(right, fwd))
    return out


_BASIS = _camera_basis()


def horizon_actions(cur: int, goal: int) -> list[str]:
    step = "LookDown_15" if goal > cur else "LookUp_15"
    return [step] * (abs(goal - cur) // 15)


def _footprint_distance(obj, px, pz) -> float:
    x0, z0, x1, z1 = scenelib.footprint(obj)
    return math.hypot(max(x0 - px, 0.0, px - x1), max(z0 - pz, 0.0, pz - z1))


def _nearest_horizon(pitch: float) -> int:
    return min(scenelib.HORIZONS, key=lambda h: (abs(h - pitch), h))


# ----------------------------------------------------------------------------------------------
# the expert


class Expert:
    """Plays one task in an Env, recording ALFRED's plan. Use `expert_trajectory` instead."""

    def __init__(self, env, task, scene_dict: dict):
        self.env = env
        self.task = task
        self.scene_dict = scene_dict
        self.obs = env.reset(_stub_traj(task, scene_dict))
        self.size = self.obs.instances.shape[0]
        self.min_pixels = max(4, int(MIN_PIXEL_FRAC * self.size * self.size))
        self.high: list[dict] = []
        self.low: list[dict] = []
        self.steps: list[StepInfo] = []

    # -- state -----------------------------------------------------------------------------------
    @property
    def world(self):
        return self.env.world

    def _state(self):
        a = self.world.agent
        return (a.cell[0], a.cell[1], (a.rotation // 90) % 4)

    # -- recording -------------------------------------------------------------------------------
    def _begin(self, action: str, args: list[str], planner: dict, step: StepInfo) -> None:
        self.high.append(trajlib.high_pddl_entry(len(self.high), action, args, {"action": action, **planner}))
        self.steps.append(step)

    def _nav(self, action: str) -> None:
        # Navigation goes straight to the world (what Env.step does for it) without rendering the
        # intermediate frames; the frame is rendered when the next interaction needs it.
        r = self.world.apply(action)
        if not r.success:
            raise ExpertFailure(f"{action} failed during navigation: {r.error}")
        self.low.append(trajlib.nav_low_action(action, len(self.high) - 1))

    def _mask_of(self, oid: str) -> np.ndarray:
        iid = self.world.instance_of.get(oid)
        if iid is None:
            raise ExpertFailure(f"{oid} has no instance id")
        return self.obs.instances == iid

    def _interact(self, action: str, oid: str, extra_api: dict | None = None) -> None:
        self.obs = self.env.observation()
        mask = self._mask_of(oid)
        if mask.sum() < 1:
            raise ExpertFailure(f"{action}: {oid} is not in view")
        held = self.world.held
        self.obs, info = self.env.step(action, mask)
        if not info.success or info.object_id != oid:
            raise ExpertFailure(f"{action} on {oid} failed: {info.error or 'hit ' + str(info.object_id)}")
        self.low.append(trajlib.interact_low_action(action, oid, mask, len(self.high) - 1,
                                                    held_object_id=held, extra_api=extra_api))

    # -- looking at things -----------------------------------------------------------------------
    def _render_instances(self, world) -> np.ndarray:
        return self.env.renderer.render(world)[1]

    def _visible_enough(self, world, oid) -> bool:
        """`oid` shows with enough pixels for its own mask to select it. (A mask that is exactly
        an instance's pixels has IoU 1 with it and 0 with every other, so ALFRED's rule picks
        it unless it is the held object or not interactable.)"""
        iid = world.instance_of.get(oid)
        if iid is None or oid == world.held or not world.obj(oid).cls.interactable:
            return False
        inst = self._render_instances(world)
        return int(np.count_nonzero(inst == iid)) >= self.min_pixels

    def _simulate(self, world, script) -> bool:
        """Run a subgoal's interactions on a world copy: does every one see its target and work?

        A target acted on in the previous step by an open/close/toggle/put is not re-checked
        (those leave it in view); the real run checks every frame anyway."""
        prev = None
        for action, oid, _ in script:
            if not (prev is not None and prev[1] == oid and prev[0] in _KEEPS_VIEW) \
                    and not self._visible_enough(world, oid):
                return False
            if not world.apply(action, oid).success:
                return False
            prev = (action, oid)
        return True

    def _dry_run(self, script) -> bool:
        """Would `script` work from some pose at all? (Reach and view ignored; no rendering.)"""
        w = self.world.copy()
        w.reach = 1e9
        return all(w.apply(a, oid).success for a, oid, _ in script)

    def _candidates(self, tree, oids, cur_h):
        """(cost, tie, off-centre, state, horizon) of poses within reach of all `oids` whose
        camera frames their centres, cheapest first (the rendered check comes later)."""
        w = self.world
        objs = [w.obj(o) for o in oids]
        states = list(tree)
        st = np.array(states, np.int64).reshape(-1, 3)
        dist = np.array([tree[s][0] for s in states], np.int64)
        px, pz = st[:, 0] * scenelib.GRID, st[:, 1] * scenelib.GRID
        ok = np.ones(len(st), bool)
        for o in objs:  # horizontal distance to the footprint, as the world measures reach
            x0, z0, x1, z1 = scenelib.footprint(o)
            dx = np.maximum(np.maximum(x0 - px, 0.0), px - x1)
            dz = np.maximum(np.maximum(z0 - pz, 0.0), pz - z1)
            ok &= np.hypot(dx, dz) <= w.reach - 0.02
        idx = np.flatnonzero(ok)
        if len(idx) == 0:
            return []
        cam = np.stack([px[idx], np.full(len(idx), scenelib.CAMERA_HEIGHT), pz[idx]], 1)
        v = np.array([o.centre for o in objs], np.float64)[None] - cam[:, None]  # (N, K, 3)
        r = st[idx, 2]
        offs = np.full((len(idx), len(scenelib.HORIZONS)), np.inf)
        for hi in range(len(scenelib.HORIZONS)):
            fwd, right, up = _BASIS[r, hi, 0], _BASIS[r, hi, 1], _BASIS[r, hi, 2]  # (N, 3)
            z = np.einsum("nkc,nc->nk", v, fwd)
            off = np.maximum(np.abs(np.einsum("nkc,nc->nk", v, right)),
                             np.abs(np.einsum("nkc,nc->nk", v, up))) / np.maximum(z, 1e-6)
            off[z < 0.1] = np.inf
            offs[:, hi] = off.max(1)
        out = []
        for n in np.flatnonzero((offs <= FRAME_MARGIN).any(1)):
            order = np.argsort(offs[n], kind="stable")[:2]
            for k, hi in enumerate(order):
                if offs[n, hi] > FRAME_MARGIN:
                    break
                h = scenelib.HORIZONS[hi]
                s = states[idx[n]]
                out.append((int(dist[idx[n]]) + abs(h - cur_h) // 15, k, round(float(offs[n, hi]), 3), s, h))
        out.sort(key=lambda c: (c[0], c[1], c[2], c[3], c[4]))
        return out

    def find_pose(self, oids, script):
        """The cheapest pose facing `oids` from which `script` runs through: (state, horizon, tree)."""
        tree = bfs(self.world, self._state())
        for n, (_cost, _, _, s, h) in enumerate(self._candidates(tree, oids, self.world.agent.horizon)):
            if n >= MAX_VERIFY:
                break
            w = self.world.copy()
            w.agent = scenelib.AgentPose(s[0] * scenelib.GRID, s[1] * scenelib.GRID, s[2] * 90, h)
            if self._simulate(w, script):
                return s, h, tree
        return None

    def rough_cost(self, oids) -> float:
        """Cheapest unverified pose cost (for ranking instances); inf if none."""
        tree = bfs(self.world, self._state())
        c = self._candidates(tree, oids, self.world.agent.horizon)
        return c[0][0] if c else math.inf

    # -- subgoals --------------------------------------------------------------------------------
    def _go(self, pose, dest_cls: str) -> None:
        s, h, tree = pose
        actions = path_actions(tree, s) + horizon_actions(self.world.agent.horizon, h)
        if not actions:
            return  # already there: ALFRED has no empty subgoals
        loc = trajlib.location_string(s[0], s[1], s[2] * 90, h)
        self._begin("GotoLocation", [dest_cls.lower()], {"location": loc},
                    StepInfo("GotoLocation", dest_cls, nav=tuple(actions)))
        for a in actions:
            self._nav(a)

    def _run(self, script) -> None:
        for action, oid, extra in script:
            self._interact(action, oid, extra)

    def act(self, options, what: str) -> tuple:
        """Go to and do the first feasible of `options` = [(key, look_at_oids, dest_cls, script,
        record)], ranked by rough cost. `record(key)` writes the subgoal(s) and runs the script."""
        tree = bfs(self.world, self._state())
        h = self.world.agent.horizon
        costs = []
        for n, o in enumerate(options):
            c = self._candidates(tree, o[1], h)
            costs.append((c[0][0] if c else math.inf, n, o))
        ranked = sorted(costs, key=lambda t: t[:2])
        for cost, _, (key, look, dest, script, record) in ranked:
            if cost == math.inf:
                break
            if not self._dry_run(script):
                continue  # fails wherever the agent stands (no room in the receptacle, ...)
            pose = self.find_pose(look, script)
            if pose is None:
                continue
            self._go(pose, dest)
            record(key)
            return key
        raise ExpertFailure(f"no pose from which to {what}")

    def _closed_container(self, oid: str) -> str | None:
        """The outermost closed container holding `oid` (what must be opened to reach it)."""
        out = None
        for r in self.world.parent_receptacles(oid):
            ro = self.world.obj(r)
            if ro.cls.container and not ro.is_open:
                out = r
        return out

    def _coord(self, oid: str) -> list:
        o = self.world.obj(oid)
        x0, y0, z0, x1, y1, z1 = o.box
        return [o.object_type, [round(v / scenelib.GRID, 4) for v in (x0, x1, z0, z1, y0, y1)]]

    def _landmark(self, oid: str) -> tuple[str, str] | None:
        """The nearest other-class object in view within LANDMARK_RADIUS of `oid`, and where
        `oid` is relative to it from the agent's viewpoint."""
        w = self.world
        obs = self.env.observation()
        target = w.obj(oid)
        tx, _, tz = target.centre
        best, best_d = None, LANDMARK_RADIUS
        # not itself, its own contents, nor what holds it (or the furniture that holds that)
        related = {oid, target.parent} | set(w.parent_receptacles(oid))
        related |= {w.obj(r).support for r in list(related) if r is not None and r in w.objects}
        for k, cls in obs.objects.values():
            if k in related or cls == target.object_type or w.is_held(k) or oid in w.parent_receptacles(k):
                continue
            o = w.obj(k)
            if o.cls.fixture and o.cls.wall:
                continue
            lx, _, lz = o.centre
            d = math.hypot(tx - lx, tz - lz)
            if d < best_d:
                best, best_d = o, d
        if best is None:
            return None
        th = math.radians(w.agent.rotation)
        right, fwd = (math.cos(th), -math.sin(th)), (math.sin(th), math.cos(th))
        dx, dz = tx - best.centre[0], tz - best.centre[2]
        lat, dep = dx * right[0] + dz * right[1], dx * fwd[0] + dz * fwd[1]
        if abs(lat) >= abs(dep):
            rel = "right of" if lat > 0 else "left of"
        else:
            rel = "behind" if dep > 0 else "in front of"
        return rel, best.object_type

    # pickup ---------------------------------------------------------------------------------------
    def _pickup_script(self, oid):
        c = self._closed_container(oid)
        script = [("PickupObject", oid, None)]
        if c:
            script = [("OpenObject", c, None)] + script + [("CloseObject", c, None)]
        return script, c

    def _record_pickup(self, oid: str, script, container) -> None:
        w = self.world
        o = w.obj(oid)
        parent = o.parent
        planner = {"objectId": oid, "coordinateObjectId": self._coord(oid), "forceVisible": True}
        if parent:
            planner["coordinateReceptacleObjectId"] = self._coord(parent)
        step = StepInfo("PickupObject", o.object_type, recep=w.obj(parent).object_type if parent else "",
                        opened=w.obj(container).object_type if container else "")
        self._begin("PickupObject", [_arg(o.object_type)], planner, step)
        if not container:  # (inside a container the instance is not in view before opening)
            step.landmark = self._landmark(oid)
        self._run(script)

    def _pickup_option(self, oid: str, then=()):
        """Go to `oid` and pick it up; `then` = extra script run on a copy to check the pose."""
        script, c = self._pickup_script(oid)
        parent = self.world.obj(oid).parent
        dest = self.world.obj(parent).object_type if parent else self.world.obj(oid).object_type
        return (oid, [c] if c else [oid], dest, script + list(then),
                lambda k, script=script, c=c: self._record_pickup(k, script, c))

    def fetch(self, oids, what: str) -> str:
        """GotoLocation + PickupObject of the cheapest feasible of `oids`."""
        if not oids:
            raise ExpertFailure(f"no {what} in the scene")
        return self.act([self._pickup_option(k) for k in oids], f"pick up a {what}")

    # put --------------------------------------------------------------------------------------------
    def _put_script(self, rid):
        r = self.world.obj(rid)
        closed = r.cls.openable and not r.is_open
        script = [("PutObject", rid, None)]
        if closed:
            script = [("OpenObject", rid, None)] + script + [("CloseObject", rid, None)]
        return script, closed

    def _record_put(self, rid: str, script, closed: bool) -> None:
        w = self.world
        held = w.held
        r, h = w.obj(rid), w.obj(held)
        planner = {"objectId": held, "receptacleObjectId": rid, "coordinateObjectId": self._coord(held),
                   "coordinateReceptacleObjectId": self._coord(rid), "forceVisible": True}
        step = StepInfo("PutObject", h.object_type, recep=r.object_type, opened=r.object_type if closed else "")
        self._begin("PutObject", [_arg(h.object_type), _arg(r.object_type)], planner, step)
        self._run(script)
        if not closed:  # where it landed, relative to a neighbour in view
            step.landmark = self._landmark(held)

    def _put_option(self, rid: str, then=(), after=None):
        script, closed = self._put_script(rid)

        def record(k, script=script, closed=closed):
            self._record_put(k, script, closed)
            if after is not None:
                after(k)
        return (rid, [rid], self.world.obj(rid).object_type, script + list(then), record)

    def deliver(self, rids, what: str) -> str:
        """GotoLocation + PutObject into the cheapest feasible of `rids`."""
        if not rids:
            raise ExpertFailure(f"no {what} in the scene")
        return self.act([self._put_option(k) for k in rids], f"put it on/in a {what}")

    # state changes ------------------------------------------------------------------------------
    def _heat_cool_script(self, fid: str, heat: bool):
        held = self.world.held
        extra = {"coordinateReceptacleObjectId": self._coord(fid), "forceVisible": True}
        script = [] if self.world.obj(fid).is_open else [("OpenObject", fid, None)]
        script += [("PutObject", fid, None), ("CloseObject", fid, None)]
        if heat:
            script += [("ToggleObjectOn", fid, extra), ("ToggleObjectOff", fid, extra)]
        script += [("OpenObject", fid, None), ("PickupObject", held, None), ("CloseObject", fid, None)]
        return script

    def heat_or_cool(self, heat: bool) -> None:
        fixture = cat.HEAT_RECEPTACLE if heat else cat.COOL_RECEPTACLE
        held = self.world.held
        cls = self.world.obj(held).object_type
        action = "HeatObject" if heat else "CoolObject"

        def record(fid):
            script = self._heat_cool_script(fid, heat)
            extra = {"coordinateReceptacleObjectId": self._coord(fid), "forceVisible": True}
            self._begin(action, [_arg(cls)], {"objectId": fid, **extra}, StepInfo(action, cls))
            self._run(script)
        opts = [(f, [f], fixture, self._heat_cool_script(f, heat), record) for f in self._instances(fixture)]
        if not opts:
            raise ExpertFailure(f"no {fixture}")
        self.act(opts, f"{action} the {cls}")

    def clean(self) -> None:
        w = self.world
        held = w.held
        cls = w.obj(held).object_type
        opts = []
        for b in self._instances(cat.CLEAN_RECEPTACLE):
            f = self._faucet_of(b)
            if f is None:
                continue
            extra = {"cleanObjectId": held, "coordinateObjectId": self._coord(held),
                     "coordinateReceptacleObjectId": self._coord(b), "forceVisible": True}
            script = [("PutObject", b, None), ("ToggleObjectOn", f, extra), ("ToggleObjectOff", f, extra),
                      ("PickupObject", held, None)]

            def record(k, script=script, extra=extra):
                self._begin("CleanObject", [_arg(cls)], {"objectId": k, **extra}, StepInfo("CleanObject", cls))
                self._run(script)
            opts.append((b, [b, f], "SinkBasin", script, record))
        if not opts:
            raise ExpertFailure("no sink basin with a faucet")
        self.act(opts, f"clean the {cls}")

    def _faucet_of(self, basin: str) -> str | None:
        w = self.world
        for k, o in w.objects.items():
            if o.object_type == "Faucet" and w._basin_of(o) == basin:
                return k
        return None

    def slice_option(self, oid: str):
        o = self.world.obj(oid)

        def record(k):
            self._begin("SliceObject", [_arg(o.object_type)],
                        {"objectId": k, "coordinateObjectId": self._coord(k), "forceVisible": True},
                        StepInfo("SliceObject", o.object_type))
            self._run([("SliceObject", k, None)])
        return (oid, [oid], o.object_type, [("SliceObject", oid, None)], record)

    def toggle_option(self, lid: str):
        o = self.world.obj(lid)
        extra = {"coordinateObjectId": self._coord(lid), "coordinateReceptacleObjectId": self._coord(lid),
                 "forceVisible": True}

        def record(k):
            self._begin("ToggleObject", [_arg(o.object_type)], {"objectId": k, **extra},
                        StepInfo("ToggleObject", o.object_type))
            self._run([("ToggleObjectOn", k, extra)])
        return (lid, [lid], o.object_type, [("ToggleObjectOn", lid, extra)], record)

    # -- choosing instances ------------------------------------------------------------------------
    def _instances(self, cls: str, pred=None) -> list[str]:
        w = self.world
        out = [k for k, o in w.objects.items() if o.object_type == cls and not w.is_held(k)]
        return [k for k in out if pred is None or pred(k)]

    def _has_room(self, k: str) -> bool:
        return self.world.room(k) > 0

    # -- the plans ---------------------------------------------------------------------------------
    def run(self) -> ExpertResult:
        t = self.task
        w = self.world
        met0, total = self.env.goal_conditions()
        if met0:
            raise ExpertFailure(f"goal already partly met at the start ({met0}/{total})")
        obj_cls = t.object_target
        if t.object_sliced:
            self._slice_prefix(obj_cls)
            obj_cls = cat.get(t.object_target).slice_class
        tt = t.task_type
        def parents():
            return self._instances(t.parent_target, self._has_room)
        if tt == "pick_and_place_simple":
            self.fetch(self._instances(obj_cls), obj_cls)
            self.deliver(parents(), t.parent_target)
        elif tt == "pick_two_obj_and_place":
            self.fetch(self._instances(obj_cls), obj_cls)
            p = self.deliver(parents(), t.parent_target)
            self.fetch(self._instances(obj_cls, lambda k: w.obj(k).parent != p), "second " + obj_cls)
            self.deliver([p], t.parent_target)
        elif tt == "look_at_obj_in_light":
            self.fetch(self._instances(obj_cls), obj_cls)
            lamps = self._instances(t.toggle_target, lambda k: not w.obj(k).is_toggled)
            if not lamps:
                raise ExpertFailure("no lamp that is off")
            self.act([self.toggle_option(k) for k in lamps], "turn on a lamp")
        elif tt in ("pick_heat_then_place_in_recep", "pick_cool_then_place_in_recep"):
            self.fetch(self._instances(obj_cls), obj_cls)
            self.heat_or_cool("heat" in tt)
            self.deliver(parents(), t.parent_target)
        elif tt == "pick_clean_then_place_in_recep":
            self.fetch(self._instances(obj_cls), obj_cls)
            self.clean()
            self.deliver(parents(), t.parent_target)
        elif tt == "pick_and_place_with_movable_recep":
            self.fetch(self._instances(obj_cls), obj_cls)
            # put the object into the movable receptacle and pick that up from the same spot
            opts = []
            for m in self._instances(t.mrecep_target, self._has_room):
                if self._closed_container(m) or w.obj(m).cls.openable and not w.obj(m).is_open:
                    continue
                opts.append(self._put_option(m, then=[("PickupObject", m, None)],
                                             after=lambda k: self._record_pickup(k, [("PickupObject", k, None)], None)))
            if not opts:
                raise ExpertFailure(f"no open {t.mrecep_target} with room")
            self.act(opts, f"put the {obj_cls} in a {t.mrecep_target}")
            self.deliver(parents(), t.parent_target)
        else:
            raise ExpertFailure(f"unknown task type {tt!r}")
        self.high.append(trajlib.end_entry(len(self.high)))
        if not self.env.goal_satisfied():
            met, total = self.env.goal_conditions()
            raise ExpertFailure(f"plan finished but the goal is not met ({met}/{total})")
        return ExpertResult(self.high, self.low, self.steps, self.scene_dict, self.env.goal_conditions())

    def _slice_prefix(self, obj_cls: str) -> None:
        """ALFRED's sliced variant: get a knife, slice, put the knife down (then the task goes
        on with a slice)."""
        w = self.world
        self.fetch(self._instances("Knife"), "knife")
        wholes = [k for k in self._instances(obj_cls) if not self._closed_container(k)]
        if not wholes:
            raise ExpertFailure(f"no {obj_cls} outside closed containers to slice")
        self.act([self.slice_option(k) for k in wholes], f"slice a {obj_cls}")
        spots = [k for k, o in w.objects.items()
                 if cat.can_hold(o.object_type, "Knife") and not o.cls.openable and not o.cls.pickupable
                 and not w.is_hidden(k)]
        self.deliver(spots, "place for the knife")


def _arg(cls: str) -> str:
    """ALFRED's discrete_action args: lowercase class, slices named by their whole object."""
    return cls[: -len("Sliced")].lower() if cls.endswith("Sliced") else cls.lower()


def _stub_traj(task, scene_dict: dict) -> dict:
    return {"task_type": task.task_type, "pddl_params": task.pddl_params, "scene": scene_dict,
            "plan": {"high_pddl": [], "low_actions": []}, "task_id": task.trial,
            "turk_annotations": {"anns": []}}


# ----------------------------------------------------------------------------------------------
# entry points


def plan(task, env) -> ExpertResult:
    """Plan one sampled task in `env` (raises ExpertFailure if this instance cannot be done)."""
    scene_dict = scenelib.scene_to_alfred(task.scene, task.start_pose)
    return Expert(env, task, scene_dict).run()


def expert_trajectory(split_or_task, index: int | None = None, seed: int | None = None, *,
                      frame_size: int = spec.FRAME_SIZE, env=None, max_attempts: int = 50) -> dict:
    """The full traj_data dict of trajectory (split, index, seed): the first sampled task the
    expert completes, with its language. Also accepts a sampler Task (its split/index/seed)."""
    if isinstance(split_or_task, sampler.Task):
        t0 = split_or_task
        split, index, seed = t0.split, t0.index, t0.seed
    else:
        split = split_or_task
    if env is None:
        env = Env(frame_size=frame_size)
    errors = []
    for task in sampler.candidates(split, index, seed, max_attempts):
        try:
            res = plan(task, env)
        except ExpertFailure as e:
            errors.append(f"attempt {task.attempt}: {e}")
            continue
        info = Task.from_pddl(task.task_type, task.pddl_params)
        anns = annotate(info, res.steps, n=N_ANNOTATIONS, seed=hash_seed(split, index, seed))
        sim = {"task_dir": task.task_dir, "split": split, "index": index, "seed": seed,
               "attempt": task.attempt, "room_kind": task.scene.room_kind,
               "unseen": bool(task.scene.unseen), "frame_size": int(env.frame_size),
               "goal_conditions": list(res.goal_conditions)}
        return trajlib.build_traj(task_id=task.trial, task_type=task.task_type,
                                  pddl_params=task.pddl_params, scene=res.scene,
                                  high_pddl=res.high_pddl, low_actions=res.low_actions, anns=anns, sim=sim)
    raise ExpertFailure(f"{split}[{index}] (seed {seed}): no task the expert could complete in "
                        f"{max_attempts} attempts; last errors: {errors[-3:]}")


def hash_seed(*key) -> int:
    return int.from_bytes(hashlib.sha256(repr(("lang",) + key).encode()).digest()[:8], "little")


__all__ = ["Expert", "ExpertFailure", "ExpertResult", "plan", "expert_trajectory", "bfs",
           "path_actions", "horizon_actions"]
