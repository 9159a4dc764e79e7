"""Feature extraction: every frame of every trajectory through the frozen encoder, per DA variant.

For each trajectory of the requested splits, the T+1 frames are replayed by the simulator,
resized to `perception.image_size`, augmented per variant (training split: the variants of
`data.feature_variants` when `data.da`; every other split: 'orig' only, as MOCA) and encoded;
each variant is one `FeatureStore` file. A file is cached under a key of the encoder weights,
input size, dtype and augmentation seed, so that:

- a rerun skips what is done (resumable after a crash: a half-written file is only ever a
  temporary, removed on the next run);
- features made with other weights are rebuilt, never trusted.

Frames of the next trajectories are replayed and augmented in background threads while the
encoder runs on the current one. An encoder that runs on the host (`runs_on_host`: the semantic
and the predicted features, NumPy and OpenCV, one core each) is instead run in `processes`
spawned processes (default: one per core, at most 8), each replaying, encoding and writing
whole trajectories with its own copy of the config's encoder; the ResNet runs in XLA, whose
threads already take every core. An encoder with `encode_variants` (the semantic one) is
handed a trajectory's frames once and makes its variants itself (their class channels are the
same; a colour-swapped frame's cell colours are the original's, reordered).

ALFRED's frames are not re-rendered: with `raw_images=True` they are read from the full
release's `<traj>/raw_images/*.jpg` (`frames.raw_image_frames`, the rows convert-feat picks),
and then go through the same resize, augmentation, encoder and store; their files are keyed as
the simulator's (prefixed `RAW_IMAGES_KEY`, which convert-feat leaves alone), and a trajectory
that fails (no raw_images, an image count that maps to no layout, an unreadable JPEG) is
reported in the summary's `errors` while the others are done (CLI: `raw-features`).
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import os
import time
from collections import deque
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from moca_jax.data import schema
from moca_jax.data.augment import augment_frames
from moca_jax.data.features import RAW_IMAGES_KEY, FeatureError, FeatureStore
from moca_jax.perception.encoder import FrozenEncoder, config_encoder, resize_frames
from moca_jax.perception.frames import Frame, config_frame_source, raw_image_frames, replay
from moca_jax.util import exit_with_parent, file_digest, progress_bar


FRAMES_PER_PROCESS = 4000


def feature_key(encoder: FrozenEncoder, perception_cfg) -> str:
    """What a feature file depends on: the weights, the input size, the dtype, the DA seed."""
    path = encoder.meta.get("path")
    weights = file_digest(path) if path and Path(path).is_file() else encoder.meta.get("source", "?")
    text = json.dumps({"weights": weights, "image_size": encoder.image_size, "width": encoder.width,
                       "dtype": perception_cfg.feature_dtype, "augment_seed": perception_cfg.augment_seed},
                      sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def trajectory_key(key: str, traj_path: str | os.PathLike) -> str:
    """`key` plus the trajectory file's content: a regenerated trajectory gets new features."""
    return hashlib.sha256(f"{key}:{file_digest(traj_path)}".encode()).hexdigest()[:12]


def split_variants(cfg, split: str) -> tuple[str, ...]:
    """The DA variants a split gets: training all of `data.feature_variants`, others 'orig'."""
    if split == cfg.data.train_split and cfg.data.da:
        return tuple(cfg.data.feature_variants)
    return ("orig",)


def _frames_array(frames: list, where: str, expected: int) -> np.ndarray:
    rgb = np.stack([np.asarray(getattr(f, "rgb", f), np.uint8) for f in frames]) if len(frames) else None
    if rgb is None or len(rgb) != expected:
        got = 0 if rgb is None else len(rgb)
        raise FeatureError(f"{where}: the replay gave {got} frames, expected {expected} (len(low_actions) + 1)")
    return rgb


def _no_frames(traj: dict, frame_size: int, depth: bool = False):
    raise FeatureError(f"trajectory {traj.get('task_id')!r}: an ALFRED data root has no frames to re-render; "
                       "convert ALFRED's feat_conv.pt of every trajectory into <traj>/features/orig.npy with "
                       "`python -m moca_jax.perception convert-feat --root <data.root>`, or encode the full "
                       "release's raw images with `python -m moca_jax.perception raw-features --root <data.root>`")


def raw_images_encoder(cfg):
    """The encoder of ALFRED's raw images: the configured weights (`perception.encoder_weights`,
    e.g. ImageNet's, converted); never a default pretrained on simulator frames."""
    if cfg.perception.mode != "resnet":
        raise FeatureError(f"perception.mode={cfg.perception.mode!r}: ALFRED's raw images are RGB only (no "
                           "instance maps); their features need perception.mode=resnet")
    if not cfg.perception.encoder_weights:
        raise FeatureError("perception.encoder_weights is empty: ALFRED's raw images are encoded with given "
                           "weights, e.g. torchvision's ImageNet ResNet-18 (`python -m moca_jax.perception "
                           "convert-weights resnet18.pth encoder.npz`, then --set perception.encoder_weights="
                           "encoder.npz)")
    return config_encoder(cfg, build=False)


def extract_features(cfg, root: str | os.PathLike | None = None, splits: Sequence[str] | None = None,
                     progress: bool = True, *, encoder: FrozenEncoder | None = None,
                     frame_source: Callable[..., list] | None = None, raw_images: bool = False,
                     workers: int = 1, processes: int | None = None) -> dict:
    """Extract (or complete) the features of `splits` under `root`; returns a summary dict.

    `encoder` defaults to the config's (`config_encoder(cfg)`, which makes the default weights when
    missing; with `raw_images`, `raw_images_encoder(cfg)`); `frame_source(traj, frame_size) ->
    frames` to the simulator's replay; `raw_images=True` reads ALFRED's `<traj>/raw_images/*.jpg`
    instead (see the module docstring); an encoder that `needs_depth` gets frames from
    `frame_source(traj, frame_size, depth=True)`. `workers` threads read and augment the frames of the
    next trajectories while the encoder runs. `processes` > 1 shares the trajectories among that
    many processes instead, each with the config's own encoder and frames (so `frame_source` must
    be None, and a given `encoder` of another feature key than the config's is a FeatureError);
    None: `default_processes(encoder, frames to do)` with the config's own frames, else 1.
    """
    root = Path(root or cfg.data.root)
    splits = list(splits or (cfg.data.train_split, *cfg.data.valid_splits))
    if workers < 1:
        raise FeatureError(f"workers={workers}: expected at least 1")
    if processes is not None and processes < 1:
        raise FeatureError(f"processes={processes}: expected at least 1")
    if processes is not None and processes > 1 and (frame_source is not None or raw_images):
        raise FeatureError("processes > 1 make the config's own frames (no frame_source, no raw_images)")
    own_frames = frame_source is None and not raw_images
    given = encoder is not None
    if encoder is None:
        encoder = raw_images_encoder(cfg) if raw_images else config_encoder(cfg, progress=progress)
    if raw_images and (frame_source is not None or getattr(encoder, "needs_instances", False)):
        raise FeatureError("raw_images=True reads the frames from raw_images/*.jpg (RGB only): no frame_source, "
                           "and an encoder of RGB frames (perception.mode=resnet)")
    source = frame_source or _config_source(cfg, root)
    pcfg = cfg.perception
    key = feature_key(encoder, pcfg)
    split_file = schema.resolve_splits_file(root, cfg.data.splits_file or None)
    errors: list[str] = []  # raw images: one bad trajectory must not stop a whole root

    # What is missing, and how many frames it takes (known from the JSON: len(low_actions) + 1).
    jobs = []
    total_frames = done_files = 0
    for split in splits:
        for ref in schema.iter_split(root, split_file, split):
            store = FeatureStore(ref.dir)
            variants = split_variants(cfg, split)
            if raw_images and not ref.path.is_file():
                errors.append(str(ref.missing()))
                continue
            if raw_images:  # keyed as the simulator's, so that a rerun skips exactly what is done
                wanted = RAW_IMAGES_KEY + trajectory_key(key, ref.path)
            else:  # ALFRED's converted features cannot be re-made here: any existing file is taken as it is
                wanted = None if cfg.data.source == "alfred" else trajectory_key(key, ref.path)
            todo = [v for v in variants if not store.has(v, wanted)]
            done_files += len(variants) - len(todo)
            if not todo:
                continue
            try:
                n = len(ref.load()["plan"]["low_actions"]) + 1
            except schema.DataError as e:
                if not raw_images:
                    raise
                errors.append(str(e))
                continue
            jobs.append((ref, todo, n, wanted))  # the trajectory is re-read when its turn comes (memory)
            total_frames += n * len(todo)

    if processes is None:
        processes = default_processes(encoder, total_frames) if own_frames and cfg.data.source != "alfred" else 1
    if processes > 1 and given and feature_key(config_encoder(cfg, build=False, progress=False), pcfg) != key:
        raise FeatureError(f"processes={processes} make the config's own encoder in each process, and the "
                           "given encoder has another feature key: pass processes=1 to use it")

    def prepare(job):
        return _prepare(cfg, encoder, source, job, raw_images=raw_images)

    written = encoded = 0
    t0 = time.perf_counter()
    bar = progress_bar(total=total_frames, unit="frame", desc="raw-features" if raw_images else "features",
                       disable=not progress, smoothing=0.1)

    def done(n: int, files: int) -> None:
        nonlocal written, encoded
        written += files
        encoded += n * files
        bar.update(n * files)
        bar.set_postfix(fps=f"{bar.n / max(time.perf_counter() - t0, 1e-9):.1f}")

    if processes > 1 and len(jobs) > 1:
        ctx = multiprocessing.get_context("spawn")  # JAX is not fork-safe
        with ProcessPoolExecutor(min(processes, len(jobs)), mp_context=ctx, initializer=_init_process,
                                 initargs=(cfg, str(root), key)) as pool:
            for n, files in pool.map(_process_job, jobs, chunksize=4):
                done(n, files)
    else:
        with ThreadPoolExecutor(workers) as pool:
            pending = deque(pool.submit(prepare, job) for job in jobs[:workers])
            for i, job in enumerate(jobs):
                future = pending.popleft()
                if i + workers < len(jobs):
                    pending.append(pool.submit(prepare, jobs[i + workers]))
                try:
                    prepared = future.result()
                except schema.DataError as e:  # FeatureError included
                    if not raw_images:
                        raise
                    errors.append(str(e))
                    bar.update(job[2] * len(job[1]))
                    continue
                done(job[2], _write(encoder, job, prepared, pcfg, key))
    bar.close()
    seconds = time.perf_counter() - t0
    return {"root": str(root), "splits": splits, "key": key, "files_written": written, "files_cached": done_files,
            "frames": encoded, "seconds": seconds, "processes": processes if len(jobs) > 1 else 1,
            "frames_per_s": encoded / seconds if encoded and seconds > 0 else 0.0, "errors": errors}


def default_processes(encoder, frames: int) -> int:
    """One process per core (at most 8) for an encoder that runs on the host, else 1; at least
    `FRAMES_PER_PROCESS` frames each (starting a process, its imports and its encoder, takes
    about as long as a thousand semantic frames: 16 trajectories ran 2x slower in 2 processes,
    64 ran 1.7x faster)."""
    if not getattr(encoder, "runs_on_host", False):
        return 1
    return max(1, min(os.cpu_count() or 1, 8, frames // FRAMES_PER_PROCESS))


def _config_source(cfg, root) -> Callable[..., list]:
    """The config's frames: the simulator's replay; ALFRED-grounded: rendered on the rebuilt
    floor plans; an ALFRED root has none to re-render."""
    if cfg.data.source == "alfred":
        return _no_frames
    return config_frame_source(cfg, root) or replay


def _prepare(cfg, encoder, source, job, *, raw_images: bool = False) -> tuple:
    """One job's trajectory made ready for `_write`: (its frames, resized, as `Frame`s with their
    instances for an encoder that `needs_instances`; {variant: augmented frames}). An encoder
    with `encode_variants` (the semantic one) augments for itself from the frames: none are
    made here."""
    ref, todo, n, _ = job
    pcfg = cfg.perception
    if raw_images:
        raw = raw_image_frames(ref.dir, ref.load())
    elif getattr(encoder, "needs_depth", False):  # only then: a frame source need not know of depth
        raw = source(ref.load(), cfg.env.frame_size, depth=True)
    else:
        raw = source(ref.load(), cfg.env.frame_size)
    frames = resize_frames(_frames_array(raw, str(ref.path), n), encoder.image_size)

    def as_input(rgb):  # (augmented) colours, with the frames' own instances for an encoder that needs them
        if not getattr(encoder, "needs_instances", False):
            return rgb
        return [Frame(c, f.instances, f.objects, f.depth) for c, f in zip(rgb, raw)]

    if hasattr(encoder, "encode_variants"):
        return as_input(frames), {}
    return as_input(frames), {v: as_input(augment_frames(frames, v, seed=pcfg.augment_seed, trajectory=ref.task))
                              for v in todo}


def _write(encoder, job, prepared: tuple, pcfg, key: str) -> int:
    """Encode and store one job's variants (`_prepare`'s); returns the number of files written."""
    ref, todo, _, wanted = job
    frames, augmented = prepared
    store = FeatureStore(ref.dir)
    store.clean()
    if hasattr(encoder, "encode_variants"):
        features = encoder.encode_variants(frames, todo, seed=pcfg.augment_seed, trajectory=ref.task).items()
    else:  # a variant at a time, each written before the next is encoded
        features = ((v, encoder.encode(augmented[v])) for v in todo)
    for v, feats in features:
        store.write(v, feats, dtype=pcfg.feature_dtype, key=wanted or key)
    return len(todo)


_PROCESS: dict = {}  # in a feature process: the config, its encoder and its frame source


def _init_process(cfg, root: str, key: str) -> None:
    import cv2

    exit_with_parent()
    cv2.setNumThreads(1)  # the processes share the cores between them
    _PROCESS.update(cfg=cfg, key=key, encoder=config_encoder(cfg, build=False, progress=False),
                    source=_config_source(cfg, root))


def _process_job(job) -> tuple[int, int]:
    p = _PROCESS
    prepared = _prepare(p["cfg"], p["encoder"], p["source"], job)
    return job[2], _write(p["encoder"], job, prepared, p["cfg"].perception, p["key"])


__all__ = ["extract_features", "default_processes", "feature_key", "trajectory_key", "split_variants",
           "raw_images_encoder"]
