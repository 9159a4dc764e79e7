"""Egocentric perspective renderer: RGB, per-pixel instance ids and, when asked, depth from one
painter's pass.

Objects are drawn from simple primitives (box faces, convex hulls of cylinders and cones,
ellipses for round things; what each type is made of is `shapes.py`) with OpenCV's
convex-polygon fills, far to near. The order comes
from a per-frame topological sort of the visible objects by separating axis (an object below
another, or on the far side of it along x or z, is drawn first; a container's interior before
its contents before its outside), so that things on and in receptacles, under counters and in
open fridges come out right without a per-pixel depth buffer. The same fills write the
instance ids, so the segmentation matches the picture exactly. Depth (`render(world, depth=True)`)
comes from the same pass too: each fill also writes its surface's number, and a pixel's depth is
where its ray meets that surface's plane (`_DepthPass`). Polygons are exact; the shapes drawn as
hulls and ellipses (cylinders, cones, round things) are given a plane facing the camera at their
mean depth, which is exact to within their size.

Closed containers hide their contents by construction: contents of a closed container are
never drawn. Appearance (room colours and patterns, light direction, tint, object colours)
comes from the Scene; the shapes add shading, lamp light and state cues (a running
microwave glows, an open fridge shows its shelves, a dirty mug has a brown stain). This module
keeps the camera, the room, the draw order and the drawing.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np

from moca_jax.env import objects as cat
from moca_jax.env.scene import CAMERA_HEIGHT, Scene, SceneObject
from moca_jax.env.shapes import READS_WORLD, Builder, Parts, darker, make_parts

# Compiled render nodes shared by every renderer of the process: a floor plan's furniture looks
# the same in each of its trajectories, and compiling it again for each was about a third of a
# replay's time. Keyed by the room's look and the object's state (`Renderer._key`); the types
# whose look reads the world besides the object (`shapes.READS_WORLD`) stay in each renderer's
# own cache, as before.
_SHARED_NODES: dict = {}
_SHARED_NODES_MAX = 10000  # about 7 KB each

NEAR = 0.08  # near clipping plane (m)
FAR = 30.0
DEFAULT_FOV = 90.0  # THOR's default field of view (degrees)


class _DepthPass:
    """The depth of one frame. Each fill also writes its surface's number into `surface` (0 =
    nothing drawn); a surface is kept as its inverse depth, affine in the pixel's ray
    (u, v) = (x/z, y/z): 1/z = a u + b v + e (from its plane n . X = d in camera space:
    (a, b, e) = n / d)."""

    def __init__(self, S: int, C: np.ndarray, R: np.ndarray):
        self.surface = np.zeros((S, S), np.int32)
        self.coefs: list[tuple[float, float, float]] = [(0.0, 0.0, 1.0 / FAR)]  # 0: nothing drawn
        self.C, self.R = C, R

    def node_planes(self, node: Parts) -> tuple[np.ndarray, np.ndarray]:
        """The node's polygon planes in camera space: normals (n, 3), offsets (n,)."""
        nw = node.planes[:, :3]
        return nw @ self.R.T, node.planes[:, 3] - nw @ self.C

    def add_plane(self, n, d: float, z: float) -> int:
        """A surface on the camera-space plane n . X = d; one seen edge-on (through the camera)
        or degenerate faces the camera at depth z instead."""
        if abs(d) < 1e-9 or not np.any(n):
            return self.add_facing(z)
        self.coefs.append((float(n[0]) / d, float(n[1]) / d, float(n[2]) / d))
        return len(self.coefs) - 1

    def add_facing(self, z: float) -> int:
        """A surface facing the camera at depth z."""
        self.coefs.append((0.0, 0.0, 1.0 / max(float(z), NEAR)))
        return len(self.coefs) - 1

    def depth(self, f: float, c: float) -> np.ndarray:
        """(S, S) float32 z-depth in metres, within [NEAR, FAR] (FAR where nothing was drawn)."""
        S = self.surface.shape[0]
        coefs = np.asarray(self.coefs, np.float32)
        ray = ((np.arange(S) - c) / f).astype(np.float32)
        s = self.surface
        # rows run down the image, so a row's y/z is -(row - c) / f
        inv = coefs[:, 0][s] * ray[None, :] - coefs[:, 1][s] * ray[:, None] + coefs[:, 2][s]
        with np.errstate(divide="ignore"):
            z = np.where(inv > 0, 1.0 / inv, FAR)
        return np.clip(z, NEAR, FAR).astype(np.float32)


class Renderer:
    """Renders a World from its agent's camera: `render(world) -> (rgb, instances, depth)`, depth
    being None unless asked for."""

    def __init__(self, scene: Scene, frame_size: int = 300, fov: float = DEFAULT_FOV):
        if frame_size <= 0:
            raise ValueError(f"frame_size must be positive, got {frame_size}")
        self.scene = scene
        self.S = int(frame_size)
        self.fov = float(fov)
        self.f = (self.S / 2) / math.tan(math.radians(self.fov) / 2)
        self.c = (self.S - 1) / 2
        self.b = Builder(scene.appearance)
        self._look = dataclasses.astuple(scene.appearance)  # what the shading reads besides the light
        self._cache: dict = {}
        self._room_light = None
        self._room: Parts | None = None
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
        p = Parts(0, (0, 0, 0, W, H, D), sortable=False)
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
            wall_lines.append(((a[0], 0.05, a[1]), (bb[0], 0.05, bb[1]), darker(ap.wall_colour, 0.6), 3))
        allr = lines + wall_lines
        self._lines = (np.array([[ln[0], ln[1]] for ln in allr], np.float64).reshape(-1, 2, 3),
                       [b.col(ln[2], (0, 1, 0)) for ln in allr], np.array([ln[3] for ln in allr], np.int32))
        self._room_fill = b.col(ap.wall_colour, None)
        self._room = p.compile()

    # -- objects ----------------------------------------------------------------------------------
    def _key(self, o: SceneObject, extra=()):
        return (o.object_id, o.position, o.size, o.facing, o.is_open, o.is_toggled, o.is_dirty,
                o.colour, self.b.light) + tuple(extra)

    def _parts(self, o: SceneObject, iid: int, world) -> list[Parts]:
        """Render nodes for one object: [node] or [interior, exterior] for open containers."""
        key = self._key(o, (iid,))
        if o.object_type in READS_WORLD:
            cache, limit = self._cache, 4000
        else:
            cache, limit, key = _SHARED_NODES, _SHARED_NODES_MAX, (self._look, *key)
        hit = cache.get(key)
        if hit is not None:
            return hit
        nodes = [p.compile() for p in make_parts(self.b, o, iid, world)]
        if len(cache) > limit:
            cache.clear()
        cache[key] = nodes
        return nodes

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

    def _draw(self, rgb, inst, node: Parts, C, R, iid=None, dep: _DepthPass | None = None):
        self._draw_many(rgb, inst, [node], C, R, iid, dep)

    def _draw_many(self, rgb, inst, nodes: list[Parts], C, R, iid=None, dep: _DepthPass | None = None):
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
                       int(node.iid if iid is None else iid), dep)
            off += nv

    def _emit(self, rgb, inst, node: Parts, C, Pc, Q, iid: int, dep: _DepthPass | None = None):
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
        if dep is not None:
            plane_n, plane_d = dep.node_planes(node)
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
                if dep is not None:
                    fill(dep.surface, q, dep.add_plane(plane_n[k], plane_d[k], Z[a:b].mean()), cv2.LINE_8, 4)
            elif kind == "hull":
                if zmin[k] < NEAR:
                    continue
                hull = cv2.convexHull(Q[a:b])
                fill(rgb, hull, colour, cv2.LINE_8, 4)
                fill(inst, hull, iid, cv2.LINE_8, 4)
                if dep is not None:
                    fill(dep.surface, hull, dep.add_facing(Z[a:b].mean()), cv2.LINE_8, 4)
                cap = node.caps[k]
                if cap is not None and C[1] > cap[3]:
                    q = Q[cap[0]:cap[1]]
                    fill(rgb, q, cap[2], cv2.LINE_8, 4)
                    fill(inst, q, iid, cv2.LINE_8, 4)
                    if dep is not None:
                        # a cap is level: the plane y = its height, in camera space
                        cap_d = cap[3] - C[1]
                        fill(dep.surface, q, dep.add_plane(dep.R[:, 1], cap_d, Z[cap[0]:cap[1]].mean()),
                             cv2.LINE_8, 4)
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
                if dep is not None:
                    cv2.ellipse(dep.surface, cen, axes, 0, 0, 360, dep.add_facing(z), -1, cv2.LINE_8, 4)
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
        forced = np.zeros((n, n), bool)
        if len(rel):
            before[rel[:, 1], rel[:, 0]] = False
            before[rel[:, 0], rel[:, 1]] = True
            forced[rel[:, 0], rel[:, 1]] = True
        np.fill_diagonal(before, False)
        np.fill_diagonal(forced, False)
        d = np.linalg.norm(np.maximum(np.maximum(lo - C, C - hi), 0), axis=1)
        indeg = before.sum(0).astype(np.int64)
        forced_in = forced.sum(0).astype(np.int64)
        done = np.zeros(n, bool)
        order = []
        for _ in range(n):
            free = (indeg == 0) & ~done
            if free.any():
                k = int(np.argmax(np.where(free, d, -1.0)))
            else:
                # a cycle of the geometric constraints: break it at the node with the fewest unmet,
                # the farthest of those, but never before what it is forced to follow (its container)
                cand = ~done & (forced_in == 0)
                if not cand.any():
                    cand = ~done
                least = indeg[cand].min()
                k = int(np.argmax(np.where(cand & (indeg == least), d, -1.0)))
            order.append(k)
            done[k] = True
            indeg -= before[k]
            forced_in -= forced[k]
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
                p = Parts(0, (x0, y0, z0, x1, y1, z1))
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

    def render(self, world, depth: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """(rgb uint8 (S, S, 3), instances int32 (S, S), depth) of the world from the agent's camera;
        depth is float32 (S, S) z-depth in metres with `depth=True` (the painter's pass records
        each pixel's surface, which costs a fill more per shape), else None."""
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
        dep = _DepthPass(self.S, C, R) if depth else None
        self._draw(rgb, inst, self._room, C, R, dep=dep)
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
                self._draw_many(rgb, inst, [nodes[sel[k]] for k in self._order(boxes[sel], C, r)], C, R,
                                dep=dep)
        if world.held is not None:
            self._draw_held(rgb, inst, world, C, R, dep)
        return rgb, inst, (dep.depth(self.f, self.c) if dep is not None else None)

    def _draw_held(self, rgb, inst, world, C, R, dep: _DepthPass | None = None):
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
            for p in make_parts(self.b, moved, world.instance_of[k], world):
                self._draw(rgb, inst, p, C, R, dep=dep)


__all__ = ["Renderer", "DEFAULT_FOV", "NEAR"]
