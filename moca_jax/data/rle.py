"""ALFRED's run-length masks: `[[start, length], ...]` of True pixels over a row-major size x size grid.

Pixel `idx` is `(idx // size, idx % size)`. `encode` writes the runs in increasing order with no
zero-length runs (ALFRED's own encoder does the same), so `encode(decode(r)) == r` for such
input; `decode` also accepts overlapping or unordered runs, as long as each lies in the grid.
"""

from __future__ import annotations

import numpy as np

from moca_jax.alfred_spec import FRAME_SIZE
from moca_jax.data.schema import DataError


def decode(rle, size: int = FRAME_SIZE, *, where: str = "mask") -> np.ndarray:
    """(size, size) bool mask; a malformed run or one past the end of the grid is a `DataError`."""
    try:
        runs = np.asarray(rle, dtype=np.int64) if len(rle) else np.zeros((0, 2), np.int64)
    except (TypeError, ValueError):
        runs = None
    if runs is None or runs.ndim != 2 or runs.shape[1] != 2:
        raise DataError(f"{where}: expected an RLE mask [[start, length], ...] of integers")
    n = size * size
    starts, lengths = runs[:, 0], runs[:, 1]
    bad = (starts < 0) | (lengths < 0) | (starts + lengths > n)
    if bad.any():
        j = int(np.argmax(bad))
        raise DataError(f"{where}[{j}]: run {runs[j].tolist()} lies outside the {size}x{size} grid; "
                        f"expected 0 <= start and start + length <= {n}")
    # Mark run starts with +1 and run ends with -1; the running sum is the coverage count.
    delta = np.zeros(n + 1, np.int32)
    np.add.at(delta, starts, 1)
    np.add.at(delta, starts + lengths, -1)
    return (np.cumsum(delta[:n]) > 0).reshape(size, size)


def encode(mask: np.ndarray) -> list[list[int]]:
    """Runs of True pixels of a square (or any 2-D) mask, row-major."""
    flat = np.asarray(mask, dtype=bool).reshape(-1)
    padded = np.concatenate([[False], flat, [False]])
    edges = np.flatnonzero(padded[1:] != padded[:-1])
    starts, ends = edges[0::2], edges[1::2]
    return [[int(s), int(e - s)] for s, e in zip(starts, ends)]


def area(rle) -> int:
    """Number of True pixels (runs assumed disjoint, as ALFRED writes them)."""
    return int(sum(length for _, length in rle))


def centroid(rle, size: int = FRAME_SIZE) -> tuple[float, float]:
    """(x, y) mean pixel position of the mask, in pixels."""
    ys, xs = np.nonzero(decode(rle, size))
    if len(xs) == 0:
        return (-1.0, -1.0)
    return (float(xs.mean()), float(ys.mean()))


__all__ = ["decode", "encode", "area", "centroid"]
