"""What each object looks like: the renderer's primitives and one small shape function per type.

`make_parts(builder, obj, iid, world)` turns a SceneObject into render nodes (`Parts`): one node,
or [interior, exterior] for an open container, so that the renderer draws the interior, then the
contents, then the outside. The look depends on the object's type (`BY_TYPE`: furniture,
appliances, fixtures), else on its catalogue shape (`BY_SHAPE`: the pickupable things), and on
its state (open, toggled, dirty). The renderer (`render.py`) keeps the camera, the draw order and
the drawing; nothing here knows about either.

A node's items are ('poly', verts, normal|None, colour, layer), ('hull', pts, colour, cap, capc,
layer) and ('ell', centre, radii, colour, highlight, layer), in world coordinates with their
shaded colours (`Builder` shades them with the scene's light).
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from moca_jax.env.scene import SceneObject


def shade(colour, normal, appearance, light: float) -> np.ndarray:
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


def polygon_plane(v: np.ndarray) -> np.ndarray:
    """(nx, ny, nz, d) of a planar polygon's plane n . X = d, n its unit Newell normal (any
    vertex order); zeros for a degenerate one. The renderer's depth reads it."""
    n = np.cross(v, np.roll(v, -1, axis=0)).sum(0)
    norm = float(np.linalg.norm(n))
    if norm < 1e-12:
        return np.zeros(4)
    n = n / norm
    return np.array([n[0], n[1], n[2], float(n @ v[0])])


class Parts:
    """The primitives of one render node, in world coordinates, with their shaded colours.

    Within a node, layer-0 items are drawn far to near (painter's order of a composite such as a
    table or a sofa), then the layer-1 decals (handles, screens, stains) in the order they were
    made. `compile` packs the items into arrays so that a frame transforms each node with one
    matrix product.
    """

    __slots__ = ("items", "iid", "box", "sortable", "V", "kinds", "ranges", "normals", "v0",
                 "two_sided", "colours", "caps", "extra", "layers", "centroids", "compiled", "starts",
                 "planes")

    def __init__(self, iid: int, box, sortable: bool = True):
        self.items: list[tuple] = []
        self.iid = iid
        self.box = box  # (x0, y0, z0, x1, y1, z1) for ordering and culling
        self.sortable = sortable
        self.compiled = False

    def compile(self) -> "Parts":
        verts, kinds, ranges, normals, v0, two, colours, caps, extra, layers, cents, planes = (
            [] for _ in range(12))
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
                planes.append(polygon_plane(v))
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
                planes.append(np.zeros(4))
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
                planes.append(np.zeros(4))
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
        self.planes = np.array(planes).reshape(-1, 4)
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
_FRONT = {0: "pz", 90: "px", 180: "nz", 270: "nx"}  # the box face a facing yaw looks out of


class Builder:
    """Adds shaded primitives (boxes, quads, cylinders, ellipsoids) to Parts, in the scene's
    appearance and the current light."""

    def __init__(self, appearance):
        self.ap = appearance
        self.light = 1.0

    def col(self, colour, normal=None):
        return tuple(float(c) for c in shade(colour, normal, self.ap, self.light))

    def box(self, p: Parts, b, colour, skip=(), inward=False, only=None, layer=0):
        x0, y0, z0, x1, y1, z1 = b
        lo, hi = (x0, y0, z0), (x1, y1, z1)
        for name, (n, corners) in _FACES.items():
            if name in skip or (only is not None and name not in only):
                continue
            v = np.array([[hi[a] if c[a] else lo[a] for a in range(3)] for c in corners], np.float64)
            nn = np.array(n, np.float64) * (-1 if inward else 1)
            p.items.append(("poly", v, nn, self.col(colour, nn), layer))

    def quad(self, p: Parts, verts, colour, normal=None, two_sided=False, layer=1):
        v = np.asarray(verts, np.float64)
        n = None if two_sided or normal is None else np.asarray(normal, np.float64)
        p.items.append(("poly", v, n, self.col(colour, normal), layer))

    def front_quad(self, p: Parts, b, facing, u0, u1, h0, h1, colour, out=0.004):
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

    def top_quad(self, p: Parts, x0, z0, x1, z1, y, colour):
        """A flat rectangle at height y facing up (a tray, a screen, a slot)."""
        self.quad(p, [(x0, y, z0), (x1, y, z0), (x1, y, z1), (x0, y, z1)], colour, (0, 1, 0))

    def cyl(self, p: Parts, cx, y0, cz, h, r0, r1, colour, cap=None, n=10, rx=None, rz=None, layer=0):
        """A (truncated) cylinder/cone as a convex hull, with an optional top cap colour."""
        t = np.linspace(0, 2 * math.pi, n, endpoint=False)
        sx0, sz0 = (rx or r0), (rz or r0)
        kx, kz = (sx0 / r0 if r0 else 1), (sz0 / r0 if r0 else 1)
        bot = np.stack([cx + r0 * kx * np.cos(t), np.full(n, y0), cz + r0 * kz * np.sin(t)], 1)
        top = np.stack([cx + r1 * kx * np.cos(t), np.full(n, y0 + h), cz + r1 * kz * np.sin(t)], 1)
        capc = self.col(cap, (0, 1, 0)) if cap is not None else None
        p.items.append(("hull", np.concatenate([bot, top]), self.col(colour, (0.6, 0.3, 0.6)),
                        top if cap is not None else None, capc, layer))

    def ellipsoid(self, p: Parts, centre, radii, colour, layer=0):
        c = np.asarray(colour, np.float64)
        p.items.append(("ell", np.asarray(centre, np.float64), np.asarray(radii, np.float64),
                        self.col(c * 0.82, (0, 0, 0)), self.col(np.minimum(c * 1.25 + 25, 255), (0, 1, 0)), layer))


def split_box(b, facing, frac):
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


def heights(b, y0, y1):
    """The part of box b's footprint between heights y0 and y1."""
    return (b[0], y0, b[2], b[3], y1, b[5])


def side_strips(b, facing, w):
    """The two side strips (left, right as seen from the front) of width w of a box footprint."""
    x0, y0, z0, x1, y1, z1 = b
    if facing % 180 == 0:
        return (x0, y0, z0, x0 + w, y1, z1), (x1 - w, y0, z0, x1, y1, z1)
    return (x0, y0, z0, x1, y1, z0 + w), (x0, y0, z1 - w, x1, y1, z1)


def darker(c, k=0.55):
    return tuple(int(v * k) for v in c)


def lighter(c, k=1.25):
    return tuple(min(255, int(v * k + 20)) for v in c)


def _depth(o: SceneObject) -> float:
    """The object's extent front to back."""
    sx, _, sz = o.size
    return max(sz if o.facing % 360 in (0, 180) else sx, 1e-3)


def _round(o: SceneObject) -> tuple[float, float, float]:
    """(cx, cz, r): the centre of the object's footprint and the radius of the disc that fits."""
    x0, _, z0, x1, _, z1 = o.box
    return (x0 + x1) / 2, (z0 + z1) / 2, min(o.size[0], o.size[2]) / 2


HANDLE = (60, 50, 40)  # drawer pulls


# ----------------------------------------------------------------------------------------------
# containers: open ones are two nodes, so that their contents are drawn between inside and outside


def _open_container(b: Builder, o: SceneObject, iid: int) -> list[Parts]:
    """An open fridge, cabinet, microwave or safe: hollow shell, (contents,) outside and a door
    swung open by 90 degrees at the left hinge."""
    box = x0, y0, z0, x1, y1, z1 = o.box
    sx, sy, sz = o.size
    col, f = o.colour, o.facing % 360
    inner = Parts(iid, box)
    w = 0.03
    b.box(inner, (x0 + w, y0 + w, z0 + w, x1 - w, y1 - w, z1 - w), darker(col, 0.8), skip=(_FRONT[f],), inward=True)
    if o.object_type == "Fridge":
        for yy in (0.45, 0.75):
            y = y0 + yy * sy
            fb, _ = split_box((x0 + w, y - 0.01, z0 + w, x1 - w, y, z1 - w), f, 1.0)
            b.box(inner, fb, lighter(col, 1.0), only=("py",))
    outer = Parts(iid, box)
    b.box(outer, box, col, skip=(_FRONT[f],))
    dw = sx if f in (0, 180) else sz
    if f == 0:
        hx, hz = x0, z1
        v = [(hx, y0, hz), (hx, y0, hz + dw), (hx, y1, hz + dw), (hx, y1, hz)]
    elif f == 180:
        hx, hz = x1, z0
        v = [(hx, y0, hz), (hx, y0, hz - dw), (hx, y1, hz - dw), (hx, y1, hz)]
    elif f == 90:
        hx, hz = x1, z1
        v = [(hx, y0, hz), (hx + dw, y0, hz), (hx + dw, y1, hz), (hx, y1, hz)]
    else:
        hx, hz = x0, z0
        v = [(hx, y0, hz), (hx - dw, y0, hz), (hx - dw, y1, hz), (hx, y1, hz)]
    b.quad(outer, v, darker(col, 0.9) if o.object_type != "Microwave" else (40, 40, 45), two_sided=True, layer=0)
    return [inner, outer]


def _open_top(b: Builder, o: SceneObject, iid: int) -> list[Parts]:
    """An open drawer or box: floor and walls inside, (contents,) then the outside."""
    box = x0, y0, z0, x1, y1, z1 = o.box
    col, sy = o.colour, o.size[1]
    inner = Parts(iid, box)
    w = 0.015
    b.box(inner, (x0 + w, y0 + w, z0 + w, x1 - w, y1, z1 - w), darker(col, 0.75), skip=("py",), inward=True)
    outer = Parts(iid, box)
    b.box(outer, box, col, skip=("py",))
    b.box(outer, box, darker(col, 0.9), only=())
    if o.object_type == "Drawer":
        b.front_quad(outer, box, o.facing, 0.4, 0.6, sy * 0.45, sy * 0.6, HANDLE, out=0.004)
    return [inner, outer]


def _fronted(b: Builder, o: SceneObject, iid: int, quads) -> list[Parts]:
    """The object's box with rectangles on its front face, each (u0, u1, h0, h1, colour[, out])
    as `Builder.front_quad` takes them."""
    p = Parts(iid, o.box)
    b.box(p, o.box, o.colour)
    for q in quads:
        b.front_quad(p, o.box, o.facing, *q)
    return [p]


def _cabinet(b: Builder, o: SceneObject, iid: int, world) -> list[Parts]:
    sy, col = o.size[1], o.colour
    if o.support is not None:  # set into a counter or a dresser: only its door shows
        p = Parts(iid, o.box)
        b.front_quad(p, o.box, o.facing, 0.04, 0.96, 0.04, sy - 0.04, lighter(col, 1.08), out=0.012)
        b.front_quad(p, o.box, o.facing, 0.78, 0.86, sy * 0.6, sy * 0.85, (70, 65, 60), out=0.016)
        return [p]
    return _fronted(b, o, iid, [(0.06, 0.94, 0.04, sy - 0.04, lighter(col, 1.08)),
                                (0.78, 0.86, sy * 0.6, sy * 0.85, (70, 65, 60), 0.01)])


def _drawer(b: Builder, o: SceneObject, iid: int, world) -> list[Parts]:
    if o.is_open:
        return _open_top(b, o, iid)
    if o.support is None:  # a drawer of a counter run: a cabinet front
        return _cabinet(b, o, iid, world)
    box, sy, col, f = o.box, o.size[1], o.colour, o.facing
    p = Parts(iid, box)  # a closed drawer in a dresser/desk: only its front panel shows
    b.front_quad(p, box, f, 0.02, 0.98, 0.02, sy - 0.02, col, out=0.012)
    b.front_quad(p, box, f, 0.4, 0.6, sy * 0.45, sy * 0.6, HANDLE, out=0.016)
    return [p]


def _fridge(b: Builder, o: SceneObject, iid: int, world) -> list[Parts]:
    sy, door, grip = o.size[1], lighter(o.colour, 1.05), (90, 90, 95)
    return _fronted(b, o, iid, [(0.02, 0.98, 1.12, sy - 0.02, door), (0.02, 0.98, 0.02, 1.08, door),
                                (0.86, 0.92, 0.7, 1.0, grip, 0.01), (0.86, 0.92, 1.2, 1.45, grip, 0.01)])


def _microwave(b: Builder, o: SceneObject, iid: int, world) -> list[Parts]:
    sy = o.size[1]
    glow = (255, 200, 90) if o.is_toggled else (25, 30, 35)  # a running microwave glows
    return _fronted(b, o, iid, [(0.06, 0.68, 0.05, sy - 0.05, glow), (0.74, 0.94, 0.08, sy - 0.08, (90, 95, 100))])


def _safe(b: Builder, o: SceneObject, iid: int, world) -> list[Parts]:
    sy = o.size[1]
    return _fronted(b, o, iid, [(0.08, 0.92, 0.05, sy - 0.05, darker(o.colour, 0.8)),
                                (0.45, 0.6, sy * 0.45, sy * 0.6, (200, 200, 200), 0.01)])


def _box(b: Builder, o: SceneObject, iid: int, world) -> list[Parts]:
    if o.is_open:
        return _open_top(b, o, iid)
    box = x0, y0, z0, x1, y1, z1 = o.box
    cx = (x0 + x1) / 2
    p = Parts(iid, box)
    b.box(p, box, o.colour)
    b.top_quad(p, cx - 0.02, z0, cx + 0.02, z1, y1 + 0.002, (210, 190, 140))  # the tape
    return [p]


# ----------------------------------------------------------------------------------------------
# furniture and fixtures


def _plain(b: Builder, o: SceneObject, iid: int, world) -> list[Parts]:
    p = Parts(iid, o.box)
    b.box(p, o.box, o.colour)
    return [p]


def _basin(b: Builder, o: SceneObject, iid: int, world) -> list[Parts]:
    """A sink or bathtub basin: its rim and floor, just above the fixture's top."""
    box = x0, y0, z0, x1, y1, z1 = o.box
    col = o.colour
    p = Parts(iid, box)
    y = y1 + 0.003
    b.quad(p, [(x0, y, z0), (x0, y, z1), (x1, y, z1), (x1, y, z0)], darker(col, 0.85), (0, 1, 0))
    m = 0.04
    b.quad(p, [(x0 + m, y + 0.001, z0 + m), (x0 + m, y + 0.001, z1 - m), (x1 - m, y + 0.001, z1 - m),
               (x1 - m, y + 0.001, z0 + m)], darker(col, 0.65), (0, 1, 0))
    return [p]


def _faucet(b: Builder, o: SceneObject, iid: int, world) -> list[Parts]:
    box = x0, y0, z0, x1, y1, z1 = o.box
    cx, cz, col = (x0 + x1) / 2, (z0 + z1) / 2, o.colour
    p = Parts(iid, box)
    b.box(p, (cx - 0.02, y0, cz - 0.02, cx + 0.02, y1, cz + 0.02), col)
    dx, dz = {0: (0, 0.12), 180: (0, -0.12), 90: (0.12, 0), 270: (-0.12, 0)}[o.facing % 360]
    b.box(p, (min(cx, cx + dx) - 0.02, y1 - 0.04, min(cz, cz + dz) - 0.02,
              max(cx, cx + dx) + 0.02, y1, max(cz, cz + dz) + 0.02), col)
    if o.is_toggled:  # running water
        b.box(p, (cx + dx - 0.01, y0 - 0.12, cz + dz - 0.01, cx + dx + 0.01, y1 - 0.04, cz + dz + 0.01),
              (150, 190, 240))
    return [p]


def _table(b: Builder, o: SceneObject, iid: int, world) -> list[Parts]:
    """A top on four legs; desks and side tables also have a back panel."""
    box = x0, y0, z0, x1, y1, z1 = o.box
    col = o.colour
    p = Parts(iid, box)
    th = 0.05
    b.box(p, (x0, y1 - th, z0, x1, y1, z1), col)
    lw = 0.05
    for (a, bb) in ((x0, z0), (x1 - lw, z0), (x0, z1 - lw), (x1 - lw, z1 - lw)):
        b.box(p, (a, y0, bb, a + lw, y1 - th, bb + lw), darker(col, 0.8))
    if o.object_type in ("Desk", "SideTable"):
        _, back = split_box((x0, y0 + 0.3, z0, x1, y1 - th, z1), o.facing, 0.9)
        b.box(p, back, darker(col, 0.85))
    return [p]


def _shelf(b: Builder, o: SceneObject, iid: int, world) -> list[Parts]:
    box = x0, y0, z0, x1, y1, z1 = o.box
    sy, col, f = o.size[1], o.colour, o.facing % 360
    p = Parts(iid, box)
    w = 0.03
    _, back = split_box(box, f, 1 - w / _depth(o))
    b.box(p, back, darker(col, 0.8))
    left, right = side_strips(box, f, w)
    b.box(p, left, col)
    b.box(p, right, col)
    for k in range(4):
        y = y0 + k * (sy - w) / 3
        b.box(p, (x0, y, z0, x1, y + w, z1), lighter(col, 1.05))
    return [p]


def _seat(b: Builder, o: SceneObject, iid: int, world) -> list[Parts]:
    """A sofa or armchair: seat, backrest and two armrests."""
    box, y0, sy, col, f = o.box, o.box[1], o.size[1], o.colour, o.facing % 360
    p = Parts(iid, box)
    seat = y0 + o.cls.surface_frac * sy
    frontb, backb = split_box(box, f, 1 - o.cls.back / _depth(o))
    b.box(p, heights(frontb, y0, seat), col)
    b.box(p, backb, darker(col, 0.9))
    left, right = side_strips(box, f, 0.14)
    b.box(p, heights(left, y0, seat + 0.16), darker(col, 0.95))
    b.box(p, heights(right, y0, seat + 0.16), darker(col, 0.95))
    return [p]


def _bed(b: Builder, o: SceneObject, iid: int, world) -> list[Parts]:
    box = x0, y0, z0, x1, y1, z1 = o.box
    sy, col, f = o.size[1], o.colour, o.facing % 360
    p = Parts(iid, box)
    top = y0 + o.cls.surface_frac * sy
    wood = (110, 80, 55)
    b.box(p, (x0, y0, z0, x1, top - 0.2, z1), wood)
    frontb, backb = split_box(box, f, 1 - o.cls.back / _depth(o))
    b.box(p, heights(frontb, top - 0.2, top), col)  # the mattress
    b.box(p, backb, wood)  # the headboard
    return [p]


def _toilet(b: Builder, o: SceneObject, iid: int, world) -> list[Parts]:
    box = x0, y0, z0, x1, y1, z1 = o.box
    col = o.colour
    p = Parts(iid, box)
    frontb, backb = split_box(box, o.facing % 360, 0.62)
    b.box(p, heights(backb, y0 + 0.35, y1), col)
    bx, bz = (frontb[0] + frontb[3]) / 2, (frontb[2] + frontb[5]) / 2
    rx = (frontb[3] - frontb[0]) / 2
    rz = (frontb[5] - frontb[2]) / 2
    b.cyl(p, bx, y0, bz, 0.42, min(rx, rz) * 0.7, min(rx, rz), col, cap=(200, 205, 210),
          rx=rx * 0.8, rz=rz * 0.8)
    return [p]


def _bin(b: Builder, o: SceneObject, iid: int, world) -> list[Parts]:
    """A garbage can or laundry hamper: a tapered cylinder, dark inside."""
    cx, cz, r = _round(o)
    p = Parts(iid, o.box)
    b.cyl(p, cx, o.box[1], cz, o.size[1], r * 0.85, r, o.colour, cap=darker(o.colour, 0.35))
    return [p]


def _tv_stand(b: Builder, o: SceneObject, iid: int, world) -> list[Parts]:
    sy, doors = o.size[1], darker(o.colour, 0.6)
    return _fronted(b, o, iid, [(0.05, 0.48, 0.05, sy - 0.05, doors), (0.52, 0.95, 0.05, sy - 0.05, doors)])


def _television(b: Builder, o: SceneObject, iid: int, world) -> list[Parts]:
    box = x0, y0, z0, x1, y1, z1 = o.box
    sy, col, f = o.size[1], o.colour, o.facing % 360
    cx, cz = (x0 + x1) / 2, (z0 + z1) / 2
    p = Parts(iid, box)
    frontb, _ = split_box(box, f, 0.5)
    screen_box = heights(frontb, y0 + 0.1, y1)
    b.box(p, screen_box, col)
    b.front_quad(p, screen_box, f, 0.04, 0.96, 0.03, sy - 0.13, (70, 130, 200) if o.is_toggled else (12, 12, 16))
    b.box(p, (cx - 0.12, y0, cz - 0.04, cx + 0.12, y0 + 0.1, cz + 0.04), darker(col, 0.8))
    return [p]


def _lamp(b: Builder, o: SceneObject, iid: int, world) -> list[Parts]:
    y0, y1 = o.box[1], o.box[4]
    cx, cz, r = _round(o)
    p = Parts(iid, o.box)
    shade_h = 0.18 if o.object_type == "DeskLamp" else 0.3
    b.cyl(p, cx, y0, cz, 0.03, r * 0.7, r * 0.7, (60, 60, 60), n=8)
    b.box(p, (cx - 0.012, y0 + 0.03, cz - 0.012, cx + 0.012, y1 - shade_h, cz + 0.012), (70, 70, 70))
    lampshade = (255, 240, 170) if o.is_toggled else darker(o.colour, 0.85)
    b.cyl(p, cx, y1 - shade_h, cz, shade_h, r, r * 0.6, lampshade, cap=darker(lampshade, 0.8), n=10)
    return [p]


def _house_plant(b: Builder, o: SceneObject, iid: int, world) -> list[Parts]:
    y0, sy = o.box[1], o.size[1]
    cx, cz, r = _round(o)
    p = Parts(iid, o.box)
    b.cyl(p, cx, y0, cz, sy * 0.35, r * 0.7, r * 0.85, (150, 80, 50), cap=(70, 50, 30))
    b.ellipsoid(p, (cx, y0 + sy * 0.65, cz), (r * 1.1, sy * 0.32, r * 1.1), o.colour, layer=1)
    return [p]


def _wall_picture(b: Builder, o: SceneObject, iid: int, world) -> list[Parts]:
    """Paintings, posters, mirrors and windows: a frame and what is inside it."""
    box, sy, col, f, t = o.box, o.size[1], o.colour, o.facing, o.object_type
    p = Parts(iid, box)
    frame = (90, 70, 50) if t == "Painting" else lighter(col, 1.1)
    b.box(p, box, frame)
    inner = {"Painting": col, "Poster": darker(col, 0.8), "Mirror": (215, 225, 232),
             "Window": (175, 215, 245) if b.light > 0 else col}[t]
    b.front_quad(p, box, f, 0.07, 0.93, 0.07, sy - 0.07, inner)
    if t == "Window":
        b.front_quad(p, box, f, 0.48, 0.52, 0.07, sy - 0.07, frame, out=0.008)
        b.front_quad(p, box, f, 0.07, 0.93, sy / 2 - 0.02, sy / 2 + 0.02, frame, out=0.008)
    if t == "Painting":
        b.front_quad(p, box, f, 0.2, 0.55, 0.2, sy * 0.6, lighter(col, 1.4), out=0.008)
    return [p]


def _light_switch(b: Builder, o: SceneObject, iid: int, world) -> list[Parts]:
    sy = o.size[1]
    lo, hi = (0.5, 0.7) if o.is_toggled else (0.3, 0.5)  # the toggle up or down
    return _fronted(b, o, iid, [(0.3, 0.7, sy * lo, sy * hi, (120, 120, 120), 0.006)])


def _stove_burner(b: Builder, o: SceneObject, iid: int, world) -> list[Parts]:
    cx, cz, r = _round(o)
    p = Parts(iid, o.box)
    knob_on = any(k.object_type == "StoveKnob" and k.is_toggled for k in world.objects.values())
    b.cyl(p, cx, o.box[1], cz, o.size[1], r, r, o.colour,
          cap=(190, 60, 30) if knob_on else lighter(o.colour, 1.4), n=12)
    return [p]


def _coffee_machine(b: Builder, o: SceneObject, iid: int, world) -> list[Parts]:
    """The body at the back; in front, the head above and the drip tray below."""
    y0, y1, col = o.box[1], o.box[4], o.colour
    frontb, backb = split_box(o.box, o.facing % 360, 0.5)
    p = Parts(iid, o.box)
    for part, colour in ((backb, col), (heights(frontb, y1 - 0.08, y1), col),
                         (heights(frontb, y0, y0 + 0.03), darker(col, 0.8))):
        b.box(p, part, colour)
    return [p]


def _toaster(b: Builder, o: SceneObject, iid: int, world) -> list[Parts]:
    box = x0, y0, z0, x1, y1, z1 = o.box
    sx, _, sz = o.size
    f = o.facing % 360
    p = Parts(iid, box)
    b.box(p, box, o.colour)
    for u in (0.3, 0.65):  # two bread slots on top
        if f % 180 == 0:
            ax = x0 + u * sx
            b.quad(p, [(ax - 0.015, y1 + 0.002, z0 + 0.04), (ax + 0.015, y1 + 0.002, z0 + 0.04),
                       (ax + 0.015, y1 + 0.002, z1 - 0.04), (ax - 0.015, y1 + 0.002, z1 - 0.04)],
                   (20, 20, 20), (0, 1, 0))
        else:
            az = z0 + u * sz
            b.quad(p, [(x0 + 0.04, y1 + 0.002, az - 0.015), (x1 - 0.04, y1 + 0.002, az - 0.015),
                       (x1 - 0.04, y1 + 0.002, az + 0.015), (x0 + 0.04, y1 + 0.002, az + 0.015)],
                   (20, 20, 20), (0, 1, 0))
    return [p]


def _ottoman(b: Builder, o: SceneObject, iid: int, world) -> list[Parts]:
    box = x0, y0, z0, x1, y1, z1 = o.box
    p = Parts(iid, box)
    b.box(p, box, o.colour)
    b.top_quad(p, x0 + 0.05, z0 + 0.05, x1 - 0.05, z1 - 0.05, y1 + 0.002, lighter(o.colour, 1.1))  # cushion
    return [p]


ShapeFn = Callable[[Builder, SceneObject, int, object], list]

BY_TYPE: dict[str, ShapeFn] = {
    "Cabinet": _cabinet, "Drawer": _drawer, "Fridge": _fridge, "Microwave": _microwave, "Safe": _safe,
    "Box": _box,
    "CounterTop": _plain, "Sink": _plain, "Bathtub": _plain, "StoveKnob": _plain, "Dresser": _plain,
    "TowelHolder": _plain, "HandTowelHolder": _plain, "ToiletPaperHanger": _plain,
    "SinkBasin": _basin, "BathtubBasin": _basin, "Faucet": _faucet,
    "DiningTable": _table, "SideTable": _table, "CoffeeTable": _table, "Desk": _table,
    "Shelf": _shelf, "Sofa": _seat, "ArmChair": _seat, "Bed": _bed, "Toilet": _toilet,
    "GarbageCan": _bin, "LaundryHamper": _bin, "TVStand": _tv_stand, "Television": _television,
    "DeskLamp": _lamp, "FloorLamp": _lamp, "HousePlant": _house_plant,
    "Painting": _wall_picture, "Poster": _wall_picture, "Mirror": _wall_picture, "Window": _wall_picture,
    "LightSwitch": _light_switch, "StoveBurner": _stove_burner, "CoffeeMachine": _coffee_machine,
    "Toaster": _toaster, "Ottoman": _ottoman,
}


# ----------------------------------------------------------------------------------------------
# pickupable things, by their catalogue shape: (builder, node, object) add to the node


def _sphere(b: Builder, p: Parts, o: SceneObject) -> None:
    x0, y0, z0, x1, y1, z1 = o.box
    sx, sy, sz = o.size
    cx, cz = (x0 + x1) / 2, (z0 + z1) / 2
    b.ellipsoid(p, (cx, y0 + sy / 2, cz), (sx / 2, sy / 2, sz / 2), o.colour)
    if o.object_type in ("Apple", "Tomato"):  # the stalk
        b.box(p, (cx - 0.004, y1 - 0.005, cz - 0.004, cx + 0.004, y1 + 0.015, cz + 0.004), (70, 50, 20), layer=1)


def _cylinder(b: Builder, p: Parts, o: SceneObject) -> None:
    x0, y0, z0, x1, y1, z1 = o.box
    sx, sy, sz = o.size
    cx, cz, col, t = (x0 + x1) / 2, (z0 + z1) / 2, o.colour, o.object_type
    r = min(sx, sz) / 2
    top_c = darker(col, 0.45) if o.cls.receptacle else lighter(col, 1.05)
    if t in ("Mug", "Kettle", "WateringCan"):  # narrower, with a handle
        r = min(sx, sz) / 2 * (0.78 if t == "Mug" else 0.7)
        off = r + 0.015
        if sx >= sz:
            hb = (cx + off - 0.012, y0 + sy * 0.25, cz - 0.008, cx + off + 0.012, y0 + sy * 0.8, cz + 0.008)
        else:
            hb = (cx - 0.008, y0 + sy * 0.25, cz + off - 0.012, cx + 0.008, y0 + sy * 0.8, cz + off + 0.012)
        b.box(p, hb, darker(col, 0.85))
    b.cyl(p, cx, y0, cz, sy, r, r, col, cap=top_c)


def _disc(b: Builder, p: Parts, o: SceneObject) -> None:
    x0, y0, z0, x1, y1, z1 = o.box
    sx, sy, sz = o.size
    r = min(sx, sz) / 2
    b.cyl(p, (x0 + x1) / 2, y0, (z0 + z1) / 2, max(sy, 0.01), r * (0.85 if o.object_type == "Plate" else 1.0), r,
          o.colour, cap=lighter(o.colour, 1.05), rx=sx / 2, rz=sz / 2)


def _bowl(b: Builder, p: Parts, o: SceneObject) -> None:
    x0, y0, z0, x1, y1, z1 = o.box
    sx, sy, sz = o.size
    cx, cz, t = (x0 + x1) / 2, (z0 + z1) / 2, o.object_type
    r = min(sx, sz) / 2
    if t == "Pan":  # the handle
        if sx >= sz:
            hb = (cx + r, y0 + sy * 0.5, cz - 0.012, cx + r + 0.16, y0 + sy * 0.8, cz + 0.012)
        else:
            hb = (cx - 0.012, y0 + sy * 0.5, cz + r, cx + 0.012, y0 + sy * 0.8, cz + r + 0.16)
        b.box(p, hb, (30, 30, 30))
    b.cyl(p, cx, y0, cz, sy, r * (0.6 if t == "Bowl" else 0.95), r, o.colour, cap=darker(o.colour, 0.6))


def _cone(b: Builder, p: Parts, o: SceneObject) -> None:
    x0, y0, z0, x1, y1, z1 = o.box
    sx, sy, sz = o.size
    cx, cz, col, t = (x0 + x1) / 2, (z0 + z1) / 2, o.colour, o.object_type
    r = min(sx, sz) / 2
    if t in ("WineBottle", "Glassbottle", "SoapBottle", "SprayBottle"):  # body and neck
        b.cyl(p, cx, y0, cz, sy * 0.62, r, r, col, cap=darker(col, 0.9))
        b.cyl(p, cx, y0 + sy * 0.62, cz, sy * 0.38, r * 0.9, r * 0.3, darker(col, 0.85), cap=darker(col, 0.5))
    elif t == "TeddyBear":  # body and head
        b.ellipsoid(p, (cx, y0 + sy * 0.3, cz), (sx / 2, sy * 0.3, sz / 2), col)
        b.ellipsoid(p, (cx, y0 + sy * 0.78, cz), (sx * 0.32, sy * 0.22, sx * 0.32), lighter(col, 1.1))
    elif t in ("Plunger", "ScrubBrush"):  # head and stick
        b.cyl(p, cx, y0, cz, sy * 0.22, r, r * 0.8, col, cap=darker(col, 0.8))
        b.box(p, (cx - 0.012, y0 + sy * 0.22, cz - 0.012, cx + 0.012, y1, cz + 0.012), (170, 130, 80))
    else:  # statue, vase
        b.cyl(p, cx, y0, cz, sy * 0.7, r * 0.6, r, col, cap=darker(col, 0.7))
        b.cyl(p, cx, y0 + sy * 0.7, cz, sy * 0.3, r, r * 0.5, col, cap=darker(col, 0.5))


_HANDLES = {"Knife": (35, 30, 30), "Spatula": (30, 30, 30)}


def _thin(b: Builder, p: Parts, o: SceneObject) -> None:
    """Knives, spoons, bats...: a handle and a blade along the longer side."""
    x0, y0, z0, x1, y1, z1 = o.box
    sx, sy, sz = o.size
    cx, cz, col, t = (x0 + x1) / 2, (z0 + z1) / 2, o.colour, o.object_type
    along_x = sx >= sz
    L = sx if along_x else sz
    hfrac = 0.35
    if along_x:
        hb = (x0, y0, z0, x0 + hfrac * L, y1, z1)
        bl = (x0 + hfrac * L, y0, z0, x1, y0 + sy * 0.6, z1)
    else:
        hb = (x0, y0, z0, x1, y1, z0 + hfrac * L)
        bl = (x0, y0, z0 + hfrac * L, x1, y0 + sy * 0.6, z1)
    if t in _HANDLES:
        handle = _HANDLES[t]
    else:
        handle = darker(col, 0.8 if t in ("ButterKnife", "BaseballBat") else 0.85)
    b.box(p, hb, handle)
    b.box(p, bl, col)
    if t in ("Spoon", "Ladle", "Spatula", "Fork"):  # the head at the blade's end
        ex, ez = (x1, cz) if along_x else (cx, z1)
        w = max(min(sx, sz), 0.03) * (1.5 if t != "Spatula" else 1.2)
        b.top_quad(p, ex - w, ez - w, ex + w, ez + w, y0 + 0.012, col)


def _slab(b: Builder, p: Parts, o: SceneObject) -> None:
    box = x0, y0, z0, x1, y1, z1 = o.box
    col = o.colour
    if o.object_type == "Laptop":
        b.box(p, (x0, y0, z0, x1, y0 + 0.02, z1), col)
        if o.is_open:
            _, back = split_box((x0, y0 + 0.02, z0, x1, y0 + 0.26, z1), o.facing % 360, 0.93)
            b.box(p, back, col)
            screen = (80, 140, 210) if o.is_toggled else (20, 22, 28)
            b.front_quad(p, back, o.facing % 360, 0.06, 0.94, 0.03, 0.22, screen, out=0.003)
        else:
            b.box(p, (x0, y0 + 0.02, z0, x1, y1, z1), darker(col, 0.9))
    else:  # tennis racket: frame + strings
        b.box(p, box, col)
        b.top_quad(p, x0 + 0.03, z0 + 0.03, x1 - 0.03, z1 - 0.03, y1 + 0.002, (230, 230, 200))


def _hanging(b: Builder, p: Parts, o: SceneObject) -> None:
    """Towels hang flat, with a stripe near the top."""
    b.box(p, o.box, o.colour)
    sy = o.size[1]
    b.front_quad(p, o.box, o.facing % 360, 0.0, 1.0, sy * 0.85, sy * 0.9, lighter(o.colour, 1.2), out=0.003)


def _small_box(b: Builder, p: Parts, o: SceneObject) -> None:
    """Box-shaped small things (bread, books, phones, remotes...)."""
    x0, y0, z0, x1, y1, z1 = o.box
    sx, _, sz = o.size
    col, t = o.colour, o.object_type
    b.box(p, o.box, col)
    if t == "Book":  # the pages
        b.box(p, (x0 - 0.002, y0 + 0.004, z0 - 0.002, x1 + 0.002, y1 - 0.004, z1 + 0.002), (240, 235, 220),
              only=("px", "nx", "pz", "nz"), layer=1)
    elif t in ("CellPhone", "RemoteControl", "AlarmClock"):  # a screen or a button panel
        m = 0.012
        b.top_quad(p, x0 + m, z0 + m, x1 - m, z1 - m, y1 + 0.002,
                   lighter(col, 1.6) if t != "CellPhone" else (35, 60, 90))
    elif t == "Bread":  # the crust
        b.ellipsoid(p, ((x0 + x1) / 2, y1 - 0.01, (z0 + z1) / 2), (sx / 2 * 0.95, 0.03, sz / 2 * 0.95),
                    darker(col, 0.9), layer=1)


BY_SHAPE: dict[str, Callable[[Builder, Parts, SceneObject], None]] = {
    "sphere": _sphere, "cylinder": _cylinder, "disc": _disc, "basin": _bowl, "cone": _cone,
    "thin": _thin, "slab": _slab, "quad": _hanging,
}


# The types whose look reads the world besides the object itself (a burner glows while any knob
# is on): the renderer caches their nodes per renderer, the others' across renderers.
READS_WORLD = frozenset({"StoveBurner"})


def make_parts(b: Builder, o: SceneObject, iid: int, world) -> list[Parts]:
    """Render nodes for one object: [node], or [interior, exterior] for open containers."""
    t = o.object_type
    if o.cls.container and o.is_open and t not in ("Box", "Drawer"):
        return _open_container(b, o, iid)
    by_type = BY_TYPE.get(t)
    if by_type is not None:
        return by_type(b, o, iid, world)
    p = Parts(iid, o.box)
    BY_SHAPE.get(o.cls.shape, _small_box)(b, p, o)
    if o.is_dirty:  # a brown stain on top
        x0, _, z0, x1, y1, z1 = o.box
        r = min(o.size[0], o.size[2]) * 0.3
        b.ellipsoid(p, ((x0 + x1) / 2, y1 + 0.004, (z0 + z1) / 2), (r, 0.004, r), (95, 75, 45), layer=1)
    return [p]


__all__ = ["Parts", "Builder", "make_parts", "READS_WORLD", "BY_TYPE", "BY_SHAPE", "shade", "split_box", "heights",
           "side_strips", "darker", "lighter"]
