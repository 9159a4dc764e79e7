"""Mask generators for object-centric localisation: `generator(obs) -> list[Detection]`.

MOCA takes the instances of the predicted class from a 119-class Mask R-CNN;
the agent's instance association then picks one (`moca_jax.agent.ocl`). Three generators share
one interface, so perfect, learned and external perception can be compared:

- `OracleMasks`: the simulator's ground-truth instances, with optional detection noise (score
  jitter, missed small objects, class confusion). Zero noise returns exactly the ground truth.
- `LearnedMasks`: the segmenter trained on simulator frames (`segmenter/`).
- `PrecomputedMasks`: detections read from files, keyed by the frame's content, so a Mask R-CNN
  run elsewhere can be plugged in; `PrecomputedWriter` writes them.

Precomputed file format (`<dir>/*.jsonl`, one line per frame):
`{"frame": "<sha1 of the (H, W, 3) uint8 RGB bytes + shape>", "size": [H, W],
  "detections": [{"class_id": int, "class_name": str, "score": float, "mask": RLE}, ...]}`
with ALFRED's row-major RLE (`moca_jax.data.rle`).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from moca_jax.alfred_spec import CLASSES, class_id
from moca_jax.data import rle
from moca_jax.util import atomic_path


@dataclass
class Detection:
    class_id: int  # index into alfred_spec.CLASSES (0 = background is never detected)
    mask: np.ndarray  # (H, W) bool
    score: float

    def __eq__(self, other):
        return (isinstance(other, Detection) and self.class_id == other.class_id and self.score == other.score
                and np.array_equal(self.mask, other.mask))


# ----------------------------------------------------------------------------------------------
# oracle


@dataclass
class OracleNoise:
    """Detection noise for the oracle. All zero = exact ground truth."""

    score_jitter: float = 0.0  # score = 1 - jitter * U(0, 1): random order among same-class instances
    small_pixels: int = 0  # instances with fewer pixels than this ...
    miss_small: float = 0.0  # ... are missed with this probability
    confusion: float = 0.0  # probability that an instance is given another (random) class
    seed: int = 0


class OracleMasks:
    """Ground-truth instances of the observation (`obs.instances`, `obs.objects`)."""

    def __init__(self, noise: OracleNoise | None = None, **noise_kw):
        self.noise = noise or OracleNoise(**noise_kw)
        for k in ("score_jitter", "miss_small", "confusion"):
            if not 0.0 <= getattr(self.noise, k) <= 1.0:
                raise ValueError(f"OracleNoise.{k} must be in [0, 1], got {getattr(self.noise, k)}")
        self.rng = np.random.default_rng(self.noise.seed)

    def __call__(self, obs) -> list[Detection]:
        inst = np.asarray(obs.instances)
        n = self.noise
        dets = []
        for iid in sorted(obs.objects):
            mask = inst == iid
            area = int(mask.sum())
            if area == 0:
                continue
            cid = class_id(obs.objects[iid][1])
            score = 1.0
            if n.score_jitter:
                score = float(1.0 - n.score_jitter * self.rng.random())
            if n.miss_small and area < n.small_pixels and self.rng.random() < n.miss_small:
                continue
            if n.confusion and self.rng.random() < n.confusion:
                cid = int(self.rng.integers(1, len(CLASSES) - 1))
                cid += cid >= class_id(obs.objects[iid][1])  # any class but the true one
            dets.append(Detection(cid, mask, score))
        return dets


# ----------------------------------------------------------------------------------------------
# precomputed


def frame_key(rgb: np.ndarray) -> str:
    rgb = np.ascontiguousarray(np.asarray(rgb, np.uint8))
    h = hashlib.sha1(str(rgb.shape).encode())
    h.update(rgb.tobytes())
    return h.hexdigest()


class PrecomputedWriter:
    """Collect detections per frame; `close()` writes `<dir>/<name>.jsonl` atomically."""

    def __init__(self, out_dir: str | os.PathLike, name: str = "detections"):
        self.path = Path(out_dir) / f"{name}.jsonl"
        # The file is streamed to the shared atomic writer's temporary name and renamed on close.
        self._atomic = contextlib.ExitStack()
        self.tmp = self._atomic.enter_context(atomic_path(self.path))
        self.f = open(self.tmp, "w")
        self.count = 0

    def add(self, rgb: np.ndarray, detections: list) -> None:
        h, w = np.asarray(rgb).shape[:2]
        if h != w:
            raise ValueError(f"precomputed detections need square frames (ALFRED's RLE), got {h}x{w}")
        rows = []
        for d in detections:
            cid = int(d.class_id)
            rows.append({"class_id": cid, "class_name": CLASSES[cid], "score": float(d.score),
                         "mask": rle.encode(np.asarray(d.mask) > 0)})
        self.f.write(json.dumps({"frame": frame_key(rgb), "size": [h, w], "detections": rows}) + "\n")
        self.count += 1

    def close(self) -> Path:
        self.f.close()
        self._atomic.close()
        return self.path

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:  # nothing half-written: the temporary file is removed
            self.f.close()
            self._atomic.__exit__(exc_type, exc, tb)


class PrecomputedMasks:
    """Detections looked up by frame content from `<dir>/*.jsonl`.

    A frame that is not in the files gives no detections (counted in `.misses`), or a KeyError
    with `strict=True`.
    """

    def __init__(self, directory: str | os.PathLike, *, strict: bool = False):
        self.dir = Path(directory)
        self.strict = strict
        self.misses = 0
        files = sorted(self.dir.glob("*.jsonl")) if self.dir.is_dir() else []
        if not files:
            raise FileNotFoundError(f"{self.dir}: no precomputed detection files (*.jsonl) found "
                                    "(write them with moca_jax.perception.masks.PrecomputedWriter)")
        self.table: dict[str, tuple[list, int]] = {}
        for path in files:
            with open(path) as f:
                for n, line in enumerate(f, 1):
                    if not line.strip():
                        continue
                    try:
                        row = json.loads(line)
                        size = row["size"]
                        dets = [(int(d["class_id"]), d["mask"], float(d["score"])) for d in row["detections"]]
                        if any(not 0 < c < len(CLASSES) for c, _, _ in dets):
                            raise ValueError(f"class_id outside 1..{len(CLASSES) - 1}")
                        self.table[row["frame"]] = (dets, int(size[0]))
                    except (KeyError, ValueError, TypeError, json.JSONDecodeError) as e:
                        raise ValueError(f"{path}:{n}: bad detection record ({type(e).__name__}: {e}); expected "
                                         '{"frame", "size", "detections": [{"class_id", "score", "mask"}]}') from None

    def __len__(self) -> int:
        return len(self.table)

    def __call__(self, obs) -> list[Detection]:
        rgb = getattr(obs, "rgb", obs)
        key = frame_key(rgb)
        if key not in self.table:
            if self.strict:
                raise KeyError(f"frame {key[:12]}... has no precomputed detections in {self.dir}")
            self.misses += 1
            return []
        dets, size = self.table[key]
        return [Detection(c, rle.decode(m, size, where=f"{self.dir} frame {key[:12]}"), s) for c, m, s in dets]


def write_precomputed(out_dir: str | os.PathLike, frames, generator, name: str = "detections") -> Path:
    """Run a generator over frames (objects with `.rgb`) and save what it detects."""
    with PrecomputedWriter(out_dir, name) as w:
        for obs in frames:
            w.add(obs.rgb, generator(obs))
    return w.path


# ----------------------------------------------------------------------------------------------
# learned


class LearnedMasks:
    """The trained segmenter (either kind: `segmenter.open_segmenter`) as a mask generator. It
    reads only the observation's RGB frame."""

    def __init__(self, weights, **segmenter_kw):
        from moca_jax.perception.segmenter import open_segmenter

        self.segmenter = weights if hasattr(weights, "detect") else open_segmenter(weights, **segmenter_kw)

    def __call__(self, obs) -> list[Detection]:
        rgb = np.asarray(getattr(obs, "rgb", obs), np.uint8)
        return [Detection(c, m, s) for c, m, s in self.segmenter.detect(rgb[None])[0]]

    def batch(self, rgb_NHW3: np.ndarray) -> list[list[Detection]]:
        return [[Detection(c, m, s) for c, m, s in dets] for dets in self.segmenter.detect(rgb_NHW3)]


def load_learned_masks(cfg) -> LearnedMasks:
    """The config's segmenter (`perception.segmenter_weights`, else the default, made if missing)."""
    from moca_jax.perception.pretrain import ensure_segmenter
    from moca_jax.perception.segmenter import open_segmenter

    return LearnedMasks(open_segmenter(ensure_segmenter(cfg), cfg.perception))


__all__ = ["Detection", "OracleNoise", "OracleMasks", "PrecomputedMasks", "PrecomputedWriter", "write_precomputed",
           "LearnedMasks", "load_learned_masks", "frame_key"]
