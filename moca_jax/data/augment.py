"""Image augmentation for MOCA's DA: colour swap and the AutoAugment ImageNet policy.

NumPy/OpenCV re-implementations (no PIL) of the operations that MOCA/ABP apply to each frame
before the frozen encoder:

- colour swap: a random permutation of the RGB channels, drawn independently per frame, the
  identity included (probability 1/6), as ABP's `color_swap`;
- AutoAugment ImageNet policy (Cubuk et al. 2019, Table 9; the DeepVoltaire `ImageNetPolicy` that
  ABP uses): per frame, one of 25 sub-policies of two (operation, probability, magnitude index)
  steps; geometric operations fill with grey (128, 128, 128).

The PIL semantics are matched: enhancement operations blend with PIL's degenerate images
(greyscale, mean grey, black, smoothed), `equalize` follows PIL's lookup-table rule, geometric
transforms use nearest-neighbour sampling. Every random draw comes from an explicit
`numpy.random.Generator`, and `frame_rng` derives one per (trajectory, variant, frame) so an
augmented trajectory is reproducible in any process and in any order.

Images are (H, W, 3) uint8 RGB.
"""

from __future__ import annotations

import re
import zlib
from typing import Callable

import cv2
import numpy as np

FILL = (128, 128, 128)  # AutoAugment's fill colour for pixels a geometric transform uncovers


# ----------------------------------------------------------------------------------------------
# seeding


def frame_rng(seed: int, trajectory: str, variant: str, frame: int) -> np.random.Generator:
    """The generator for one frame of one variant of one trajectory (stable across processes)."""
    key = [int(seed) & 0xFFFFFFFF, zlib.crc32(trajectory.encode()), zlib.crc32(variant.encode()), int(frame)]
    return np.random.default_rng(key)


# ----------------------------------------------------------------------------------------------
# pixel operations (PIL ImageOps / ImageEnhance semantics)


def _check(img: np.ndarray) -> np.ndarray:
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) uint8 RGB image, got {img.dtype} {img.shape}")
    return img


def invert(img: np.ndarray) -> np.ndarray:
    return 255 - _check(img)


def posterize(img: np.ndarray, bits: int) -> np.ndarray:
    """Keep the `bits` most significant bits of every channel value."""
    bits = int(bits)
    if not 1 <= bits <= 8:
        raise ValueError(f"posterize bits must be in 1..8, got {bits}")
    mask = np.uint8((0xFF << (8 - bits)) & 0xFF)
    return _check(img) & mask


def solarize(img: np.ndarray, threshold: float) -> np.ndarray:
    """Invert every value at or above `threshold` (PIL: v < threshold stays)."""
    img = _check(img)
    return np.where(img < threshold, img, 255 - img).astype(np.uint8)


def autocontrast(img: np.ndarray) -> np.ndarray:
    """Stretch each channel so its minimum maps to 0 and its maximum to 255 (cutoff 0)."""
    img = _check(img)
    out = np.empty_like(img)
    for c in range(3):
        ch = img[..., c]
        lo, hi = int(ch.min()), int(ch.max())
        if hi <= lo:
            out[..., c] = ch
            continue
        scale = 255.0 / (hi - lo)
        lut = np.clip((np.arange(256) - lo) * scale, 0, 255).astype(np.int64)  # PIL truncates
        lut[: lo + 1] = 0
        out[..., c] = lut.astype(np.uint8)[ch]
    return out


def equalize(img: np.ndarray) -> np.ndarray:
    """Histogram equalisation per channel, with PIL's lookup-table rule."""
    img = _check(img)
    out = np.empty_like(img)
    for c in range(3):
        ch = img[..., c]
        hist = np.bincount(ch.ravel(), minlength=256)
        nonzero = hist[hist > 0]
        step = (int(nonzero.sum()) - int(nonzero[-1])) // 255
        if step == 0:
            out[..., c] = ch
            continue
        # lut[i] = (pixels below value i + step // 2) // step
        below = np.concatenate([[0], np.cumsum(hist)[:-1]])
        lut = np.minimum((below + step // 2) // step, 255).astype(np.uint8)
        out[..., c] = lut[ch]
    return out


def _grey(img: np.ndarray) -> np.ndarray:
    """PIL's RGB -> L conversion (ITU-R 601-2 luma, integer rounding)."""
    r, g, b = (img[..., i].astype(np.int32) for i in range(3))
    return ((r * 19595 + g * 38470 + b * 7471 + 0x8000) >> 16).astype(np.uint8)


def _blend(degenerate: np.ndarray, img: np.ndarray, factor: float) -> np.ndarray:
    """PIL ImageEnhance: degenerate + factor * (img - degenerate), clipped."""
    out = degenerate.astype(np.float32) + factor * (img.astype(np.float32) - degenerate.astype(np.float32))
    return np.clip(out, 0, 255).astype(np.uint8)


def color(img: np.ndarray, factor: float) -> np.ndarray:
    """Saturation: 0 gives the greyscale image, 1 the original."""
    img = _check(img)
    return _blend(np.repeat(_grey(img)[..., None], 3, axis=2), img, factor)


def contrast(img: np.ndarray, factor: float) -> np.ndarray:
    """0 gives a uniform image of the mean grey level, 1 the original."""
    img = _check(img)
    mean = int(_grey(img).mean() + 0.5)
    return _blend(np.full_like(img, mean), img, factor)


def brightness(img: np.ndarray, factor: float) -> np.ndarray:
    """0 gives black, 1 the original."""
    img = _check(img)
    return _blend(np.zeros_like(img), img, factor)


def sharpness(img: np.ndarray, factor: float) -> np.ndarray:
    """Blend with PIL's SMOOTH-filtered image (border pixels kept): <1 blurs, >1 sharpens."""
    img = _check(img)
    kernel = np.array([[1, 1, 1], [1, 5, 1], [1, 1, 1]], np.float32) / 13.0
    smooth = cv2.filter2D(img.astype(np.float32), -1, kernel, borderType=cv2.BORDER_REPLICATE)
    smooth = np.clip(np.round(smooth), 0, 255).astype(np.uint8)
    smooth[0, :], smooth[-1, :], smooth[:, 0], smooth[:, -1] = img[0, :], img[-1, :], img[:, 0], img[:, -1]
    return _blend(smooth, img, factor)


def _affine(img: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """Warp with a 2x3 matrix mapping OUTPUT (x, y) to INPUT (x, y), as PIL's `transform`
    (nearest: the output pixel centre (x + .5, y + .5) maps to a source point, truncated)."""
    h, w = img.shape[:2]
    (a, b, c), (d, e, f) = np.asarray(matrix, np.float64)
    y, x = np.mgrid[:h, :w] + 0.5
    xs, ys = a * x + b * y + c, d * x + e * y + f
    inside = (xs >= 0) & (xs < w) & (ys >= 0) & (ys < h)
    out = np.empty_like(img)
    out[:] = FILL
    out[inside] = img[ys[inside].astype(np.int64), xs[inside].astype(np.int64)]
    return out


def shear_x(img: np.ndarray, shear: float) -> np.ndarray:
    """Output (x, y) samples input (x + shear * y, y)."""
    return _affine(_check(img), np.array([[1, shear, 0], [0, 1, 0]]))


def shear_y(img: np.ndarray, shear: float) -> np.ndarray:
    """Output (x, y) samples input (x, y + shear * x)."""
    return _affine(_check(img), np.array([[1, 0, 0], [shear, 1, 0]]))


def translate_x(img: np.ndarray, pixels: float) -> np.ndarray:
    """Output (x, y) samples input (x + pixels, y): content moves left for pixels > 0."""
    return _affine(_check(img), np.array([[1, 0, pixels], [0, 1, 0]]))


def translate_y(img: np.ndarray, pixels: float) -> np.ndarray:
    return _affine(_check(img), np.array([[1, 0, 0], [0, 1, pixels]]))


def rotate(img: np.ndarray, degrees: float) -> np.ndarray:
    """Counter-clockwise rotation about the image centre (PIL `rotate`), uncovered pixels grey."""
    img = _check(img)
    h, w = img.shape[:2]
    # Centre of the pixel grid, so that 90-degree turns of a square image are exact.
    matrix = cv2.getRotationMatrix2D(((w - 1) / 2.0, (h - 1) / 2.0), degrees, 1.0)
    return cv2.warpAffine(img, matrix, (w, h), flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                          borderValue=FILL)


# ----------------------------------------------------------------------------------------------
# AutoAugment ImageNet policy

# Magnitude index 0..9 -> operation argument (the AutoAugment paper's ranges).
_RANGES: dict[str, np.ndarray] = {
    "shearX": np.linspace(0, 0.3, 10),
    "shearY": np.linspace(0, 0.3, 10),
    "translateX": np.linspace(0, 150 / 331, 10),  # fraction of the image width
    "translateY": np.linspace(0, 150 / 331, 10),
    "rotate": np.linspace(0, 30, 10),
    "color": np.linspace(0.0, 0.9, 10),
    "posterize": np.round(np.linspace(8, 4, 10), 0).astype(int),
    "solarize": np.linspace(256, 0, 10),
    "contrast": np.linspace(0.0, 0.9, 10),
    "sharpness": np.linspace(0.0, 0.9, 10),
    "brightness": np.linspace(0.0, 0.9, 10),
    "autocontrast": np.zeros(10),
    "equalize": np.zeros(10),
    "invert": np.zeros(10),
}


def _sign(rng: np.random.Generator) -> float:
    return 1.0 if rng.random() < 0.5 else -1.0


# name -> (img, magnitude, rng) -> img; the random sign is drawn where the policy draws one.
OPERATIONS: dict[str, Callable[[np.ndarray, float, np.random.Generator], np.ndarray]] = {
    "shearX": lambda img, m, rng: shear_x(img, m * _sign(rng)),
    "shearY": lambda img, m, rng: shear_y(img, m * _sign(rng)),
    "translateX": lambda img, m, rng: translate_x(img, m * img.shape[1] * _sign(rng)),
    "translateY": lambda img, m, rng: translate_y(img, m * img.shape[0] * _sign(rng)),
    "rotate": lambda img, m, rng: rotate(img, m),
    "color": lambda img, m, rng: color(img, 1 + m * _sign(rng)),
    "posterize": lambda img, m, rng: posterize(img, int(m)),
    "solarize": lambda img, m, rng: solarize(img, m),
    "contrast": lambda img, m, rng: contrast(img, 1 + m * _sign(rng)),
    "sharpness": lambda img, m, rng: sharpness(img, 1 + m * _sign(rng)),
    "brightness": lambda img, m, rng: brightness(img, 1 + m * _sign(rng)),
    "autocontrast": lambda img, m, rng: autocontrast(img),
    "equalize": lambda img, m, rng: equalize(img),
    "invert": lambda img, m, rng: invert(img),
}

# The 25 sub-policies of the ImageNet policy: ((op, probability, magnitude index), (op, p, m)).
IMAGENET_POLICY: tuple[tuple[tuple[str, float, int], tuple[str, float, int]], ...] = (
    (("posterize", 0.4, 8), ("rotate", 0.6, 9)),
    (("solarize", 0.6, 5), ("autocontrast", 0.6, 5)),
    (("equalize", 0.8, 8), ("equalize", 0.6, 3)),
    (("posterize", 0.6, 7), ("posterize", 0.6, 6)),
    (("equalize", 0.4, 7), ("solarize", 0.2, 4)),
    (("equalize", 0.4, 4), ("rotate", 0.8, 8)),
    (("solarize", 0.6, 3), ("equalize", 0.6, 7)),
    (("posterize", 0.8, 5), ("equalize", 1.0, 2)),
    (("rotate", 0.2, 3), ("solarize", 0.6, 8)),
    (("equalize", 0.6, 8), ("posterize", 0.4, 6)),
    (("rotate", 0.8, 8), ("color", 0.4, 0)),
    (("rotate", 0.4, 9), ("equalize", 0.6, 2)),
    (("equalize", 0.0, 7), ("equalize", 0.8, 8)),
    (("invert", 0.6, 4), ("equalize", 1.0, 8)),
    (("color", 0.6, 4), ("contrast", 1.0, 8)),
    (("rotate", 0.8, 8), ("color", 1.0, 2)),
    (("color", 0.8, 8), ("solarize", 0.8, 7)),
    (("sharpness", 0.4, 7), ("invert", 0.6, 8)),
    (("shearX", 0.6, 5), ("equalize", 1.0, 9)),
    (("color", 0.4, 0), ("equalize", 0.6, 3)),
    (("equalize", 0.4, 7), ("solarize", 0.2, 4)),
    (("solarize", 0.6, 5), ("autocontrast", 0.6, 5)),
    (("invert", 0.6, 4), ("equalize", 1.0, 8)),
    (("color", 0.6, 4), ("contrast", 1.0, 8)),
    (("equalize", 0.8, 8), ("equalize", 0.6, 3)),
)
assert len(IMAGENET_POLICY) == 25


def apply_subpolicy(img: np.ndarray, index: int, rng: np.random.Generator) -> np.ndarray:
    """Sub-policy `index`: each of its two steps runs with its probability."""
    for op, prob, mag_idx in IMAGENET_POLICY[index]:
        if rng.random() < prob:
            img = OPERATIONS[op](img, _RANGES[op][mag_idx], rng)
    return img


def imagenet_policy(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One frame through the AutoAugment ImageNet policy (a uniformly drawn sub-policy)."""
    return apply_subpolicy(_check(img), int(rng.integers(len(IMAGENET_POLICY))), rng)


def swap_order(rng: np.random.Generator) -> np.ndarray:
    """(3,) the channel order `color_swap` draws: a uniform permutation, identity included."""
    return rng.permutation(3)


def color_swap(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A uniformly drawn permutation of the RGB channels (identity included)."""
    return np.ascontiguousarray(_check(img)[..., swap_order(rng)])


# ----------------------------------------------------------------------------------------------
# variants

_VARIANT = re.compile(r"^(orig|colorswap[1-9][0-9]*|autoaug[1-9][0-9]*)$")


def check_variant(variant: str) -> str:
    """'orig', 'colorswapK' or 'autoaugK' (K >= 1); anything else is a ValueError."""
    if not isinstance(variant, str) or not _VARIANT.match(variant):
        raise ValueError(f"unknown feature variant {variant!r}: expected 'orig', 'colorswapK' or 'autoaugK' (K >= 1)")
    return variant


def augment_frame(img: np.ndarray, variant: str, rng: np.random.Generator) -> np.ndarray:
    """Apply the augmentation a variant names ('orig' returns the frame unchanged)."""
    check_variant(variant)
    if variant == "orig":
        return img
    if variant.startswith("colorswap"):
        return color_swap(img, rng)
    return imagenet_policy(img, rng)


def augment_frames(frames_NHW3: np.ndarray, variant: str, *, seed: int, trajectory: str,
                   start: int = 0) -> np.ndarray:
    """Augment a trajectory's frames; frame i uses `frame_rng(seed, trajectory, variant, start + i)`."""
    check_variant(variant)
    if variant == "orig":
        return frames_NHW3
    return np.stack([augment_frame(f, variant, frame_rng(seed, trajectory, variant, start + i))
                     for i, f in enumerate(frames_NHW3)])


def channel_orders(n: int, variant: str, *, seed: int, trajectory: str, start: int = 0) -> np.ndarray | None:
    """(n, 3) the channel order of each of `augment_frames`' frames where the variant only
    reorders the RGB channels (frame i's augmented channel c is the original's channel
    `orders[i, c]`): 'orig' the identity, 'colorswapK' `color_swap`'s draws; None for
    'autoaugK'. What an encoder of per-channel sums needs instead of the augmented frames."""
    check_variant(variant)
    if variant == "orig":
        return np.tile(np.arange(3), (n, 1))
    if variant.startswith("colorswap"):
        return np.array([swap_order(frame_rng(seed, trajectory, variant, start + i)) for i in range(n)],
                        np.intp).reshape(n, 3)
    return None


__all__ = [
    "FILL", "frame_rng", "invert", "posterize", "solarize", "autocontrast", "equalize", "color",
    "contrast", "brightness", "sharpness", "shear_x", "shear_y", "translate_x", "translate_y",
    "rotate", "OPERATIONS", "IMAGENET_POLICY", "apply_subpolicy", "imagenet_policy", "swap_order", "color_swap",
    "check_variant", "augment_frame", "augment_frames", "channel_orders",
]
