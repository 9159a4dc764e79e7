"""The segmenter network, its weights files, and inference: frames -> (class_id, mask, score).

SegNet gives per pixel an objectness logit, logits over the 118 object classes and an instance
boundary logit (`class_maps`); `instances_from_maps` turns the maps into instances. Weights files
(`moca_jax.segmenter.v2`): an `.npz` of the Flax variables and a `__meta__` JSON.
"""

from __future__ import annotations

import functools
import json
import os
from pathlib import Path

import cv2
import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from moca_jax.alfred_spec import CLASSES
from moca_jax.perception.convert import WeightsError, flatten, read_weights_file, unflatten
from moca_jax.perception.resnet import normalize
from moca_jax.util import atomic_path

N_CLASSES = len(CLASSES)
FORMAT = "moca_jax.segmenter.v2"


# ----------------------------------------------------------------------------------------------
# model


def _widths(width: int, levels: int) -> list[int]:
    return [width * 2 ** min(i, 3) for i in range(levels)]


class SegNet(nn.Module):
    """(N, S, S, 3) normalised -> (N, S, S, 1 + 118 + 1): objectness logit, object-class logits
    and an instance-boundary logit (see `class_maps`).

    The first convolution has stride `stem`: the U-Net works at S / stem and its logits are
    upsampled (bilinear) to S, so a larger input keeps small objects for the same CPU cost."""

    width: int = 16
    levels: int = 5
    stem: int = 2
    train: bool = False

    @nn.compact
    def __call__(self, x):
        he = nn.initializers.variance_scaling(2.0, "fan_in", "normal")

        def conv_bn(x, f, k=3, stride=1):
            x = nn.Conv(f, (k, k), strides=stride, use_bias=False, kernel_init=he)(x)
            return nn.relu(nn.BatchNorm(use_running_average=not self.train, momentum=0.9)(x))

        n, size = x.shape[0], x.shape[1]
        widths = _widths(self.width, self.levels)
        x = conv_bn(conv_bn(x, widths[0], stride=self.stem), widths[0])
        skips = [x]
        for f in widths[1:]:
            x = conv_bn(conv_bn(x, f, stride=2), f)
            skips.append(x)
        x = skips.pop()
        for i in reversed(range(self.levels - 1)):
            x = conv_bn(x, widths[i], k=1)  # narrow before upsampling: the costly layers are the wide ones
            _, h, w, c = x.shape
            x = jax.image.resize(x, (n, h * 2, w * 2, c), "bilinear") + skips[i]
            x = conv_bn(x, widths[i])
        out = nn.Conv(N_CLASSES + 1, (1, 1))(x)
        if self.stem > 1:
            out = jax.image.resize(out, (n, size, size, out.shape[-1]), "bilinear")
        return out


def init_variables(width: int, size: int, levels: int = 5, seed: int = 0, stem: int = 2) -> dict:
    """SegNet's variables drawn with NumPy (tracing `init` is slow on a CPU): He-normal conv
    kernels, LeCun-normal for the output layer, zero biases, unit BN scales and variances."""
    shapes = jax.eval_shape(lambda: SegNet(width, levels, stem).init(jax.random.PRNGKey(0),
                                                                     jnp.zeros((1, size, size, 3))))
    rng = np.random.default_rng(seed)

    def fill(path, leaf):
        name = path[-1].key
        if name == "kernel":
            fan_in = int(np.prod(leaf.shape[:-1]))
            gain = 1.0 if len(path) == 3 else 2.0  # params/<output conv>/kernel vs the ReLU layers
            return (rng.standard_normal(leaf.shape) * np.sqrt(gain / fan_in)).astype(np.float32)
        if name in ("scale", "var"):
            return np.ones(leaf.shape, np.float32)
        return np.zeros(leaf.shape, np.float32)

    return jax.tree_util.tree_map_with_path(fill, dict(shapes))


@functools.lru_cache(maxsize=None)
def _predict_fn(width: int, levels: int, stem: int):
    """One jitted forward per architecture, shared by every Segmenter (fewer compiles).
    `bias` is added to the objectness logit (a traced argument: no recompile)."""
    model = SegNet(width, levels, stem, train=False)

    def predict(v, rgb, bias):
        out = model.apply(v, normalize(rgb))
        cls, conf = class_maps(out, bias)
        return cls, conf, jax.nn.sigmoid(out[..., N_CLASSES])

    return jax.jit(predict)


def check_size(size: int, levels: int = 5, key: str = "segmenter_size", stem: int = 2) -> None:
    if size % (stem * 2 ** (levels - 1)):
        raise ValueError(f"perception.{key}={size}: must be a multiple of {stem * 2 ** (levels - 1)} "
                         f"(segmenter_stem={stem} x 2 ** (segmenter_levels={levels} - 1))")



def class_maps(out, bias=0.0):
    """Network output -> (class map, confidence). Channel 0 is the objectness logit (object
    when > -bias), channels 1..118 score the object classes among themselves: deciding "is
    this an object" apart from "which one" keeps the 80 % of background pixels from drowning
    the class scores (a 119-way softmax sits for hundreds of steps at "all background")."""
    obj = jax.nn.sigmoid(out[..., 0] + bias)
    prob = jax.nn.softmax(out[..., 1:N_CLASSES], -1)
    cls = jnp.where(obj > 0.5, jnp.argmax(prob, -1) + 1, 0).astype(jnp.int32)
    return cls, obj * jnp.max(prob, -1)


# ----------------------------------------------------------------------------------------------
# weights files


def save_segmenter(path: str | os.PathLike, variables: dict, meta: dict) -> Path:
    path = Path(path)
    meta = {"format": FORMAT, **meta}
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez(tmp, __meta__=np.array(json.dumps(meta, sort_keys=True)),
                 **{k: np.asarray(v) for k, v in flatten(variables).items()})
    return path


def load_segmenter(path: str | os.PathLike) -> tuple[dict, dict]:
    arrays, meta = read_weights_file(path, "segmenter weights",
                                     "train them with `python -m moca_jax.perception segmenter --config C`")
    if meta.get("format") != FORMAT:
        raise WeightsError(f"{str(path)!r}: format {meta.get('format')!r}, expected {FORMAT!r}")
    return unflatten(arrays), meta


# ----------------------------------------------------------------------------------------------
# inference: instances from class + boundary maps


class Segmenter:
    """Frames -> per-instance (class_id, mask at frame size, score)."""

    def __init__(self, variables: dict, *, size: int, width: int, levels: int = 5, stem: int = 2, min_pixels: int = 16,
                 score_threshold: float = 0.05, batch_size: int = 8, background_bias: float = 0.0,
                 meta: dict | None = None):
        if set(variables) != {"params", "batch_stats"}:
            raise WeightsError(f"segmenter variables need 'params' and 'batch_stats', got {sorted(variables)}")
        self.variables = jax.tree_util.tree_map(jnp.asarray, variables)
        self.size, self.width, self.levels, self.stem = size, width, levels, stem
        self.min_pixels, self.score_threshold = min_pixels, score_threshold
        self.batch_size = batch_size
        self.background_bias = float(background_bias)
        self.meta = dict(meta or {})
        self._predict = _predict_fn(width, levels, stem)

    @classmethod
    def from_file(cls, path, **kw) -> "Segmenter":
        variables, meta = load_segmenter(path)
        kw.setdefault("background_bias", float(meta.get("background_bias", 0.0)))
        return cls(variables, size=int(meta["size"]), width=int(meta["width"]), levels=int(meta["levels"]),
                   stem=int(meta["stem"]),
                   meta={**meta, "path": str(path)}, **kw)

    def predict_maps(self, rgb_NHW3: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(classes, confidence, boundary probability), each (N, S, S)."""
        frames = np.asarray(rgb_NHW3, np.uint8)
        if frames.shape[1:3] != (self.size, self.size):
            frames = np.stack([cv2.resize(f, (self.size, self.size), interpolation=cv2.INTER_AREA) for f in frames])
        outs = []
        # Pad to a power of two up to batch_size: one frame (the agent's case) costs one frame,
        # and the number of compiled shapes stays small.
        rows = min(self.batch_size, 1 << max(0, (len(frames) - 1).bit_length()))
        for s in range(0, len(frames), rows):
            chunk = frames[s:s + rows]
            k = len(chunk)
            if k < rows:
                chunk = np.concatenate([chunk, np.zeros((rows - k, *chunk.shape[1:]), np.uint8)])
            outs.append([np.asarray(o)[:k] for o in self._predict(self.variables, chunk, self.background_bias)])
        return tuple(np.concatenate(parts) for parts in zip(*outs))

    def detect(self, rgb_NHW3: np.ndarray) -> list[list[tuple[int, np.ndarray, float]]]:
        """Per frame: [(class_id, (H, W) bool mask, score), ...], highest score first."""
        h, w = np.asarray(rgb_NHW3).shape[1:3]
        classes, conf, edge = self.predict_maps(rgb_NHW3)
        return [instances_from_maps(c, p, e, (h, w), self.min_pixels, self.score_threshold)
                for c, p, e in zip(classes, conf, edge)]


_KERNEL = np.ones((3, 3), np.uint8)


def instances_from_maps(classes: np.ndarray, conf: np.ndarray, edge: np.ndarray, out_hw: tuple[int, int],
                        min_pixels: int, score_threshold: float) -> list[tuple[int, np.ndarray, float]]:
    """Split each predicted class into instances at the predicted boundaries.

    Seeds are the 4-connected components of a class's pixels off the boundary; each grows back
    over the boundary pixels next to it (two passes, nearest seed first). Pixels no seed
    reaches (a thin object that is all boundary) form instances of their own, so nothing the
    class map found is lost."""
    s = classes.shape[0]
    scale = (out_hw[0] * out_hw[1]) / float(s * s)
    labels = np.zeros(classes.shape, np.int32)  # instance label per pixel (0 = none)
    info = []  # (class_id, score)
    for c in np.unique(classes):
        if c == 0:
            continue
        region = classes == c
        n, comp = cv2.connectedComponents((region & (edge < 0.5)).astype(np.uint8), connectivity=4)
        comp = comp.astype(np.int32)
        for _ in range(2):  # grow seeds over the boundary, one pixel per pass
            grown = cv2.dilate(comp.astype(np.float32), _KERNEL).astype(np.int32)
            comp = np.where(region & (comp == 0), grown, comp)
        rest = (region & (comp == 0)).astype(np.uint8)
        if rest.any():
            m_rest, comp_rest = cv2.connectedComponents(rest, connectivity=8)
            comp = np.where(comp_rest > 0, comp_rest + n - 1, comp)
            n += m_rest - 1
        # per-component area and mean confidence in one pass (a noisy map has many components)
        lab = comp[region]
        area = np.bincount(lab, minlength=n)
        score = np.bincount(lab, weights=conf[region], minlength=n) / np.maximum(area, 1)
        keep = np.flatnonzero((area * scale >= min_pixels) & (score >= score_threshold))
        keep = keep[keep > 0]
        if len(keep):
            lut = np.zeros(n, np.int32)
            lut[keep] = np.arange(len(info) + 1, len(info) + 1 + len(keep))
            labels = np.where(region, lut[comp], labels)
            info += [(int(c), float(score[k])) for k in keep]
    if not info:
        return []
    big = cv2.resize(labels, (out_hw[1], out_hw[0]), interpolation=cv2.INTER_NEAREST_EXACT)
    dets = [(c, big == i + 1, score) for i, (c, score) in enumerate(info)]
    dets = [d for d in dets if d[1].any()]
    return sorted(dets, key=lambda d: -d[2])

