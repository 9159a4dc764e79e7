"""The Scene data types: one room as plain data, whoever made it (a generator or a loader).

Conventions (THOR's): x to the east, z to the north, y up, metres. Yaw 0 faces +z, 90 faces
+x, 180 faces -z, 270 faces -x. The camera horizon is positive looking down. Agent positions
are multiples of GRID; a cell index (i, j) is the position (i * GRID, j * GRID).
"""

from __future__ import annotations

import copy
import hashlib
import math
from dataclasses import dataclass, field
from numbers import Real

import numpy as np

from moca_jax import alfred_spec
from moca_jax.env import objects as cat

GRID = 0.25  # ALFRED's grid size (m)
AGENT_RADIUS = 0.2  # a cell is navigable when the agent's disc of this radius is free
CAMERA_HEIGHT = 1.5  # camera height above the floor (m); THOR's is about 1.5-1.6
HORIZONS = tuple(range(-30, 61, 15))  # ALFRED's allowed camera horizons
ROTATIONS = (0, 90, 180, 270)

# Held-out scenes: ALFRED's valid_unseen floor plans. Their layouts are their own (a layout is
# a function of the scene number) and their floor/wall patterns are drawn from a set that seen
# scenes never use, so an unseen room looks new.
UNSEEN_SCENES: tuple[int, ...] = (10, 219, 308, 424)
ALL_SCENES: tuple[int, ...] = tuple(n for r in alfred_spec.ROOM_KINDS.values() for n in r)
SEEN_SCENES: tuple[int, ...] = tuple(n for n in ALL_SCENES if n not in UNSEEN_SCENES)


class SceneError(ValueError):
    """A scene description (or ALFRED `scene` dict) that cannot be built."""


def is_unseen(scene_num: int) -> bool:
    """True for the held-out scene numbers (never used for training)."""
    return int(scene_num) in UNSEEN_SCENES


def room_kind(scene_num: int) -> str:
    """ALFRED's room kind of a floor-plan number (1-30 kitchen, 201-230 living room, ...)."""
    for kind, numbers in alfred_spec.ROOM_KINDS.items():
        if int(scene_num) in numbers:
            return kind
    raise SceneError(f"scene number {scene_num!r} is not an ALFRED floor plan: expected 1-30, "
                     f"201-230, 301-330 or 401-430")


# ---------------------------------------------------------------------------------------------
# data


@dataclass(frozen=True)
class AgentPose:
    """The agent on the grid: position (m), yaw in {0, 90, 180, 270}, horizon in -30..60."""

    x: float
    z: float
    rotation: int
    horizon: int

    @property
    def cell(self) -> tuple[int, int]:
        return (int(round(self.x / GRID)), int(round(self.z / GRID)))

    def facing(self) -> tuple[int, int]:
        """Cell step (di, dj) of one MoveAhead."""
        return {0: (0, 1), 90: (1, 0), 180: (0, -1), 270: (-1, 0)}[self.rotation % 360]


def check_pose(x, z, rotation, horizon, where: str) -> AgentPose:
    """The pose on the grid (x and z snapped to it, the yaw modulo 360), or SceneError naming the
    field unless x and z are finite numbers and the angles ALFRED's (`check_pose_angles`): the
    one check of every pose the agent is put at (reset's init_action, teleport)."""
    for key, v in (("x", x), ("z", z)):
        if isinstance(v, bool) or not isinstance(v, Real) or not math.isfinite(v):
            raise SceneError(f"{where}.{key}: expected a finite number of metres, got {v!r}")
    rot, hor = check_pose_angles(rotation, horizon, where)
    return AgentPose(round(x / GRID) * GRID, round(z / GRID) * GRID, rot, hor)


def check_pose_angles(rotation, horizon, where: str) -> tuple[int, int]:
    """(yaw, horizon) as ints, the yaw taken modulo 360, or SceneError unless they are ALFRED's
    (0/90/180/270 and HORIZONS): the one check of every pose the agent is put at."""
    try:
        rot = int(round(float(rotation))) % 360
        hor = int(round(float(horizon)))
    except (TypeError, ValueError, OverflowError):  # None, text, nan, inf
        raise SceneError(f"{where}: rotation and horizon must be numbers, got {rotation!r} and "
                         f"{horizon!r}") from None
    if rot not in ROTATIONS:
        raise SceneError(f"{where}.rotation: expected 0/90/180/270, got {rotation!r}")
    if hor not in HORIZONS:
        raise SceneError(f"{where}.horizon: expected one of {HORIZONS}, got {horizon!r}")
    return rot, hor


@dataclass
class SceneObject:
    """One object: ALFRED identity, box geometry and state.

    `position` is the bottom centre (x, y, z) of the axis-aligned box and `size` its extent
    (x, y, z) in world axes (already rotated). `facing` is the yaw its front faces (doors,
    handles, screens). `parent` is the objectId of the receptacle it is in or on (THOR's
    parentReceptacles[0]); `support` is what a fixture stands on without being its content
    (a Microwave on a CounterTop, a Faucet on a Sink). `colour` is the scene's jittered colour.
    """

    object_id: str
    object_type: str
    name: str  # THOR's objectName, e.g. Apple_1a2b3c4d (object_poses key)
    position: tuple[float, float, float]
    size: tuple[float, float, float]
    facing: int = 0
    parent: str | None = None
    support: str | None = None
    is_open: bool = False
    is_toggled: bool = False
    is_sliced: bool = False
    is_dirty: bool = False
    colour: tuple[int, int, int] = (128, 128, 128)

    @property
    def cls(self) -> cat.ObjectClass:
        return cat.CATALOGUE[self.object_type]

    @property
    def box(self) -> tuple[float, float, float, float, float, float]:
        """(x0, y0, z0, x1, y1, z1)."""
        x, y, z = self.position
        sx, sy, sz = self.size
        return (x - sx / 2, y, z - sz / 2, x + sx / 2, y + sy, z + sz / 2)

    @property
    def centre(self) -> tuple[float, float, float]:
        x, y, z = self.position
        return (x, y + self.size[1] / 2, z)


@dataclass
class Appearance:
    """How the room looks: floor/wall colours and procedural patterns, and the light."""

    floor_colour: tuple[int, int, int]
    floor_colour2: tuple[int, int, int]
    floor_pattern: str
    floor_scale: float  # pattern period (m)
    wall_colour: tuple[int, int, int]
    wall_colour2: tuple[int, int, int]
    wall_pattern: str
    wall_scale: float
    ceiling_colour: tuple[int, int, int]
    light_dir: tuple[float, float, float]  # unit vector towards the light
    ambient: float  # 0..1
    light_tint: tuple[float, float, float]  # per-channel multiplier


@dataclass
class Scene:
    """A room: extent, navigable grid, structure, objects, appearance.

    `navigable[i, j]` is True when the agent may stand at (i * GRID, j * GRID). `structure`
    holds unnamed boxes that block and render but are not objects (instance id 0), as
    `(x0, y0, z0, x1, y1, z1, (r, g, b))`.

    Three fields only the ALFRED-grounded scenes set (scene/grounded.py); their defaults are the
    procedural world's rules. `grid_origin` is the ALFRED grid cell (x/0.25, z/0.25) of this
    scene's cell (0, 0): ALFRED's coordinates may be negative, a Scene's start at 0, so planner
    locations (`loc|x|z|...`) are shifted by it. `slice_counts` overrides a class's number of
    pieces (THOR cuts a Bread into up to 9, the catalogue into 3). `any_receptacle` is THOR's
    PutObject with forceAction: any pickupable goes in any receptacle, instead of the catalogue's
    `receptacles` lists, and no receptacle has a capacity (`room`).
    """

    scene_num: int
    room_kind: str
    random_seed: int
    width: float  # x extent (m), room spans [0, width] x [0, depth]
    depth: float
    wall_height: float
    navigable: np.ndarray  # bool (nx, nz)
    objects: list[SceneObject]
    appearance: Appearance
    start_pose: AgentPose
    structure: list[tuple] = field(default_factory=list)
    dirty_and_empty: bool = False
    grid_origin: tuple[int, int] = (0, 0)
    slice_counts: dict[str, int] = field(default_factory=dict)
    any_receptacle: bool = False

    @property
    def unseen(self) -> bool:
        return is_unseen(self.scene_num)

    @property
    def floor_plan(self) -> str:
        return f"FloorPlan{self.scene_num}"

    def room(self, recep: SceneObject, n_contents: int) -> float:
        """How many more objects `recep` takes while it holds `n_contents`: the catalogue's
        capacity (`ObjectClass.room`: a Pan 2, a Mug 1, inf for most) in the procedural scenes,
        no limit (inf) in scenes with THOR's rules (`any_receptacle`). The one capacity rule of
        a kind of scene: PutObject, SliceObject, the expert and the task sampler all ask here."""
        return math.inf if self.any_receptacle else recep.cls.room(n_contents)

    def object(self, object_id: str) -> SceneObject:
        for o in self.objects:
            if o.object_id == object_id:
                return o
        raise KeyError(f"scene {self.scene_num}: no object {object_id!r}")

    def navigable_cells(self) -> list[tuple[int, int]]:
        return [tuple(int(v) for v in c) for c in np.argwhere(self.navigable)]

    def copy(self) -> "Scene":
        return copy.deepcopy(self)


# ---------------------------------------------------------------------------------------------
# ids and seeds


def key_seed(*key) -> int:
    """A 64-bit seed of any key (names, layouts, colours: stable across runs and machines)."""
    return int.from_bytes(hashlib.sha256(repr(key).encode()).digest()[:8], "little")


def format_object_id(object_type: str, x: float, y: float, z: float) -> str:
    """ALFRED's objectId `Type|+00.00|+00.00|+00.00` (two decimals, signed, zero-padded)."""
    return f"{object_type}|{x:+06.2f}|{y:+06.2f}|{z:+06.2f}"


def object_id_xyz(object_id: str) -> tuple[float, float, float] | None:
    """The (x, y, z) a THOR objectId carries (`Class|x|y|z...`: where THOR had the object), or None."""
    parts = object_id.split("|") if isinstance(object_id, str) else []
    try:
        return tuple(float(v) for v in parts[1:4]) if len(parts) >= 4 else None
    except ValueError:
        return None


def sliced_object_id(parent_id: str, slice_class: str, k: int) -> str:
    """`Apple|x|y|z|AppleSliced_0`, as THOR names the pieces of a sliced object."""
    return f"{parent_id}|{slice_class}_{k}"
