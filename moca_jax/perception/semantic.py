"""Privileged perception: per-cell class occupancy from the simulator's instance map.

`perception.mode = 'semantic'` replaces the frozen ResNet-18 by `SemanticEncoder`, as
privileged-perception baselines in embodied AI do. It is a named departure from MOCA (which
sees through ImageNet ResNet-18 features) for CPU-sized runs, where an encoder pretrained for a
few minutes on simulator frames carries little (see docs/results.md).

A frame is cut into a `grid` x `grid` array of cells (row r covers pixel rows
[r*H//grid, (r+1)*H//grid), columns likewise). Each cell gets `N_CLASSES + 3` channels:

- channel k < 119: `scale * sqrt(fraction of the cell's pixels of MOCA class k)`, class 0
  being everything that is not an interactable object (walls, floor, fixtures). The square root
  lets a small, far object register (1 % of a cell gives 0.1 * scale, not 0.01 * scale);
- the next 3: `scale * (mean R, G, B of the cell) / 255`, the coarse look of walls and floor,
  which the instance map does not separate (and which colour-swap augmentation changes);
- with `perception.semantic_depth`, 2 more from the rendered depth d (metres, taken as
  min(d, DEPTH_RANGE) / DEPTH_RANGE): `scale *` the cell's mean depth, and `scale *` the depth of
  the cell's nearest interactable-object pixel (1 where it has none). They tell how far the
  walls and things in view are, which occupancy gives only through how much of a cell a thing
  covers; the policy needs it to stop a walk at the right step.

`scale` brings the feature norms near those of ResNet features, which the model's dynamic
filters expect (they divide by sqrt(C)). The features need the frames' instances, so they are
computed from `Frame`s or env `Observation`s, never from RGB alone.
"""

from __future__ import annotations

import functools
from typing import Sequence

import cv2
import numpy as np

from moca_jax.alfred_spec import CLASSES
from moca_jax.data.augment import augment_frames, channel_orders
from moca_jax.perception.frames import class_lut

N_CLASSES = len(CLASSES)
# Depths beyond this (metres) read as this: 20 MoveAheads, more than a walk to a target in view.
DEPTH_RANGE = 5.0
# Version of the feature definition: part of the cache key, so a change rebuilds the files.
SEMANTIC_VERSION = 1


def cell_edges(size: int, grid: int) -> np.ndarray:
    """(grid + 1,) pixel boundaries of the cells along one axis."""
    return (np.arange(grid + 1) * size) // grid


@functools.lru_cache(maxsize=8)
def _edges(size: int, grid: int) -> np.ndarray:
    """`cell_edges`, made once (read-only: it is shared)."""
    edges = cell_edges(size, grid)
    edges.flags.writeable = False
    return edges


@functools.lru_cache(maxsize=8)
def _pixel_cells(H: int, W: int, grid: int) -> np.ndarray:
    """(H * W,) intp cell number (row-major) of every pixel (read-only: it is shared)."""
    rows = np.searchsorted(cell_edges(H, grid), np.arange(H), side="right") - 1
    cols = np.searchsorted(cell_edges(W, grid), np.arange(W), side="right") - 1
    cells = (rows[:, None] * grid + cols[None, :]).ravel().astype(np.intp)
    cells.flags.writeable = False
    return cells


@functools.lru_cache(maxsize=8)
def _cell_pixels(H: int, W: int, grid: int) -> np.ndarray:
    """(grid, grid, 1) float64 number of pixels of each cell (read-only: it is shared)."""
    pixels = (np.diff(_edges(H, grid))[:, None] * np.diff(_edges(W, grid))[None, :])[..., None].astype(np.float64)
    pixels.flags.writeable = False
    return pixels


def semantic_channels(depth: bool = False) -> int:
    """Channels per cell: the classes, the colour and, with depth, its 2."""
    return N_CLASSES + 3 + (2 if depth else 0)


def _cell_reduce(ufunc, a: np.ndarray, grid: int) -> np.ndarray:
    """`ufunc` (np.add, np.minimum) over each cell's block of pixels: (grid, grid, ...)."""
    H, W = a.shape[:2]
    a = ufunc.reduceat(a, _edges(H, grid)[:-1], axis=0)
    return ufunc.reduceat(a, _edges(W, grid)[:-1], axis=1)


def _cell_sums(rgb: np.ndarray, grid: int) -> np.ndarray:
    """(grid, grid, 3) float64 sums of each cell's pixel values. Of uint8 pixels they are integers,
    so any order of summation gives the same exact floats; an int32 integral image (3x faster
    than float64 reductions) holds them while the frame's total stays below 2**31."""
    H, W = rgb.shape[:2]
    if rgb.dtype != np.uint8 or H * W * 255 >= 2 ** 31:
        return _cell_reduce(np.add, rgb.astype(np.float64), grid)
    corners = cv2.integral(np.ascontiguousarray(rgb))[_edges(H, grid)][:, _edges(W, grid)]  # (g+1, g+1, 3) int32
    return (corners[1:, 1:] - corners[:-1, 1:] - corners[1:, :-1] + corners[:-1, :-1]).astype(np.float64)


def _class_counts(instances: np.ndarray, objects: dict, grid: int) -> tuple[np.ndarray, np.ndarray]:
    """(grid, grid, N_CLASSES) float64 pixel counts of each class in each cell, and the class of
    each instance id (`class_lut`). The pixels are counted per (instance, cell), then the
    instances' counts summed per class: one pass over the pixels, no per-pixel class lookup."""
    g2 = grid * grid
    lut = class_lut(objects, int(instances.max(initial=0)) + 1)
    pairs = np.multiply(instances.ravel(), g2, dtype=np.intp)  # instance * g2 + cell
    pairs += _pixel_cells(*instances.shape, grid)
    per_instance = np.bincount(pairs, minlength=len(lut) * g2)
    counts = np.bincount((lut[:, None] * g2 + np.arange(g2)).ravel(), weights=per_instance,
                         minlength=N_CLASSES * g2)  # float64, exact: integers far below 2**53
    return np.ascontiguousarray(counts.reshape(N_CLASSES, grid, grid).transpose(1, 2, 0)), lut


def _colour(rgb: np.ndarray, grid: int) -> np.ndarray:
    """The colour channels (before `scale`): the cells' mean R, G, B over 255."""
    return _cell_sums(rgb, grid) / _cell_pixels(*rgb.shape[:2], grid) / 255.0


def semantic_grid(rgb: np.ndarray, instances: np.ndarray, objects: dict, grid: int,
                  scale: float, depth: np.ndarray | None = None) -> np.ndarray:
    """(grid, grid, N_CLASSES + 3 [+ 2 with depth]) float32 features of one frame (see the
    module docstring)."""
    H, W = instances.shape
    if rgb.shape[:2] != (H, W):
        raise ValueError(f"rgb {rgb.shape[:2]} and instances {(H, W)} differ in size")
    if depth is not None and depth.shape != (H, W):
        raise ValueError(f"depth {depth.shape} and instances {(H, W)} differ in size")
    if H < grid or W < grid:
        raise ValueError(f"a {H}x{W} frame cannot be cut into a {grid}x{grid} grid")
    counts, lut = _class_counts(instances, objects, grid)
    pixels = _cell_pixels(H, W, grid)  # = counts.sum(-1, keepdims=True), exactly
    parts = [np.sqrt(counts / pixels), _colour(rgb, grid)]
    if depth is not None:
        d = np.minimum(np.asarray(depth, np.float64), DEPTH_RANGE) / DEPTH_RANGE
        parts.append(_cell_reduce(np.add, d, grid)[..., None] / pixels)
        parts.append(_cell_reduce(np.minimum, np.where(lut[instances] > 0, d, 1.0), grid)[..., None])
    return (np.concatenate(parts, -1) * scale).astype(np.float32)


class SemanticEncoder:
    """`encode(frames) -> (N, grid, grid, N_CLASSES + 3) float32` from frames with instances.

    Has the attributes feature extraction and the agent read from a frame encoder
    (`image_size`, `width`, `meta`, `feature_shape`): frames are used at the size they come in
    (`image_size` = the simulator's frame size), `needs_instances` tells feature extraction to
    hand over whole frames rather than RGB arrays, and `needs_depth` (with `depth=True`) that
    those frames must carry the rendered depth. `encode_variants` makes a trajectory's DA
    variants at once, for feature extraction."""

    needs_instances = True
    runs_on_host = True  # NumPy and OpenCV: feature extraction runs one process per core
    width = 0

    def __init__(self, grid: int, scale: float, image_size: int, depth: bool = False):
        if grid <= 0:
            raise ValueError(f"perception.semantic_grid must be positive, got {grid}")
        self.grid = grid
        self.scale = float(scale)
        self.image_size = image_size
        self.needs_depth = bool(depth)
        self.channels = semantic_channels(depth)
        source = f"semantic:v{SEMANTIC_VERSION}:grid{grid}:scale{self.scale:g}"
        if depth:
            source += f":depth{DEPTH_RANGE:g}"
        self.meta = {"source": source, "width": 0}

    @property
    def feature_shape(self) -> tuple[int, int, int]:
        return (self.grid, self.grid, self.channels)

    def encode(self, frames: Sequence) -> np.ndarray:
        if isinstance(frames, np.ndarray):
            raise TypeError("perception.mode='semantic' needs the simulator's instance frames "
                            "(Frame or Observation objects with .instances), not an RGB array")
        out = np.empty((len(frames), *self.feature_shape), np.float32)
        for i, f in enumerate(frames):
            depth = None
            if self.needs_depth:
                depth = getattr(f, "depth", None)
                if depth is None:
                    raise ValueError("perception.semantic_depth needs frames with the rendered depth (an Env "
                                     "made with depth=True, or replay(..., depth=True)); this frame has none")
            out[i] = semantic_grid(np.asarray(f.rgb), np.asarray(f.instances), f.objects, self.grid, self.scale,
                                   depth)
        return out

    def encode_variants(self, frames: Sequence, variants: Sequence[str], *, seed: int,
                        trajectory: str) -> dict[str, np.ndarray]:
        """{variant: `encode` of the frames with their RGB as `augment_frames(rgb, variant,
        seed=seed, trajectory=trajectory)` makes it} (the instances and depth as they are), for
        less: only the colour channels differ between variants (augmentation leaves the
        instances and depth alone), and as each is made from its own RGB channel alone, a frame
        whose channels are only reordered (orig, colorswapK) has the original's reordered. Only
        autoaugK's frames are made."""
        frames = list(frames)
        base = self.encode(frames)  # 'orig'
        colour = slice(N_CLASSES, N_CLASSES + 3)
        out = {}
        for v in variants:
            orders = channel_orders(len(frames), v, seed=seed, trajectory=trajectory)
            feats = base.copy()
            if orders is not None:  # (N, 3): frame i's channel c is the original's channel orders[i, c]
                feats[..., colour] = np.take_along_axis(base[..., colour], orders[:, None, None, :], axis=-1)
            elif frames:  # autoaugK: the RGB really changes
                rgb = augment_frames(np.stack([np.asarray(f.rgb) for f in frames]), v, seed=seed,
                                     trajectory=trajectory)
                feats[..., colour] = [(_colour(x, self.grid) * self.scale).astype(np.float32) for x in rgb]
            out[v] = feats
        return out

    __call__ = encode


__all__ = ["SemanticEncoder", "semantic_grid", "semantic_channels", "cell_edges", "N_CLASSES", "SEMANTIC_VERSION",
           "DEPTH_RANGE"]
