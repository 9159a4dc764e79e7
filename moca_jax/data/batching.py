"""Padded batches in the contract's layout (docs/contracts.md §3), with bounded shapes.

A `Sample` is one (annotation, feature variant) pair: as in MOCA, each augmentation variant of
a training trajectory is a separate sample (original + variants; validation uses 'orig' only).
`Collator` turns a list of samples into one padded batch of NumPy arrays: lengths are rounded
up to `time_buckets` / `lang_buckets` (empty = the batch maximum, MOCA's padding; the model's
softmaxes and the losses end at the batch's longest real sequence, so buckets change only the
compiled shapes), filler rows
(`sample_valid=False`, all zeros, every length 0) complete a short batch so every batch has the
same B. What a batch needs of each pp record is parsed once and kept (`Collator.record`: small
arrays, about 1 KB per annotation). Features are memory-mapped (`<traj_dir>/features/<variant>.npy`) and cast to float32
row by row, so only the batch is ever in memory (`moca_jax.data.features.FeatureStore`).

`Batches` orders the samples: a permutation drawn from (seed, epoch) alone (with
`data.length_grouping`, batches of similar lengths, in random order), so `batches(epoch,
start_step)` resumes exactly; `epoch_shapes(epoch)` lists the distinct padded shapes (= jit
compiles) an epoch will produce without reading any feature. A background thread prepares the
next batches while the current one is used.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np

from moca_jax.alfred_spec import FRAME_SIZE
from moca_jax.data import rle
from moca_jax.data.features import FeatureStore
from moca_jax.data.preprocess import SplitIndex, load_pp
from moca_jax.data.schema import DataError

# MOCA removes these 6 training trajectories (20 annotations) as imperfect (its not_perfect_list).
NOT_PERFECT: frozenset[str] = frozenset({
    "pick_and_place_simple-SprayBottle-None-Toilet-422/trial_T20190909_124852_071149",
    "pick_heat_then_place_in_recep-PotatoSliced-None-SinkBasin-14/trial_T20190910_120350_730711",
    "pick_heat_then_place_in_recep-PotatoSliced-None-SinkBasin-23/trial_T20190907_123248_978930",
    "pick_heat_then_place_in_recep-Mug-None-CoffeeMachine-5/trial_T20190908_003714_311231",
    "pick_two_obj_and_place-SoapBar-None-BathtubBasin-422/trial_T20190909_133405_341380",
    "pick_two_obj_and_place-Candle-None-Shelf-422/trial_T20190906_192421_941599",
})


@dataclass(frozen=True)
class Sample:
    pp: Path  # the annotation's pp record
    traj_dir: Path
    variant: str  # feature variant: 'orig', 'colorswapK', 'autoaugK'
    length: int  # actions incl. <<stop>> (= feature rows used)
    goal_len: int
    instr_len: int

    @property
    def goal_instr_len(self) -> int:
        return self.goal_len + self.instr_len

    @property
    def features(self) -> Path:
        return FeatureStore(self.traj_dir).path(self.variant)


def make_samples(index: SplitIndex, variants: Sequence[str] = ("orig",),
                 tasks_to_drop: frozenset[str] = frozenset(), limit: int = 0) -> list[Sample]:
    """One sample per (annotation, variant), variant-major like MOCA's copied training list."""
    rows = [r for r in index.rows if r["task"] not in tasks_to_drop]
    if limit:
        rows = rows[:limit]
    if rows and "length" not in rows[0]:
        raise DataError(f"{index.root / index.split}: split {index.split!r} has no expert actions "
                        "(a test split); it cannot be batched for training or validation")
    out = []
    for variant in variants:
        for r in rows:
            pp = index.root / r["pp"]
            out.append(Sample(pp, pp.parent.parent, variant, r["length"], r["goal_len"], r["instr_len"]))
    return out


def split_samples(data_cfg, index: SplitIndex, *, train: bool) -> list[Sample]:
    """The samples of a split under the config: training gets the DA variants (if `data.da`),
    MOCA's imperfect-trajectory filter and `max_train_annotations`; validation 'orig' only
    (at most `max_valid_annotations`)."""
    if not train:
        return make_samples(index, ("orig",), limit=getattr(data_cfg, "max_valid_annotations", 0))
    variants = tuple(data_cfg.feature_variants) if data_cfg.da else ("orig",)
    drop = NOT_PERFECT if data_cfg.drop_not_perfect else frozenset()
    return make_samples(index, variants, drop, data_cfg.max_train_annotations)


# ----------------------------------------------------------------------------------------------
# padding


def bucket_length(n: int, buckets: Sequence[int]) -> int:
    """The smallest bucket >= n; past the largest, the next multiple of it; no buckets: n."""
    if not buckets:
        return n
    for b in sorted(buckets):
        if n <= b:
            return b
    top = max(buckets)
    return -(-n // top) * top


class BatchDims(NamedTuple):
    B: int
    T: int
    Lg: int
    Li: int
    Lgi: int


def read_features(traj_dir: Path, variant: str, length: int,
                  grid: tuple[int, int, int] | None = None) -> np.ndarray:
    """A sample's `(length, h, w, C)` features, memory-mapped (the perception package's store)."""
    return FeatureStore(traj_dir).read(variant, length=length, grid=grid)


def language_batch(records: Sequence[dict], lang_buckets: Sequence[int] = (),
                   batch_size: int | None = None) -> dict[str, np.ndarray]:
    """The language keys of a batch from pp records (or their `num`): `goal` (goal + <<goal>>),
    `instr` (the sentences concatenated, ending with <<stop>>), `goal_instr` (both joined), each
    with its `_len`; padded with 0 to the bucketed maximum; rows past the records are filler."""
    nums = [r.get("num", r) for r in records]
    B = len(nums) if batch_size is None else batch_size
    goals = [list(n["lang_goal"]) for n in nums]
    instrs = [[w for sent in n["lang_instr"] for w in sent] for n in nums]
    out: dict[str, np.ndarray] = {}
    for name, seqs in (("goal", goals), ("instr", instrs), ("goal_instr", [g + i for g, i in zip(goals, instrs)])):
        arr = np.zeros((B, bucket_length(max(map(len, seqs)), lang_buckets)), np.int32)
        lens = np.zeros(B, np.int32)
        for i, seq in enumerate(seqs):
            arr[i, :len(seq)] = seq
            lens[i] = len(seq)
        out[name], out[f"{name}_len"] = arr, lens
    return out


def mask_targets(interact: np.ndarray, masks: np.ndarray) -> dict[str, np.ndarray]:
    """The mask decoder's training targets (model.ocl=false), packed to the interaction steps.

    ALFRED's mask loss counts only the interaction steps (about 1 in 7), so the model decodes
    masks only there: `mask_steps` (B, K) lists each row's interaction steps in time order,
    then index 0 as filler (row b's first `interact[b].sum()` entries are real), and `masks`
    (B, K, S, S) holds their gold masks. K is the rows' largest count rounded up to a power of
    two (at most T), so the shapes stay few. `interact` (B, T) bool; `masks` (B, T, S, S)."""
    interact = np.asarray(interact, bool)
    B, T = interact.shape
    counts = interact.sum(1)
    K = min(T, 1 << max(0, int(counts.max(initial=0)) - 1).bit_length())
    steps = np.zeros((B, K), np.int32)
    packed = np.zeros((B, K, *masks.shape[2:]), bool)
    for b in range(B):
        ts = np.flatnonzero(interact[b])
        steps[b, :len(ts)] = ts
        packed[b, :len(ts)] = masks[b, ts]
    return {"mask_steps": steps, "masks": packed}


class Collator:
    """`collate(samples, batch_size) -> batch`, the callable the training pipeline uses."""

    def __init__(self, *, time_buckets: Sequence[int] = (), lang_buckets: Sequence[int] = (),
                 mask_size: int = 0, frame_size: int = FRAME_SIZE,
                 feature_shape: tuple[int, int, int] | None = None, vocab_hash: str | None = None):
        self.time_buckets = tuple(time_buckets)
        self.lang_buckets = tuple(lang_buckets)
        self.mask_size = mask_size  # > 0: add gold `masks` at this size (for model.ocl=False)
        self.frame_size = frame_size
        self.feature_shape = feature_shape  # (h, w, C); None = taken from the first sample
        self.vocab_hash = vocab_hash  # if given, records made with another vocabulary are an error
        self._records: dict[Path, dict] = {}  # pp path -> `record(sample)`

    @classmethod
    def from_config(cls, cfg, vocab_hash: str | None = None) -> "Collator":
        return cls(time_buckets=cfg.data.time_buckets, lang_buckets=cfg.data.lang_buckets,
                   mask_size=0 if cfg.model.ocl else cfg.model.mask_size, frame_size=cfg.env.frame_size,
                   vocab_hash=vocab_hash)

    def dims(self, samples: Sequence[Sample], batch_size: int) -> BatchDims:
        """The padded shape of the batch these samples make (no file is read)."""
        lt, lb = self.time_buckets, self.lang_buckets
        return BatchDims(batch_size,
                         bucket_length(max(s.length for s in samples), lt),
                         bucket_length(max(s.goal_len for s in samples), lb),
                         bucket_length(max(s.instr_len for s in samples), lb),
                         bucket_length(max(s.goal_instr_len for s in samples), lb))

    def __call__(self, samples: Sequence[Sample], batch_size: int) -> dict[str, np.ndarray]:
        if not samples or len(samples) > batch_size:
            raise ValueError(f"collate needs 1..{batch_size} samples, got {len(samples)}")
        d = self.dims(samples, batch_size)
        B, T = d.B, d.T
        first = read_features(samples[0].traj_dir, samples[0].variant, samples[0].length, self.feature_shape)
        shape = tuple(first.shape[1:])  # every row of a batch must have the same (h, w, C)
        feats = [first] + [read_features(s.traj_dir, s.variant, s.length, shape) for s in samples[1:]]
        records = [self.record(s) for s in samples]
        out = language_batch(records, self.lang_buckets, B)
        out.update({
            "frames": np.zeros((B, T, *shape), np.float32),
            "actions": np.zeros((B, T), np.int32), "length": np.zeros(B, np.int32),
            "interact": np.zeros((B, T), bool), "classes": np.zeros((B, T), np.int32),
            "subgoal": np.zeros((B, T), np.float32), "progress": np.zeros((B, T), np.float32),
            "sample_valid": np.zeros(B, bool),
        })
        if self.mask_size:
            out["masks"] = np.zeros((B, T, self.mask_size, self.mask_size), bool)
        for i, (s, f, rec) in enumerate(zip(samples, feats, records)):
            n = s.length
            out["frames"][i, :n] = f  # float16 -> float32 here, one batch row at a time
            out["actions"][i, :n] = rec["action_low"]
            out["length"][i] = n
            out["interact"][i, :n] = rec["valid_interact"]
            out["classes"][i, :n] = rec["action_class"]
            out["subgoal"][i, :n] = rec["subgoal"]
            out["progress"][i, :n] = rec["progress"]
            out["sample_valid"][i] = True
            if self.mask_size:
                out["masks"][i, rec["mask_steps"]] = rec["masks"]
        if self.mask_size:
            out.update(mask_targets(out["interact"], out["masks"]))
        return out

    def record(self, s: Sample) -> dict:
        """What a batch takes from `s`'s pp record, read and checked once, then kept: parsing the
        JSON was half of a batch's preparation, every epoch again. Arrays, not lists; with
        `mask_size`, the gold masks decoded at that size."""
        rec = self._records.get(s.pp)
        if rec is not None:
            return rec
        num = load_pp(s.pp, self.vocab_hash)["num"]
        if (len(num["action_low"]), len(num["lang_goal"]), sum(map(len, num["lang_instr"]))) != \
                (s.length, s.goal_len, s.instr_len):
            raise DataError(f"{s.pp}: record lengths differ from the pp index; rerun preprocessing")
        rec = {"lang_goal": np.asarray(num["lang_goal"], np.int32),
               "lang_instr": [np.asarray([w for sent in num["lang_instr"] for w in sent], np.int32)],
               "action_low": np.asarray(num["action_low"], np.int32),
               "valid_interact": np.asarray(num["valid_interact"], bool),
               "action_class": np.asarray(num["action_class"], np.int32),
               "subgoal": np.asarray(num["subgoal"], np.float32),
               "progress": np.asarray(num["progress"], np.float32)}
        if self.mask_size:
            steps = [t for t, m in enumerate(num["mask"]) if m is not None]
            rec["mask_steps"] = np.asarray(steps, np.int64)
            rec["masks"] = np.zeros((len(steps), self.mask_size, self.mask_size), bool)
            for j, t in enumerate(steps):
                rec["masks"][j] = self._mask(num["mask"][t], s.pp, t)
        self._records[s.pp] = rec
        return rec

    def _mask(self, m, source: Path, t: int) -> np.ndarray:
        mask = rle.decode(m, self.frame_size, where=f"{source}: num.mask[{t}]")
        if self.mask_size != self.frame_size:
            mask = cv2.resize(mask.astype(np.uint8), (self.mask_size, self.mask_size),
                              interpolation=cv2.INTER_NEAREST).astype(bool)
        return mask


# ----------------------------------------------------------------------------------------------
# ordering, resume, prefetch


class Batches:
    """Epochs of batches over a sample list, a pure function of (seed, epoch, step)."""

    def __init__(self, samples: Sequence[Sample], batch_size: int, collate: Callable | None = None, *,
                 seed: int = 0, shuffle: bool = True, drop_last: bool = False, prefetch: int = 2,
                 length_grouping: int = 0):
        if batch_size <= 0:
            raise ValueError(f"batch_size must be positive, got {batch_size}")
        if length_grouping < 0:
            raise ValueError(f"length_grouping must be >= 0, got {length_grouping}")
        if not samples:
            raise ValueError("no samples to batch")
        self.samples = list(samples)
        self.batch_size = batch_size
        self.collate = collate or Collator()
        self.seed, self.shuffle, self.drop_last, self.prefetch = seed, shuffle, drop_last, prefetch
        self.length_grouping = length_grouping

    def __len__(self) -> int:
        n, b = len(self.samples), self.batch_size
        return n // b if self.drop_last else -(-n // b)

    def epoch_order(self, epoch: int) -> np.ndarray:
        if not self.shuffle:
            return np.arange(len(self.samples))
        rng = np.random.default_rng([self.seed, epoch])
        order = rng.permutation(len(self.samples))
        return self._group_by_length(order, rng) if self.length_grouping else order

    def _group_by_length(self, order: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """`data.length_grouping`: cut the shuffled order into pools of `length_grouping` batches,
        sort each pool by trajectory length and cut it into batches, then shuffle the full batches
        (the short last batch stays last). Each batch then holds similar lengths, so it pads to
        fewer steps, while which samples meet in a pool stays random."""
        B, pool = self.batch_size, self.length_grouping * self.batch_size
        lengths = np.array([s.length for s in self.samples])
        batches = []
        for i in range(0, len(order), pool):
            chunk = order[i:i + pool]
            chunk = chunk[np.argsort(lengths[chunk], kind="stable")]
            batches += [chunk[j:j + B] for j in range(0, len(chunk), B)]
        full = [b for b in batches if len(b) == B]
        short = [b for b in batches if len(b) < B]
        return np.concatenate([full[k] for k in rng.permutation(len(full))] + short)

    def batch_samples(self, epoch: int, step: int, order: np.ndarray | None = None) -> list[Sample]:
        order = self.epoch_order(epoch) if order is None else order
        idx = order[step * self.batch_size:(step + 1) * self.batch_size]
        return [self.samples[i] for i in idx]

    def epoch_shapes(self, epoch: int) -> dict[BatchDims, int]:
        """Distinct padded shapes of the epoch's batches, with how many batches have each."""
        order = self.epoch_order(epoch)
        shapes: dict[BatchDims, int] = {}
        for step in range(len(self)):
            d = self.collate.dims(self.batch_samples(epoch, step, order), self.batch_size)
            shapes[d] = shapes.get(d, 0) + 1
        return shapes

    def epoch(self, epoch: int, start_step: int = 0) -> Iterator[dict[str, np.ndarray]]:
        """The batches `start_step, ...` of one epoch."""
        order = self.epoch_order(epoch)

        def produce():
            for step in range(start_step, len(self)):
                yield self.collate(self.batch_samples(epoch, step, order), self.batch_size)

        return prefetch(produce(), self.prefetch) if self.prefetch else produce()

    def iterate(self, start_epoch: int = 0, start_step: int = 0,
                num_epochs: int | None = None) -> Iterator[tuple[int, int, dict[str, np.ndarray]]]:
        """(epoch, step, batch) from (start_epoch, start_step) on, across epochs."""
        epoch = start_epoch
        while num_epochs is None or epoch < start_epoch + num_epochs:
            step0 = start_step if epoch == start_epoch else 0
            for step, batch in enumerate(self.epoch(epoch, step0), start=step0):
                yield epoch, step, batch
            epoch += 1


def prefetch(it: Iterator, depth: int = 2) -> Iterator:
    """Run `it` in a background thread, `depth` items ahead; errors re-raise in the consumer."""
    q: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()
    done = object()

    def worker():
        try:
            for item in it:
                while not stop.is_set():
                    try:
                        q.put((True, item), timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if stop.is_set():
                    return
            q.put((True, done))
        except BaseException as e:  # handed to the consumer, raised there
            q.put((False, e))

    thread = threading.Thread(target=worker, name="moca-batch-prefetch", daemon=True)
    thread.start()
    try:
        while True:
            ok, item = q.get()
            if not ok:
                raise item
            if item is done:
                return
            yield item
    finally:
        stop.set()
        # Unblock a worker waiting on a full queue, then let it finish.
        while thread.is_alive():
            try:
                q.get_nowait()
            except queue.Empty:
                thread.join(timeout=0.1)


def describe_shapes(shapes: dict[BatchDims, int]) -> str:
    """A small table of an epoch's batch shapes (= the jit compiles it causes)."""
    lines = [f"{len(shapes)} distinct batch shapes over {sum(shapes.values())} batches",
             f"{'B':>4} {'T':>5} {'Lg':>4} {'Li':>5} {'Lgi':>5} {'batches':>8}"]
    for d, n in sorted(shapes.items()):
        lines.append(f"{d.B:>4} {d.T:>5} {d.Lg:>4} {d.Li:>5} {d.Lgi:>5} {n:>8}")
    return "\n".join(lines)


__all__ = [
    "Sample", "make_samples", "split_samples", "NOT_PERFECT", "bucket_length", "BatchDims",
    "Collator", "mask_targets", "Batches", "prefetch", "read_features", "describe_shapes",
    "language_batch",
]
