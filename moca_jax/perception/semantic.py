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

import numpy as np

from moca_jax.alfred_spec import CLASSES
from moca_jax.perception.frames import class_map

N_CLASSES = len(CLASSES)
# Depths beyond this (metres) read as this: 20 MoveAheads, more than a walk to a target in view.
DEPTH_RANGE = 5.0
# Version of the feature definition: part of the cache key, so a change rebuilds the files.
SEMANTIC_VERSION = 1


def cell_edges(size: int, grid: int) -> np.ndarray:
    """(grid + 1,) pixel boundaries of the cells along one axis."""
    return (np.arange(grid + 1) * size) // grid


@functools.lru_cache(maxsize=8)
def _cell_index(H: int, W: int, grid: int) -> np.ndarray:
    """(H * W,) cell number (row-major) of every pixel, times N_CLASSES."""
    rows = np.searchsorted(cell_edges(H, grid), np.arange(H), side="right") - 1
    cols = np.searchsorted(cell_edges(W, grid), np.arange(W), side="right") - 1
    return ((rows[:, None] * grid + cols[None, :]) * N_CLASSES).ravel()


def semantic_channels(depth: bool = False) -> int:
    """Channels per cell: the classes, the colour and, with depth, its 2."""
    return N_CLASSES + 3 + (2 if depth else 0)


def _cell_reduce(ufunc, a: np.ndarray, grid: int) -> np.ndarray:
    """`ufunc` (np.add, np.minimum) over each cell's block of pixels: (grid, grid, ...)."""
    H, W = a.shape[:2]
    a = ufunc.reduceat(a, cell_edges(H, grid)[:-1], axis=0)
    return ufunc.reduceat(a, cell_edges(W, grid)[:-1], axis=1)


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
    classes = class_map(instances, objects)
    counts = np.bincount(_cell_index(H, W, grid) + classes.ravel(), minlength=grid * grid * N_CLASSES)
    counts = counts.reshape(grid, grid, N_CLASSES).astype(np.float64)
    pixels = counts.sum(-1, keepdims=True)
    occupancy = np.sqrt(counts / pixels)
    parts = [occupancy, _cell_reduce(np.add, rgb.astype(np.float64), grid) / pixels / 255.0]
    if depth is not None:
        d = np.minimum(np.asarray(depth, np.float64), DEPTH_RANGE) / DEPTH_RANGE
        parts.append(_cell_reduce(np.add, d, grid)[..., None] / pixels)
        parts.append(_cell_reduce(np.minimum, np.where(classes > 0, d, 1.0), grid)[..., None])
    return (np.concatenate(parts, -1) * scale).astype(np.float32)


class SemanticEncoder:
    """`encode(frames) -> (N, grid, grid, N_CLASSES + 3) float32` from frames with instances.

    Has the attributes feature extraction and the agent read from a frame encoder
    (`image_size`, `width`, `meta`, `feature_shape`): frames are used at the size they come in
    (`image_size` = the simulator's frame size), `needs_instances` tells feature extraction to
    hand over whole frames rather than RGB arrays, and `needs_depth` (with `depth=True`) that
    those frames must carry the rendered depth."""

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

    __call__ = encode


__all__ = ["SemanticEncoder", "semantic_grid", "semantic_channels", "cell_edges", "N_CLASSES", "SEMANTIC_VERSION",
           "DEPTH_RANGE"]
