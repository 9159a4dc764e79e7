"""The learned instance segmenter: per-pixel class + instance boundary, then connected components.

MOCA localises objects with a 119-class Mask R-CNN whose weights and training recipe were never
released. Here the segmenter is trained on the simulator's
frames and instance ids (training split only) and is a small U-Net: the frame, resized to
`segmenter_size`, gives per-pixel logits over the 119 classes plus one instance-boundary logit.
Instances are the connected components of each predicted class with boundary pixels removed
(so touching objects of one class separate), grown back over their boundary; each instance's
score is its mean class probability. Detections are returned at frame size, as Mask R-CNN's.

Quality is reported as class-wise mean IoU (semantic) and AP at IoU 0.5 (instances ranked by
score, per class, averaged over the classes present) on `valid_unseen` frames.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax

from moca_jax.alfred_spec import CLASSES, class_id
from moca_jax.perception.convert import WeightsError, flatten, unflatten
from moca_jax.perception.frames import Frame, boundary_map, class_map, resize_labels
from moca_jax.perception.resnet import normalize

N_CLASSES = len(CLASSES)
FORMAT = "moca_jax.segmenter.v1"


# ----------------------------------------------------------------------------------------------
# model


class _Block(nn.Module):
    features: int

    @nn.compact
    def __call__(self, x):
        init = nn.initializers.variance_scaling(2.0, "fan_in", "normal")
        x = nn.relu(nn.Conv(self.features, (3, 3), kernel_init=init)(x))
        return nn.relu(nn.Conv(self.features, (3, 3), kernel_init=init)(x))


class SegNet(nn.Module):
    """(N, S, S, 3) normalised -> (N, S, S, 119 + 1): class logits and a boundary logit."""

    width: int = 32
    levels: int = 4

    @nn.compact
    def __call__(self, x):
        skips = []
        for i in range(self.levels):
            x = _Block(self.width * 2 ** min(i, 3))(x)
            if i < self.levels - 1:
                skips.append(x)
                x = nn.max_pool(x, (2, 2), (2, 2))
        for i in reversed(range(self.levels - 1)):
            n, h, w, c = x.shape
            x = jax.image.resize(x, (n, h * 2, w * 2, c), "nearest")
            x = _Block(self.width * 2 ** min(i, 3))(jnp.concatenate([x, skips[i]], -1))
        return nn.Conv(N_CLASSES + 1, (1, 1))(x)


def init_params(width: int, size: int, seed: int = 0) -> dict:
    """SegNet's initialisers drawn with NumPy (tracing `init` is slow on a CPU): He-normal
    kernels inside the blocks, LeCun-normal for the output layer, zero biases."""
    shapes = jax.eval_shape(lambda: SegNet(width).init(jax.random.PRNGKey(0), jnp.zeros((1, size, size, 3))))["params"]
    rng = np.random.default_rng(seed)

    def fill(path, leaf):
        if path[-1].key == "kernel":
            fan_in = int(np.prod(leaf.shape[:-1]))
            gain = 1.0 if len(path) == 2 else 2.0  # the top-level output conv vs the ReLU blocks
            return (rng.standard_normal(leaf.shape) * np.sqrt(gain / fan_in)).astype(np.float32)
        return np.zeros(leaf.shape, np.float32)

    return jax.tree_util.tree_map_with_path(fill, shapes)


@functools.lru_cache(maxsize=None)
def _predict_fn(width: int):
    """One jitted forward per width, shared by every Segmenter (fewer compiles)."""
    model = SegNet(width)

    def predict(p, rgb):
        out = model.apply({"params": p}, normalize(rgb))
        prob = jax.nn.softmax(out[..., :N_CLASSES], -1)
        return jnp.argmax(prob, -1).astype(jnp.int32), jnp.max(prob, -1), jax.nn.sigmoid(out[..., N_CLASSES])

    return jax.jit(predict)


def check_size(size: int, levels: int = 4) -> None:
    if size % (2 ** (levels - 1)):
        raise ValueError(f"perception.segmenter_size={size}: must be a multiple of {2 ** (levels - 1)}")


# ----------------------------------------------------------------------------------------------
# training data


@dataclass
class SegData:
    rgb: np.ndarray  # (N, S, S, 3) uint8
    classes: np.ndarray  # (N, S, S) int32
    boundary: np.ndarray  # (N, S, S) bool


def seg_targets(frames: list[Frame], size: int) -> SegData:
    rgb, cls, bnd = [], [], []
    for f in frames:
        inst = resize_labels(f.instances, size)
        rgb.append(cv2.resize(f.rgb, (size, size), interpolation=cv2.INTER_AREA) if f.rgb.shape[0] != size else f.rgb)
        cls.append(class_map(inst, f.objects))
        bnd.append(boundary_map(inst))
    return SegData(np.stack(rgb), np.stack(cls), np.stack(bnd))


def _loss(params, model, rgb, classes, boundary, fg_weight):
    out = model.apply({"params": params}, normalize(rgb))
    logits, edge = out[..., :N_CLASSES], out[..., N_CLASSES]
    # Objects are a small share of the pixels (walls and floor are background): weight them up.
    w = jnp.where(classes > 0, fg_weight, 1.0)
    ce = (optax.softmax_cross_entropy_with_integer_labels(logits, classes) * w).sum() / w.sum()
    bce = optax.sigmoid_binary_cross_entropy(edge, boundary.astype(jnp.float32)).mean()
    acc = (jnp.argmax(logits, -1) == classes).mean()
    return ce + bce, {"loss": ce + bce, "class_ce": ce, "boundary_bce": bce, "pixel_acc": acc}


def make_train_step(model: SegNet, lr: float, fg_weight: float = 1.0):
    tx = optax.adam(lr)

    @jax.jit
    def step(state, rgb, classes, boundary):
        params, opt = state
        (_, metrics), grads = jax.value_and_grad(_loss, has_aux=True)(params, model, rgb, classes, boundary, fg_weight)
        updates, opt = tx.update(grads, opt, params)
        return (optax.apply_updates(params, updates), opt), metrics

    return tx, step


def sampler(data: SegData, batch: int):
    def sample(rng: np.random.Generator):
        idx = rng.integers(len(data.rgb), size=batch)
        flip = rng.random(batch) < 0.5  # horizontal flips: a free, label-preserving augmentation
        rgb, cls, bnd = data.rgb[idx].copy(), data.classes[idx].copy(), data.boundary[idx].copy()
        rgb[flip], cls[flip], bnd[flip] = rgb[flip][:, :, ::-1], cls[flip][:, :, ::-1], bnd[flip][:, :, ::-1]
        return rgb, cls, bnd
    return sample


def train_segmenter(frames: list[Frame], *, size: int, width: int, steps: int, batch: int, lr: float,
                    seed: int, work_dir: Path, fg_weight: float = 1.0, checkpoint_every: int = 100,
                    progress: bool = True) -> dict:
    """Train (or resume) a segmenter; returns its Flax params."""
    from moca_jax.perception.trainer import train_loop

    check_size(size)
    data = seg_targets(frames, size)
    model = SegNet(width)
    params = init_params(width, size, seed)
    tx, step = make_train_step(model, lr, fg_weight)
    state = (params, jax.jit(tx.init)(params))  # one compile, not one per parameter shape
    state = train_loop(work_dir=work_dir, state=state, step_fn=step, sample=sampler(data, batch), steps=steps,
                       seed=seed, checkpoint_every=checkpoint_every, desc="segmenter", progress=progress)
    return jax.device_get(state[0])


# ----------------------------------------------------------------------------------------------
# weights files


def save_segmenter(path: str | os.PathLike, params: dict, meta: dict) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    meta = {"format": FORMAT, **meta}
    np.savez(tmp, __meta__=np.array(json.dumps(meta, sort_keys=True)),
             **{k: np.asarray(v) for k, v in flatten(params).items()})
    os.replace(tmp, path)
    return path


def load_segmenter(path: str | os.PathLike) -> tuple[dict, dict]:
    path = Path(path)
    if not path.is_file():
        raise WeightsError(f"segmenter weights {str(path)!r} do not exist (train them with "
                           "`python -m moca_jax.perception segmenter --data DIR`)")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(str(arrays.pop("__meta__")))
    except Exception as e:
        raise WeightsError(f"segmenter weights {str(path)!r} could not be read: {type(e).__name__}: {e}") from None
    if meta.get("format") != FORMAT:
        raise WeightsError(f"{str(path)!r}: format {meta.get('format')!r}, expected {FORMAT!r}")
    return unflatten(arrays), meta


# ----------------------------------------------------------------------------------------------
# inference: instances from class + boundary maps


class Segmenter:
    """Frames -> per-instance (class_id, mask at frame size, score)."""

    def __init__(self, params: dict, *, size: int, width: int, min_pixels: int = 16,
                 score_threshold: float = 0.05, batch_size: int = 8, meta: dict | None = None):
        self.params = jax.tree_util.tree_map(jnp.asarray, params)
        self.size, self.width = size, width
        self.min_pixels, self.score_threshold = min_pixels, score_threshold
        self.batch_size = batch_size
        self.meta = dict(meta or {})
        self._predict = _predict_fn(width)

    @classmethod
    def from_file(cls, path, **kw) -> "Segmenter":
        params, meta = load_segmenter(path)
        return cls(params, size=int(meta["size"]), width=int(meta["width"]), meta={**meta, "path": str(path)}, **kw)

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
            outs.append([np.asarray(o)[:k] for o in self._predict(self.params, chunk)])
        return tuple(np.concatenate(parts) for parts in zip(*outs))

    def detect(self, rgb_NHW3: np.ndarray) -> list[list[tuple[int, np.ndarray, float]]]:
        """Per frame: [(class_id, (H, W) bool mask, score), ...], highest score first."""
        h, w = np.asarray(rgb_NHW3).shape[1:3]
        classes, conf, edge = self.predict_maps(rgb_NHW3)
        return [instances_from_maps(c, p, e, (h, w), self.min_pixels, self.score_threshold)
                for c, p, e in zip(classes, conf, edge)]


def instances_from_maps(classes: np.ndarray, conf: np.ndarray, edge: np.ndarray, out_hw: tuple[int, int],
                        min_pixels: int, score_threshold: float) -> list[tuple[int, np.ndarray, float]]:
    """Split each predicted class into instances at the predicted boundaries."""
    s = classes.shape[0]
    scale = (out_hw[0] * out_hw[1]) / float(s * s)
    labels = np.zeros(classes.shape, np.int32)  # instance label per pixel (0 = none)
    info = []  # (class_id, score)
    kernel = np.ones((3, 3), np.uint8)
    for c in np.unique(classes):
        if c == 0:
            continue
        region = classes == c
        interior = (region & (edge < 0.5)).astype(np.uint8)
        n, comp = cv2.connectedComponents(interior, connectivity=4)
        for k in range(1, n):
            m = comp == k
            # grow back over the boundary pixels of this class (one pixel is what the boundary takes)
            grown = cv2.dilate(m.astype(np.uint8), kernel).astype(bool) & region & (labels == 0)
            m = m | grown
            if m.sum() * scale < min_pixels:
                continue
            score = float(conf[m].mean())
            if score < score_threshold:
                continue
            info.append((int(c), score))
            labels[m & (labels == 0)] = len(info)
    if not info:
        return []
    big = cv2.resize(labels, (out_hw[1], out_hw[0]), interpolation=cv2.INTER_NEAREST)
    dets = [(c, big == i + 1, score) for i, (c, score) in enumerate(info)]
    dets = [d for d in dets if d[1].any()]
    return sorted(dets, key=lambda d: -d[2])


# ----------------------------------------------------------------------------------------------
# evaluation: class-wise IoU and AP at IoU 0.5


def _ap(tp: np.ndarray, scores: np.ndarray, n_gt: int) -> float:
    """Area under the interpolated precision-recall curve (VOC/COCO style, all points)."""
    if n_gt == 0:
        return float("nan")
    if len(scores) == 0:
        return 0.0
    order = np.argsort(-scores, kind="stable")
    tp = tp[order].astype(np.float64)
    ctp, cfp = np.cumsum(tp), np.cumsum(1 - tp)
    recall, precision = ctp / n_gt, ctp / np.maximum(ctp + cfp, 1e-12)
    mrec = np.concatenate([[0.0], recall, [1.0]])
    mpre = np.concatenate([[1.0], precision, [0.0]])
    mpre = np.maximum.accumulate(mpre[::-1])[::-1]
    idx = np.flatnonzero(mrec[1:] != mrec[:-1])
    return float(np.sum((mrec[idx + 1] - mrec[idx]) * mpre[idx + 1]))


def evaluate_detections(frames: list[Frame], detections: list[list], iou_threshold: float = 0.5) -> dict:
    """Mean class IoU (semantic, over classes present in the ground truth) and mean AP@IoU."""
    inter = np.zeros(N_CLASSES)
    union = np.zeros(N_CLASSES)
    present = np.zeros(N_CLASSES, bool)
    per_class: dict[int, list] = {}  # class -> [(score, tp)]
    n_gt = np.zeros(N_CLASSES, np.int64)
    for f, dets in zip(frames, detections):
        gt_cls = class_map(f.instances, f.objects)
        pred_cls = np.zeros_like(gt_cls)
        for c, m, _ in sorted(dets, key=lambda d: d[2]):  # higher scores painted last
            pred_cls[m] = c
        for c in np.union1d(np.unique(gt_cls), np.unique(pred_cls)):
            if c == 0:
                continue
            g, p = gt_cls == c, pred_cls == c
            inter[c] += (g & p).sum()
            union[c] += (g | p).sum()
            present[c] |= g.any()
        gts = [(class_id(cls), f.instances == iid) for iid, (_, cls) in f.objects.items()]
        gts = [g for g in gts if g[1].any()]
        for c, _ in gts:
            n_gt[c] += 1
        used = set()
        for c, m, score in sorted(dets, key=lambda d: -d[2]):
            best, best_j = 0.0, -1
            for j, (gc, gm) in enumerate(gts):
                if gc != c or j in used:
                    continue
                iou = (m & gm).sum() / max((m | gm).sum(), 1)
                if iou > best:
                    best, best_j = iou, j
            tp = best >= iou_threshold
            if tp:
                used.add(best_j)
            per_class.setdefault(c, []).append((score, tp))
    ious = inter[present] / np.maximum(union[present], 1)
    aps = []
    for c in np.flatnonzero(n_gt):
        rows = per_class.get(int(c), [])
        aps.append(_ap(np.array([t for _, t in rows], bool), np.array([s for s, _ in rows]), int(n_gt[c])))
    return {"frames": len(frames), "classes": int(present.sum()), "mean_iou": float(ious.mean()) if len(ious) else 0.0,
            "ap50": float(np.mean(aps)) if aps else 0.0, "gt_instances": int(n_gt.sum()),
            "detections": int(sum(len(d) for d in detections))}


def params_digest(params) -> str:
    h = hashlib.sha256()
    for k, v in sorted(flatten(params).items()):
        h.update(k.encode())
        h.update(np.asarray(v).tobytes())
    return h.hexdigest()[:12]


__all__ = ["SegNet", "Segmenter", "SegData", "seg_targets", "train_segmenter", "save_segmenter", "load_segmenter",
           "instances_from_maps", "evaluate_detections", "N_CLASSES", "FORMAT", "check_size"]
