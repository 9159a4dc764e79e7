"""The learned instance segmenter: objectness, object class and instance boundary per pixel,
then connected components.

MOCA localises objects with a 119-class Mask R-CNN whose weights and training recipe were never
released. Here the segmenter is trained on the simulator's frames and instance ids (training
split only). It is a small U-Net with batch norm (a strided stem, strided 3x3 convolutions down,
1x1 + upsample + skip + 3x3 up): the frame, resized to `segmenter_size`, gives per pixel an
objectness logit, logits over the 118 object classes and a logit for "this pixel borders another
object instance" (`class_maps`). Instances are the connected components of each predicted class
with boundary pixels removed (so touching objects of one class separate), grown back over their
boundary; each instance's score is its mean objectness x class probability. Detections are
returned at frame size, as Mask R-CNN's.

What it takes to work on unseen scenes (each a named `perception.segmenter_*` setting):
- objectness apart from class: a 119-way softmax over frames that are 80 % walls and floor sits
  at "all background" for hundreds of steps; a binary objectness head plus a class softmax
  over object pixels only learns the classes from the first step;
- class balancing: object pixels are weighted by (median class frequency / class frequency)
  ** `class_balance` (clipped), so small interactable things (a key chain, an egg) are not
  drowned by counters and fridges;
- the boundary target marks only pixels where two object instances touch (object-background
  edges already follow from the objectness map), with `boundary_weight` on its positives, so
  small objects are not eaten by their own outline;
- augmentation (`augment`): zoom crops, flips, brightness / contrast / saturation / tint
  jitter, and random stripe / grid / checker textures painted over the background (unseen
  scenes have floor and wall patterns that training scenes never show);
- AdamW with a linear warm-up and cosine decay; an objectness offset calibrated on training
  frames (`background_bias`).

Quality is reported as class-wise mean IoU (semantic) and AP at IoU 0.5 (instances ranked by
score, per class, averaged over the classes present) on `valid_unseen` frames
(`evaluate_detections`), and as how often the masks find the experts' interaction targets
(`evaluate_interactions`).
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
from moca_jax.perception.frames import Frame, class_map, resize_labels
from moca_jax.perception.resnet import normalize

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
    shapes = jax.eval_shape(lambda: SegNet(width, levels, stem).init(jax.random.PRNGKey(0), jnp.zeros((1, size, size, 3))))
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


# ----------------------------------------------------------------------------------------------
# training data


def instance_boundary(instances: np.ndarray) -> np.ndarray:
    """(..., H, W) bool: object pixels that touch a different object instance (4-neighbourhood).

    Object-background edges are left out: the class map already draws them, and marking them
    would erase small objects (all outline) before their components are found."""
    inst = instances
    edge = np.zeros(inst.shape, bool)
    for a, b in (((slice(None, -1), slice(None)), (slice(1, None), slice(None))),
                 ((slice(None), slice(None, -1)), (slice(None), slice(1, None)))):
        ia, ib = inst[(..., *a)], inst[(..., *b)]
        touch = (ia != ib) & (ia > 0) & (ib > 0)
        edge[(..., *a)] |= touch
        edge[(..., *b)] |= touch
    return edge


@dataclass
class SegData:
    """Training frames kept at `store` px (> the network's size, so zoom crops stay sharp)."""

    rgb: np.ndarray  # (N, Z, Z, 3) uint8
    instances: np.ndarray  # (N, Z, Z) uint8 frame-local instance index (0 = none)
    luts: np.ndarray  # (N, 256) int32: frame-local index -> MOCA class id
    class_weights: np.ndarray  # (119,) float32 loss weight per class


def class_weights(pixel_counts: np.ndarray, balance: float, fg_weight: float, clip: float = 4.0) -> np.ndarray:
    """Loss weight per class: background 1; an object class `fg_weight` times
    (median object-class frequency / its frequency) ** balance, clipped to [1/clip, clip]."""
    w = np.full(N_CLASSES, float(fg_weight), np.float64)
    present = np.flatnonzero(pixel_counts[1:] > 0) + 1
    if balance > 0 and len(present):
        freq = pixel_counts[present].astype(np.float64)
        w[present] *= np.clip((np.median(freq) / freq) ** balance, 1.0 / clip, clip)
    w[0] = 1.0
    return w.astype(np.float32)


def seg_targets(frames: list[Frame], size: int, *, store: int | None = None, balance: float = 0.5,
                fg_weight: float = 3.0) -> SegData:
    store = store or size
    rgb = np.empty((len(frames), store, store, 3), np.uint8)
    inst = np.zeros((len(frames), store, store), np.uint8)
    luts = np.zeros((len(frames), 256), np.int32)
    counts = np.zeros(N_CLASSES, np.int64)
    for n, f in enumerate(frames):
        rgb[n] = f.rgb if f.rgb.shape[0] == store else cv2.resize(f.rgb, (store, store), interpolation=cv2.INTER_AREA)
        big = resize_labels(f.instances, store)
        ids = [i for i in sorted(f.objects) if 0 < int(i)]
        if len(ids) > 255:
            raise ValueError(f"a frame has {len(ids)} object instances; the segmenter's training data holds 255")
        remap = np.zeros(int(big.max(initial=0)) + 1, np.uint8)
        for k, iid in enumerate(ids, 1):
            if iid < len(remap):
                remap[iid] = k
            luts[n, k] = class_id(f.objects[iid][1])
        inst[n] = remap[big]
        counts += np.bincount(luts[n][inst[n]].ravel(), minlength=N_CLASSES)
    return SegData(rgb, inst, luts, class_weights(counts, balance, fg_weight))


# Augmentation ranges (training only).
ZOOM_PROB, ZOOM_MIN = 0.5, 0.55  # half the samples are crops of 55-100 % of the frame's side
BRIGHTNESS, CONTRAST, SATURATION, TINT = 0.35, 0.3, 0.3, 0.12  # log-brightness, factors, per-channel
TEXTURE_PROB, TEXTURE_STRENGTH = 0.5, 0.25


def _texture(rng: np.random.Generator, s: int) -> np.ndarray:
    """A random stripe, grid or checker pattern in [-1, 1], (s, s)."""
    yy, xx = np.mgrid[0:s, 0:s].astype(np.float32)
    a = rng.uniform(0, np.pi)
    period = rng.uniform(4, s / 3)
    u = (xx * np.cos(a) + yy * np.sin(a)) / period
    v = (-xx * np.sin(a) + yy * np.cos(a)) / period
    kind = rng.integers(3)
    line = rng.uniform(0.05, 0.3)
    if kind == 0:  # stripes
        return np.where((u % 1) < line, 1.0, -0.2).astype(np.float32)
    if kind == 1:  # grid lines
        return np.where(((u % 1) < line) | ((v % 1) < line), 1.0, -0.2).astype(np.float32)
    return np.where((np.floor(u) + np.floor(v)) % 2 == 0, 1.0, -1.0).astype(np.float32)  # checker


def augment_sample(rng: np.random.Generator, rgb: np.ndarray, inst: np.ndarray, size: int,
                   crop: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """One training sample: a `crop` px window (default: the whole frame) at the scale the
    network sees frames at (`size` px per frame), sometimes magnified (zoom), flipped, with
    photometric jitter and a random background texture."""
    crop = crop or size
    z = rgb.shape[0]
    zoom = rng.uniform(1.0, 1.0 / ZOOM_MIN) if rng.random() < ZOOM_PROB else 1.0
    side = min(z, max(1, int(round(crop * z / (size * zoom)))))
    y, x = (int(v) for v in rng.integers(0, z - side + 1, 2))
    rgb, inst = rgb[y:y + side, x:x + side], inst[y:y + side, x:x + side]
    if side != crop:
        rgb = cv2.resize(rgb, (crop, crop), interpolation=cv2.INTER_AREA if side > crop else cv2.INTER_LINEAR)
        inst = cv2.resize(inst, (crop, crop), interpolation=cv2.INTER_NEAREST_EXACT)
    if rng.random() < 0.5:
        rgb, inst = rgb[:, ::-1], inst[:, ::-1]
    x = rgb.astype(np.float32)
    if rng.random() < TEXTURE_PROB:
        bg = (inst == 0)[..., None]
        x = np.where(bg, x * (1.0 + rng.uniform(0.05, TEXTURE_STRENGTH) * _texture(rng, crop)[..., None]), x)
    grey = x.mean(-1, keepdims=True)
    x = grey + (x - grey) * rng.uniform(1 - SATURATION, 1 + SATURATION)
    x = x.mean() + (x - x.mean()) * rng.uniform(1 - CONTRAST, 1 + CONTRAST)
    x = x * np.exp(rng.uniform(-BRIGHTNESS, BRIGHTNESS)) * np.exp(rng.uniform(-TINT, TINT, 3))
    x = x + rng.normal(0, 2.0, x.shape)
    return np.clip(x, 0, 255).astype(np.uint8), np.ascontiguousarray(inst)


def sampler(data: SegData, batch: int, size: int, augment: bool = True, crop: int | None = None):
    """`sample(rng) -> (rgb, classes, boundary)` batches of `crop` px windows (default: whole
    frames at `size`) for `trainer.train_loop`. The network is fully convolutional: it trains
    on windows and runs on whole frames."""
    crop = crop or size

    def sample(rng: np.random.Generator):
        idx = rng.integers(len(data.rgb), size=batch)
        rgb = np.empty((batch, crop, crop, 3), np.uint8)
        inst = np.empty((batch, crop, crop), np.uint8)
        for k, i in enumerate(idx):
            if augment:
                rgb[k], inst[k] = augment_sample(rng, data.rgb[i], data.instances[i], size, crop)
                continue
            r, m = data.rgb[i], data.instances[i]
            if r.shape[0] != size:
                r = cv2.resize(r, (size, size), interpolation=cv2.INTER_AREA)
                m = cv2.resize(m, (size, size), interpolation=cv2.INTER_NEAREST_EXACT)
            y, x = (int(v) for v in rng.integers(0, size - crop + 1, 2))
            rgb[k], inst[k] = r[y:y + crop, x:x + crop], m[y:y + crop, x:x + crop]
        classes = np.take_along_axis(data.luts[idx], inst.reshape(batch, -1).astype(np.int64), 1).reshape(inst.shape)
        return rgb, classes.astype(np.int32), instance_boundary(inst)
    return sample


def class_maps(out, bias=0.0):
    """Network output -> (class map, confidence). Channel 0 is the objectness logit (object
    when > -bias), channels 1..118 score the object classes among themselves: deciding "is
    this an object" apart from "which one" keeps the 80 % of background pixels from drowning
    the class scores (a 119-way softmax sits for hundreds of steps at "all background")."""
    obj = jax.nn.sigmoid(out[..., 0] + bias)
    prob = jax.nn.softmax(out[..., 1:N_CLASSES], -1)
    cls = jnp.where(obj > 0.5, jnp.argmax(prob, -1) + 1, 0).astype(jnp.int32)
    return cls, obj * jnp.max(prob, -1)


def _loss(params, stats, model, rgb, classes, boundary, weights, boundary_weight, focal_gamma):
    out, upd = model.apply({"params": params, "batch_stats": stats}, normalize(rgb), mutable=["batch_stats"])
    fg = classes > 0
    w = weights[classes]  # background 1, object classes fg_weight * balance
    # objectness: binary cross-entropy, object pixels weighted like their class
    obj = optax.sigmoid_binary_cross_entropy(out[..., 0], fg.astype(jnp.float32))
    obj = (obj * w).sum() / w.sum()
    # which object: cross-entropy over the 118 object classes, on object pixels only
    nll = optax.softmax_cross_entropy_with_integer_labels(out[..., 1:N_CLASSES], jnp.maximum(classes - 1, 0))
    if focal_gamma:  # focal loss: pixels already right count less
        nll = nll * (1.0 - jnp.exp(-nll)) ** focal_gamma
    wf = jnp.where(fg, w, 0.0)
    ce = (nll * wf).sum() / jnp.maximum(wf.sum(), 1e-6)
    b = boundary.astype(jnp.float32)
    bce = (optax.sigmoid_binary_cross_entropy(out[..., N_CLASSES], b) * (1.0 + (boundary_weight - 1.0) * b)).mean()
    pred = class_maps(out)[0]
    loss = obj + ce + bce
    metrics = {"loss": loss, "objectness_bce": obj, "class_ce": ce, "boundary_bce": bce,
               "pixel_acc": (pred == classes).mean(),
               "object_pixel_acc": ((pred == classes) & fg).sum() / jnp.maximum(fg.sum(), 1)}
    return loss, (upd["batch_stats"], metrics)


def make_train_step(model: SegNet, lr: float, steps: int, weights: np.ndarray, boundary_weight: float = 5.0,
                    focal_gamma: float = 0.0, warmup: float = 0.05, weight_decay: float = 1e-4):
    schedule = optax.warmup_cosine_decay_schedule(0.0, lr, max(1, int(warmup * steps)), max(2, steps), lr * 0.01)
    tx = optax.adamw(schedule, weight_decay=weight_decay)
    weights = jnp.asarray(weights)

    @jax.jit
    def step(state, rgb, classes, boundary):
        params, stats, opt = state
        (_, (stats, metrics)), grads = jax.value_and_grad(_loss, has_aux=True)(
            params, stats, model, rgb, classes, boundary, weights, boundary_weight, focal_gamma)
        updates, opt = tx.update(grads, opt, params)
        return (optax.apply_updates(params, updates), stats, opt), metrics

    return tx, step


def train_segmenter(frames: list[Frame], *, size: int, width: int, steps: int, batch: int, lr: float,
                    seed: int, work_dir: Path, levels: int = 5, stem: int = 2, crop: int = 0, fg_weight: float = 3.0,
                    class_balance: float = 0.5, boundary_weight: float = 5.0, focal_gamma: float = 0.0,
                    augment: bool = True, checkpoint_every: int = 100, progress: bool = True) -> dict:
    """Train (or resume) a segmenter on `crop` px windows (0: whole frames) of frames seen at
    `size` px; returns its Flax variables {'params', 'batch_stats'}."""
    from moca_jax.perception.trainer import train_loop

    check_size(size, levels, stem=stem)
    crop = crop or size
    if not 0 < crop <= size:
        raise ValueError(f"perception.segmenter_crop={crop}: expected 0 (whole frames) or 1..segmenter_size={size}")
    check_size(crop, levels, "segmenter_crop", stem)
    frame = frames[0].rgb.shape[0] if frames else size
    store = min(frame, int(np.ceil(size / ZOOM_MIN))) if augment else size
    data = seg_targets(frames, size, store=max(store, size), balance=class_balance, fg_weight=fg_weight)
    model = SegNet(width, levels, stem, train=True)
    variables = init_variables(width, size, levels, seed, stem)
    tx, step = make_train_step(model, lr, steps, data.class_weights, boundary_weight, focal_gamma)
    params, stats = variables["params"], variables["batch_stats"]
    state = (params, stats, jax.jit(tx.init)(params))  # one compile, not one per parameter shape
    state = train_loop(work_dir=work_dir, state=state, step_fn=step, sample=sampler(data, batch, size, augment, crop),
                       steps=steps, seed=seed, checkpoint_every=checkpoint_every, desc="segmenter", progress=progress)
    params, stats, _ = jax.device_get(state)
    return {"params": params, "batch_stats": stats}


# ----------------------------------------------------------------------------------------------
# weights files


def save_segmenter(path: str | os.PathLike, variables: dict, meta: dict) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    meta = {"format": FORMAT, **meta}
    np.savez(tmp, __meta__=np.array(json.dumps(meta, sort_keys=True)),
             **{k: np.asarray(v) for k, v in flatten(variables).items()})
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


def calibrate_background_bias(seg: "Segmenter", frames: list[Frame],
                              candidates=(0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0)) -> tuple[float, dict]:
    """The objectness-logit offset that maximises the semantic mean IoU on `frames` (training
    frames: no unseen data), at the network's resolution.

    A classifier trained briefly on frames that are 80 % background is shy of calling a pixel
    an object; a constant offset trades that against false alarms. Returns (best offset,
    {offset: mean IoU})."""
    rgb = np.stack([f.rgb for f in frames])
    gt = np.stack([class_map(resize_labels(f.instances, seg.size), f.objects) for f in frames]).ravel()
    old, scores = seg.background_bias, {}
    try:
        for b in candidates:
            seg.background_bias = float(b)
            pred = seg.predict_maps(rgb)[0].ravel()
            conf = np.bincount(gt * N_CLASSES + pred, minlength=N_CLASSES ** 2).reshape(N_CLASSES, N_CLASSES)
            inter, present = np.diag(conf), conf.sum(1) > 0
            union = conf.sum(0) + conf.sum(1) - inter
            present[0] = False
            scores[float(b)] = float(np.mean(inter[present] / np.maximum(union[present], 1))) if present.any() else 0.0
    finally:
        seg.background_bias = old
    return max(scores, key=lambda b: (scores[b], -b)), scores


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


def evaluate_detections(frames: list[Frame], detections: list[list], iou_threshold: float = 0.5,
                        focus: set[int] | None = None) -> dict:
    """Mean class IoU (semantic, over classes present in the ground truth) and mean AP@IoU.

    IoU per class accumulates intersection and union over all frames (the semantic map is the
    detections painted lowest score first). AP: per class, detections ranked by score over all
    frames, each matched to the unmatched ground-truth instance of its class with the highest
    IoU (a true positive at >= `iou_threshold`), area under the interpolated precision-recall
    curve; averaged over the classes with ground truth. `per_class` has both per class name;
    with `focus` (class ids, e.g. the interaction targets) `focus_mean_iou` / `focus_ap50`
    average over those classes only."""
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
    iou_c = {int(c): float(inter[c] / max(union[c], 1)) for c in np.flatnonzero(present)}
    ap_c = {}
    for c in np.flatnonzero(n_gt):
        rows = per_class.get(int(c), [])
        ap_c[int(c)] = _ap(np.array([t for _, t in rows], bool), np.array([s for s, _ in rows]), int(n_gt[c]))
    out = {"frames": len(frames), "classes": int(present.sum()),
           "mean_iou": float(np.mean(list(iou_c.values()))) if iou_c else 0.0,
           "ap50": float(np.mean(list(ap_c.values()))) if ap_c else 0.0, "gt_instances": int(n_gt.sum()),
           "detections": int(sum(len(d) for d in detections)),
           "per_class": {CLASSES[c]: {"iou": round(iou_c[c], 4), "ap50": round(ap_c[c], 4), "gt_instances": int(n_gt[c])}
                         for c in sorted(iou_c)}}
    if focus is not None:
        fc = sorted(c for c in focus if c in iou_c)
        out["focus_classes"] = len(fc)
        out["focus_mean_iou"] = float(np.mean([iou_c[c] for c in fc])) if fc else 0.0
        out["focus_ap50"] = float(np.mean([ap_c[c] for c in fc])) if fc else 0.0
    return out


def evaluate_interactions(interactions: list, detections: list[list], iou_threshold: float = 0.5) -> dict:
    """How often a generator's masks would let the agent act on the expert's target.

    Per interaction frame, with the target's class given (a perfect IPM): `target_recall50`,
    a detection of that class overlaps the target with IoU >= `iou_threshold`; `target_hit`,
    the most confident detection of that class (MOCA's instance association on a new class)
    selects the target under ALFRED's mask -> object rule (the instance with the highest IoU
    with the mask; here without ALFRED's held-object exclusion); `class_found`, any detection
    of that class exists (else the interaction fails with a bad mask). By action and overall."""
    rows = []
    for it, dets in zip(interactions, detections):
        inst = it.frame.instances
        target = inst == it.target
        same = [(m, s) for c, m, s in dets if c == it.class_id]
        recall = any((m & target).sum() / max((m | target).sum(), 1) >= iou_threshold for m, _ in same)
        hit = False
        if same:
            m = max(same, key=lambda d: d[1])[0]
            inter = np.bincount(inst[m].ravel(), minlength=int(inst.max()) + 1).astype(np.float64)
            inter[0] = 0
            if inter.any():
                total = np.bincount(inst.ravel(), minlength=len(inter))[:len(inter)]
                iou = inter / (total + m.sum() - inter)
                hit = int(np.argmax(iou)) == it.target
        rows.append((it.action, bool(same), recall, hit))

    def summary(rs):
        n = max(len(rs), 1)
        return {"n": len(rs), "class_found": sum(r[1] for r in rs) / n, "target_recall50": sum(r[2] for r in rs) / n,
                "target_hit": sum(r[3] for r in rs) / n}

    out = summary(rows)
    out["by_action"] = {a: summary([r for r in rows if r[0] == a]) for a in sorted({r[0] for r in rows})}
    return out


def params_digest(params) -> str:
    h = hashlib.sha256()
    for k, v in sorted(flatten(params).items()):
        h.update(k.encode())
        h.update(np.asarray(v).tobytes())
    return h.hexdigest()[:12]


__all__ = ["SegNet", "Segmenter", "SegData", "seg_targets", "train_segmenter", "save_segmenter", "load_segmenter",
           "instances_from_maps", "evaluate_detections", "evaluate_interactions", "calibrate_background_bias", "N_CLASSES", "FORMAT", "check_size"]
