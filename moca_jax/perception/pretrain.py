"""Default perception weights, learned from simulator frames of training scenes only.

No ImageNet (or MOCA Mask R-CNN) weights can be downloaded here, so:

- the frozen encoder's default weights come from pretraining ResNet-18 with a dense,
  object-aware objective: for every cell of the output grid (7x7 at 224, 4x4 at 112), predict
  the distribution of object classes under the cell (119 classes, background included), from
  the instance frames; soft-target cross-entropy through a 1x1 head that is dropped afterwards.
  Reported: cell accuracy (argmax = the cell's dominant class) on `valid_unseen` frames, overall
  and over object cells (those whose dominant class is not background);
- the segmenter's default weights come from `segmenter.train_segmenter` on frames of the same
  split (at most `segmenter_max_frames`); reported: mean IoU, AP@0.5, per class, and how often
  its masks find the experts' interaction targets, on `valid_unseen`.

Both are cached under `<data.root>/perception/` by a key of the settings they depend on,
resumable (`trainer.py`), and made on demand by `ensure_encoder(cfg)` / `ensure_segmenter(cfg)`.
Real weights replace them through `perception.encoder_weights` (a torchvision state dict works)
and `perception.segmenter_weights` or `eval.mask_generator='precomputed'`.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import optax
import flax.linen as nn

from moca_jax.alfred_spec import CLASSES
from moca_jax.perception.convert import WeightsError, save_variables
from moca_jax.perception.frames import Frame, class_map, config_frame_source, interaction_frames, sample_frames
from moca_jax.perception.resnet import ResNet18, init_variables, normalize, output_grid
from moca_jax.perception.segmenter import (Segmenter, calibrate_background_bias, evaluate_detections,
                                           evaluate_interactions, save_segmenter, train_segmenter)
from moca_jax.perception.trainer import train_loop
from moca_jax.perception.weights import (ENCODER_FIELDS, SEGMENTER_FIELDS, cached_weights,  # noqa: F401
                                         default_encoder_path, default_segmenter_path, perception_dir)
from moca_jax.util import progress_bar, write_json

N_CLASSES = len(CLASSES)
UNSEEN_SPLIT = "valid_unseen"


# ----------------------------------------------------------------------------------------------
# frames


def collect(cfg, split: str, max_frames: int, *, frame_source=None, progress: bool = True) -> list[Frame]:
    """Frames with instances from a split of `cfg.data.root` (kept at frame size)."""
    it = stream(cfg, split, max_frames, frame_source=frame_source)
    return list(progress_bar(it, total=max_frames, desc=f"frames ({split})", unit="frame", disable=not progress))


def stream(cfg, split: str, max_frames: int, *, frame_source=None):
    """`collect`'s frames one at a time, rendered as they are asked for (none kept)."""
    root = Path(cfg.data.root)
    frame_source = frame_source or config_frame_source(cfg)
    if cfg.data.source != "sim" and frame_source is None:
        raise WeightsError(f"data.source={cfg.data.source!r}: the default perception weights are learned from "
                           "simulator frames; set perception.encoder_weights (e.g. a converted torchvision "
                           "ResNet-18) and perception.segmenter_weights to existing files")
    return sample_frames(root, split, max_frames=max_frames, stride=cfg.perception.frame_stride,
                         frame_size=cfg.env.frame_size, splits_file=cfg.data.splits_file, seed=cfg.data.sim_seed,
                         frame_source=frame_source)


# ----------------------------------------------------------------------------------------------
# encoder pretraining


def cell_targets(frames: list[Frame], grid: int) -> np.ndarray:
    """(N, grid, grid, 119) float32: the class distribution of the pixels under each cell."""
    out = np.zeros((len(frames), grid, grid, N_CLASSES), np.float32)
    for n, f in enumerate(frames):
        cls = class_map(f.instances, f.objects)
        h, w = cls.shape
        ys = np.linspace(0, h, grid + 1).astype(int)
        xs = np.linspace(0, w, grid + 1).astype(int)
        for i in range(grid):
            for j in range(grid):
                block = cls[ys[i]:ys[i + 1], xs[j]:xs[j + 1]]
                out[n, i, j] = np.bincount(block.ravel(), minlength=N_CLASSES) / max(block.size, 1)
    return out


def _resize_all(frames: list[Frame], size: int) -> np.ndarray:
    return np.stack([f.rgb if f.rgb.shape[0] == size else
                     cv2.resize(f.rgb, (size, size), interpolation=cv2.INTER_AREA if size < f.rgb.shape[0]
                                else cv2.INTER_LINEAR) for f in frames])


class PretrainNet(nn.Module):
    width: int
    train: bool = True

    @nn.compact
    def __call__(self, x):
        feats = ResNet18(self.width, self.train, name="encoder")(x)
        return nn.Dense(N_CLASSES, name="head")(feats)


def _cell_metrics(logits, targets):
    pred = jnp.argmax(logits, -1)
    dom = jnp.argmax(targets, -1)
    obj = dom != 0
    return {"cell_acc": (pred == dom).mean(),
            "object_cell_acc": ((pred == dom) & obj).sum() / jnp.maximum(obj.sum(), 1)}


def pretrain_encoder(cfg, *, out: str | os.PathLike | None = None, frame_source=None, progress: bool = True,
                     train_frames: list[Frame] | None = None, eval_frames: list[Frame] | None = None) -> Path:
    """Pretrain (or resume) the encoder; writes the weights and a JSON report; returns the path."""
    p = cfg.perception
    out = Path(out) if out else default_encoder_path(cfg)
    size, grid = p.image_size, output_grid(p.image_size)
    if train_frames is None:
        train_frames = collect(cfg, cfg.data.train_split, p.pretrain_max_frames, frame_source=frame_source,
                               progress=progress)
    images, targets = _resize_all(train_frames, size), cell_targets(train_frames, grid)

    model = PretrainNet(p.encoder_width, train=True)
    enc_vars = init_variables(p.encoder_width, seed=cfg.train.seed)
    feat = 8 * p.encoder_width  # the head: LeCun-normal kernel, zero bias (drawn with NumPy: no compiles)
    hrng = np.random.default_rng(cfg.train.seed)
    head = {"kernel": (hrng.standard_normal((feat, N_CLASSES)) / np.sqrt(feat)).astype(np.float32),
            "bias": np.zeros(N_CLASSES, np.float32)}
    params = {"encoder": enc_vars["params"], "head": head}
    stats = {"encoder": enc_vars["batch_stats"]}
    tx = optax.adam(p.pretrain_lr)

    def loss_fn(params, stats, x, t):
        logits, upd = model.apply({"params": params, "batch_stats": stats}, normalize(x), mutable=["batch_stats"])
        loss = optax.softmax_cross_entropy(logits, t).mean()
        return loss, (upd["batch_stats"], logits)

    @jax.jit
    def step(state, x, t):
        params, stats, opt = state
        (loss, (stats, logits)), g = jax.value_and_grad(loss_fn, has_aux=True)(params, stats, x, t)
        upd, opt = tx.update(g, opt, params)
        return (optax.apply_updates(params, upd), stats, opt), {"loss": loss, **_cell_metrics(logits, t)}

    def sample(rng):
        idx = rng.integers(len(images), size=p.pretrain_batch_size)
        x, t = images[idx].copy(), targets[idx].copy()
        flip = rng.random(len(idx)) < 0.5
        x[flip], t[flip] = x[flip][:, :, ::-1], t[flip][:, :, ::-1]
        return x, t

    work = out.with_suffix(".work")
    state = train_loop(work_dir=work, state=(params, stats, jax.jit(tx.init)(params)), step_fn=step, sample=sample,
                       steps=p.pretrain_steps, seed=cfg.train.seed, checkpoint_every=p.checkpoint_every,
                       desc="pretrain encoder", progress=progress)
    params, stats, _ = jax.device_get(state)
    variables = {"params": params["encoder"], "batch_stats": stats["encoder"]}

    # Accuracy on frames of unseen scenes, with the frozen (inference-mode) encoder.
    report = {"train_frames": len(train_frames), "image_size": size, "grid": grid, "steps": p.pretrain_steps,
              "batch_size": p.pretrain_batch_size}
    if eval_frames is None and p.eval_max_frames > 0:
        try:
            eval_frames = collect(cfg, UNSEEN_SPLIT, p.eval_max_frames, frame_source=frame_source, progress=progress)
        except Exception as e:  # no unseen split: report without it
            report["unseen_error"] = str(e)
    if eval_frames:
        report.update({f"unseen_{k}": v for k, v in
                       evaluate_encoder(variables, params["head"], p.encoder_width, eval_frames, size).items()})
    save_variables(out, variables, {"width": p.encoder_width, "source": "simulator-pretrained",
                                    "image_size": size, "report": report})
    write_json(out.with_suffix(".json"), report, indent=1, sort_keys=False, ensure_ascii=False)
    return out


def evaluate_encoder(variables: dict, head_params: dict, width: int, frames: list[Frame], size: int,
                     batch: int = 32) -> dict:
    """Cell accuracy of the frozen encoder + head on frames; with the always-background baseline."""
    model = PretrainNet(width, train=False)
    grid = output_grid(size)
    fn = jax.jit(lambda v, x: model.apply(v, normalize(x)))
    v = {"params": {"encoder": variables["params"], "head": head_params},
         "batch_stats": {"encoder": variables["batch_stats"]}}
    images, targets = _resize_all(frames, size), cell_targets(frames, grid)
    correct = obj_correct = obj = 0
    for s in range(0, len(images), batch):
        x = images[s:s + batch]
        k = len(x)
        if k < batch:
            x = np.concatenate([x, np.zeros((batch - k, *x.shape[1:]), np.uint8)])
        pred = np.argmax(np.asarray(fn(v, x))[:k], -1)
        dom = np.argmax(targets[s:s + k], -1)
        correct += (pred == dom).sum()
        obj_correct += ((pred == dom) & (dom != 0)).sum()
        obj += (dom != 0).sum()
    cells = len(images) * grid * grid
    dom_all = np.argmax(targets, -1)
    return {"frames": len(frames), "cell_acc": float(correct / cells),
            "object_cell_acc": float(obj_correct / max(obj, 1)),
            "background_baseline_acc": float((dom_all == 0).mean())}


def ensure_encoder(cfg, *, progress: bool = True) -> Path:
    """The encoder weights of `cfg`: `perception.encoder_weights` if set, else the pretrained
    default (pretrained now if it is missing)."""
    return cached_weights(cfg.perception.encoder_weights, "encoder_weights", default_encoder_path(cfg),
                          lambda out: pretrain_encoder(cfg, out=out, progress=progress))


# ----------------------------------------------------------------------------------------------
# segmenter


def _unseen(cfg, frame_source, progress, eval_frames, eval_interactions, report):
    """The valid_unseen frames and expert interactions a segmenter is reported on (or the
    reason in `report['unseen_error']`)."""
    p = cfg.perception
    if p.eval_max_frames <= 0:
        return eval_frames, eval_interactions
    try:
        if eval_frames is None:
            eval_frames = collect(cfg, UNSEEN_SPLIT, p.eval_max_frames, frame_source=frame_source, progress=progress)
        if eval_interactions is None and frame_source is None:
            eval_interactions = interaction_frames(cfg.data.root, UNSEEN_SPLIT, max_frames=p.eval_max_frames,
                                                   frame_size=cfg.env.frame_size, splits_file=cfg.data.splits_file,
                                                   seed=cfg.data.sim_seed, frame_source=config_frame_source(cfg))
    except Exception as e:  # no unseen split: report without it
        report["unseen_error"] = str(e)
    return eval_frames, eval_interactions


def train_region_segmenter(cfg, *, out: Path, frame_source=None, progress: bool = True,
                           train_frames: list[Frame] | None = None, eval_frames: list[Frame] | None = None,
                           eval_interactions: list | None = None) -> Path:
    """`perception.segmenter_kind='regions'`: describe the regions of up to
    `segmenter_max_frames` training frames (cached in the work folder, so a crash resumes after
    them), train the region MLP (resumable), and report on valid_unseen frames: mean IoU, AP@0.5,
    per class and for the small pickupables, the same on noisy and JPEG-compressed frames, the
    experts' interaction targets, and the time per frame."""
    from moca_jax.perception.segmenter.classifier import (RegionSegmenter, load_region_data, region_data,
                                                          save_region_data, save_region_segmenter, train_classifier)
    from moca_jax.perception.segmenter.metrics import evaluate_robustness

    p = cfg.perception
    work = out.with_suffix(".work")
    work.mkdir(parents=True, exist_ok=True)
    timings = {}
    t0 = time.perf_counter()
    cache = work / "regions.npz"
    data = load_region_data(cache)
    if data is None:
        frames = train_frames if train_frames is not None else stream(cfg, cfg.data.train_split,
                                                                      p.segmenter_max_frames,
                                                                      frame_source=frame_source)
        total = len(train_frames) if train_frames is not None else p.segmenter_max_frames
        data = region_data(frames, p.region_threshold, augment=p.region_augment, seed=cfg.train.seed, total=total,
                           progress=progress)
        save_region_data(cache, data)
    timings["regions_s"] = round(time.perf_counter() - t0, 1)  # of this call (cached: the load)
    t0 = time.perf_counter()
    weights = train_classifier(data, hidden=p.region_hidden, layers=p.region_layers, steps=p.region_steps,
                               batch=p.region_batch, lr=p.region_lr, balance=p.region_balance, seed=cfg.train.seed,
                               work_dir=work, checkpoint_every=p.checkpoint_every * 10, progress=progress)
    timings["train_s"] = round(time.perf_counter() - t0, 1)
    report = {"kind": "regions", "train_regions": int(len(data.targets)), "augment": p.region_augment,
              "train_classes": int(len(np.unique(data.targets))), "threshold": p.region_threshold,
              "hidden": p.region_hidden, "layers": p.region_layers, "steps": p.region_steps,
              "batch_size": p.region_batch, "timings": timings}
    eval_frames, eval_interactions = _unseen(cfg, frame_source, progress, eval_frames, eval_interactions, report)
    seg = RegionSegmenter(weights, threshold=p.region_threshold, min_pixels=p.region_min_pixels,
                          score_threshold=p.segmenter_score_threshold, secondary=p.region_secondary)
    focus = {it.class_id for it in eval_interactions} if eval_interactions else None
    if eval_frames:
        t0 = time.perf_counter()
        dets = seg.detect(np.stack([f.rgb for f in eval_frames]))
        timings["detect_ms_per_frame"] = round(1000 * (time.perf_counter() - t0) / len(eval_frames), 1)
        clean = evaluate_detections(eval_frames, dets, focus=focus)
        report.update({f"unseen_{k}": v for k, v in clean.items()})
        report["unseen_robustness"] = evaluate_robustness(seg.detect, eval_frames, clean_report=clean)
    if eval_interactions:
        dets = seg.detect(np.stack([it.frame.rgb for it in eval_interactions]))
        report["unseen_interactions"] = evaluate_interactions(eval_interactions, dets)
    save_region_segmenter(out, weights, {"threshold": p.region_threshold, "report": report})
    write_json(out.with_suffix(".json"), report, indent=1, sort_keys=False, ensure_ascii=False)
    return out


def train_default_segmenter(cfg, *, out: str | os.PathLike | None = None, frame_source=None, progress: bool = True,
                            train_frames: list[Frame] | None = None, eval_frames: list[Frame] | None = None,
                            eval_interactions: list | None = None) -> Path:
    """Train (or resume) the segmenter of `cfg` (`perception.segmenter_kind`); writes the weights
    and a JSON report of its unseen-scene quality (`unseen_*`: mean IoU, AP@0.5, per class, and
    on the interaction targets of the split's experts); returns the path."""
    p = cfg.perception
    out = Path(out) if out else default_segmenter_path(cfg)
    if p.segmenter_kind == "regions":
        return train_region_segmenter(cfg, out=out, frame_source=frame_source, progress=progress,
                                      train_frames=train_frames, eval_frames=eval_frames,
                                      eval_interactions=eval_interactions)
    bias = _background_bias(p.segmenter_background_bias)
    timings = {}
    t0 = time.perf_counter()
    if train_frames is None:
        train_frames = collect(cfg, cfg.data.train_split, p.segmenter_max_frames, frame_source=frame_source,
                               progress=progress)
    timings["frames_s"] = round(time.perf_counter() - t0, 1)
    t0 = time.perf_counter()
    variables = train_segmenter(train_frames, size=p.segmenter_size, width=p.segmenter_width, levels=p.segmenter_levels,
                                stem=p.segmenter_stem, steps=p.segmenter_steps, batch=p.segmenter_batch_size,
                                crop=p.segmenter_crop, lr=p.segmenter_lr, fg_weight=p.segmenter_fg_weight,
                                class_balance=p.segmenter_class_balance,
                                boundary_weight=p.segmenter_boundary_weight, focal_gamma=p.segmenter_focal_gamma,
                                augment=p.segmenter_augment,
                                seed=cfg.train.seed, work_dir=out.with_suffix(".work"),
                                checkpoint_every=p.checkpoint_every, progress=progress)
    timings["train_s"] = round(time.perf_counter() - t0, 1)  # of this call (a resumed run: the rest)
    report = {"kind": "unet", "train_frames": len(train_frames), "size": p.segmenter_size,
              "width": p.segmenter_width, "levels": p.segmenter_levels, "stem": p.segmenter_stem,
              "steps": p.segmenter_steps, "batch_size": p.segmenter_batch_size, "crop": p.segmenter_crop,
              "timings": timings}
    eval_frames, eval_interactions = _unseen(cfg, frame_source, progress, eval_frames, eval_interactions, report)
    seg = Segmenter(variables, size=p.segmenter_size, width=p.segmenter_width, levels=p.segmenter_levels,
                    stem=p.segmenter_stem, min_pixels=p.segmenter_min_pixels,
                    score_threshold=p.segmenter_score_threshold, batch_size=16)

    if bias is None:  # calibrated on (a spread of) the training frames: no unseen data
        t0 = time.perf_counter()
        bias, scores = calibrate_background_bias(seg, train_frames[::max(1, len(train_frames) // 100)][:100])
        report["background_bias_calibration"] = {"train_mean_iou": scores, "chosen": bias}
        timings["calibrate_s"] = round(time.perf_counter() - t0, 1)
    seg.background_bias = report["background_bias"] = float(bias)

    def detect_all(rgbs):
        return [d for s in range(0, len(rgbs), 32) for d in seg.detect(np.stack(rgbs[s:s + 32]))]

    focus = {it.class_id for it in eval_interactions} if eval_interactions else None
    if eval_frames:
        t0 = time.perf_counter()
        dets = detect_all([f.rgb for f in eval_frames])
        timings["detect_frames_per_s"] = round(len(eval_frames) / (time.perf_counter() - t0), 1)
        report.update({f"unseen_{k}": v for k, v in evaluate_detections(eval_frames, dets, focus=focus).items()})
    if eval_interactions:
        dets = detect_all([it.frame.rgb for it in eval_interactions])
        report["unseen_interactions"] = evaluate_interactions(eval_interactions, dets)
    save_segmenter(out, variables, {"size": p.segmenter_size, "width": p.segmenter_width, "levels": p.segmenter_levels,
                                    "stem": p.segmenter_stem, "background_bias": float(bias), "report": report})
    write_json(out.with_suffix(".json"), report, indent=1, sort_keys=False, ensure_ascii=False)
    return out


def _background_bias(value: str) -> float | None:
    """`perception.segmenter_background_bias`: 'auto' (None: calibrate) or a number."""
    if str(value).strip().lower() == "auto":
        return None
    try:
        return float(value)
    except ValueError:
        raise ValueError(f"perception.segmenter_background_bias={value!r}: expected 'auto' or a number") from None


def ensure_segmenter(cfg, *, progress: bool = True) -> Path:
    """`perception.segmenter_weights` if set, else the simulator-trained default (trained if missing)."""
    return cached_weights(cfg.perception.segmenter_weights, "segmenter_weights", default_segmenter_path(cfg),
                          lambda out: train_default_segmenter(cfg, out=out, progress=progress))


__all__ = ["ensure_encoder", "ensure_segmenter", "cached_weights", "pretrain_encoder", "train_default_segmenter",
           "evaluate_encoder", "cell_targets", "collect", "default_encoder_path", "default_segmenter_path",
           "PretrainNet"]
