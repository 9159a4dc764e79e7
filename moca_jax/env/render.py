"""Egocentric perspective renderer: RGB and per-pixel instance ids from one painter's pass.

Objects are drawn from simple primitives (box faces, convex hulls of cylinders and cones,
ellipses for round things) with OpenCV's convex-polygon fills, far to near. The order comes
from a per-frame topological sort of the visible objects by separating axis (an object below
another, or on the far side of it along x or z, is drawn first; a container's interior before
its contents before its outside), so that things on and in receptacles, under counters and in
open fridges come out right without a per-pixel depth buffer. The same fills write the
instance ids, so the segmentation matches the picture exactly.

Closed containers hide their contents by construction: contents of a closed container are
never drawn. Appearance (room colours and patterns, light direction, tint, object colours)
comes from the Scene; the renderer adds shading, lamp light and state cues (a running
microwave glows, an open fridge shows its shelves, a dirty mug has a brown stain).
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np

from moca_jax.env import objects as cat
from moca_jax.env.scene import CAMERA_HEIGHT, Scene, SceneObject

NEAR = 0.08  # near clipping plane (m)
FAR = 30.0
DEFAULT_FOV = 90.0  # THOR's default field of view (degrees)


def _shade(colour, normal, appearance, light: float) -> np.ndarray:
    """Flat Lambert shading of a face, tinted by the scene's light."""
    a = appearance.ambient
    if normal is None:
        k = a + (1 - a) * 0.6
    else:
        n = np.asarray(normal, np.float64)
        k = a + (1 - a) * max(0.0, float(np.dot(n, appearance.light_dir)))
        if n[1] > 0.5:
            k = max(k, a + (1 - a) * 0.75)  # tops catch the ceiling light
    c = np.asarray(colour, np.float64) * k * light * np.asarray(appearance.light_tint)
    return np.clip(c, 0, 255)


class _Parts:
    """The primitives of one render node, in world coordinates, with their shaded colours.

    Items are ('poly', verts, normal|None, colour, layer), ('hull', pts, colour, cap, capc,
    layer) and ('ell', centre, radii, colour, highlight, layer). Within a node, layer-0 items
    are drawn far to near (painter's order of a composite such as a table or a sofa), then the
    layer-1 decals (handles, screens, stains) in the order they were made. `compile` packs the
    items into arrays so that a frame transforms each node with one matrix product.
    """

    __slots__ = ("items", "iid", "box", "sortable", "V", "kinds", "ranges", "normals", "v0",
                 "two_sided", "colours", "caps", "extra", "layers", "centroids", "compiled", "starts")

    def __init__(self, iid: int, box, sortable: bool = True):
        self.items: list[tuple] = []
        self.iid = iid
        self.box = box  # (x0, y0, z0, x1, y1, z1) for ordering and culling
        self.sortable = sortable
        self.compiled = False

    def compile(self) -> "_Parts":
        verts, kinds, ranges, normals, v0, two, colours, caps, extra, layers, cents = ([] for _ in range(11))
        n = 0
        for it in self.items:
            kind = it[0]
            if kind == "poly":
                _, v, nrm, col, layer = it
                verts.append(v)
                ranges.append((n, n + len(v)))
                n += len(v)
                normals.append(nrm if nrm is not None else np.zeros(3))
                v0.append(v[0])
                two.append(nrm is None)
                caps.append(None)
                extra.append(None)
                cents.append(v.mean(0))
            elif kind == "hull":
                _, pts, col, cap, capc, layer = it
                verts.append(pts)
                ranges.append((n, n + len(pts)))
                n += len(pts)
                if cap is not None:
                    verts.append(cap)
                    caps.append((n, n + len(cap), capc, float(cap[0, 1])))
                    n += len(cap)
                else:
                    caps.append(None)
                normals.append(np.zeros(3))
                v0.append(pts[0])
                two.append(True)
                extra.append(None)
                cents.append(pts.mean(0))
            else:
                _, centre, radii, col, hi, layer = it
                verts.append(centre[None])
                ranges.append((n, n + 1))
                n += 1
                normals.append(np.zeros(3))
                v0.append(centre)
                two.append(True)
                caps.append(None)
                extra.append((radii, hi))
                cents.append(centre)
            kinds.append(kind)
            colours.append(col)
            layers.append(layer)
        self.V = np.concatenate(verts) if verts else np.zeros((0, 3))
        self.kinds, self.ranges, self.caps, self.extra = kinds, ranges, caps, extra
        self.starts = np.array([r[0] for r in ranges] or [0], np.int64)
        self.normals = np.array(normals).reshape(-1, 3)
        self.v0 = np.array(v0).reshape(-1, 3)
        self.two_sided = np.array(two, bool)
        self.colours = colours
        self.layers = np.array(layers, np.int32)
        self.centroids = np.array(cents).reshape(-1, 3)
        self.compiled = True
        self.items = []
        return self


_FACES = {  # name: (normal, corner index order on the unit cube (x, y, z) in {0, 1})
    "px": ((1, 0, 0), ((1, 0, 0), (1, 1, 0), (1, 1, 1), (1, 0, 1))),
    "nx": ((-1, 0, 0), ((0, 0, 0), (0, 0, 1), (0, 1, 1), (0, 1, 0))),
    "py": ((0, 1, 0), ((0, 1, 0), (0, 1, 1), (1, 1, 1), (1, 1, 0))),
    "ny": ((0, -1, 0), ((0, 0, 0), (1, 0, 0), (1, 0, 1), (0, 0, 1))),
    "pz": ((0, 0, 1), ((0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1))),
    "nz": ((0, 0, -1), ((0, 0, 0), (0, 1, 0), (1, 1, 0), (1, 0, 0))),
}
_FRONT = {0: "pz", 90: "px", 180: "nz", 270: "nx"}
_OPPOSITE = {"px": "nx", "nx": "px", "py": "ny", "ny": "py", "pz": "nz", "nz": "pz"}


class _Builder:
    """Turns objects into _Parts (cached per object state)."""

    def __init__(self, appearance):
        self.ap = appearance
        self.light = 1.0

    def col(self, colour, normal=None):
        return tuple(float(c) for c in _shade(colour, normal, self.ap, self.light))

    def box(self, p: _Parts, b, colour, skip=(), inward=False, only=None, layer=0):
        x0, y0, z0, x1, y1, z1 = b
        lo, hi = (x0, y0, z0), (x1, y1, z1)
        for name, (n, corners) in _FACES.items():
            if name in skip or (only is not None and name not in only):
                continue
            v = np.array([[hi[a] if c[a] else lo[a] for a in range(3)] for c in corners], np.float64)
            nn = np.array(n, np.float64) * (-1 if inward else 1)
            p.items.append(("poly", v, nn, self.col(colour, nn), layer))

    def quad(self, p: _Parts, verts, colour, normal=None, two_sided=False, layer=1):
        v = np.asarray(verts, np.float64)
        n = None if two_sided or normal is None else np.asarray(normal, np.float64)
        p.items.append(("poly", v, n, self.col(colour, normal), layer))

    def front_quad(self, p: _Parts, b, facing, u0, u1, h0, h1, colour, out=0.004):
        """A rectangle on the front face of box b: u along the face (0..1 left to right as seen
        from the front), h in metres above the box bottom."""
        x0, y0, z0, x1, y1, z1 = b
        f = facing % 360
        if f == 0:
            z = z1 + out
            a, c = x0 + u0 * (x1 - x0), x0 + u1 * (x1 - x0)
            v = [(a, y0 + h0, z), (c, y0 + h0, z), (c, y0 + h1, z), (a, y0 + h1, z)]
            n = (0, 0, 1)
        elif f == 180:
            z = z0 - out
            a, c = x1 - u0 * (x1 - x0), x1 - u1 * (x1 - x0)
            v = [(a, y0 + h0, z), (c, y0 + h0, z), (c, y0 + h1, z), (a, y0 + h1, z)]
            n = (0, 0, -1)
        elif f == 90:
            x = x1 + out
            a, c = z1 - u0 * (z1 - z0), z1 - u1 * (z1 - z0)
            v = [(x, y0 + h0, a), (x, y0 + h0, c), (x, y0 + h1, c), (x, y0 + h1, a)]
            n = (1, 0, 0)
        else:
            x = x0 - out
            a, c = z0 + u0 * (z1 - z0), z0 + u1 * (z1 - z0)
            v = [(x, y0 + h0, a), (x, y0 + h0, c), (x, y0 + h1, c), (x, y0 + h1, a)]
            n = (-1, 0, 0)
        self.quad(p, v, colour, n, layer=1)

    def cyl(self, p: _Parts, cx, y0, cz, h, r0, r1, colour, cap=None, n=10, rx=None, rz=None, layer=0):
        """A (truncated) cylinder/cone as a convex hull, with an optional top cap colour."""
        t = np.linspace(0, 2 * math.pi, n, endpoint=False)
        sx0, sz0 = (rx or r0), (rz or r0)
        kx, kz = (sx0 / r0 if r0 else 1), (sz0 / r0 if r0 else 1)
        bot = np.stack([cx + r0 * kx * np.cos(t), np.full(n, y0), cz + r0 * kz * np.sin(t)], 1)
        top = np.stack([cx + r1 * kx * np.cos(t), np.full(n, y0 + h), cz + r1 * kz * np.sin(t)], 1)
        capc = self.col(cap, (0, 1, 0)) if cap is not None else None
        p.items.append(("hull", np.concatenate([bot, top]), self.col(colour, (0.6, 0.3, 0.6)),
                        top if cap is not None else None, capc, layer))

    def ellipsoid(self, p: _Parts, centre, radii, colour, layer=0):
        c = np.asarray(colour, np.float64)
        p.items.append(("ell", np.asarray(centre, np.float64), np.asarray(radii, np.float64),
                        self.col(c * 0.82, (0, 0, 0)), self.col(np.minimum(c * 1.25 + 25, 255), (0, 1, 0)), layer))


def _split(b, facing, frac):
    """Split box b at `frac` of its depth from the front: (front part, back part)."""
    x0, y0, z0, x1, y1, z1 = b
    f = facing % 360
    if f == 0:
        m = z1 - frac * (z1 - z0)
        return (x0, y0, m, x1, y1, z1), (x0, y0, z0, x1, y1, m)
    if f == 180:
        m = z0 + frac * (z1 - z0)
        return (x0, y0, z0, x1, y1, m), (x0, y0, m, x1, y1, z1)
    if f == 90:
        m = x1 - frac * (x1 - x0)
        return (m, y0, z0, x1, y1, z1), (x0, y0, z0, m, y1, z1)
    m = x0 + frac * (x1 - x0)
    return (x0, y0, z0, m, y1, z1), (m, y0, z0, x1, y1, z1)


def _side_strips(b, facing, w):
    """The two side strips (left, right as seen from the front) of width w of a box footprint."""
    x0, y0, z0, x1, y1, z1 = b
    if facing % 180 == 0:
        return (x0, y0, z0, x0 + w, y1, z1), (x1 - w, y0, z0, x1, y1, z1)
    return (x0, y0, z0, x1, y1, z0 + w), (x0, y0, z1 - w, x1, y1, z1)


def _dark(c, k=0.55):
    return tuple(int(v * k) for v in c)


def _light(c, k=1.25):
    return tuple(min(255, int(v * k + 20)) for v in c)


class Renderer:
    """Renders a World from its agent's camera: `render(world) -> (rgb, instances)`."""

    def __init__(self, scene: Scene, frame_size: int = 300, fov: float = DEFAULT_FOV):
        if frame_size <= 0:
            raise ValueError(f"frame_size must be positive, got {frame_size}")
        self.scene = scene
        self.S = int(frame_size)
        self.fov = float(fov)
        self.f = (self.S / 2) / math.tan(math.radians(self.fov) / 2)
        self.c = (self.S - 1) / 2
        self.b = _Builder(scene.appearance)
        self._cache: dict = {}
        self._room_light = None
        self._room: _Parts | None = None
        self._lines = None
        self._room_fill = (0, 0, 0)
        self._nodes_key = None
        self._nodes = None
        self._bg = None
        self._bg_light = None
        self._cameras: dict = {}

    # -- camera -----------------------------------------------------------------------------------
    def camera(self, pose):
        """(camera position, rotation with rows right/up/forward) of an agent pose."""
        R = self._cameras.get((pose.rotation, pose.horizon))
        if R is None:
            R = self._rotation(pose.rotation, pose.horizon)
            self._cameras[(pose.rotation, pose.horizon)] = R
        return np.array([pose.x, CAMERA_HEIGHT, pose.z]), R

    @staticmethod
    def _rotation(rotation, horizon):
        th, h = math.radians(rotation), math.radians(horizon)
        fwd = np.array([math.sin(th) * math.cos(h), -math.sin(h), math.cos(th) * math.cos(h)])
        right = np.array([math.cos(th), 0.0, -math.sin(th)])
        up = np.cross(fwd, right)
        return np.stack([right, up, fwd])

    # -- room -------------------------------------------------------------------------------------
    def _build_room(self, light: float):
        s, ap, b = self.scene, self.scene.appearance, self.b
        W, D, H = s.width, s.depth, s.wall_height
        p = _Parts(0, (0, 0, 0, W, H, D), sortable=False)
        b.quad(p, [(0, 0, 0), (W, 0, 0), (W, 0, D), (0, 0, D)], ap.floor_colour, (0, 1, 0))
        b.quad(p, [(0, H, 0), (0, H, D), (W, H, D), (W, H, 0)], ap.ceiling_colour, (0, -1, 0))
        walls = [([(0, 0, 0), (0, H, 0), (W, H, 0), (W, 0, 0)], (0, 0, 1)),
                 ([(W, 0, 0), (W, H, 0), (W, H, D), (W, 0, D)], (-1, 0, 0)),
                 ([(W, 0, D), (W, H, D), (0, H, D), (0, 0, D)], (0, 0, -1)),
                 ([(0, 0, D), (0, H, D), (0, H, 0), (0, 0, 0)], (1, 0, 0))]
        for v, n in walls:
            b.quad(p, v, ap.wall_colour, n)
        # floor patterns: checker tiles are quads, the rest are lines
        lines = []
        sc = ap.floor_scale
        if ap.floor_pattern == "checker":
            sc = max(sc, 0.5)  # every tile is a polygon: keep their number (and the cost) bounded
            for i in range(int(math.ceil(W / sc))):
                for j in range(int(math.ceil(D / sc))):
                    if (i + j) % 2:
                        x0, z0 = i * sc, j * sc
                        x1, z1 = min(W, x0 + sc), min(D, z0 + sc)
                        b.quad(p, [(x0, 0.001, z0), (x1, 0.001, z0), (x1, 0.001, z1), (x0, 0.001, z1)],
                               ap.floor_colour2, (0, 1, 0))
        elif ap.floor_pattern in ("planks", "tiles"):
            for x in np.arange(sc, W, sc):
                lines.append(((x, 0.002, 0), (x, 0.002, D), ap.floor_colour2, 2))
            if ap.floor_pattern == "tiles":
                for z in np.arange(sc, D, sc):
                    lines.append(((0, 0.002, z), (W, 0.002, z), ap.floor_colour2, 2))
            else:
                for k, x in enumerate(np.arange(0, W, sc)):
                    for z in np.arange((k % 3) * sc, D, 3 * sc)[1:]:
                        lines.append(((x, 0.002, z), (min(W, x + sc), 0.002, z), ap.floor_colour2, 1))
        elif ap.floor_pattern == "diagonal":
            for t in np.arange(-D, W, sc):
                a = (max(t, 0.0), 0.002, max(-t, 0.0))
                e = min(W - t, D)
                lines.append((a, (t + e, 0.002, e), ap.floor_colour2, 2))
        ws = ap.wall_scale
        wall_lines = []
        if ap.wall_pattern in ("stripes", "grid", "panels"):
            for (a, bb) in (((0, 0.003), (W, 0.003)), ((W - 0.003, 0), (W - 0.003, D)),
                            ((0, D - 0.003), (W, D - 0.003)), ((0.003, 0), (0.003, D))):
                L = math.hypot(bb[0] - a[0], bb[1] - a[1])
                step = ws if ap.wall_pattern != "panels" else 3 * ws
                for t in np.arange(step, L, step):
                    x = a[0] + (bb[0] - a[0]) * t / L
                    z = a[1] + (bb[1] - a[1]) * t / L
                    y0 = 0.0 if ap.wall_pattern != "panels" else 0.0
                    y1 = H if ap.wall_pattern != "panels" else 0.9
                    wall_lines.append(((x, y0, z), (x, y1, z), ap.wall_colour2, 2))
                if ap.wall_pattern in ("grid", "panels"):
                    for y in ((0.9,) if ap.wall_pattern == "panels" else np.arange(ws, H, ws)):
                        wall_lines.append(((a[0], y, a[1]), (bb[0], y, bb[1]), ap.wall_colour2, 2))
        # skirting boards make the wall-floor edge readable
        for (a, bb) in (((0, 0.004), (W, 0.004)), ((W - 0.004, 0), (W - 0.004, D)),
                        ((0, D - 0.004), (W, D - 0.004)), ((0.004, 0), (0.004, D))):
            wall_lines.append(((a[0], 0.05, a[1]), (bb[0], 0.05, bb[1]), _dark(ap.wall_colour, 0.6), 3))
        allr = lines + wall_lines
        self._lines = (np.array([[l[0], l[1]] for l in allr], np.float64).reshape(-1, 2, 3),
                       [b.col(l[2], (0, 1, 0)) for l in allr], np.array([l[3] for l in allr], np.int32))
        self._room_fill = b.col(ap.wall_colour, None)
        self._room = p.compile()

    # -- objects ----------------------------------------------------------------------------------
    def _key(self, o: SceneObject, extra=()):
        return (o.object_id, o.position, o.size, o.facing, o.is_open, o.is_toggled, o.is_dirty,
                o.colour, self.b.light) + tuple(extra)

    def _parts(self, o: SceneObject, iid: int, world) -> list[_Parts]:
        """Render nodes for one object: [node] or [interior, exterior] for open containers."""
        key = self._key(o, (iid,))
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        nodes = [p.compile() for p in self._make_parts(o, iid, world)]
        if len(self._cache) > 4000:
            self._cache.clear()
        self._cache[key] = nodes
        return nodes

    def _make_parts(self, o: SceneObject, iid: int, world) -> list[_Parts]:
        b = self.b
        c = o.cls
        t = o.object_type
        box = o.box
        x0, y0, z0, x1, y1, z1 = box
        cx, cz = (x0 + x1) / 2, (z0 + z1) / 2
        sx, sy, sz = o.size
        col = o.colour
        f = o.facing % 360
        p = _Parts(iid, box)
        front = _FRONT[f]

        if c.container and o.is_open and t not in ("Box", "Drawer"):
            # open fridge / cabinet / microwave / safe: hollow shell, contents, then outside + door
            inner = _Parts(iid, box)
            w = 0.03
            b.box(inner, (x0 + w, y0 + w, z0 + w, x1 - w, y1 - w, z1 - w), _dark(col, 0.8), skip=(front,), inward=True)
            if t == "Fridge":
                for yy in (0.45, 0.75):
                    y = y0 + yy * sy
                    fb, _ = _split((x0 + w, y - 0.01, z0 + w, x1 - w, y, z1 - w), f, 1.0)
                    b.box(inner, fb, _light(col, 1.0), only=("py",))
            outer = _Parts(iid, box)
            b.box(outer, box, col, skip=(front,))
            # door, swung open by 90 degrees at the left hinge
            dw = sx if f in (0, 180) else sz
            if f == 0:
                hinge = (x0, z1)
                v = [(hinge[0], y0, hinge[1]), (hinge[0], y0, hinge[1] + dw), (hinge[0], y1, hinge[1] + dw), (hinge[0], y1, hinge[1])]
            elif f == 180:
                hinge = (x1, z0)
                v = [(hinge[0], y0, hinge[1]), (hinge[0], y0, hinge[1] - dw), (hinge[0], y1, hinge[1] - dw), (hinge[0], y1, hinge[1])]
            elif f == 90:
                hinge = (x1, z1)
                v = [(hinge[0], y0, hinge[1]), (hinge[0] + dw, y0, hinge[1]), (hinge[0] + dw, y1, hinge[1]), (hinge[0], y1, hinge[1])]
            else:
                hinge = (x0, z0)
                v = [(hinge[0], y0, hinge[1]), (hinge[0] - dw, y0, hinge[1]), (hinge[0] - dw, y1, hinge[1]), (hinge[0], y1, hinge[1])]
            b.quad(outer, v, _dark(col, 0.9) if t != "Microwave" else (40, 40, 45), two_sided=True, layer=0)
            return [inner, outer]

        if t in ("Cabinet", "Safe", "Microwave", "Fridge") or (t == "Drawer" and not o.is_open):
            if t == "Drawer" and o.support is not None:
                # a closed drawer in a dresser/desk: only its front panel shows
                b.front_quad(p, box, f, 0.02, 0.98, 0.02, sy - 0.02, col, out=0.012)
                b.front_quad(p, box, f, 0.4, 0.6, sy * 0.45, sy * 0.6, (60, 50, 40), out=0.016)
                return [p]
            b.box(p, box, col)
            if t == "Fridge":
                b.front_quad(p, box, f, 0.02, 0.98, 1.12, sy - 0.02, _light(col, 1.05))
                b.front_quad(p, box, f, 0.02, 0.98, 0.02, 1.08, _light(col, 1.05))
                b.front_quad(p, box, f, 0.86, 0.92, 0.7, 1.0, (90, 90, 95), out=0.01)
                b.front_quad(p, box, f, 0.86, 0.92, 1.2, 1.45, (90, 90, 95), out=0.01)
            elif t == "Microwave":
                glow = (255, 200, 90) if o.is_toggled else (25, 30, 35)
                b.front_quad(p, box, f, 0.06, 0.68, 0.05, sy - 0.05, glow)
                b.front_quad(p, box, f, 0.74, 0.94, 0.08, sy - 0.08, (90, 95, 100))
            elif t == "Safe":
                b.front_quad(p, box, f, 0.08, 0.92, 0.05, sy - 0.05, _dark(col, 0.8))
                b.front_quad(p, box, f, 0.45, 0.6, sy * 0.45, sy * 0.6, (200, 200, 200), out=0.01)
            else:
                b.front_quad(p, box, f, 0.06, 0.94, 0.04, sy - 0.04, _light(col, 1.08))
                b.front_quad(p, box, f, 0.78, 0.86, sy * 0.6, sy * 0.85, (70, 65, 60), out=0.01)
            return [p]
        if t in ("Drawer", "Box") and (o.is_open or t == "Box"):
            if o.is_open:  # open-topped: floor and walls inside, then the contents, then outside
                inner = _Parts(iid, box)
                w = 0.015
                b.box(inner, (x0 + w, y0 + w, z0 + w, x1 - w, y1, z1 - w), _dark(col, 0.75), skip=("py",), inward=True)
                outer = _Parts(iid, box)
                b.box(outer, box, col, skip=("py",))
                b.box(outer, box, _dark(col, 0.9), only=())
                if t == "Drawer":
                    b.front_quad(outer, box, f, 0.4, 0.6, sy * 0.45, sy * 0.6, (60, 50, 40), out=0.004)
                return [inner, outer]
            b.box(p, box, col)
            b.quad(p, [(cx - 0.02, y1 + 0.002, z0), (cx + 0.02, y1 + 0.002, z0), (cx + 0.02, y1 + 0.002, z1),
                       (cx - 0.02, y1 + 0.002, z1)], (210, 190, 140), (0, 1, 0))
            return [p]
        if t == "CounterTop":
            b.box(p, box, col)
            return [p]
        if t == "Sink":
            b.box(p, box, col)
            return [p]
        if t in ("SinkBasin", "BathtubBasin"):
            y = y1 + 0.003
            b.quad(p, [(x0, y, z0), (x0, y, z1), (x1, y, z1), (x1, y, z0)], _dark(col, 0.85), (0, 1, 0))
            m = 0.04
            b.quad(p, [(x0 + m, y + 0.001, z0 + m), (x0 + m, y + 0.001, z1 - m), (x1 - m, y + 0.001, z1 - m),
                       (x1 - m, y + 0.001, z0 + m)], _dark(col, 0.65), (0, 1, 0))
            return [p]
        if t == "Faucet":
            b.box(p, (cx - 0.02, y0, cz - 0.02, cx + 0.02, y1, cz + 0.02), col)
            dx, dz = {0: (0, 0.12), 180: (0, -0.12), 90: (0.12, 0), 270: (-0.12, 0)}[f]
            b.box(p, (min(cx, cx + dx) - 0.02, y1 - 0.04, min(cz, cz + dz) - 0.02,
                      max(cx, cx + dx) + 0.02, y1, max(cz, cz + dz) + 0.02), col)
            if o.is_toggled:  # running water
                b.box(p, (cx + dx - 0.01, y0 - 0.12, cz + dz - 0.01, cx + dx + 0.01, y1 - 0.04, cz + dz + 0.01),
                      (150, 190, 240))
            return [p]
        if t in ("DiningTable", "SideTable", "CoffeeTable", "Desk"):
            th = 0.05
            b.box(p, (x0, y1 - th, z0, x1, y1, z1), col)
            lw = 0.05
            for (a, bb) in ((x0, z0), (x1 - lw, z0), (x0, z1 - lw), (x1 - lw, z1 - lw)):
                b.box(p, (a, y0, bb, a + lw, y1 - th, bb + lw), _dark(col, 0.8))
            if t in ("Desk", "SideTable"):
                _, back = _split((x0, y0 + 0.3, z0, x1, y1 - th, z1), f, 0.9)
                b.box(p, back, _dark(col, 0.85))
            return [p]
        if t == "Shelf":
            w = 0.03
            _, back = _split(box, f, 1 - w / max(sz if f in (0, 180) else sx, 1e-3))
            b.box(p, back, _dark(col, 0.8))
            left, right = _side_strips(box, f, w)
            b.box(p, left, col)
            b.box(p, right, col)
            for k in range(4):
                y = y0 + k * (sy - w) / 3
                b.box(p, (x0, y, z0, x1, y + w, z1), _light(col, 1.05))
            return [p]
        if t in ("Sofa", "ArmChair"):
            seat = y0 + c.surface_frac * sy
            frontb, backb = _split(box, f, 1 - c.back / max(sz if f in (0, 180) else sx, 1e-3))
            b.box(p, (frontb[0], y0, frontb[2], frontb[3], seat, frontb[5]), col)
            b.box(p, backb, _dark(col, 0.9))
            left, right = _side_strips(box, f, 0.14)
            b.box(p, (left[0], y0, left[2], left[3], seat + 0.16, left[5]), _dark(col, 0.95))
            b.box(p, (right[0], y0, right[2], right[3], seat + 0.16, right[5]), _dark(col, 0.95))
            return [p]
        if t == "Bed":
            top = y0 + c.surface_frac * sy
            b.box(p, (x0, y0, z0, x1, top - 0.2, z1), (110, 80, 55))
            frontb, backb = _split(box, f, 1 - c.back / max(sz if f in (0, 180) else sx, 1e-3))
            b.box(p, (frontb[0], top - 0.2, frontb[2], frontb[3], top, frontb[5]), col)
            b.box(p, backb, (110, 80, 55))
            return [p]
        if t == "Toilet":
            frontb, backb = _split(box, f, 0.62)
            b.box(p, (backb[0], y0 + 0.35, backb[2], backb[3], y1, backb[5]), col)
            bx, bz = (frontb[0] + frontb[3]) / 2, (frontb[2] + frontb[5]) / 2
            rx = (frontb[3] - frontb[0]) / 2
            rz = (frontb[5] - frontb[2]) / 2
            b.cyl(p, bx, y0, bz, 0.42, min(rx, rz) * 0.7, min(rx, rz), col, cap=(200, 205, 210),
                  rx=rx * 0.8, rz=rz * 0.8)
            return [p]
        if t == "Bathtub":
            b.box(p, box, col)
            return [p]
        if t in ("GarbageCan", "LaundryHamper"):
            r = min(sx, sz) / 2
            b.cyl(p, cx, y0, cz, sy, r * 0.85, r, col, cap=_dark(col, 0.35))
            return [p]
        if t == "TVStand":
            b.box(p, box, col)
            b.front_quad(p, box, f, 0.05, 0.48, 0.05, sy - 0.05, _dark(col, 0.6))
            b.front_quad(p, box, f, 0.52, 0.95, 0.05, sy - 0.05, _dark(col, 0.6))
            return [p]
        if t == "Television":
            frontb, _ = _split(box, f, 0.5)
            b.box(p, (frontb[0], y0 + 0.1, frontb[2], frontb[3], y1, frontb[5]), col)
            b.front_quad(p, (frontb[0], y0 + 0.1, frontb[2], frontb[3], y1, frontb[5]), f, 0.04, 0.96, 0.03,
                         sy - 0.13, (70, 130, 200) if o.is_toggled else (12, 12, 16))
            b.box(p, (cx - 0.12, y0, cz - 0.04, cx + 0.12, y0 + 0.1, cz + 0.04), _dark(col, 0.8))
            return [p]
        if t in ("DeskLamp", "FloorLamp"):
            r = min(sx, sz) / 2
            shade_h = 0.18 if t == "DeskLamp" else 0.3
            b.cyl(p, cx, y0, cz, 0.03, r * 0.7, r * 0.7, (60, 60, 60), n=8)
            b.box(p, (cx - 0.012, y0 + 0.03, cz - 0.012, cx + 0.012, y1 - shade_h, cz + 0.012), (70, 70, 70))
            shade = (255, 240, 170) if o.is_toggled else _dark(col, 0.85)
            b.cyl(p, cx, y1 - shade_h, cz, shade_h, r, r * 0.6, shade, cap=_dark(shade, 0.8), n=10)
            return [p]
        if t == "HousePlant":
            r = min(sx, sz) / 2
            b.cyl(p, cx, y0, cz, sy * 0.35, r * 0.7, r * 0.85, (150, 80, 50), cap=(70, 50, 30))
            b.ellipsoid(p, (cx, y0 + sy * 0.65, cz), (r * 1.1, sy * 0.32, r * 1.1), col, layer=1)
            return [p]
        if t in ("Painting", "Poster", "Mirror", "Window", "LightSwitch"):
            frame = (90, 70, 50) if t == "Painting" else _light(col, 1.1)
            b.box(p, box, frame if t != "LightSwitch" else col)
            inner = {"Painting": col, "Poster": _dark(col, 0.8), "Mirror": (215, 225, 232),
                     "Window": (175, 215, 245) if self.b.light > 0 else col, "LightSwitch": (200, 200, 195)}[t]
            if t == "LightSwitch":
                b.front_quad(p, box, f, 0.3, 0.7, sy * (0.5 if o.is_toggled else 0.3), sy * (0.7 if o.is_toggled else 0.5),
                             (120, 120, 120), out=0.006)
            else:
                b.front_quad(p, box, f, 0.07, 0.93, 0.07, sy - 0.07, inner)
            if t == "Window":
                b.front_quad(p, box, f, 0.48, 0.52, 0.07, sy - 0.07, frame, out=0.008)
                b.front_quad(p, box, f, 0.07, 0.93, sy / 2 - 0.02, sy / 2 + 0.02, frame, out=0.008)
            if t == "Painting":
                b.front_quad(p, box, f, 0.2, 0.55, 0.2, sy * 0.6, _light(col, 1.4), out=0.008)
            return [p]
        if t in ("TowelHolder", "HandTowelHolder", "ToiletPaperHanger"):
            b.box(p, box, col)
            return [p]
        if t in ("StoveBurner",):
            r = min(sx, sz) / 2
            knob_on = any(k.object_type == "StoveKnob" and k.is_toggled for k in world.objects.values())
            b.cyl(p, cx, y0, cz, sy, r, r, col, cap=(190, 60, 30) if knob_on else _light(col, 1.4), n=12)
            return [p]
        if t == "StoveKnob":
            b.box(p, box, col)
            return [p]
        if t == "CoffeeMachine":
            frontb, backb = _split(box, f, 0.5)
            b.box(p, backb, col)
            b.box(p, (frontb[0], y1 - 0.08, frontb[2], frontb[3], y1, frontb[5]), col)
            b.box(p, (frontb[0], y0, frontb[2], frontb[3], y0 + 0.03, frontb[5]), _dark(col, 0.8))
            return [p]
        if t == "Toaster":
            b.box(p, box, col)
            for u in (0.3, 0.65):
                ax = x0 + u * sx if f % 180 == 0 else cx
                az = cz if f % 180 == 0 else z0 + u * sz
                if f % 180 == 0:
                    b.quad(p, [(ax - 0.015, y1 + 0.002, z0 + 0.04), (ax + 0.015, y1 + 0.002, z0 + 0.04),
                               (ax + 0.015, y1 + 0.002, z1 - 0.04), (ax - 0.015, y1 + 0.002, z1 - 0.04)], (20, 20, 20), (0, 1, 0))
                else:
                    b.quad(p, [(x0 + 0.04, y1 + 0.002, az - 0.015), (x1 - 0.04, y1 + 0.002, az - 0.015),
                               (x1 - 0.04, y1 + 0.002, az + 0.015), (x0 + 0.04, y1 + 0.002, az + 0.015)], (20, 20, 20), (0, 1, 0))
            return [p]
        if t in ("Dresser", "Ottoman"):
            b.box(p, box, col)
            if t == "Ottoman":
                b.quad(p, [(x0 + 0.05, y1 + 0.002, z0 + 0.05), (x1 - 0.05, y1 + 0.002, z0 + 0.05),
                           (x1 - 0.05, y1 + 0.002, z1 - 0.05), (x0 + 0.05, y1 + 0.002, z1 - 0.05)], _light(col, 1.1), (0, 1, 0))
            return [p]
        # ---- pickupable things, by shape ----
        sh = c.shape
        if sh == "sphere":
            b.ellipsoid(p, (cx, y0 + sy / 2, cz), (sx / 2, sy / 2, sz / 2), col)
            if t in ("Apple", "Tomato"):
                b.box(p, (cx - 0.004, y1 - 0.005, cz - 0.004, cx + 0.004, y1 + 0.015, cz + 0.004), (70, 50, 20),
                      layer=1)
        elif sh == "cylinder":
            r = min(sx, sz) / 2
            top_c = _dark(col, 0.45) if c.receptacle else _light(col, 1.05)
            if t in ("Mug", "Kettle", "WateringCan"):
                r = min(sx, sz) / 2 * (0.78 if t == "Mug" else 0.7)
                hx = 1 if sx >= sz else 0
                off = (r + 0.015)
                hb = (cx + off - 0.012, y0 + sy * 0.25, cz - 0.008, cx + off + 0.012, y0 + sy * 0.8, cz + 0.008) if hx else \
                    (cx - 0.008, y0 + sy * 0.25, cz + off - 0.012, cx + 0.008, y0 + sy * 0.8, cz + off + 0.012)
                b.box(p, hb, _dark(col, 0.85))
            b.cyl(p, cx, y0, cz, sy, r, r, col, cap=top_c)
        elif sh == "disc":
            r = min(sx, sz) / 2
            b.cyl(p, cx, y0, cz, max(sy, 0.01), r * (0.85 if t == "Plate" else 1.0), r, col,
                  cap=_light(col, 1.05), rx=sx / 2, rz=sz / 2)
        elif sh == "basin":
            r = min(sx, sz) / 2
            if t == "Pan":
                hx = 1 if sx >= sz else 0
                hb = (cx + r, y0 + sy * 0.5, cz - 0.012, cx + r + 0.16, y0 + sy * 0.8, cz + 0.012) if hx else \
                    (cx - 0.012, y0 + sy * 0.5, cz + r, cx + 0.012, y0 + sy * 0.8, cz + r + 0.16)
                b.box(p, hb, (30, 30, 30))
            b.cyl(p, cx, y0, cz, sy, r * (0.6 if t == "Bowl" else 0.95), r, col, cap=_dark(col, 0.6))
        elif sh == "cone":
            r = min(sx, sz) / 2
            if t in ("WineBottle", "Glassbottle", "SoapBottle", "SprayBottle"):
                b.cyl(p, cx, y0, cz, sy * 0.62, r, r, col, cap=_dark(col, 0.9))
                b.cyl(p, cx, y0 + sy * 0.62, cz, sy * 0.38, r * 0.9, r * 0.3, _dark(col, 0.85), cap=_dark(col, 0.5))
            elif t == "TeddyBear":
                b.ellipsoid(p, (cx, y0 + sy * 0.3, cz), (sx / 2, sy * 0.3, sz / 2), col)
                b.ellipsoid(p, (cx, y0 + sy * 0.78, cz), (sx * 0.32, sy * 0.22, sx * 0.32), _light(col, 1.1))
            elif t in ("Plunger", "ScrubBrush"):
                b.cyl(p, cx, y0, cz, sy * 0.22, r, r * 0.8, col, cap=_dark(col, 0.8))
                b.box(p, (cx - 0.012, y0 + sy * 0.22, cz - 0.012, cx + 0.012, y1, cz + 0.012), (170, 130, 80))
            else:  # statue, vase, faucet-like
                b.cyl(p, cx, y0, cz, sy * 0.7, r * 0.6, r, col, cap=_dark(col, 0.7))
                b.cyl(p, cx, y0 + sy * 0.7, cz, sy * 0.3, r, r * 0.5, col, cap=_dark(col, 0.5))
        elif sh == "thin":
            along_x = sx >= sz
            L = sx if along_x else sz
            hfrac = 0.35
            if along_x:
                hb = (x0, y0, z0, x0 + hfrac * L, y1, z1)
                bl = (x0 + hfrac * L, y0, z0, x1, y0 + sy * 0.6, z1)
            else:
                hb = (x0, y0, z0, x1, y1, z0 + hfrac * L)
                bl = (x0, y0, z0 + hfrac * L, x1, y0 + sy * 0.6, z1)
            handle = {"Knife": (35, 30, 30), "ButterKnife": _dark(col, 0.8), "BaseballBat": _dark(col, 0.8),
                      "Spatula": (30, 30, 30)}.get(t, _dark(col, 0.85))
            b.box(p, hb, handle)
            b.box(p, bl, col)
            if t in ("Spoon", "Ladle", "Spatula", "Fork"):
                ex, ez = (x1, cz) if along_x else (cx, z1)
                w = max(min(sx, sz), 0.03) * (1.5 if t != "Spatula" else 1.2)
                b.quad(p, [(ex - w, y0 + 0.012, ez - w), (ex + w, y0 + 0.012, ez - w), (ex + w, y0 + 0.012, ez + w),
                           (ex - w, y0 + 0.012, ez + w)], col, (0, 1, 0))
        elif sh == "slab":
            if t == "Laptop":
                b.box(p, (x0, y0, z0, x1, y0 + 0.02, z1), col)
                if o.is_open:
                    _, back = _split((x0, y0 + 0.02, z0, x1, y0 + 0.26, z1), f, 0.93)
                    b.box(p, back, col)
                    scr = (80, 140, 210) if o.is_toggled else (20, 22, 28)
                    b.front_quad(p, back, f, 0.06, 0.94, 0.03, 0.22, scr, out=0.003)
                else:
                    b.box(p, (x0, y0 + 0.02, z0, x1, y1, z1), _dark(col, 0.9))
            else:  # tennis racket: frame + handle
                b.box(p, box, col)
                b.quad(p, [(x0 + 0.03, y1 + 0.002, z0 + 0.03), (x1 - 0.03, y1 + 0.002, z0 + 0.03),
                           (x1 - 0.03, y1 + 0.002, z1 - 0.03), (x0 + 0.03, y1 + 0.002, z1 - 0.03)], (230, 230, 200), (0, 1, 0))
        elif sh == "quad":  # towels hang flat
            b.box(p, box, col)
            b.front_quad(p, box, f, 0.0, 1.0, sy * 0.85, sy * 0.9, _light(col, 1.2), out=0.003)
        else:  # box-shaped small things (bread, books, phones, remotes...)
            b.box(p, box, col)
            if t == "Book":
                b.box(p, (x0 - 0.002, y0 + 0.004, z0 - 0.002, x1 + 0.002, y1 - 0.004, z1 + 0.002), (240, 235, 220),
                      only=("px", "nx", "pz", "nz"), layer=1)
            elif t in ("CellPhone", "RemoteControl", "AlarmClock"):
                m = 0.012
                b.quad(p, [(x0 + m, y1 + 0.002, z0 + m), (x1 - m, y1 + 0.002, z0 + m), (x1 - m, y1 + 0.002, z1 - m),
                           (x0 + m, y1 + 0.002, z1 - m)], _light(col, 1.6) if t != "CellPhone" else (35, 60, 90), (0, 1, 0))
            elif t == "Bread":
                b.ellipsoid(p, (cx, y1 - 0.01, cz), (sx / 2 * 0.95, 0.03, sz / 2 * 0.95), _dark(col, 0.9), layer=1)
        if o.is_dirty:
            r = min(sx, sz) * 0.3
            b.ellipsoid(p, (cx, y1 + 0.004, cz), (r, 0.004, r), (95, 75, 45), layer=1)
        return [p]

    # -- drawing ----------------------------------------------------------------------------------
    @staticmethod
    def _clip(Pc: np.ndarray) -> np.ndarray:
        """Sutherland-Hodgman clip of a convex camera-space polygon against z >= NEAR."""
        out = []
        n = len(Pc)
        for k in range(n):
            a, b = Pc[k], Pc[(k + 1) % n]
            ina, inb = a[2] >= NEAR, b[2] >= NEAR
            if ina:
                out.append(a)
            if ina != inb:
                t = (NEAR - a[2]) / (b[2] - a[2])
                out.append(a + t * (b - a))
        return np.array(out) if out else np.zeros((0, 3))

    def _q(self, Pc: np.ndarray) -> np.ndarray:
        """Camera space -> fixed-point (4 fractional bits) pixel coordinates."""
        z = np.maximum(Pc[:, 2], NEAR)
        q = np.empty((len(Pc), 2))
        q[:, 0] = self.c + self.f * Pc[:, 0] / z
        q[:, 1] = self.c - self.f * Pc[:, 1] / z
        q *= 16
        np.clip(q, -(1 << 22), 1 << 22, out=q)
        return np.rint(q).astype(np.int32)

    def _draw(self, rgb, inst, node: _Parts, C, R, iid=None):
        self._draw_many(rgb, inst, [node], C, R, iid)

    def _draw_many(self, rgb, inst, nodes: list[_Parts], C, R, iid=None):
        """Draw nodes in order; their vertices are transformed and projected in one batch."""
        nodes = [n if n.compiled else n.compile() for n in nodes]
        nodes = [n for n in nodes if len(n.V)]
        if not nodes:
            return
        V = np.concatenate([n.V for n in nodes]) if len(nodes) > 1 else nodes[0].V
        Pc_all = (V - C) @ R.T
        Q_all = self._q(Pc_all)
        off = 0
        for node in nodes:
            nv = len(node.V)
            self._emit(rgb, inst, node, C, Pc_all[off:off + nv], Q_all[off:off + nv],
                       int(node.iid if iid is None else iid))
            off += nv

    def _emit(self, rgb, inst, node: _Parts, C, Pc, Q, iid: int):
        Z = Pc[:, 2]
        zmin = np.minimum.reduceat(Z, node.starts)
        facing = node.two_sided | (((C - node.v0) * node.normals).sum(1) > 1e-9)
        n = len(node.kinds)
        if node.sortable and n > 1:
            d = ((node.centroids - C) ** 2).sum(1)
            order = np.lexsort((-d, node.layers))
        else:
            order = range(n)
        fill = cv2.fillConvexPoly
        for k in order:
            if not facing[k]:
                continue
            kind = node.kinds[k]
            a, b = node.ranges[k]
            colour = node.colours[k]
            if kind == "poly":
                if zmin[k] < NEAR:
                    if Z[a:b].max() < NEAR:
                        continue
                    clipped = self._clip(Pc[a:b])
                    if len(clipped) < 3:
                        continue
                    q = self._q(clipped)
                else:
                    q = Q[a:b]
                fill(rgb, q, colour, cv2.LINE_8, 4)
                fill(inst, q, iid, cv2.LINE_8, 4)
            elif kind == "hull":
                if zmin[k] < NEAR:
                    continue
                hull = cv2.convexHull(Q[a:b])
                fill(rgb, hull, colour, cv2.LINE_8, 4)
                fill(inst, hull, iid, cv2.LINE_8, 4)
                cap = node.caps[k]
                if cap is not None and C[1] > cap[3]:
                    q = Q[cap[0]:cap[1]]
                    fill(rgb, q, cap[2], cv2.LINE_8, 4)
                    fill(inst, q, iid, cv2.LINE_8, 4)
            else:
                radii, hi = node.extra[k]
                z = Z[a]
                if z < NEAR + radii.max():
                    continue
                ax = self.f * radii[0] / z
                ay = self.f * radii[1] / z
                if ax > 4 * self.S or ay > 4 * self.S:
                    continue
                cen = (int(Q[a, 0]), int(Q[a, 1]))
                axes = (max(1, int(ax * 16)), max(1, int(ay * 16)))
                cv2.ellipse(rgb, cen, axes, 0, 0, 360, colour, -1, cv2.LINE_8, 4)
                cv2.ellipse(inst, cen, axes, 0, 0, 360, iid, -1, cv2.LINE_8, 4)
                if ax >= 2:
                    hc = (int(cen[0] - 4 * ax), int(cen[1] - 4.8 * ay))
                    cv2.ellipse(rgb, hc, (max(1, int(ax * 7)), max(1, int(ay * 6.4))), 0, 0, 360, hi, -1,
                                cv2.LINE_8, 4)

    def _draw_lines(self, rgb, C, R):
        if self._lines is None or len(self._lines[0]) == 0:
            return
        segs, colours, thick = self._lines
        Pc = (segs.reshape(-1, 3) - C) @ R.T
        Pc = Pc.reshape(-1, 2, 3)
        a, b = Pc[:, 0].copy(), Pc[:, 1].copy()
        za, zb = a[:, 2], b[:, 2]
        keep = (za >= NEAR) | (zb >= NEAR)
        fa = za < NEAR
        fb = zb < NEAR
        t = np.where(fa, (NEAR - za) / np.where(zb - za == 0, 1, zb - za), 0)[:, None]
        a = np.where(fa[:, None], a + t * (b - a), a)
        t = np.where(fb, (NEAR - zb) / np.where(za - zb == 0, 1, za - zb), 0)[:, None]
        b = np.where(fb[:, None], b + t * (a - b), b)
        qa, qb = self._q(a), self._q(b)
        for k in np.flatnonzero(keep):
            cv2.line(rgb, (int(qa[k, 0]), int(qa[k, 1])), (int(qb[k, 0]), int(qb[k, 1])), colours[k],
                     int(thick[k]), cv2.LINE_8, 4)

    def _order(self, boxes: np.ndarray, C, rel: np.ndarray) -> list[int]:
        """Far-to-near order of nodes: a topological sort by separating axis, ties by distance.

        before[i, j] means i must be drawn before j (j may occlude i from the camera).
        `rel` (k, 2) forces pairs i before j (ancestors before contents, interiors first...).
        """
        n = len(boxes)
        lo, hi = boxes[:, :3], boxes[:, 3:]
        eps = 1e-4
        before = np.zeros((n, n), bool)
        for ax in range(3):
            # i entirely on the low side of j along this axis: the camera's side decides
            sep = hi[:, None, ax] <= lo[None, :, ax] + eps
            before |= sep & (C[ax] >= lo[None, :, ax])  # camera on j's side: j nearer, i first
            before |= sep.T & (C[ax] <= hi[None, :, ax])  # i on the high side, camera on j's side
        # boxes separated along two axes with the camera on opposite sides do not constrain
        before &= ~(before & before.T)
        if len(rel):
            before[rel[:, 1], rel[:, 0]] = False
            before[rel[:, 0], rel[:, 1]] = True
        np.fill_diagonal(before, False)
        d = np.linalg.norm(np.maximum(np.maximum(lo - C, C - hi), 0), axis=1)
        indeg = before.sum(0).astype(np.int64)
        done = np.zeros(n, bool)
        order = []
        big = 10 ** 6
        for _ in range(n):
            cand = np.where((indeg == 0) & ~done, d, -1.0)
            k = int(np.argmax(cand))
            if cand[k] < 0:  # a cycle: break it at the farthest remaining node
                k = int(np.argmax(np.where(done, -1.0, d)))
            order.append(k)
            done[k] = True
            indeg -= before[k]
            indeg[k] = big
        return order

    def _scene_nodes(self, world, light):
        """Render nodes of the world's objects and their forced order pairs (cached per state)."""
        key = (id(world), world.objects_version, light)
        if self._nodes_key == key:
            return self._nodes
        nodes, owner, kind = [], [], []
        for (x0, y0, z0, x1, y1, z1, colour) in self.scene.structure:
            ck = ("structure", x0, z0, light)
            p = self._cache.get(ck)
            if p is None:
                p = _Parts(0, (x0, y0, z0, x1, y1, z1))
                self.b.box(p, (x0, y0, z0, x1, y1, z1), colour)
                p.compile()
                self._cache[ck] = p
            nodes.append(p)
            owner.append(None)
            kind.append(0)
        for oid, o in world.objects.items():
            if world.is_held(oid) or world.is_hidden(oid):
                continue
            parts = self._parts(o, world.instance_of[oid], world)
            for k, p in enumerate(parts):
                nodes.append(p)
                owner.append(oid)
                kind.append(0 if len(parts) == 1 else k + 1)
        node_of: dict[str, list[int]] = {}
        for i, oid in enumerate(owner):
            if oid is not None:
                node_of.setdefault(oid, []).append(i)
        rel = []
        for i, oid in enumerate(owner):
            if oid is None or kind[i] == 2:
                continue
            if kind[i] == 1:
                rel += [(i, j) for j in node_of[oid] if kind[j] == 2]
            o = world.objects[oid]
            base = o.parent or o.support
            depth = 0
            while base is not None and depth < 8:
                for j in node_of.get(base, []):
                    # contents before the container's outside; ancestors and interiors before contents
                    rel.append((i, j) if kind[j] == 2 else (j, i))
                bo = world.objects.get(base)
                base = (bo.parent or bo.support) if bo is not None else None
                depth += 1
        boxes = np.array([p.box for p in nodes], np.float64).reshape(-1, 6)
        corners = np.stack([boxes[:, [a, b, c]] for a in (0, 3) for b in (1, 4) for c in (2, 5)], 1)
        self._nodes = (nodes, boxes, corners, np.array(rel, np.int64).reshape(-1, 2))
        self._nodes_key = key
        return self._nodes

    def render(self, world) -> tuple[np.ndarray, np.ndarray]:
        """(rgb uint8 (S, S, 3), instances int32 (S, S)) of the world from the agent's camera."""
        light = 1.0 if world.light_on else 0.6
        lamps_on = sum(1 for o in world.objects.values() if o.object_type in cat.LAMPS and o.is_toggled)
        light = min(1.25, light + 0.12 * lamps_on)
        if self._room is None or self._room_light != light:
            self.b.light = light
            self._build_room(light)
            self._room_light = light
        C, R = self.camera(world.agent)
        if self._bg is None or self._bg_light != light:
            self._bg = np.empty((self.S, self.S, 3), np.uint8)
            self._bg[:] = np.array(self._room_fill, np.uint8)
            self._bg_light = light
        rgb = self._bg.copy()
        inst = np.zeros((self.S, self.S), np.int32)
        self._draw(rgb, inst, self._room, C, R)
        self._draw_lines(rgb, C, R)
        nodes, boxes, corners, rel = self._scene_nodes(world, light)
        if len(nodes):
            Pc = (corners - C) @ R.T
            zc = Pc[..., 2]
            m = np.maximum(zc, 1e-6) * 1.05
            keep = (zc > NEAR).any(1)
            keep &= ~((Pc[..., 0] > m).all(1) | (Pc[..., 0] < -m).all(1))
            keep &= ~((Pc[..., 1] > m).all(1) | (Pc[..., 1] < -m).all(1))
            sel = np.flatnonzero(keep)
            if len(sel):
                pos = np.full(len(nodes), -1, np.int64)
                pos[sel] = np.arange(len(sel))
                r = pos[rel] if len(rel) else rel
                r = r[(r >= 0).all(1)] if len(r) else r
                self._draw_many(rgb, inst, [nodes[sel[k]] for k in self._order(boxes[sel], C, r)], C, R)
        if world.held is not None:
            self._draw_held(rgb, inst, world, C, R)
        return rgb, inst

    def _draw_held(self, rgb, inst, world, C, R):
        """The held object floats in front of the camera, low and to the right (as in THOR)."""
        o = world.objects[world.held]
        target = C + R.T @ np.array([0.16, -0.22, 0.55]) - np.array([0, o.size[1] / 2, 0])
        dx = target - np.array(o.position)
        todo = [world.held]
        items = []
        while todo:
            k = todo.pop()
            items.append(k)
            todo += world.contents(k)
        for k in items:
            if world.is_hidden(k):  # inside a closed box in the hand
                continue
            ob = world.objects[k]
            moved = dataclasses.replace(ob, position=tuple(float(v) for v in np.array(ob.position) + dx))
            for p in self._make_parts(moved, world.instance_of[k], world):
                self._draw(rgb, inst, p, C, R)


__all__ = ["Renderer", "DEFAULT_FOV", "NEAR"]
