"""ALFRED-grounded floor plans: each of ALFRED's floor plans rebuilt as a Scene from ALFRED's own
trajectory files, and each trajectory's initial state on it.

What the files give, and how each part of the Scene is made from it:

- navigable cells: ALFRED's reachable positions (`gen/layouts/FloorPlan<n>-layout.npy`, as AI2-THOR
  reported them to ALFRED's generator; `read_reachable`), so that no evaluated path carves the
  map. Those positions stop one cell short of most walls, where the experts walk: the cells one
  step (8-neighbourhood) from them and the ring around their bounding box are navigable too
  unless a rebuilt fixture stands on its centre, and so is every cell a training trajectory walks
  (`CARVING_SPLITS`). Without the layouts (`reachable=None`, the earlier builder) the navigable
  cells are the poses every trajectory passes through (replay `scene.init_action`, then
  MoveAhead / Rotate / Look on the 0.25 m grid; yaw 0 = +z, 90 = +x).
- walls one cell beyond the outermost navigable cell (or fixture); what blocks the agent is drawn:
  every other cell no fixture covers gets a low block (`Scene.structure`), so that no move is
  refused by something the agent cannot see (`blocked_moves` counts them).
- fixtures (receptacles, faucets, lamps, ...): at their objectId positions (`Class|x|y|z`), sized
  by the catalogue's class prior, grown to hold the objects the plans pick up from them and, for
  large furniture (counters, tables, beds), to reach the point the agent looked at when it put
  something on them; never over a navigable cell.
- pickupables: every trajectory's own `scene.object_poses` (their objectIds are their initial
  positions, as THOR names them), applied at reset by `initial_state`, with `object_toggles` and
  `dirty_and_empty`.

ALFRED's coordinates may be negative and a Scene starts at (0, 0): positions are shifted by a
whole number of grid cells (`Scene.grid_origin`); objectIds keep ALFRED's strings. valid_unseen's
floor plans (10, 219, 308, 424) are built from valid_unseen files alone (`SPLITS_FOR`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from collections import Counter, defaultdict
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np

from moca_jax.env import objects as cat
from moca_jax.env.scene.data import (AGENT_RADIUS, CAMERA_HEIGHT, GRID, AgentPose, Appearance, Scene, SceneError,
                                     SceneObject, check_pose, format_object_id, is_unseen, key_seed,
                                     object_id_xyz, room_kind)
from moca_jax.env.scene.alfred import apply_toggles_and_dirt
from moca_jax.env.scene.geometry import footprint, surface
from moca_jax.env.scene.procedural import scene_appearance

FORMAT = "moca_jax.grounded_scene.v1"
TRAJ_FILE = "traj_data.json"
CLEARANCE = 0.15  # m a fixture keeps from every navigable cell (the agent stands there)
LAYOUT_FILE = "FloorPlan{n}-layout.npy"  # ALFRED's gen/layouts: reachable (x, z) on the 0.25 m grid
# With the layouts, only training paths add navigable cells: no evaluated path carves the map.
CARVING_SPLITS = ("train",)
# A cell beside the reachable ones stays navigable unless its centre is inside a fixture's footprint
# (0 m; chosen on the train split's paths: 96.4 % of them stay on navigable cells, 90.9 % at CLEARANCE).
BESIDE_CLEARANCE = 0.0
BLOCK_HEIGHT = 0.4  # m: the block drawn on a cell the agent cannot enter and no fixture covers
BLOCK_GAP = 0.02  # m between a block's side and its cells' edge (the blocks read as separate pieces)
WALL_HEIGHT = 2.6
# THOR cuts these into more pieces than the catalogue (the largest index in ALFRED's plans + 1).
SLICE_COUNTS = {"Apple": 3, "Tomato": 7, "Bread": 9, "Lettuce": 8, "Potato": 9, "Egg": 1}
# Furniture whose objectId is far from the part touched: grown towards where the agent looked.
LARGE = ("CounterTop", "DiningTable", "CoffeeTable", "SideTable", "Shelf", "Sofa", "ArmChair", "TVStand",
         "Bed", "Desk", "Dresser", "BathtubBasin", "Ottoman", "Toilet")
# Appliances whose objectId height is their base on the counter (a microwave's content sits above it).
ON_COUNTER = ("Microwave", "CoffeeMachine", "Toaster")
BASINS = ("SinkBasin", "BathtubBasin")
MAX_SINK = 0.1  # m: an appliance this far into (or above) the counter under it stands on it
GAZE_RANGE = (0.35, 1.2)  # m: how far ahead the agent's gaze point may lie
NAV_ACTIONS = {"MoveAhead": None, "RotateLeft": -90, "RotateRight": 90, "LookUp": -15, "LookDown": 15}
UNSEEN_SPLIT = "valid_unseen"
SEEN_SPLITS = ("train", "valid_seen")


def splits_for(scene_num: int) -> tuple[str, ...]:
    """The splits whose trajectories may build a floor plan: valid_unseen's own four plans only from
    valid_unseen (nothing of them may leak into training), every other one from train + valid_seen."""
    return (UNSEEN_SPLIT,) if is_unseen(scene_num) else SEEN_SPLITS


# ---------------------------------------------------------------------------------------------
# reading a trajectory


def parse_object_id(object_id: str, where: str) -> tuple[str, tuple[float, float, float]]:
    """(class, (x, y, z)) of a THOR objectId `Class|x|y|z`, `Sink|x|y|z|SinkBasin` (the basin) or
    `Apple|x|y|z|AppleSliced_2` (a piece: the class of the piece, the whole's position)."""
    parts = object_id.split("|") if isinstance(object_id, str) else []
    xyz = object_id_xyz(object_id)
    if len(parts) not in (4, 5) or xyz is None:
        raise SceneError(f"{where}: {object_id!r} is not a THOR objectId (expected Class|x|y|z)")
    cls = parts[0] if len(parts) == 4 else re.sub(r"_\d+$", "", parts[4])
    return cls, xyz


def _pose_of(init_action: dict, where: str) -> AgentPose:
    if not isinstance(init_action, dict) or "x" not in init_action or "z" not in init_action:
        raise SceneError(f"{where}: expected a TeleportFull dict with numbers x and z, got {init_action!r}")
    return check_pose(init_action["x"], init_action["z"], init_action.get("rotation"), init_action.get("horizon"),
                      where)


def replay_poses(traj: dict, where: str = "traj_data") -> list[AgentPose]:
    """The agent's pose (ALFRED's coordinates) before each low action, then after the last: the
    expert's path replayed on the grid from `scene.init_action`. Interactions leave it where it is."""
    try:
        init, lows = traj["scene"]["init_action"], traj["plan"]["low_actions"]
    except (KeyError, TypeError):
        raise SceneError(f"{where}: expected scene.init_action and plan.low_actions") from None
    pose = _pose_of(init, f"{where}.scene.init_action")
    poses = [pose]
    for k, low in enumerate(lows):
        action = ((low or {}).get("api_action") or {}).get("action")
        if action == "MoveAhead":
            di, dj = pose.facing()
            pose = dataclasses.replace(pose, x=pose.x + di * GRID, z=pose.z + dj * GRID)
        elif action in ("RotateLeft", "RotateRight"):
            pose = dataclasses.replace(pose, rotation=(pose.rotation + NAV_ACTIONS[action]) % 360)
        elif action in ("LookUp", "LookDown"):
            pose = dataclasses.replace(pose, horizon=pose.horizon + NAV_ACTIONS[action])
        elif action is None:
            raise SceneError(f"{where}.plan.low_actions[{k}]: no api_action.action")
        poses.append(pose)
    return poses


def interaction_target(low: dict) -> str | None:
    """The objectId an interaction low action acts on (a Put's receptacle), None for navigation."""
    api = (low or {}).get("api_action") or {}
    if api.get("action") in NAV_ACTIONS:
        return None
    return api.get("receptacleObjectId") if api.get("action") == "PutObject" else api.get("objectId")


def pose_class(object_name: str) -> str:
    """THOR's class of an objectName (`Mug_291e6e8a` -> Mug)."""
    return object_name.rsplit("_", 1)[0] if "_" in object_name else object_name


def _coordinate(entry, where: str) -> tuple[str, tuple[float, float, float]] | None:
    """ALFRED's planner `coordinate*ObjectId`: [Class, [4x, 4x, 4z, 4z, 4y, 4y]] -> (Class, (x, y, z))."""
    if not (isinstance(entry, list) and len(entry) == 2 and isinstance(entry[0], str)
            and isinstance(entry[1], list) and len(entry[1]) == 6):
        return None
    b = [float(v) / 4 for v in entry[1]]
    return entry[0], ((b[0] + b[1]) / 2, (b[4] + b[5]) / 2, (b[2] + b[3]) / 2)


def is_fixture_class(cls: str) -> bool:
    """Placed by the floor plan (not by object_poses): the catalogue's non-pickupable classes."""
    c = cat.CATALOGUE.get(cls)
    return c is not None and not c.pickupable


# ---------------------------------------------------------------------------------------------
# building a floor plan


@dataclasses.dataclass
class _Fixture:
    object_id: str
    cls: str
    xyz: tuple[float, float, float]
    touches: list = dataclasses.field(default_factory=list)  # (AgentPose, action) interacting with it
    holds: list = dataclasses.field(default_factory=list)  # (x, y, z) of objects picked up from it


@dataclasses.dataclass
class FloorPlanEvidence:
    """What one floor plan's trajectories say about it (ALFRED's coordinates)."""

    scene_num: int
    walked: dict = dataclasses.field(default_factory=lambda: defaultdict(set))  # split -> cells its poses visit
    fixtures: dict = dataclasses.field(default_factory=dict)
    trajectories: int = 0
    skipped_classes: dict = dataclasses.field(default_factory=lambda: defaultdict(int))
    # (x, y, z, source receptacle) of the pickupables the plans act on: no other fixture may hide them
    targets: set = dataclasses.field(default_factory=set)
    sources: list = dataclasses.field(default_factory=list)  # pickups' source receptacles, resolved at build

    @property
    def cells(self) -> set:
        """Every cell a trajectory's poses visit, of any split."""
        return set().union(*self.walked.values())

    def fixture(self, object_id: str, cls: str, xyz) -> _Fixture:
        f = self.fixtures.get(object_id)
        if f is None:
            f = self.fixtures[object_id] = _Fixture(object_id, cls, tuple(xyz))
        return f

    def add(self, traj: dict, where: str = "traj_data", split: str = "train") -> None:
        """Add one trajectory of `split`: its poses' cells, the fixtures it touches and where."""
        poses = replay_poses(traj, where)
        self.trajectories += 1
        self.walked[split].update((int(round(p.x / GRID)), int(round(p.z / GRID))) for p in poses)
        lows = traj["plan"]["low_actions"]
        first_touch = {}
        for k, low in enumerate(lows):
            oid = interaction_target(low)
            if oid is None:
                continue
            cls, xyz = parse_object_id(oid, f"{where}.plan.low_actions[{k}].api_action")
            if is_fixture_class(cls):
                self.fixture(oid, cls, xyz).touches.append((poses[k], low["api_action"]["action"]))
            elif cls in cat.CATALOGUE and oid.count("|") == 3:
                first_touch.setdefault(oid, (*xyz, None))
            elif cls not in cat.CATALOGUE:
                self.skipped_classes[cls] += 1
        # a pickup's source receptacle (the planner's coordinateReceptacleObjectId) holds the object
        for h, entry in enumerate(traj["plan"].get("high_pddl", [])):
            pa = (entry or {}).get("planner_action") or {}
            if pa.get("action") != "PickupObject":
                continue
            src = _coordinate(pa.get("coordinateReceptacleObjectId"), f"{where}.plan.high_pddl[{h}]")
            obj = _coordinate(pa.get("coordinateObjectId"), f"{where}.plan.high_pddl[{h}]")
            if src is None or obj is None or not is_fixture_class(src[0]):
                continue
            self.sources.append((src[0], src[1], obj[1], pa.get("objectId")))
        self.targets.update(first_touch.values())

    def resolve_sources(self, tol: float = 0.5) -> None:
        """Give each pickup's source (a class and a planner coordinate, which for a basin is not its
        objectId's position) to the nearest known fixture of its class within `tol`, else a new one;
        its target's entry in `targets` names it."""
        for cls, xyz, held, oid in self.sources:
            # a `Sink|..|SinkBasin` objectId has the sink's height, the planner's coordinate the basin's
            axes = slice(None, None, 2) if cls in BASINS else slice(None)
            dist = {f.object_id: math.dist(f.xyz[axes], xyz[axes]) for f in self.fixtures.values() if f.cls == cls}
            near = self.fixtures[min(dist, key=dist.get)] if dist else None
            f = near if near is not None and dist[near.object_id] <= tol else \
                self.fixture(format_object_id(cls, *xyz), cls, xyz)
            f.holds.append(held)
            for t in [t for t in self.targets if t[3] is None and oid and
                      math.dist(t[:3], parse_object_id(oid, "objectId")[1]) < 1e-6]:
                self.targets.discard(t)
                self.targets.add((*t[:3], f.object_id))
        self.sources = []


def _facing(fx: float, fz: float, touches) -> int:
    """The yaw a fixture's front faces: against the way the agent looked when using it (THOR's
    agent faces one of four directions, and faces a door or drawer front to open it); where as
    many looks point two ways, towards where the agent stood."""
    if not touches:
        return 0
    ax = float(np.mean([p.x for p, _ in touches])) - fx
    az = float(np.mean([p.z for p, _ in touches])) - fz
    norm = math.hypot(ax, az) or 1.0
    looks = Counter((p.rotation + 180) % 360 for p, _ in touches)

    def score(yaw: int) -> float:
        t = math.radians(yaw)
        towards = (math.sin(t) * ax + math.cos(t) * az) / norm
        return looks[yaw] - looks[(yaw + 180) % 360] + 0.5 * towards

    return max((0, 90, 180, 270), key=score)


def _conflicts(box, cells_xz: np.ndarray, clearance: float = CLEARANCE) -> np.ndarray:
    """The navigable cell positions closer than `clearance` to a (x0, z0, x1, z1) box."""
    x0, z0, x1, z1 = box
    dx = np.maximum(np.maximum(x0 - cells_xz[:, 0], cells_xz[:, 0] - x1), 0.0)
    dz = np.maximum(np.maximum(z0 - cells_xz[:, 1], cells_xz[:, 1] - z1), 0.0)
    return cells_xz[dx * dx + dz * dz < clearance ** 2]


def _clear(box, cells_xz: np.ndarray, keep=None, clearance: float = CLEARANCE):
    """Shrink a box until no navigable cell is within CLEARANCE: each conflicting cell is cut off
    on the side that keeps the most area (and `keep`, a point that must stay inside, if possible)."""
    box = list(box)
    for _ in range(64):
        bad = _conflicts(box, cells_xz, clearance)
        if not len(bad):
            return tuple(box)
        cx, cz = bad[0]
        options = [(0, cx + clearance), (2, cx - clearance), (1, cz + clearance), (3, cz - clearance)]
        best, best_area = None, -1.0
        for side, v in options:
            b = list(box)
            if side in (0, 1):
                b[side] = max(b[side], v)
            else:
                b[side] = min(b[side], v)
            w, d = b[2] - b[0], b[3] - b[1]
            if w < 0.05 or d < 0.05:
                continue
            area = w * d + (10.0 if keep is not None and b[0] <= keep[0] <= b[2] and b[1] <= keep[1] <= b[3] else 0)
            if area > best_area:
                best, best_area = b, area
        if best is None:
            return None
        box = best
    return tuple(box)


def _gaze_point(pose: AgentPose, y: float) -> tuple[float, float]:
    """Where the agent's view ray meets the plane at height y (clamped to GAZE_RANGE ahead)."""
    h = math.radians(pose.horizon)
    d = (CAMERA_HEIGHT - y) / math.tan(h) if h > math.radians(5) and CAMERA_HEIGHT > y else GAZE_RANGE[1]
    d = min(max(d, GAZE_RANGE[0]), GAZE_RANGE[1])
    th = math.radians(pose.rotation)
    return pose.x + d * math.sin(th), pose.z + d * math.cos(th)


def _vertical(cls: cat.ObjectClass, y_id: float, holds: list) -> tuple[float, float]:
    """(bottom, height) of a fixture's box from its objectId height, what it holds and its prior."""
    sy = cls.size[1]
    ys = [p[1] for p in holds]
    if cls.receptacle and cls.holds == "top":
        top = float(np.median(ys)) if ys else (y_id if y_id > 0.25 else sy * cls.surface_frac)
        if cls.on_floor:
            return 0.0, max(top / cls.surface_frac, 0.05)
        return max(top - sy, 0.0), sy
    if cls.on_floor and y_id < 0.3:
        y0 = 0.0
    elif cls.name in ON_COUNTER:
        y0 = y_id
    else:
        y0 = max(y_id - sy / 2, 0.0)
    if ys:  # its contents rest inside it, and a top far above them would hide them from above
        y0 = min(y0, max(min(ys) - 0.04, 0.0))
        sy = min(max(sy, max(ys) + 0.15 - y0), max(ys) + 0.35 - y0)
    return y0, sy


def fit_fixture(f: _Fixture, cells_xz: np.ndarray) -> SceneObject:
    """A fixture's SceneObject (ALFRED's coordinates): the class prior at its objectId position,
    grown to hold what was picked up from it and (large furniture) to where the agent looked when
    using it, kept CLEARANCE away from every navigable cell (where no box fits, a small one as far
    from the cells as it gets)."""
    c = cat.get(f.cls)
    x, y_id, z = f.xyz
    facing = _facing(x, z, f.touches)
    sx, sz = (c.size[2], c.size[0]) if facing % 180 == 90 else (c.size[0], c.size[2])
    y0, sy = _vertical(c, y_id, f.holds)
    if f.cls == "SinkBasin" and f.touches:  # its objectId is the sink's: the basin is where the agent looked
        gaze = np.array([_gaze_point(p, y0 + sy) for p, _ in f.touches])
        x, z = float(np.median(gaze[:, 0])), float(np.median(gaze[:, 1]))
    box = (x - sx / 2, z - sz / 2, x + sx / 2, z + sz / 2)
    holds = f.holds
    if c.holds == "inside":
        # a container is no larger than about its prior: a pickup placed far away is another's
        reach = max(sx, sz) + 0.5
        holds = [p for p in holds if math.hypot(p[0] - x, p[2] - z) <= reach]
    if c.receptacle and c.holds == "inside" and holds and f.touches:
        # its contents sit just behind its open front (seen through it), not deep in a prior box
        axis, sign = {0: (1, 1), 90: (0, 1), 180: (1, -1), 270: (0, -1)}[facing]
        front = max(sign * p[2 * axis] for p in holds) + 0.1
        depth = sz if axis == 1 else sx
        lo_hi = sorted((sign * front, sign * (front - depth)))
        box = (box[0], lo_hi[0], box[2], lo_hi[1]) if axis == 1 else (lo_hi[0], box[1], lo_hi[1], box[3])
    pts = [(p[0], p[2]) for p in holds]
    if f.cls in LARGE:
        top = y0 + sy * (c.surface_frac if c.receptacle else 1.0)
        pts += [_gaze_point(p, top) for p, _ in f.touches]
    for px, pz in pts:  # grow to each point unless that would cover a navigable cell
        grown = (min(box[0], px - 0.06), min(box[1], pz - 0.06), max(box[2], px + 0.06), max(box[3], pz + 0.06))
        if not len(_conflicts(grown, cells_xz)):
            box = grown
    cleared = _clear(box, cells_xz, keep=pts[0] if pts else (x, z))
    if cleared is None:  # squeezed between cells: a small box where it is farthest from them
        gx, gz = np.meshgrid(np.linspace(box[0], box[2], 9), np.linspace(box[1], box[3], 9))
        cand = np.stack([gx.ravel(), gz.ravel()], 1)
        far = cand[np.argmax([np.min(np.hypot(*(cells_xz - c).T)) for c in cand])]
        cleared = (far[0] - 0.08, far[1] - 0.08, far[0] + 0.08, far[1] + 0.08)
    box = cleared
    x0, z0, x1, z1 = box
    name = f"{f.cls}_{key_seed('name', f.object_id) & 0xFFFFFFFF:08x}"
    return SceneObject(object_id=f.object_id, object_type=f.cls, name=name,
                       position=(float(x0 + x1) / 2, float(y0), float(z0 + z1) / 2),
                       size=(float(x1 - x0), float(sy), float(z1 - z0)), facing=facing,
                       colour=c.colour)


def _carve_basins(fixtures: list[SceneObject]) -> None:
    """A counter's box may not cover the sink basin set into it (its top would hide the basin)."""
    basins = [o for o in fixtures if o.object_type in ("SinkBasin", "BathtubBasin", "StoveBurner")]
    for o in fixtures:
        if o.object_type not in LARGE or o.object_type == "BathtubBasin":
            continue
        for b in basins:
            bx0, bz0, bx1, bz1 = footprint(b)
            x0, z0, x1, z1 = footprint(o)
            if b.object_type == "StoveBurner" or not (bx0 < x1 and x0 < bx1 and bz0 < z1 and z0 < bz1):
                continue
            half = max(bx1 - bx0, bz1 - bz0) / 2
            box = _clear((x0, z0, x1, z1), np.array([[(bx0 + bx1) / 2, (bz0 + bz1) / 2]]), clearance=half)
            if box is not None:
                o.position = ((box[0] + box[2]) / 2, o.position[1], (box[1] + box[3]) / 2)
                o.size = (box[2] - box[0], o.size[1], box[3] - box[1])


def _uncover(fixtures: list[SceneObject], items: list) -> None:
    """Keep the plans' targets out of the boxes of fixtures they are not in (a box drawn around an
    object hides it): a top's height comes down to an object on a lower shelf, otherwise the
    footprint gives way."""
    for o in fixtures:
        container = o.cls.receptacle and o.cls.holds == "inside"
        for x, y, z, source in items:
            if source == o.object_id:
                continue
            x0, y0, z0, x1, y1, z1 = o.box
            if not (x0 - 0.05 < x < x1 + 0.05 and z0 - 0.05 < z < z1 + 0.05 and y0 - 0.02 < y < y1 - 0.03):
                continue
            if o.cls.receptacle and not container and y >= 0.25 and y - y0 >= 0.4 * (y1 - y0):
                o.size = (o.size[0], y - y0, o.size[2])
                continue
            box = _clear((x0, z0, x1, z1), np.array([[x, z]]))
            if box is not None:
                bx0, bz0, bx1, bz1 = box
                o.position = ((bx0 + bx1) / 2, o.position[1], (bz0 + bz1) / 2)
                o.size = (bx1 - bx0, o.size[1], bz1 - bz0)


def _stand_on_counters(fixtures: list[SceneObject]) -> None:
    """An appliance's objectId height is its base, a counter's top comes from what rested on it:
    where the two disagree by a few centimetres the appliance would sink into the counter (whose
    top then hides what is put inside it), so it stands on the top under its centre."""
    tops = [(footprint(o), o.box[4]) for o in fixtures
            if o.object_type in LARGE and o.cls.receptacle and o.cls.holds == "top"]
    for o in fixtures:
        if o.object_type not in ON_COUNTER:
            continue
        x, y0, z = o.position
        under = [top for (x0, z0, x1, z1), top in tops
                 if x0 <= x <= x1 and z0 <= z <= z1 and abs(top - y0) <= MAX_SINK]
        if under:
            o.position = (x, max(under), z)


# Furniture whose rebuilt box may swallow the drawers and cabinets set into it.
HOSTS = ("CounterTop", "Dresser", "Desk", "SideTable", "TVStand", "Shelf")


def _mount_fronts(fixtures: list[SceneObject]) -> None:
    """A drawer or cabinet whose box lies mostly inside a counter's or a dresser's (the rebuilt
    boxes nest them, where THOR's counter has them in its front) is mounted in it: its support,
    so that it is drawn after the furniture, as its front; a faucet likewise on its basin."""
    def overlap(a, b) -> float:
        return float(np.prod([max(0.0, min(a[i + 3], b[i + 3]) - max(a[i], b[i])) for i in range(3)]))

    basins = [(b, object_id_xyz(b.object_id)) for b in fixtures if b.object_type == "SinkBasin"]
    basins = [(b, xyz[::2]) for b, xyz in basins if xyz is not None]
    for o in fixtures:  # a faucet stands at its basin: drawn after it, not under its rim
        xyz = object_id_xyz(o.object_id) if o.object_type == "Faucet" and o.support is None else None
        if xyz is None or not basins:
            continue
        near, bxz = min(basins, key=lambda t: math.dist(t[1], xyz[::2]))
        if math.dist(bxz, xyz[::2]) <= 0.6:
            o.support = near.object_id
    hosts = [o for o in fixtures if o.object_type in HOSTS]
    for o in fixtures:
        if o.object_type not in ("Drawer", "Cabinet") or o.support is not None:
            continue
        vol = float(np.prod(o.size))
        best = max(hosts, key=lambda h: overlap(o.box, h.box), default=None)
        if best is not None and vol > 0 and overlap(o.box, best.box) >= 0.5 * vol:
            o.support = best.object_id


def read_reachable(layouts_dir, scene_num: int) -> set[tuple[int, int]]:
    """ALFRED's reachable positions of a floor plan as grid cells (round(x / GRID), round(z / GRID)),
    from `<layouts_dir>/FloorPlan<n>-layout.npy` (ALFRED's gen/layouts: an (N, 2) array of x, z)."""
    path = Path(layouts_dir) / LAYOUT_FILE.format(n=int(scene_num))
    if not path.is_file():
        raise SceneError(f"{path}: no such file; expected ALFRED's layout of FloorPlan{scene_num} (ALFRED's "
                         "gen/layouts folder, config key 'data.alfred_layouts')")
    try:
        xz = np.load(path, allow_pickle=False)
    except (ValueError, OSError) as e:
        raise SceneError(f"{path}: not a NumPy array file ({e})") from None
    if xz.ndim != 2 or xz.shape[1] != 2 or not len(xz) or not np.isfinite(xz).all():
        raise SceneError(f"{path}: expected an (N, 2) array of finite reachable (x, z) positions, got shape "
                         f"{xz.shape}")
    return {(int(round(x / GRID)), int(round(z / GRID))) for x, z in xz}


def near_reachable(reachable: set) -> set:
    """Cells beside ALFRED's reachable positions that the experts also walk: each one's 8
    neighbours and the ring around their bounding box (THOR's positions stop a cell short of most
    walls). They are navigable where no rebuilt fixture stands."""
    out = {(i + di, j + dj) for i, j in reachable for di in (-1, 0, 1) for dj in (-1, 0, 1)}
    i0, i1 = min(i for i, _ in reachable) - 1, max(i for i, _ in reachable) + 1
    j0, j1 = min(j for _, j in reachable) - 1, max(j for _, j in reachable) + 1
    out |= {(i, j) for i in range(i0, i1 + 1) for j in (j0, j1)} | {(i, j) for i in (i0, i1) for j in range(j0, j1 + 1)}
    return out - set(reachable)


def _covered(fixtures: list[SceneObject], cells_xz: np.ndarray, clearance: float = CLEARANCE) -> np.ndarray:
    """Which cell positions a fixture stands on (its footprint within `clearance`, its bottom below
    the camera: something the agent would walk into)."""
    hit = np.zeros(len(cells_xz), bool)
    for o in fixtures:
        if o.box[1] >= CAMERA_HEIGHT:
            continue
        x0, z0, x1, z1 = footprint(o)
        dx = np.maximum(np.maximum(x0 - cells_xz[:, 0], cells_xz[:, 0] - x1), 0.0)
        dz = np.maximum(np.maximum(z0 - cells_xz[:, 1], cells_xz[:, 1] - z1), 0.0)
        hit |= dx * dx + dz * dz < clearance ** 2 if clearance > 0 else (dx == 0) & (dz == 0)
    return hit


def _blocks(free: np.ndarray, colour) -> list[tuple]:
    """Structure boxes over the True cells of `free` (scene grid indices): runs along x merged
    with equal runs in the next rows, so that a floor plan draws a few boxes, not hundreds."""
    runs = []  # [i0, i1, j0, j1]
    open_runs: dict = {}
    for j in range(free.shape[1]):
        row, now, i = free[:, j], {}, 0
        while i < len(row):
            if not row[i]:
                i += 1
                continue
            k = i
            while k + 1 < len(row) and row[k + 1]:
                k += 1
            run = open_runs.get((i, k))
            if run is None:
                run = [i, k, j, j]
                runs.append(run)
            run[3] = j
            now[(i, k)] = run
            i = k + 1
        open_runs = now
    return [((i0 - 0.5) * GRID + BLOCK_GAP, 0.0, (j0 - 0.5) * GRID + BLOCK_GAP, (i1 + 0.5) * GRID - BLOCK_GAP,
             BLOCK_HEIGHT, (j1 + 0.5) * GRID - BLOCK_GAP, tuple(colour)) for i0, i1, j0, j1 in runs]


def blocked_moves(scene: Scene) -> dict:
    """The moves the floor plan refuses (a navigable cell and a heading whose next cell is not
    navigable) and how many of them lead into a cell nothing visible covers: no fixture
    (`_covered`), no structure block, no wall (cells on the room's edge are in the wall)."""
    nav = scene.navigable
    nx, nz = nav.shape
    blocked, empty = 0, 0
    targets = []
    for i, j in np.argwhere(nav):
        for di, dj in ((0, 1), (1, 0), (0, -1), (-1, 0)):
            a, b = i + di, j + dj
            if 0 <= a < nx and 0 <= b < nz and nav[a, b]:
                continue
            blocked += 1
            if 0 < a < nx - 1 and 0 < b < nz - 1:
                targets.append((a, b))
    if targets:
        xz = np.array(targets, float) * GRID
        hit = _covered(scene.objects, xz)
        for x0, _, z0, x1, _, z1, _ in scene.structure:
            hit |= (xz[:, 0] >= x0) & (xz[:, 0] <= x1) & (xz[:, 1] >= z0) & (xz[:, 1] <= z1)
        empty = int((~hit).sum())
    return {"blocked": blocked, "empty_looking": empty}


def build_floor_plan(evidence: FloorPlanEvidence, reachable: set | None = None) -> Scene:
    """The Scene of one floor plan (fixtures only; pickupables come with each trajectory). With
    `reachable` (ALFRED's reachable cells, `read_reachable`) the navigable cells come from it, the
    training paths and the free cells beside it; without, from every trajectory's path."""
    n = evidence.scene_num
    evidence.resolve_sources()
    if reachable is None:
        kept, beside = evidence.cells, set()
    else:
        kept = set(reachable).union(*(evidence.walked.get(s, set()) for s in CARVING_SPLITS))
        beside = near_reachable(set(reachable)) - kept
    if not kept:
        raise SceneError(f"FloorPlan{n}: no reachable cells or trajectory poses to build it from")
    cells_alfred = np.array(sorted(kept), float) * GRID
    fixtures = [o for o in (fit_fixture(f, cells_alfred) for f in evidence.fixtures.values()) if o is not None]
    _carve_basins(fixtures)
    _uncover(fixtures, sorted(evidence.targets, key=lambda t: (t[:3], t[3] or "")))
    _stand_on_counters(fixtures)
    _mount_fronts(fixtures)
    ids = {o.object_id for o in fixtures}
    for o in fixtures:
        if o.object_type == "SinkBasin":  # ALFRED's `Sink|...|SinkBasin` stands in its Sink, where that is built
            sink = o.object_id.rsplit("|", 1)[0] if o.object_id.count("|") == 4 else None
            o.support = sink if sink in ids else None
    beside = sorted(beside)
    if beside:
        free = ~_covered(fixtures, np.array(beside, float) * GRID, BESIDE_CLEARANCE)
        kept = kept | {c for c, ok in zip(beside, free) if ok}
    cells = np.array(sorted(kept))
    # the walls pass through the cell centres one cell beyond the outermost navigable cell or fixture
    prints = [footprint(o) for o in fixtures]
    ox = min([int(cells[:, 0].min()) - 1] + [math.floor(p[0] / GRID) for p in prints])
    oz = min([int(cells[:, 1].min()) - 1] + [math.floor(p[1] / GRID) for p in prints])
    ex = max([int(cells[:, 0].max()) + 1] + [math.ceil(p[2] / GRID) for p in prints])
    ez = max([int(cells[:, 1].max()) + 1] + [math.ceil(p[3] / GRID) for p in prints])
    nav = np.zeros((ex - ox + 1, ez - oz + 1), bool)
    nav[cells[:, 0] - ox, cells[:, 1] - oz] = True
    for o in fixtures:
        o.position = (o.position[0] - ox * GRID, o.position[1], o.position[2] - oz * GRID)
    # a block on every inner cell the agent may not enter that no fixture covers, and that holds
    # no object a plan acts on low enough for the block to hide it
    inner = np.zeros_like(nav)
    inner[1:-1, 1:-1] = True
    grid_xz = np.argwhere(inner & ~nav)
    free = np.zeros_like(nav)
    if len(grid_xz):
        open_ = ~_covered(fixtures, grid_xz * GRID)
        free[grid_xz[open_, 0], grid_xz[open_, 1]] = True
    for x, y, z, _ in evidence.targets:
        if y < BLOCK_HEIGHT:
            i, j = int(round(x / GRID)) - ox, int(round(z / GRID)) - oz
            if 0 <= i < free.shape[0] and 0 <= j < free.shape[1]:
                free[i, j] = False
    appearance = scene_appearance(n)
    colour = tuple(int(0.55 * c) for c in appearance.wall_colour)
    start = min(map(tuple, cells.tolist()))
    return Scene(scene_num=n, room_kind=room_kind(n), random_seed=0, width=GRID * (ex - ox), depth=GRID * (ez - oz),
                 wall_height=WALL_HEIGHT, navigable=nav, objects=fixtures, appearance=appearance,
                 start_pose=AgentPose((start[0] - ox) * GRID, (start[1] - oz) * GRID, 0, 30),
                 structure=_blocks(free, colour), grid_origin=(ox, oz), slice_counts=dict(SLICE_COUNTS),
                 any_receptacle=True)


# ---------------------------------------------------------------------------------------------
# one trajectory's initial state


def _plan_ids(traj: dict) -> list[str]:
    ids = []
    for low in traj.get("plan", {}).get("low_actions", []):
        api = (low or {}).get("api_action") or {}
        ids += [api[k] for k in ("objectId", "receptacleObjectId") if isinstance(api.get(k), str)]
    return list(dict.fromkeys(ids))


def _receptacle_under(objs: list[SceneObject], x: float, y: float, z: float, skip: SceneObject) -> str | None:
    """The receptacle holding a point: inside its box (containers, basins) or resting on its
    surface, the nearest surface height winning; a movable receptacle (a cup, a bowl) first."""
    vol = skip.size[0] * skip.size[1] * skip.size[2]
    best, best_d = None, 0.3
    for r in objs:
        if r is skip or not r.cls.receptacle:
            continue
        x0, z0, x1, z1, sy, _ = surface(r)
        if not (x0 - 0.08 <= x <= x1 + 0.08 and z0 - 0.08 <= z <= z1 + 0.08):
            continue
        bx0, by0, bz0, bx1, by1, bz1 = r.box
        inside = r.cls.holds == "inside" and by0 - 0.05 <= y <= by1
        if r.cls.openable and r.cls.holds == "inside" and not inside and not r.cls.pickupable:
            continue  # on a drawer's or a fridge's top is not in it (closed, it would hide it)
        d = 0.0 if inside else (abs(y - sy) if y - sy >= -0.1 else math.inf)
        if r.cls.pickupable:
            # THOR's pivots put a spoon in a cup at the cup's own height: the larger one holds
            if y < by0 - 0.02 or (y <= by0 + 0.02 and r.size[0] * r.size[1] * r.size[2] <= vol):
                continue
            d = min(d, abs(y - by0)) - 0.05
        if d < best_d:
            best, best_d = r.object_id, d
    return best


def _open_what_the_plan_takes_from(scene: Scene, traj: dict) -> None:
    """A container the expert takes something from, or puts something in, before it ever opens
    it, or an object it closes before it ever opens it (THOR's laptops start open), was open at
    the start (ALFRED's scene record keeps no open states)."""
    by_id = {o.object_id: o for o in scene.objects}
    opened = set()
    for low in traj.get("plan", {}).get("low_actions", []):
        api = (low or {}).get("api_action") or {}
        action, oid = api.get("action"), api.get("objectId")
        if action in ("OpenObject", "CloseObject"):
            if action == "CloseObject" and oid not in opened and oid in by_id and by_id[oid].cls.openable:
                by_id[oid].is_open = True
            opened.add(oid)
            continue
        if action == "PickupObject":
            o = by_id.get(oid)
            container = by_id.get(o.parent) if o is not None and o.parent else None
        elif action == "PutObject":
            container = by_id.get(api.get("receptacleObjectId") or oid)
        else:
            continue
        if container is not None and container.cls.openable and container.object_id not in opened:
            container.is_open = True
            opened.add(container.object_id)


def initial_state(floor: Scene, traj: dict, where: str = "traj_data") -> tuple[Scene, AgentPose]:
    """One trajectory's initial Scene on its floor plan: `object_poses` (objectIds as the plan
    names them), `object_toggles`, `dirty_and_empty`; and its `init_action` pose."""
    sd = traj.get("scene") if isinstance(traj, dict) else None
    if not isinstance(sd, dict):
        raise SceneError(f"{where}: missing key 'scene'")
    if sd.get("scene_num") != floor.scene_num:
        raise SceneError(f"{where}.scene.scene_num: {sd.get('scene_num')!r}, but the floor plan is "
                         f"FloorPlan{floor.scene_num}")
    poses = sd.get("object_poses")
    if not isinstance(poses, list):
        raise SceneError(f"{where}.scene.object_poses: expected a list")
    ox, oz = floor.grid_origin[0] * GRID, floor.grid_origin[1] * GRID
    scene = floor.copy()
    named = defaultdict(list)  # class -> the plan's objectIds of that class (exact strings to reuse)
    for oid in _plan_ids(traj):
        parts = oid.split("|")
        if len(parts) == 4:
            named[parts[0]].append(oid)
    taken = {o.object_id for o in scene.objects}
    new = []
    for k, p in enumerate(poses):
        w = f"{where}.scene.object_poses[{k}]"
        try:
            name, pos = p["objectName"], p["position"]
            x, y, z = float(pos["x"]), float(pos["y"]), float(pos["z"])
        except (KeyError, TypeError, ValueError):
            raise SceneError(f"{w}: expected objectName and position {{x, y, z}}") from None
        cls = pose_class(name)
        c = cat.CATALOGUE.get(cls)
        if c is None or not c.pickupable:
            continue  # a class the simulator does not model (Footstool)
        oid = format_object_id(cls, x, y, z)
        for cand in named.get(cls, []):  # THOR's rounding of the id: take the plan's own string
            if max(abs(a - b) for a, b in zip(parse_object_id(cand, w)[1], (x, y, z))) <= 0.011:
                oid = cand
                break
        if oid in taken:
            continue  # ALFRED lists some objects twice at one place
        taken.add(oid)
        yaw = int(round(float((p.get("rotation") or {}).get("y", 0.0)) / 90)) % 4 * 90
        sx, sy, sz = c.size
        if yaw % 180 == 90:
            sx, sz = sz, sx
        # THOR 2.1's boxes have no lid: ALFRED's experts put into them without opening them
        new.append(SceneObject(object_id=oid, object_type=cls, name=name, position=(x - ox, y, z - oz),
                               size=(sx, sy, sz), facing=yaw, colour=c.colour, is_open=cls == "Box"))
    scene.objects = scene.objects + new
    for o in new:
        o.parent = _receptacle_under(scene.objects, *o.position, skip=o)
    # the plan's own word on where its targets start (a pickup's coordinateReceptacleObjectId)
    by_id = {o.object_id: o for o in scene.objects}
    placed = set()
    for entry in traj.get("plan", {}).get("high_pddl", []):
        pa = (entry or {}).get("planner_action") or {}
        src = _coordinate(pa.get("coordinateReceptacleObjectId"), where)
        target = by_id.get(pa.get("objectId", ""))
        if pa.get("action") != "PickupObject" or src is None or target is None or target.object_id in placed:
            continue  # only an object's first pickup says where it starts (a later one, where it was put)
        placed.add(target.object_id)
        cands = [r for r in scene.objects if r.object_type == src[0] and r is not target]
        if cands:  # by objectId position: a fitted box may have moved from it
            r = min(cands, key=lambda r: sum((a - b) ** 2 for a, b in zip(parse_object_id(r.object_id, where)[1],
                                                                          src[1])))
            target.parent = r.object_id
    for o in scene.objects:  # two bowls each "in" the other: the later link goes
        seen, r = {o.object_id}, o.parent
        while r is not None and r in by_id:
            if r in seen:
                o.parent = None
                break
            seen.add(r)
            r = by_id[r].parent
    _open_what_the_plan_takes_from(scene, traj)
    apply_toggles_and_dirt(scene, sd, f"{where}.scene")
    pose = _pose_of(sd.get("init_action") or {}, f"{where}.scene.init_action")
    return scene, AgentPose(pose.x - ox, pose.z - oz, pose.rotation, pose.horizon)


# ---------------------------------------------------------------------------------------------
# a root's floor plans, files


def iter_split_files(root, split: str) -> Iterator[Path]:
    """Every `<root>/<split>/<task>/<trial>/traj_data.json`, sorted."""
    folder = Path(root) / split
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such split folder (expected ALFRED's json_2.1.0 layout "
                                f"<root>/<split>/<task>/<trial>/{TRAJ_FILE})")
    yield from sorted(folder.glob(f"*/*/{TRAJ_FILE}"))


def read_traj(path: Path) -> dict:
    try:
        return json.loads(Path(path).read_text())
    except json.JSONDecodeError as e:
        raise SceneError(f"{path}: not valid JSON ({e})") from None


def collect_evidence(root, splits: Iterable[str], scene_nums: Iterable[int] | None = None,
                     progress=None) -> dict[int, FloorPlanEvidence]:
    """Each floor plan's evidence from the trajectories of `splits` that may build it (`splits_for`)."""
    wanted = set(scene_nums) if scene_nums is not None else None
    out: dict[int, FloorPlanEvidence] = {}
    for split in splits:
        for path in iter_split_files(root, split):
            named = scene_num_of_task(path.parent.parent.name)
            if wanted is not None and named is not None and named not in wanted:
                if progress is not None:
                    progress.update(1)
                continue  # its folder names another floor plan: not read
            traj = read_traj(path)
            num = (traj.get("scene") or {}).get("scene_num")
            if not isinstance(num, int):
                raise SceneError(f"{path}: scene.scene_num: expected an int, got {num!r}")
            if progress is not None:
                progress.update(1)
            if split not in splits_for(num) or (wanted is not None and num not in wanted):
                continue
            out.setdefault(num, FloorPlanEvidence(num)).add(traj, str(path), split)
    return out


def scene_to_json(scene: Scene) -> dict:
    """A Scene as plain JSON (the navigable grid as its cells)."""
    d = dataclasses.asdict(scene)
    d["navigable"] = {"shape": list(scene.navigable.shape), "cells": [list(c) for c in scene.navigable_cells()]}
    return {"format": FORMAT, "scene": d}


def scene_from_json(obj: dict, where: str = "scene file") -> Scene:
    """The Scene `scene_to_json` wrote."""
    if not isinstance(obj, dict) or obj.get("format") != FORMAT:
        raise SceneError(f"{where}: not a grounded scene file (expected format {FORMAT!r}, got "
                         f"{obj.get('format') if isinstance(obj, dict) else type(obj).__name__!r})")
    d = dict(obj["scene"])
    nav = np.zeros(tuple(d["navigable"]["shape"]), bool)
    for i, j in d["navigable"]["cells"]:
        nav[i, j] = True
    d["navigable"] = nav
    d["objects"] = [SceneObject(**{k: tuple(v) if isinstance(v, list) else v for k, v in o.items()})
                    for o in d["objects"]]
    d["appearance"] = Appearance(**{k: tuple(v) if isinstance(v, list) else v for k, v in d["appearance"].items()})
    d["start_pose"] = AgentPose(**d["start_pose"])
    d["structure"] = [tuple(tuple(v) if isinstance(v, list) else v for v in s) for s in d["structure"]]
    d["grid_origin"] = tuple(d["grid_origin"])
    return Scene(**d)


def scene_file(out_dir, scene_num: int) -> Path:
    return Path(out_dir) / f"FloorPlan{int(scene_num)}.json"


def load_floor_plan(out_dir, scene_num: int) -> Scene:
    path = scene_file(out_dir, scene_num)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no grounded scene for FloorPlan{scene_num} (build it with "
                                f"`python -m moca_jax.env alfred-scenes --root ALFRED_ROOT --out {out_dir}`)")
    return scene_from_json(json.loads(path.read_text()), str(path))


class FloorPlans:
    """Rebuilt floor plans by number: from a folder of FloorPlan<n>.json (read once each, when
    first asked for) or a {scene_num: Scene} mapping. `get(n)` never hands out a Scene to change:
    `initial_state` copies it."""

    def __init__(self, source):
        if isinstance(source, dict):
            self.folder, self._cache = None, {int(k): v for k, v in source.items()}
        else:
            self.folder, self._cache = Path(source), {}

    def get(self, scene_num) -> Scene:
        if not isinstance(scene_num, int):
            raise SceneError(f"scene.scene_num: expected an int, got {scene_num!r}")
        floor = self._cache.get(scene_num)
        if floor is None:
            if self.folder is None:
                raise SceneError(f"FloorPlan{scene_num}: not among the rebuilt floor plans given "
                                 f"({', '.join(map(str, sorted(self._cache))) or 'none'})")
            floor = self._cache[scene_num] = load_floor_plan(self.folder, scene_num)
        return floor

    def __repr__(self) -> str:
        return f"FloorPlans({str(self.folder) if self.folder else sorted(self._cache)})"


def scene_num_of_task(task_dir: str) -> int | None:
    """The floor plan a task folder names (ALFRED's `<type>-<object>-<mrecep>-<parent>-<scene_num>`)."""
    tail = str(task_dir).rsplit("-", 1)[-1]
    return int(tail) if tail.isdigit() else None


__all__ = ["FloorPlanEvidence", "FloorPlans", "scene_num_of_task", "blocked_moves", "near_reachable",
           "read_reachable", "build_floor_plan", "collect_evidence", "fit_fixture", "initial_state",
           "interaction_target", "iter_split_files", "load_floor_plan", "parse_object_id", "read_traj",
           "replay_poses", "scene_file", "scene_from_json", "scene_to_json", "splits_for", "AGENT_RADIUS"]
