"""The region segmenter: image regions classified by a learned network, joined into instances.

A frame is cut into regions along its colour edges (`regions.propose`), each region is
described by its size, shape, look and surroundings (`regions.describe`), and a small network
(an MLP, trained on the regions of training-split frames, each labelled with the class most of
its pixels have) gives each region a distribution over the 119 classes (background included).
Adjacent regions whose most probable class is the same object class form one instance
(`instances_from_regions`); its mask is the regions' pixels at the frame's own resolution, its
score the area-weighted mean probability of that class. Like a Mask R-CNN, which scores every
box for every class above its threshold, an instance is also reported under each other class
whose probability reaches `secondary` (at that lower score): the agent's OCL, asking for a
class, finds a near miss instead of nothing.

Nothing here reads a frame's instance map at inference: `RegionSegmenter` takes RGB arrays.
Weights files (`moca_jax.segmenter.regions.v1`): an `.npz` of the MLP's layers, the feature
normalisation and a `__meta__` JSON.
"""

from __future__ import annotations

import json
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import optax

from moca_jax.alfred_spec import CLASSES
from moca_jax.perception import convert
from moca_jax.perception.convert import WeightsError
from moca_jax.perception.frames import Frame, class_map
from moca_jax.perception.segmenter.metrics import add_noise, jpeg
from moca_jax.perception.segmenter.regions import N_FEATURES, describe, propose, region_targets
from moca_jax.perception.trainer import train_loop
from moca_jax.util import atomic_path, progress_bar

N_CLASSES = len(CLASSES)
FORMAT = "moca_jax.segmenter.regions.v1"


# ----------------------------------------------------------------------------------------------
# training data


@dataclass
class RegionData:
    """The regions of the training frames: descriptors, majority class and its pixel share."""

    features: np.ndarray  # (M, N_FEATURES) float32
    targets: np.ndarray  # (M,) int32 class id (0 = background)
    purity: np.ndarray  # (M,) float32 share of the region's pixels that have its target class


# Training-frame degradation (`region_data(augment=...)`): sensor noise of sigma up to
# NOISE_MAX levels, or JPEG compression at a quality in JPEG_QUALITY, half each.
NOISE_MAX, JPEG_QUALITY = 6.0, (70, 98)


def degrade(rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A randomly degraded copy of an (H, W, 3) uint8 frame (noise or JPEG, see above), so that
    the classifier learns the descriptors of regions as a camera would give them, not only the
    renderer's flat colours."""
    if rng.random() < 0.5:
        return add_noise(rgb, rng.uniform(1.0, NOISE_MAX), rng)
    return jpeg(rgb, int(rng.integers(*JPEG_QUALITY)))


def _frame_regions(frame: Frame, threshold: float, rng: np.random.Generator | None):
    rgb = frame.rgb if rng is None else degrade(frame.rgb, rng)
    labels = propose(rgb, threshold)
    target, purity = region_targets(labels, class_map(frame.instances, frame.objects), N_CLASSES)
    return describe(rgb, labels), target, purity


def region_data(frames: Iterable[Frame], threshold: float, *, augment: float = 0.0, seed: int = 0,
                total: int | None = None, workers: int = 2, progress: bool = True, chunk: int = 32) -> RegionData:
    """The regions of `frames` (an iterable: frames are described as they come and not kept); an
    `augment` share of the frames is degraded first (`degrade`), drawn from `seed` and the
    frame's position, so the result does not depend on `workers`."""
    feats, targets, purity = [], [], []
    bar = progress_bar(total=total, desc="segmenter regions", unit="frame", disable=not progress)
    it = iter(frames)
    done = 0

    def one(args):
        i, f = args
        rng = np.random.default_rng([seed, i])
        return _frame_regions(f, threshold, rng if augment and rng.random() < augment else None)

    with ThreadPoolExecutor(max(1, workers)) as pool:  # OpenCV and NumPy release the GIL
        while True:
            batch = [f for _, f in zip(range(chunk), it)]
            if not batch:
                break
            for x, t, p in pool.map(one, enumerate(batch, done)):
                feats.append(x)
                targets.append(t)
                purity.append(p)
            done += len(batch)
            bar.update(len(batch))
    bar.close()
    if not feats:
        raise ValueError("the region segmenter got no training frames")
    return RegionData(np.concatenate(feats), np.concatenate(targets), np.concatenate(purity))


def save_region_data(path: Path, data: RegionData) -> None:
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez(tmp, features=data.features, targets=data.targets, purity=data.purity)


def load_region_data(path: Path) -> RegionData | None:
    """A cached `region_data` result, or None when absent or unreadable (it is then rebuilt)."""
    if not path.is_file():
        return None
    try:
        with np.load(path) as z:
            data = RegionData(z["features"], z["targets"], z["purity"])
    except Exception:
        return None
    return data if data.features.ndim == 2 and data.features.shape[1] == N_FEATURES else None


# ----------------------------------------------------------------------------------------------
# the classifier


def init_mlp(sizes: list[int], seed: int) -> list[dict]:
    """He-normal weights, zero biases (LeCun-normal for the output layer)."""
    rng = np.random.default_rng(seed)
    layers = []
    for i, (m, n) in enumerate(zip(sizes[:-1], sizes[1:])):
        gain = 1.0 if i == len(sizes) - 2 else 2.0
        layers.append({"w": (rng.standard_normal((m, n)) * np.sqrt(gain / m)).astype(np.float32),
                       "b": np.zeros(n, np.float32)})
    return layers


def mlp_logits(layers, x):
    """Works on NumPy and JAX arrays alike."""
    for layer in layers[:-1]:
        x = x @ layer["w"] + layer["b"]
        x = x * (x > 0)
    return x @ layers[-1]["w"] + layers[-1]["b"]


def class_balance_weights(targets: np.ndarray, balance: float) -> np.ndarray:
    """Per class: (largest class count / its count) ** balance, normalised to a mean of 1 over
    the regions (so a class seen 100x less weighs 10x more per region at balance 0.5)."""
    counts = np.bincount(targets, minlength=N_CLASSES).astype(np.float64)
    w = np.where(counts > 0, (counts.max() / np.maximum(counts, 1)) ** balance, 0.0)
    return (w / max(float(w[targets].mean()), 1e-12)).astype(np.float32)


def train_classifier(data: RegionData, *, hidden: int, layers: int, steps: int, batch: int, lr: float,
                     balance: float, seed: int, work_dir: Path, checkpoint_every: int = 1000,
                     progress: bool = True) -> dict:
    """Train (or resume) the region MLP; returns {'layers', 'mean', 'std'}. Each region's loss is
    weighted by its class's balance weight and by its purity (a region split between classes
    teaches less)."""
    mean = data.features.mean(0)
    std = data.features.std(0) + 1e-6
    x = ((data.features - mean) / std).astype(np.float32)
    y = data.targets.astype(np.int32)
    w = (class_balance_weights(y, balance)[y] * data.purity).astype(np.float32)
    params = init_mlp([N_FEATURES] + [hidden] * layers + [N_CLASSES], seed)
    schedule = optax.warmup_cosine_decay_schedule(0.0, lr, max(1, steps // 20), max(2, steps), lr * 0.01)
    tx = optax.adamw(schedule, weight_decay=1e-4)

    @jax.jit
    def step(state, xb, yb, wb):
        params, opt = state

        def loss_fn(p):
            logits = mlp_logits(p, xb)
            nll = optax.softmax_cross_entropy_with_integer_labels(logits, yb)
            return (nll * wb).sum() / jnp.maximum(wb.sum(), 1e-6), logits

        (loss, logits), grads = jax.value_and_grad(loss_fn, has_aux=True)(params)
        updates, opt = tx.update(grads, opt, params)
        acc = (jnp.argmax(logits, -1) == yb).mean()
        return (optax.apply_updates(params, updates), opt), {"loss": loss, "region_acc": acc}

    def sample(rng):
        idx = rng.integers(len(x), size=batch)
        return x[idx], y[idx], w[idx]

    state = (params, jax.jit(tx.init)(params))
    state = train_loop(work_dir=work_dir, state=state, step_fn=step, sample=sample, steps=steps, seed=seed,
                       checkpoint_every=checkpoint_every, desc="segmenter", progress=progress, log_every=100)
    params = jax.device_get(state[0])
    return {"layers": [{k: np.asarray(v, np.float32) for k, v in layer.items()} for layer in params],
            "mean": mean.astype(np.float32), "std": std.astype(np.float32)}


# ----------------------------------------------------------------------------------------------
# weights files


def save_region_segmenter(path: str | os.PathLike, weights: dict, meta: dict) -> Path:
    path = Path(path)
    arrays = {"mean": weights["mean"], "std": weights["std"]}
    for i, layer in enumerate(weights["layers"]):
        arrays[f"w{i}"], arrays[f"b{i}"] = layer["w"], layer["b"]
    meta = {"format": FORMAT, **meta, "layers": len(weights["layers"])}
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez(tmp, __meta__=np.array(json.dumps(meta, sort_keys=True)), **arrays)
    return path


def read_weights_file(path: str | os.PathLike) -> tuple[dict, dict]:
    """(arrays, meta) of a segmenter weights file (either kind), with one clear error for a
    missing or unreadable one."""
    return convert.read_weights_file(path, "segmenter weights",
                                     "train them with `python -m moca_jax.perception segmenter --config C`")


def load_region_segmenter(path: str | os.PathLike) -> tuple[dict, dict]:
    arrays, meta = read_weights_file(path)
    if meta.get("format") != FORMAT:
        raise WeightsError(f"{str(path)!r}: format {meta.get('format')!r}, expected {FORMAT!r}")
    try:
        layers = [{"w": arrays[f"w{i}"], "b": arrays[f"b{i}"]} for i in range(int(meta["layers"]))]
        weights = {"layers": layers, "mean": arrays["mean"], "std": arrays["std"]}
    except KeyError as e:
        raise WeightsError(f"{str(path)!r}: missing array {e}") from None
    if weights["mean"].shape != (N_FEATURES,) or layers[-1]["w"].shape[1] != N_CLASSES:
        raise WeightsError(f"{str(path)!r}: made for {weights['mean'].shape[0]} region features and "
                           f"{layers[-1]['w'].shape[1]} classes, expected {N_FEATURES} and {N_CLASSES}")
    return weights, meta


# ----------------------------------------------------------------------------------------------
# inference


def instances_from_regions(labels: np.ndarray, probs: np.ndarray, *, min_pixels: int = 4,
                           score_threshold: float = 0.05,
                           secondary: float = 0.1) -> list[tuple[int, np.ndarray, float]]:
    """Detections [(class_id, (H, W) bool mask, score)], highest score first, from region labels
    1..n and their class probabilities (n, 119): adjacent regions of the same most probable
    object class form one instance (see the module docstring)."""
    best = probs.argmax(1)
    n = len(best)
    flat = labels.ravel() - 1
    area = np.bincount(flat, minlength=n).astype(np.float64)
    first = np.zeros(n, np.int64)
    first[flat] = np.arange(flat.size)  # one pixel of each region (which one does not matter)
    pixel_class = best[labels - 1]
    dets = []
    for c in np.unique(best):
        if c == 0:
            continue
        k, comp = cv2.connectedComponents((pixel_class == c).astype(np.uint8), connectivity=4)
        members = np.flatnonzero(best == c)
        inst = comp.ravel()[first[members]]  # a region lies whole in one component of its class
        for i in range(1, k):
            regs = members[inst == i]
            a = area[regs]
            if a.sum() < min_pixels:
                continue
            q = (probs[regs] * a[:, None]).sum(0) / a.sum()
            if q[c] < score_threshold:
                continue
            mask = comp == i
            dets.append((int(c), mask, float(q[c])))
            if secondary > 0:
                for c2 in np.flatnonzero(q >= secondary):
                    if c2 != c and c2 != 0:
                        dets.append((int(c2), mask, float(q[c2])))
    return sorted(dets, key=lambda d: -d[2])


@jax.jit
def _region_probs(layers, x):
    return jax.nn.softmax(mlp_logits(layers, x), -1)


class RegionSegmenter:
    """RGB frames -> regions with class probabilities -> instances (class_id, mask, score).

    The MLP runs jitted through XLA, its rows padded to a power of two (one compile per size
    class): NumPy's BLAS threads spin badly on a shared 2-core machine (60 ms a frame seen for
    three small matmuls), XLA's take well under a millisecond."""

    def __init__(self, weights: dict, *, threshold: float = 6.0, min_pixels: int = 4,
                 score_threshold: float = 0.05, secondary: float = 0.1, meta: dict | None = None):
        self.layers = [{k: jnp.asarray(v, jnp.float32) for k, v in layer.items()} for layer in weights["layers"]]
        self.mean, self.std = np.asarray(weights["mean"], np.float32), np.asarray(weights["std"], np.float32)
        self.threshold = float(threshold)
        self.min_pixels, self.score_threshold, self.secondary = min_pixels, score_threshold, secondary
        self.meta = dict(meta or {})

    @classmethod
    def from_file(cls, path, **kw) -> "RegionSegmenter":
        weights, meta = load_region_segmenter(path)
        kw.setdefault("threshold", float(meta.get("threshold", 6.0)))
        return cls(weights, meta={**meta, "path": str(path)}, **kw)

    def regions(self, rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(labels (H, W) 1..n, class probabilities (n, 119)) of one (H, W, 3) uint8 frame."""
        rgb = np.ascontiguousarray(rgb, np.uint8)
        labels = propose(rgb, self.threshold)
        x = (describe(rgb, labels) - self.mean) / self.std
        n = len(x)
        rows = max(64, 1 << (n - 1).bit_length())
        x = np.concatenate([x, np.zeros((rows - n, x.shape[1]), np.float32)])
        return labels, np.asarray(_region_probs(self.layers, x))[:n]

    def detect(self, rgb_NHW3: np.ndarray) -> list[list[tuple[int, np.ndarray, float]]]:
        """Per frame: [(class_id, (H, W) bool mask, score), ...], highest score first."""
        out = []
        for rgb in np.asarray(rgb_NHW3, np.uint8):
            labels, probs = self.regions(rgb)
            out.append(instances_from_regions(labels, probs, min_pixels=self.min_pixels,
                                              score_threshold=self.score_threshold, secondary=self.secondary))
        return out


__all__ = ["FORMAT", "RegionData", "RegionSegmenter", "region_data", "save_region_data", "load_region_data",
           "train_classifier", "save_region_segmenter", "load_region_segmenter", "read_weights_file",
           "instances_from_regions", "class_balance_weights", "degrade", "init_mlp", "mlp_logits"]
