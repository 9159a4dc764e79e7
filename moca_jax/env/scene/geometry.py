"""Geometry shared by the scene builders and the world rules: where a receptacle's contents rest,
where a new object fits, an object's footprint, and the navigable cells of a room."""

from __future__ import annotations

import random

import numpy as np

from moca_jax.env.scene.data import AGENT_RADIUS, GRID, SceneObject


def surface(obj: SceneObject) -> tuple[float, float, float, float, float, float] | None:
    """Where contents rest: (x0, z0, x1, z1, y, max_height) or None for non-receptacles."""
    c = obj.cls
    if not c.receptacle:
        return None
    x0, y0, z0, x1, y1, z1 = obj.box
    h = y1 - y0
    if c.holds == "inside":
        wall = 0.03 if c.shape != "basin" else 0.02
        y = y0 + (h * (1 - c.surface_frac) if c.surface_frac < 1.0 else wall)
        if c.shape == "basin":
            y = y0 + 0.02
        max_h = (y1 - wall) - y if c.shape != "basin" else 1.0
        rect = [x0 + wall, z0 + wall, x1 - wall, z1 - wall]
    else:
        y = y0 + h * c.surface_frac
        if c.shape in ("basin", "cylinder") and c.pickupable:
            y = y0 + 0.015  # contents sit inside a bowl, pot, mug
        max_h = 10.0
        m = 0.02
        rect = [x0 + m, z0 + m, x1 - m, z1 - m]
    if c.back > 0:  # keep the backrest / headboard free: it is on the side opposite `facing`
        f = obj.facing % 360
        if f == 0:
            rect[1] += c.back
        elif f == 180:
            rect[3] -= c.back
        elif f == 90:
            rect[0] += c.back
        else:
            rect[2] -= c.back
    return (rect[0], rect[1], rect[2], rect[3], y, max_h)


def overlap(a, b, gap=0.0) -> bool:
    """Do two (x0, z0, x1, z1) rectangles overlap (closer than `gap`)?"""
    return a[0] < b[2] + gap and b[0] < a[2] + gap and a[1] < b[3] + gap and b[1] < a[3] + gap


def footprint(obj: SceneObject) -> tuple[float, float, float, float]:
    x0, _, z0, x1, _, z1 = obj.box
    return (x0, z0, x1, z1)


def find_place(recep: SceneObject, obj_size: tuple[float, float, float], others: list[SceneObject],
               *, near: tuple[float, float] | None = None, rng: random.Random | None = None,
               step: float = 0.04, capacity: bool = True) -> tuple[float, float, float] | None:
    """A free bottom-centre position for an object of `obj_size` on/in `recep`, or None.

    `others` are the receptacle's current contents. Candidates lie on a grid over the surface;
    with `near` the closest free one to that point is taken (the world's deterministic rule),
    with `rng` a random free one (the generator's). Small containers with a capacity (a Mug, a
    StoveBurner) centre their single content and ignore its footprint. `capacity=False` leaves the
    class's capacity to the caller (the world asks `Scene.room`, which the rebuilt floor plans lift).
    """
    s = surface(recep)
    if s is None:
        return None
    x0, z0, x1, z1, y, max_h = s
    sx, sy, sz = obj_size
    c = recep.cls
    if capacity and c.room(len(others)) <= 0:
        return None
    if sy > max_h + 1e-6:
        return None
    if c.capacity == 1 or (c.pickupable and c.shape in ("cylinder",)):
        return ((x0 + x1) / 2, y, (z0 + z1) / 2)
    if sx > x1 - x0 or sz > z1 - z0:
        if c.capacity:  # a bowl or plate holds what overhangs it
            cands = [((x0 + x1) / 2, (z0 + z1) / 2)] if not others else []
            return (cands[0][0], y, cands[0][1]) if cands else None
        return None
    xs = np.arange(x0 + sx / 2, x1 - sx / 2 + 1e-9, step)
    zs = np.arange(z0 + sz / 2, z1 - sz / 2 + 1e-9, step)
    if len(xs) == 0:
        xs = np.array([(x0 + x1) / 2])
    if len(zs) == 0:
        zs = np.array([(z0 + z1) / 2])
    gx, gz = np.meshgrid(xs, zs, indexing="ij")
    cand = np.stack([gx.ravel(), gz.ravel()], 1)
    ok = np.ones(len(cand), bool)
    for o in others:
        ox0, oz0, ox1, oz1 = footprint(o)
        ok &= ~((cand[:, 0] - sx / 2 < ox1 + 0.01) & (ox0 - 0.01 < cand[:, 0] + sx / 2)
                & (cand[:, 1] - sz / 2 < oz1 + 0.01) & (oz0 - 0.01 < cand[:, 1] + sz / 2))
    cand = cand[ok]
    if len(cand) == 0:
        return None
    if near is not None:
        d = (cand[:, 0] - near[0]) ** 2 + (cand[:, 1] - near[1]) ** 2
        i = int(np.argmin(d))
    elif rng is not None:
        i = rng.randrange(len(cand))
    else:
        i = 0
    return (float(cand[i, 0]), y, float(cand[i, 1]))


def compute_navigable(width: float, depth: float, blockers: list[tuple[float, float, float, float]],
                      start: tuple[int, int] | None = None) -> np.ndarray:
    """Cells whose agent disc is clear of walls and blocker rects, restricted to one component.

    The component is the one containing `start`, or the largest one.
    """
    nx, nz = int(round(width / GRID)) + 1, int(round(depth / GRID)) + 1
    xs = np.arange(nx) * GRID
    zs = np.arange(nz) * GRID
    gx, gz = np.meshgrid(xs, zs, indexing="ij")
    free = (gx >= AGENT_RADIUS + 0.05) & (gx <= width - AGENT_RADIUS - 0.05)
    free &= (gz >= AGENT_RADIUS + 0.05) & (gz <= depth - AGENT_RADIUS - 0.05)
    for (x0, z0, x1, z1) in blockers:
        dx = np.maximum(np.maximum(x0 - gx, gx - x1), 0.0)
        dz = np.maximum(np.maximum(z0 - gz, gz - z1), 0.0)
        free &= (dx * dx + dz * dz) >= AGENT_RADIUS ** 2
    return _component(free, start)


def _component(free: np.ndarray, start) -> np.ndarray:
    labels = np.zeros(free.shape, np.int32)
    best, best_n, n_lab = 0, 0, 0
    for seed_cell in ([start] if start is not None and free[start] else []) + [tuple(c) for c in np.argwhere(free)]:
        if labels[seed_cell]:
            continue
        n_lab += 1
        stack, n = [seed_cell], 0
        labels[seed_cell] = n_lab
        while stack:
            i, j = stack.pop()
            n += 1
            for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                a, b = i + di, j + dj
                if 0 <= a < free.shape[0] and 0 <= b < free.shape[1] and free[a, b] and not labels[a, b]:
                    labels[a, b] = n_lab
                    stack.append((a, b))
        if start is not None and seed_cell == start:
            return labels == n_lab
        if n > best_n:
            best, best_n = n_lab, n
    return labels == best if best else free & False

