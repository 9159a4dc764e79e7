"""World state and ALFRED's 12 actions with THOR-like preconditions and ALFRED's state hooks.

A `World` is the mutable state of one episode over a `Scene`: the agent pose, every object's
place and flags, the held object, and the three sets ALFRED's env wrapper keeps (heated,
cooled, cleaned). Actions act on an objectId (`apply`); `target_from_mask` turns an
interaction mask into that objectId exactly as ALFRED's `va_interact` does.
Visibility needs a rendered frame, so the Env tells the world which ids the last frame showed
(`set_frame`); the world itself never renders.
"""

from __future__ import annotations

import copy
import dataclasses
import itertools
import math
from dataclasses import dataclass

import numpy as np

from moca_jax import alfred_spec
from moca_jax.env import objects as cat
from moca_jax.env.scene import (CAMERA_HEIGHT, GRID, HORIZONS, AgentPose, Scene, SceneObject,
                                find_place, footprint, object_id_xyz, sliced_object_id, surface)

VISIBILITY_DISTANCE = 1.5  # THOR's visibilityDistance in ALFRED (gen/constants.py)
BAD_MASK = "Bad interact mask. Couldn't locate target object"
_STATE_IDS = itertools.count(1)  # globally unique object-state versions (render caches key on them)


def mask_array(mask, shape: tuple[int, int]) -> tuple[np.ndarray | None, str]:
    """`mask` as an (H, W) bool array, or (None, error naming what was received).

    ALFRED's va_interact takes `np.nonzero(mask)`, so an array of numbers selects its non-zero
    pixels (a soft mask wherever it is not 0); only arrays that are not numbers (text, objects)
    are refused, with anything that is not an (H, W) array."""
    expected = f"Bad interact mask: expected a {shape} array of bool or numbers (non-zero = selected), got"
    if isinstance(mask, (list, tuple)):
        try:
            m = np.asarray(mask)
        except ValueError:  # numpy refuses ragged nesting
            return None, f"{expected} a {type(mask).__name__} whose rows differ in length"
        what = f"a {type(mask).__name__}"
    elif hasattr(mask, "__array__") and not isinstance(mask, np.generic):  # ndarray, jax.Array, ...
        m = np.asarray(mask)
        what = "an array"
    else:  # text, a dict, a scalar: np.asarray would make a 0-d array of it
        return None, f"{expected} a value of type {type(mask).__name__}"
    if m.shape != tuple(shape):
        return None, f"{expected} {what} of shape {m.shape}"
    if m.dtype != bool and not np.issubdtype(m.dtype, np.number):
        return None, f"{expected} {what} of dtype {m.dtype}, which is not numbers"
    return m.astype(bool, copy=False), ""


@dataclass
class ActionResult:
    """Outcome of one action: success, an error string ('' on success), the target objectId."""

    success: bool
    error: str = ""
    object_id: str | None = None


class World:
    """The state of one episode. Create with `World(scene)`; `scene` is not modified.

    Options:
      reach: the interaction / visibility distance (m, horizontal, to the object's footprint).
      alfred_state_reset: replicate ALFRED's operator-precedence quirk: a hook on an
        *empty* Microwave/Fridge/SinkBasin resets the whole heated/cooled/cleaned set to empty.
        Default False: the sets only grow, which is what the evaluator's authors meant.
    """

    def __init__(self, scene: Scene, *, agent: AgentPose | None = None, reach: float = VISIBILITY_DISTANCE,
                 alfred_state_reset: bool = False):
        self.scene = scene
        self.reach = float(reach)
        self.alfred_state_reset = bool(alfred_state_reset)
        self.objects: dict[str, SceneObject] = {o.object_id: dataclasses.replace(o) for o in scene.objects}
        # instance ids: 1.. in scene order, new ones (slices) appended; never reused
        self.instance_of: dict[str, int] = {}
        self.id_to_object: list[str | None] = [None]
        for oid in self.objects:
            self._new_instance(oid)
        self.agent: AgentPose = agent or scene.start_pose
        self.held: str | None = None
        self.heated: set[str] = set()
        self.cooled: set[str] = set()
        self.cleaned: set[str] = set()
        self.sliced_from: dict[str, str] = {}  # piece id -> the object it was cut from
        self.visible_ids: set[str] = set()  # set by set_frame: in the last frame and in reach
        self.version = 0  # bumps on every state change (render caching)
        self.objects_version = next(_STATE_IDS)  # changes whenever any object changes
        self.last_action_success = True
        self.last_error = ""
        self.light_on = not any(o.object_type == "LightSwitch" and not o.is_toggled for o in scene.objects)

    # -- bookkeeping ------------------------------------------------------------------------------
    def _new_instance(self, oid: str) -> int:
        self.id_to_object.append(oid)
        self.instance_of[oid] = len(self.id_to_object) - 1
        return self.instance_of[oid]

    def copy(self) -> "World":
        """An independent copy (the scene is shared, it is never modified)."""
        w = copy.copy(self)
        w.objects = {k: dataclasses.replace(v) for k, v in self.objects.items()}
        w.instance_of = dict(self.instance_of)
        w.id_to_object = list(self.id_to_object)
        w.heated, w.cooled, w.cleaned = set(self.heated), set(self.cooled), set(self.cleaned)
        w.sliced_from = dict(self.sliced_from)
        w.visible_ids = set(self.visible_ids)
        w.objects_version = next(_STATE_IDS)
        return w

    def obj(self, object_id: str) -> SceneObject:
        try:
            return self.objects[object_id]
        except KeyError:
            raise KeyError(f"no object {object_id!r} in the world") from None

    def contents(self, object_id: str) -> list[str]:
        """THOR's receptacleObjectIds: the objects directly in or on this receptacle."""
        return [k for k, o in self.objects.items() if o.parent == object_id]

    def room(self, object_id: str, n_contents: int | None = None) -> float:
        """How many more objects this receptacle takes while it holds `n_contents` (default: what
        it holds now): `Scene.room`, the catalogue's capacity in the procedural scenes and none
        (inf) in the rebuilt floor plans, for every action alike."""
        n = len(self.contents(object_id)) if n_contents is None else n_contents
        return self.scene.room(self.objects[object_id], n)

    def parent_receptacles(self, object_id: str) -> list[str]:
        """THOR's parentReceptacles: the chain of receptacles holding this object, innermost first."""
        out, o = [], self.objects[object_id]
        while o.parent is not None and o.parent in self.objects:
            out.append(o.parent)
            o = self.objects[o.parent]
        return out

    def is_hidden(self, object_id: str) -> bool:
        """Inside a closed container (at any depth), so never rendered or interactable."""
        for r in self.parent_receptacles(object_id):
            ro = self.objects[r]
            if ro.cls.container and not ro.is_open:
                return True
        return False

    def is_held(self, object_id: str) -> bool:
        """The held object or anything inside it (a bowl's apple travels with the bowl)."""
        if self.held is None:
            return False
        return object_id == self.held or self.held in self.parent_receptacles(object_id)

    def camera(self) -> tuple[float, float, float]:
        return (self.agent.x, CAMERA_HEIGHT, self.agent.z)

    def distance(self, object_id: str) -> float:
        """Horizontal distance from the agent to the object's footprint (0 when above it)."""
        x0, z0, x1, z1 = footprint(self.objects[object_id])
        ax, az = self.agent.x, self.agent.z
        dx = max(x0 - ax, 0.0, ax - x1)
        dz = max(z0 - az, 0.0, az - z1)
        return math.hypot(dx, dz)

    def in_reach(self, object_id: str) -> bool:
        return self.distance(object_id) <= self.reach + 1e-9

    def set_frame(self, instances_present: np.ndarray) -> None:
        """Record which instance ids the last frame showed: ids present and in reach are visible."""
        ids = set()
        for iid in np.flatnonzero(instances_present):
            if 0 < iid < len(self.id_to_object):
                oid = self.id_to_object[iid]
                if oid is not None and oid in self.objects and (self.in_reach(oid) or oid == self.held):
                    ids.add(oid)
        self.visible_ids = ids

    def is_visible(self, object_id: str) -> bool:
        """THOR's `visible`: in the last frame and within the visibility distance."""
        return object_id in self.visible_ids

    def _bump(self) -> None:
        self.version += 1

    # -- navigation -------------------------------------------------------------------------------
    def can_stand(self, cell: tuple[int, int]) -> bool:
        i, j = cell
        nav = self.scene.navigable
        return 0 <= i < nav.shape[0] and 0 <= j < nav.shape[1] and bool(nav[i, j])

    def move_ahead(self) -> ActionResult:
        di, dj = self.agent.facing()
        i, j = self.agent.cell
        if not self.can_stand((i + di, j + dj)):
            return ActionResult(False, "MoveAhead_25 failed: the way ahead is blocked")
        self.agent = dataclasses.replace(self.agent, x=(i + di) * GRID, z=(j + dj) * GRID)
        self._bump()
        return ActionResult(True)

    def rotate(self, direction: int) -> ActionResult:
        self.agent = dataclasses.replace(self.agent, rotation=(self.agent.rotation + 90 * direction) % 360)
        self._bump()
        return ActionResult(True)

    def look(self, delta: int) -> ActionResult:
        h = self.agent.horizon + delta
        if h < HORIZONS[0] or h > HORIZONS[-1]:
            name = "LookDown_15" if delta > 0 else "LookUp_15"
            return ActionResult(False, f"{name} failed: the camera horizon must stay within "
                                       f"{HORIZONS[0]}..{HORIZONS[-1]} degrees (it is {self.agent.horizon})")
        self.agent = dataclasses.replace(self.agent, horizon=h)
        self._bump()
        return ActionResult(True)

    # -- mask -> target (ALFRED's va_interact) ----------------------------------------------------
    def target_from_mask(self, mask, instances: np.ndarray,
                         counts: np.ndarray | None = None) -> tuple[str | None, str]:
        """The objectId a mask selects, or (None, error).

        `mask` is read as ALFRED's `np.nonzero(mask)` reads it: any (H, W) array of bool or
        numbers, non-zero = selected (see `mask_array`). IoU of the mask against every instance
        of the frame, highest first; the held object and ids that are not interactable are
        dropped; the best remaining id wins. Whether the action is valid for it (and it is in
        range) is checked by `apply`. `counts` may pass the frame's pixel count per instance id
        when the caller has it already. ALFRED's error, BAD_MASK, is kept and says why.
        """
        m, err = mask_array(mask, instances.shape)
        if m is None:
            return None, err
        n_mask = int(np.count_nonzero(m))
        if n_mask == 0:
            return None, f"{BAD_MASK}: the mask selects no pixel"
        n_ids = len(self.id_to_object)
        inter = np.bincount(instances[m], minlength=n_ids)
        total = counts if counts is not None and len(counts) >= len(inter) else \
            np.bincount(instances.ravel(), minlength=n_ids)
        total = total[:len(inter)]
        inter[0] = 0
        cand = np.flatnonzero(inter)
        if len(cand) == 0:
            return None, f"{BAD_MASK}: the mask covers only background (walls, floor, structure)"
        iou = inter[cand] / (total[cand] + n_mask - inter[cand])
        held, fixed, gone = False, [], False  # why candidates were passed over, for the error
        for k in np.argsort(-iou, kind="stable"):
            oid = self.id_to_object[int(cand[k])]
            if oid is None or oid not in self.objects:
                gone = True
            elif oid == self.held:
                held = True
            elif not self.objects[oid].cls.interactable:
                fixed.append(self.objects[oid].object_type)
            else:
                return oid, ""
        why = ([f"the held object ({self.held})"] if held else []) + \
            ([f"objects that cannot be interacted with ({', '.join(dict.fromkeys(fixed))})"] if fixed else []) + \
            (["objects no longer in the world"] if gone else [])
        return None, f"{BAD_MASK}: the mask covers only {' and '.join(why)}"

    # -- interactions -----------------------------------------------------------------------------
    def _check_target(self, action: str, oid: str | None) -> str:
        if oid is None or oid not in self.objects:
            return f"{action} failed: no object {oid!r}"
        if self.is_held(oid):
            return f"{action} failed: {oid} is in the agent's hand"
        if self.is_hidden(oid):
            return f"{action} failed: {oid} is inside a closed receptacle"
        if not self.in_reach(oid):
            return (f"{action} failed: {oid} is out of reach ({self.distance(oid):.2f} m > "
                    f"{self.reach:.2f} m)")
        return ""

    def apply(self, action: str, object_id: str | None = None) -> ActionResult:
        """Execute one of ALFRED's 12 actions (interactions on `object_id`); never raises."""
        if action not in alfred_spec.LOW_ACTIONS:
            res = ActionResult(False,
                               f"unknown action {action!r}: expected one of {', '.join(alfred_spec.LOW_ACTIONS)}")
        elif action == "MoveAhead_25":
            res = self.move_ahead()
        elif action == "RotateLeft_90":
            res = self.rotate(-1)
        elif action == "RotateRight_90":
            res = self.rotate(1)
        elif action == "LookUp_15":
            res = self.look(-15)
        elif action == "LookDown_15":
            res = self.look(15)
        else:
            err = self._check_target(action, object_id)
            if err:
                res = ActionResult(False, err, object_id)
            else:
                res = getattr(self, "_" + action)(object_id)
                res.object_id = object_id
                if res.success:
                    self._hooks(action, object_id)
                    self._bump()
                    self.objects_version = next(_STATE_IDS)
        self.last_action_success, self.last_error = res.success, res.error
        return res

    def _PickupObject(self, oid: str) -> ActionResult:
        o = self.objects[oid]
        if not o.cls.pickupable:
            return ActionResult(False, f"PickupObject failed: {oid} is not pickupable")
        if self.held is not None:
            return ActionResult(False, f"PickupObject failed: the agent already holds {self.held}")
        self.held = oid
        o.parent = None
        return ActionResult(True)

    def _PutObject(self, oid: str) -> ActionResult:
        r = self.objects[oid]
        if self.held is None:
            return ActionResult(False, "PutObject failed: the agent holds nothing")
        h = self.objects[self.held]
        if not r.cls.receptacle:
            return ActionResult(False, f"PutObject failed: {oid} is not a receptacle")
        if r.cls.openable and not r.is_open:
            return ActionResult(False, f"PutObject failed: {oid} is closed")
        if not self._can_hold(r, h.object_type):
            return ActionResult(False, f"PutObject failed: a {h.object_type} cannot be put in a {r.object_type}")
        if self.room(oid) <= 0:
            return ActionResult(False, f"PutObject failed: {oid} is full (a {r.object_type} holds at most "
                                       f"{r.cls.capacity}: {', '.join(self.contents(oid))})")
        spot = self._spot_for(h, r)
        if spot is None:
            return ActionResult(False, f"PutObject failed: no valid positions to place {self.held} in {oid}")
        self._move_tree(h, spot)
        h.parent = oid
        self.held = None
        return ActionResult(True)

    def _can_hold(self, r: SceneObject, obj_type: str) -> bool:
        """The catalogue's rule, or THOR's (any pickupable, space permitting) in scenes that ask."""
        if self.scene.any_receptacle:
            return r.cls.receptacle and cat.get(obj_type).pickupable
        return cat.can_hold(r.object_type, obj_type)

    def _spot_for(self, h: SceneObject, r: SceneObject, near: tuple[float, float] | None = None,
                  pending: tuple[SceneObject, ...] = ()):
        """A free spot for `h` on/in `r` (either way round), nearest `near` (default: `_put_near`);
        `pending` are objects about to be added (a slice's pieces) that take room too."""
        others = [self.objects[k] for k in self.contents(r.object_id)]
        others += [o for o in self.objects.values() if o.support == r.object_id]
        others += [p for p in pending if p.parent == r.object_id]
        if self.room(r.object_id, len(others)) <= 0:
            return None
        near = near or self._put_near(r)
        thor = self.scene.any_receptacle
        for size in (h.size, (h.size[2], h.size[1], h.size[0])):
            spot = find_place(r, size, others, near=near, capacity=False)  # the capacity: self.room
            if spot is not None:
                if size is not h.size:
                    h.size = size
                return spot
        if thor:  # THOR's forceAction + placeStationary: it goes on the surface even where things crowd
            x0, z0, x1, z1, y, _ = surface(r)
            return ((x0 + x1) / 2, y, (z0 + z1) / 2)
        return None

    def _put_near(self, r: SceneObject) -> tuple[float, float]:
        """Where a put aims: the point nearest the agent; in scenes with THOR's put rules (the
        rebuilt floor plans), the middle of an openable container's front, where the expert's
        next look finds it past the door and the side walls from wherever it stands."""
        if not (self.scene.any_receptacle and r.cls.openable and r.cls.holds == "inside"):
            return self.agent.x, self.agent.z
        x0, _, z0, x1, _, z1 = r.box
        f = r.facing % 360
        return {0: ((x0 + x1) / 2, z1), 180: ((x0 + x1) / 2, z0),
                90: (x1, (z0 + z1) / 2), 270: (x0, (z0 + z1) / 2)}[f]

    def _move_tree(self, o: SceneObject, spot) -> None:
        """Move an object (and what is inside it) so that its bottom centre is at `spot`."""
        dx, dy, dz = (spot[0] - o.position[0], spot[1] - o.position[1], spot[2] - o.position[2])
        todo = [o.object_id]
        while todo:
            k = todo.pop()
            ob = self.objects[k]
            ob.position = (ob.position[0] + dx, ob.position[1] + dy, ob.position[2] + dz)
            todo += self.contents(k)

    def _OpenObject(self, oid: str) -> ActionResult:
        o = self.objects[oid]
        if not o.cls.openable:
            return ActionResult(False, f"OpenObject failed: {oid} cannot be opened")
        if o.is_open:
            return ActionResult(False, f"OpenObject failed: {oid} is already open")
        o.is_open = True
        if o.object_type == "Microwave" and o.is_toggled:
            o.is_toggled = False  # THOR turns a running microwave off when its door opens
        if o.object_type == "Drawer":
            self._slide(o, +1)
        return ActionResult(True)

    def _CloseObject(self, oid: str) -> ActionResult:
        o = self.objects[oid]
        if not o.cls.openable:
            return ActionResult(False, f"CloseObject failed: {oid} cannot be closed")
        if not o.is_open:
            return ActionResult(False, f"CloseObject failed: {oid} is already closed")
        o.is_open = False
        if o.object_type == "Drawer":
            self._slide(o, -1)
        return ActionResult(True)

    def _slide(self, drawer: SceneObject, sign: int) -> None:
        """An open drawer sticks out of its furniture by its depth (contents move with it)."""
        d = (drawer.size[2] if drawer.facing in (0, 180) else drawer.size[0]) * 0.9
        step = {0: (0, d), 180: (0, -d), 90: (d, 0), 270: (-d, 0)}[drawer.facing % 360]
        x, y, z = drawer.position
        self._move_tree(drawer, (x + sign * step[0], y, z + sign * step[1]))

    def _toggle(self, oid: str, on: bool, action: str) -> ActionResult:
        o = self.objects[oid]
        if not o.cls.toggleable:
            return ActionResult(False, f"{action} failed: {oid} cannot be toggled")
        if o.is_toggled == on:
            return ActionResult(False, f"{action} failed: {oid} is already {'on' if on else 'off'}")
        if on and o.object_type == "Microwave" and o.is_open:
            return ActionResult(False, f"{action} failed: close {oid} before turning it on")
        o.is_toggled = on
        if o.object_type == "LightSwitch":
            self.light_on = on
        return ActionResult(True)

    def _ToggleObjectOn(self, oid: str) -> ActionResult:
        return self._toggle(oid, True, "ToggleObjectOn")

    def _ToggleObjectOff(self, oid: str) -> ActionResult:
        return self._toggle(oid, False, "ToggleObjectOff")

    def _SliceObject(self, oid: str) -> ActionResult:
        o = self.objects[oid]
        if not o.cls.sliceable:
            return ActionResult(False, f"SliceObject failed: {oid} cannot be sliced")
        if self.held is None or self.objects[self.held].object_type not in cat.KNIVES:
            return ActionResult(False, "SliceObject failed: the agent must hold a Knife or ButterKnife")
        pieces = self._pieces(o)
        # THOR leaves every piece where the object was; where a receptacle has a capacity (a Pan
        # two things in the procedural scenes, none in the rebuilt floor plans: `room`, as for
        # PutObject) the pieces it has no room for go next to it instead.
        holder = self.objects.get(o.parent) if o.parent is not None else None
        room = self.room(holder.object_id, len(self.contents(holder.object_id)) - 1) if holder else math.inf
        keep = int(min(len(pieces), max(room, 0)))
        for piece in pieces[keep:]:
            if not self._put_next_to(piece, holder, pieces):
                return ActionResult(False, f"SliceObject failed: {holder.object_id} has room for {keep} of the "
                                           f"{len(pieces)} pieces of {oid} and nothing next to it takes the rest")
        del self.objects[oid]
        for piece in pieces:
            self.objects[piece.object_id] = piece
            self._new_instance(piece.object_id)
            self.sliced_from[piece.object_id] = oid
            for s in (self.heated, self.cooled, self.cleaned):
                if oid in s:
                    s.add(piece.object_id)
        return ActionResult(True)

    def _pieces(self, o: SceneObject) -> list[SceneObject]:
        """The pieces of a sliced object, side by side along its length in its place."""
        piece_cls = cat.get(o.cls.slice_class)
        n = self.scene.slice_counts.get(o.object_type, o.cls.n_slices)
        x, y, z = o.position
        sx, sy, sz = o.size
        along_x = sx >= sz
        length = sx if along_x else sz
        out = []
        for k in range(n):
            off = (k + 0.5) / n * length - length / 2
            px, pz = (x + off, z) if along_x else (x, z + off)
            psx, psy, psz = piece_cls.size
            if along_x:
                psx = min(psx, length / n)
            else:
                psz = min(psz, length / n)
            out.append(SceneObject(object_id=sliced_object_id(o.object_id, piece_cls.name, k),
                                   object_type=piece_cls.name, name=f"{piece_cls.name}_{k}_{o.name}",
                                   position=(px, y, pz), size=(psx, psy, psz), facing=o.facing, parent=o.parent,
                                   colour=piece_cls.colour if o.object_type != "Bread" else o.colour))
        return out

    def _put_next_to(self, piece: SceneObject, container: SceneObject, pending: list[SceneObject]) -> bool:
        """Place `piece` where PutObject would, on the receptacle nearest `container` (what it
        stands on, as a rule) that takes it, at the free spot nearest the container."""
        cx, cy, cz = container.position
        near = []
        for k, r in self.objects.items():
            if k == container.object_id or not self._can_hold(r, piece.object_type) \
                    or (r.cls.openable and not r.is_open) or self.is_hidden(k):
                continue
            x0, z0, x1, z1, y, _ = surface(r)
            d = math.hypot(max(x0 - cx, 0.0, cx - x1), y - cy, max(z0 - cz, 0.0, cz - z1))
            near.append((d, k))
        for _, k in sorted(near):
            spot = self._spot_for(piece, self.objects[k], near=(cx, cz), pending=tuple(pending))
            if spot is not None:
                piece.position, piece.parent = spot, k
                return True
        return False

    # -- ALFRED's env-wrapper hooks (ThorEnv.update_states; only after a successful action) ---
    def _hooks(self, action: str, oid: str) -> None:
        o = self.objects.get(oid)
        if o is None:
            return
        if action == "ToggleObjectOn" and o.object_type == "Faucet":
            basin = self._basin_of(o)
            self._add_state(self.cleaned, basin)
            if basin is not None:
                for k in self.contents(basin):
                    self.objects[k].is_dirty = False  # ALFRED's check_clean
        elif action == "ToggleObjectOn" and o.object_type == cat.HEAT_RECEPTACLE:
            self._add_state(self.heated, oid)
        elif action == "CloseObject" and o.object_type == cat.COOL_RECEPTACLE:
            self._add_state(self.cooled, oid)

    def _add_state(self, target: set, recep: str | None) -> None:
        ids = self.contents(recep) if recep is not None else []
        if ids:
            target |= set(ids)
        elif self.alfred_state_reset:
            # ALFRED writes `s = s | set(ids) if ids is not None else set()`: with no contents
            # the whole set is emptied. Replicated only on request (see the class docstring).
            target.clear()

    def _basin_of(self, faucet: SceneObject) -> str | None:
        """The SinkBasin of the faucet's sink (ALFRED: the basin nearest the faucet, by THOR's
        positions, which objectIds carry; a rebuilt floor plan's boxes may sit elsewhere)."""
        basins = [o for o in self.objects.values() if o.object_type == cat.CLEAN_RECEPTACLE]
        same = [b for b in basins if faucet.support is not None and faucet.support in (b.support, b.object_id)]
        if same:
            return same[0].object_id
        if not basins:
            return None

        def xz(o: SceneObject) -> tuple[float, float]:
            xyz = object_id_xyz(o.object_id)
            return (xyz[0], xyz[2]) if xyz is not None else (o.position[0], o.position[2])

        f = xz(faucet)
        return min(basins, key=lambda b: math.dist(xz(b), f)).object_id

    # -- THOR-like metadata -----------------------------------------------------------------------
    def metadata(self) -> dict:
        """A THOR-like event metadata dict (objects with affordances and state, inventory, agent)."""
        objs = []
        for k, o in self.objects.items():
            c = o.cls
            objs.append({
                "objectId": k, "objectType": o.object_type, "name": o.name,
                "position": dict(zip("xyz", o.position)),
                "pickupable": c.pickupable, "receptacle": c.receptacle, "openable": c.openable,
                "toggleable": c.toggleable, "sliceable": c.sliceable,
                "isOpen": o.is_open, "isToggled": o.is_toggled, "isSliced": o.is_sliced,
                "isDirty": o.is_dirty, "visible": self.is_visible(k),
                "receptacleObjectIds": self.contents(k) if c.receptacle else None,
                "parentReceptacles": self.parent_receptacles(k) or None,
                "distance": self.distance(k),
            })
        return {
            "objects": objs,
            "inventoryObjects": ([{"objectId": self.held, "objectType": self.objects[self.held].object_type}]
                                 if self.held else []),
            "agent": {"position": {"x": self.agent.x, "y": 0.9009995, "z": self.agent.z},
                      "rotation": {"x": 0.0, "y": float(self.agent.rotation), "z": 0.0},
                      "cameraHorizon": float(self.agent.horizon)},
            "lastActionSuccess": self.last_action_success,
            "errorMessage": self.last_error,
        }


__all__ = ["World", "ActionResult", "VISIBILITY_DISTANCE", "BAD_MASK", "mask_array"]
