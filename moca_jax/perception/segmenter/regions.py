"""Region proposals and their descriptors: the frame cut along its colour edges, and what each
piece looks like, where it is and what surrounds it.

Proposals (`propose`): an edge-preserving smoothing (a bilateral filter, which averages the
sensor noise and compression ringing of a flat surface but not across its outline), then an
edge wherever two neighbouring pixels differ by more than `threshold` in some channel; the
4-connected pieces between edges are the seeds, and a watershed on the smoothed frame gives the
edge pixels to the seeds they belong to. A region is never assumed to be one object: faces of
one box shaded differently are separate regions, which the classifier labels alike and
`instances` joins again. What is assumed is only that an object's outline is a colour edge
somewhere, which holds for noisy and JPEG-compressed frames as well (the segmenter report
measures both).

Descriptors (`describe`, `N_FEATURES` per region), all computed with one pass of bincounts
and integral images over the frame:
- size and shape: log area, bounding box (position and size as fractions of the frame), fill
  of the box, second moments (elongation, orientation), whether it touches the frame's edge;
- look: mean and spread of R, G, B, mean brightness and saturation, hue as a vector weighted
  by saturation;
- context: the mean colour (and its difference from the region's) of the box around the region
  (3x its size), of a band under it (what it stands on) and of a band above it;
- neighbours: the colour, brightness, saturation, hue and size of the regions it touches
  (averaged, weighted by the length of the shared outline), the same of the regions just under
  it, and how many regions it touches.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np

BILATERAL_D, BILATERAL_SIGMA_COLOR, BILATERAL_SIGMA_SPACE = 5, 25.0, 5.0
_KERNEL = np.ones((3, 3), np.uint8)


def smooth(rgb: np.ndarray) -> np.ndarray:
    return cv2.bilateralFilter(np.ascontiguousarray(rgb, np.uint8), BILATERAL_D, BILATERAL_SIGMA_COLOR,
                               BILATERAL_SIGMA_SPACE)


def propose(rgb: np.ndarray, threshold: float = 6.0) -> np.ndarray:
    """(H, W) int32 region labels 1..n (every pixel in one region) of an (H, W, 3) uint8 frame."""
    x = smooth(rgb)
    xi = x.astype(np.int16)
    edge = np.zeros(x.shape[:2], bool)
    edge[:-1] |= np.abs(np.diff(xi, axis=0)).max(-1) > threshold
    edge[:, :-1] |= np.abs(np.diff(xi, axis=1)).max(-1) > threshold
    _, seeds = cv2.connectedComponents((~edge).astype(np.uint8), connectivity=4)
    labels = cv2.watershed(x, seeds.astype(np.int32))
    # the watershed marks the lines between basins with -1 (and leaves nothing unlabelled when
    # there are seeds): give them a neighbouring basin
    for _ in range(4):
        lines = labels < 1
        if not lines.any():
            break
        grown = cv2.dilate(np.where(lines, 0, labels).astype(np.float32), _KERNEL).astype(np.int32)
        labels = np.where(lines, grown, labels)
    if (labels < 1).any():  # a frame without any seed (all edges), or a line no dilation reached
        labels[labels < 1] = 1
    # the seeds were numbered 1..n and each keeps its basin: consecutive unless one was lost
    present = np.bincount(labels.ravel())
    if (present[1:] == 0).any():
        lut = np.cumsum(present > 0) * (present > 0)
        labels = lut[labels]
    return labels.astype(np.int32)


def _box_mean(integral: np.ndarray, y0, x0, y1, x1) -> np.ndarray:
    """Mean of the image over boxes [y0, y1) x [x0, x1) (clipped, per region) from its integral
    image (H + 1, W + 1, C)."""
    H, W = integral.shape[0] - 1, integral.shape[1] - 1
    y0, x0, y1, x1 = (np.asarray(v).astype(np.int64) for v in (y0, x0, y1, x1))
    y0, y1 = np.clip(y0, 0, H), np.clip(y1, 0, H)
    x0, x1 = np.clip(x0, 0, W), np.clip(x1, 0, W)
    y1, x1 = np.maximum(y1, y0 + 1).clip(max=H), np.maximum(x1, x0 + 1).clip(max=W)
    y0, x0 = np.minimum(y0, y1 - 1), np.minimum(x0, x1 - 1)
    s = integral[y1, x1] - integral[y0, x1] - integral[y1, x0] + integral[y0, x0]
    return s / ((y1 - y0) * (x1 - x0))[:, None]


N_FEATURES = 60


@functools.lru_cache(maxsize=4)
def _coordinate_moments(H: int, W: int) -> tuple[np.ndarray, ...]:
    """y, x, y * y, x * x, x * y of every pixel, row-major (float64: region sums of squares reach 1e9)."""
    ys, xs = np.divmod(np.arange(H * W, dtype=np.float64), W)
    return ys, xs, ys * ys, xs * xs, xs * ys


# hue (OpenCV's 0..179, half degrees) as a unit vector
_HUE_COS = np.cos(np.arange(256) * (np.pi / 90.0))
_HUE_SIN = np.sin(np.arange(256) * (np.pi / 90.0))


def describe(rgb: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """(n, N_FEATURES) float32 descriptors of regions 1..n (every label present; see the module
    docstring): sums over each region by weighted bincounts, its box from one sort of the pixels."""
    H, W = labels.shape
    n = int(labels.max())
    lab = labels.ravel() - 1
    # a stable sort of 16-bit keys is a radix sort: linear in the pixels
    order = np.argsort(lab.astype(np.uint16) if n <= 65535 else lab, kind="stable")
    area = np.bincount(lab, minlength=n).astype(np.float64)
    starts = np.concatenate([[0], np.cumsum(area[:-1]).astype(np.int64)])
    a = np.maximum(area, 1)
    rgb = np.ascontiguousarray(rgb, np.uint8)
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV).reshape(-1, 3)
    f = rgb.reshape(-1, 3) / 255.0
    sat = hsv[:, 1] / 255.0
    # per-pixel quantities summed over each region: one weighted bincount each (no copies in
    # region order, which cost more than the sums)
    per_pixel = [*_coordinate_moments(H, W), f[:, 0], f[:, 1], f[:, 2], f[:, 0] ** 2, f[:, 1] ** 2, f[:, 2] ** 2,
                 hsv[:, 2] / 255.0, sat, _HUE_COS[hsv[:, 0]] * sat, _HUE_SIN[hsv[:, 0]] * sat]
    sums = np.stack([np.bincount(lab, weights=w, minlength=n) for w in per_pixel], 1) / a[:, None]
    rows, cols = np.divmod(order, W)  # the pixels' coordinates, in region order
    cy, cx, yy, xx, xy = sums[:, :5].T
    col, colsq, look = sums[:, 5:8], sums[:, 8:11], sums[:, 11:15]
    vyy, vxx, vxy = np.maximum(yy - cy ** 2, 0), np.maximum(xx - cx ** 2, 0), xy - cx * cy
    # bounding boxes: rows come sorted within a region's run, columns need their min / max
    y0, y1 = rows[starts], rows[np.concatenate([starts[1:], [H * W]]) - 1] + 1
    x0, x1 = np.minimum.reduceat(cols, starts), np.maximum.reduceat(cols, starts) + 1
    bh, bw = (y1 - y0).astype(np.float64), (x1 - x0).astype(np.float64)
    colstd = np.sqrt(np.maximum(colsq - col ** 2, 0))

    integral = cv2.integral(rgb).astype(np.float64) / 255.0  # (H+1, W+1, 3)
    around = _box_mean(integral, y0 - bh, x0 - bw, y1 + bh, x1 + bw)
    band = np.maximum(bh / 2, 2)
    below = _box_mean(integral, y1, x0, y1 + band, x1)
    above = _box_mean(integral, y0 - band, x0, y0, x1)

    edge_touch = ((y0 == 0) | (x0 == 0) | (y1 == H) | (x1 == W)).astype(np.float64)
    s = float(max(H, W))
    # the neighbours: each region's look averaged over the regions it touches (weighted by the
    # length of the shared outline), over those just under it, and how many it touches
    own = np.concatenate([col, look, (np.log(a) / np.log(H * W))[:, None]], 1)
    up, down = labels[:-1].ravel() - 1, labels[1:].ravel() - 1
    left, right = labels[:, :-1].ravel() - 1, labels[:, 1:].ravel() - 1
    v, h = up != down, left != right
    up, down, left, right = up[v], down[v], left[h], right[h]
    src, dst = np.concatenate([up, down, left, right]), np.concatenate([down, up, right, left])
    neighbours = _neighbour_mean(own, src, dst, n)
    under = _neighbour_mean(own, up, down, n)
    degree = np.log1p(np.bincount(np.unique(src * n + dst) // n, minlength=n))
    out = np.concatenate([
        np.stack([np.log(a) / np.log(H * W), cy / H, cx / W, y0 / H, x0 / W, y1 / H, x1 / W, bh / H, bw / W,
                  area / np.maximum(bh * bw, 1), np.log((bh + 1) / (bw + 1)),
                  np.sqrt(vyy) / s * 4, np.sqrt(vxx) / s * 4, vxy / np.maximum(np.sqrt(vxx * vyy), 1e-6),
                  edge_touch], 1),
        col, colstd, look,
        around, around - col, below, below - col, above, above - col,
        neighbours, under, degree[:, None]], 1)
    return out.astype(np.float32)


def _neighbour_mean(values: np.ndarray, src: np.ndarray, dst: np.ndarray, n: int) -> np.ndarray:
    """Per region r: the mean of `values[dst]` over the boundary pixel pairs (src = r, dst);
    a region with none gets its own values."""
    count = np.bincount(src, minlength=n).astype(np.float64)
    out = np.stack([np.bincount(src, weights=values[dst, k], minlength=n) for k in range(values.shape[1])], 1)
    return np.where(count[:, None] > 0, out / np.maximum(count, 1)[:, None], values)


def region_targets(labels: np.ndarray, classes: np.ndarray, n_classes: int) -> tuple[np.ndarray, np.ndarray]:
    """Per region (1..n): the class most of its pixels have in `classes` (H, W), and that share."""
    n = int(labels.max())
    counts = np.bincount((labels.ravel() - 1) * n_classes + classes.ravel(), minlength=n * n_classes)
    counts = counts.reshape(n, n_classes)
    target = counts.argmax(1)
    purity = counts[np.arange(n), target] / np.maximum(counts.sum(1), 1)
    return target.astype(np.int32), purity.astype(np.float32)


__all__ = ["propose", "describe", "region_targets", "smooth", "N_FEATURES"]
