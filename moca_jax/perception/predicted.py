"""Learned perception for the policy: the semantic grid's features predicted from pixels.

`perception.mode = 'predicted'` makes the same `grid` x `grid` x (119 + 3) features as
`perception.mode = 'semantic'` (`semantic.py`), with the class occupancy of a cell taken from
the learned region segmenter instead of the simulator's instance map: channel k is
`scale * sqrt(mean over the cell's pixels of P(class k))`, where a pixel's P is the class
distribution the segmenter gives its region (class 0, background, included: the channels of a
cell still sum to `scale ** 2` in square). The colour channels are the cell's mean RGB, as in
the semantic features. The policy code does not change; it sees only the RGB frame.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from moca_jax.perception.semantic import _cell_sums, _pixel_cells, semantic_channels


def predicted_grid(rgb: np.ndarray, labels: np.ndarray, region_probs: np.ndarray, grid: int,
                   scale: float) -> np.ndarray:
    """(grid, grid, N_CLASSES + 3) float32 features of one frame from its regions (labels
    (H, W) 1..n) and their class probabilities (n, N_CLASSES)."""
    H, W = labels.shape
    if H < grid or W < grid:
        raise ValueError(f"a {H}x{W} frame cannot be cut into a {grid}x{grid} grid")
    n = len(region_probs)
    cell = _pixel_cells(H, W, grid)  # (H * W,) cell number of each pixel
    # pixels of each region in each cell, then the cells' mean probabilities
    pairs = np.bincount(cell * n + (labels.ravel() - 1), minlength=grid * grid * n).reshape(grid * grid, n)
    pixels = pairs.sum(1, keepdims=True).astype(np.float64)
    # einsum, not `@`: a BLAS call this small costs less than the spinning of its idle threads
    occupancy = np.sqrt(np.clip(np.einsum("cr,rk->ck", pairs, region_probs.astype(np.float64)) / pixels, 0.0, 1.0))
    colour = _cell_sums(rgb, grid).reshape(grid * grid, 3) / pixels / 255.0
    return (np.concatenate([occupancy, colour], -1).reshape(grid, grid, -1) * scale).astype(np.float32)


class PredictedEncoder:
    """`encode(frames) -> (N, grid, grid, N_CLASSES + 3) float32` from RGB frames, through a
    `RegionSegmenter`. Has the attributes feature extraction and the agent read from a frame
    encoder; frames are used at the size they come in (`image_size` = the simulator's). (Two
    threads over a trajectory's frames were measured no faster: 23.7 against 21.8 ms a frame.)"""

    needs_instances = False
    runs_on_host = True  # NumPy and OpenCV: feature extraction runs one process per core
    needs_depth = False
    width = 0

    def __init__(self, segmenter, grid: int, scale: float, image_size: int, weights_digest: str = ""):
        if grid <= 0:
            raise ValueError(f"perception.semantic_grid must be positive, got {grid}")
        self.segmenter = segmenter
        self.grid, self.scale, self.image_size = grid, float(scale), image_size
        self.channels = semantic_channels(False)
        self.meta = {"source": f"predicted:v1:grid{grid}:scale{self.scale:g}:segmenter{weights_digest}", "width": 0}

    @property
    def feature_shape(self) -> tuple[int, int, int]:
        return (self.grid, self.grid, self.channels)

    def encode(self, frames: Sequence) -> np.ndarray:
        if not isinstance(frames, np.ndarray):  # Observations or Frames: only their RGB is read
            frames = np.stack([np.asarray(f.rgb, np.uint8) for f in frames]) if len(frames) else \
                np.zeros((0, self.image_size, self.image_size, 3), np.uint8)
        out = np.empty((len(frames), *self.feature_shape), np.float32)
        for i, rgb in enumerate(frames):
            labels, probs = self.segmenter.regions(rgb)
            out[i] = predicted_grid(rgb, labels, probs, self.grid, self.scale)
        return out

    __call__ = encode


__all__ = ["PredictedEncoder", "predicted_grid"]
