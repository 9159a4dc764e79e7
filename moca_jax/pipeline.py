"""Everything training needs before its first step, built when missing and cached on disk.

`prepare(cfg)` runs, in order, only the stages whose output is missing or stale:

1. simulator dataset  (`data.source == 'sim'` and `<data.root>/splits.json` absent), or, with
   `data.source == 'alfred_grounded'`, ALFRED's own trajectories from `data.alfred_root` replayed
   on their rebuilt floor plans, the kept ones written under `data.root` with the scenes
   (`moca_jax.env.grounded_data`; a rerun replays only what is new)
2. preprocessing + word vocabulary (ALFRED's `pp`, cached next to the data)
3. the frame encoder (`perception.encoder.config_encoder`: the frozen ResNet-18's weights,
   pretrained when missing, or the semantic encoder of `perception.mode='semantic'`)
4. features of every trajectory and augmentation variant (`perception.features`; the grounded
   source's frames are rendered on the rebuilt floor plans)

With `data.source == 'alfred'` nothing is generated: a missing root or feature file is one
`PipelineError` saying what to run (or, for the DA variants ALFRED does not ship, which switch
to turn; a file `convert-feat` could not convert is named with why). Then every feature file's
header is checked (frames, dtype, and the per-frame shape of the encoder that made them or, for
ALFRED's own features, of the config's ResNet-18: `expected_feature_shape`), so a bad file stops
training before its first step, listed with all the others. The result,
`Prepared`, hands the loop its batches: the training order is a pure function of (seed, epoch),
which makes resumed runs exact.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import numpy as np

from moca_jax.config import Config


class PipelineError(RuntimeError):
    """Missing or unusable inputs, with what to run to make them."""


@dataclass
class Prepared:
    """The training and validation samples and how to batch them.

    `collate(samples, batch_size)` returns one padded batch in the contract's format
    (docs/contracts.md §3), completing a short list with filler rows (`sample_valid` False);
    ordering and resume positions are the data package's `Batches` (a pure function of
    (seed, epoch, step)). Training keeps MOCA's last, smaller batch (filler rows count nowhere
    in the losses), so every step has the same B and divides over the devices."""

    root: Path
    vocab_path: Path
    vocab_size: int
    train_samples: Sequence[Any]
    valid_samples: dict[str, Sequence[Any]]
    collate: Callable[[Sequence[Any], int], dict[str, np.ndarray]]
    seed: int
    timings: dict[str, float] = field(default_factory=dict)
    length_grouping: int = 0  # data.length_grouping, for the training order

    @property
    def valid_splits(self) -> tuple[str, ...]:
        return tuple(self.valid_samples)

    def _batches(self, samples, batch_size: int, shuffle: bool):
        from moca_jax.data.batching import Batches

        return Batches(samples, batch_size, self.collate, seed=self.seed, shuffle=shuffle,
                       length_grouping=self.length_grouping if shuffle else 0)

    def num_train_samples(self) -> int:
        return len(self.train_samples)

    def num_train_batches(self, batch_size: int) -> int:
        return len(self._batches(self.train_samples, batch_size, True)) if self.train_samples else 0

    def train_batches(self, epoch: int, batch_size: int, start: int = 0,
                      limit: int | None = None) -> Iterator[dict[str, np.ndarray]]:
        """Batches `start, start+1, ... < limit` of the epoch's order (MOCA reshuffles every
        epoch)."""
        stop = self.num_train_batches(batch_size) if limit is None else limit
        it = self._batches(self.train_samples, batch_size, True).epoch(epoch, start)
        try:
            for _ in range(start, stop):
                yield next(it)
        finally:
            it.close()  # stops the prefetch thread when an epoch is cut short

    def num_valid_batches(self, split: str, batch_size: int) -> int:
        return len(self._batches(self.valid_samples[split], batch_size, False))

    def valid_batches(self, split: str, batch_size: int) -> Iterator[dict[str, np.ndarray]]:
        """Every sample once, in order; the last batch completed with filler rows."""
        return self._batches(self.valid_samples[split], batch_size, False).epoch(0)

    def example_batch(self, batch_size: int) -> dict[str, np.ndarray]:
        """A batch of the right structure (for initialising the model)."""
        return self.collate(list(self.train_samples[:batch_size]), batch_size)

    def summary(self) -> str:
        lines = [f"data root: {self.root}",
                 f"vocabulary: {self.vocab_size} words ({self.vocab_path})",
                 f"train samples: {len(self.train_samples)}"]
        lines += [f"{s} samples: {len(v)}" for s, v in self.valid_samples.items()]
        lines += [f"time {k}: {v:.1f} s" for k, v in self.timings.items()]
        return "\n".join(lines)


def _workers() -> int:
    return max(1, min(os.cpu_count() or 1, 8))


def _sim_data(cfg: Config, root: Path, progress: bool) -> None:
    """Generate (or complete) the simulator dataset; a no-op when it is all there."""
    from moca_jax.env.generate import GenerateError, generate_dataset

    try:
        generate_dataset(root, dict(cfg.data.sim_trajectories), cfg.data.sim_seed,
                         workers=_workers(), frame_size=cfg.env.frame_size, progress=progress)
    except GenerateError as e:
        raise PipelineError(f"config key 'data.sim_trajectories': {e}") from None


def _grounded_data(cfg: Config, root: Path, splits: Sequence[str], progress: bool) -> dict:
    """ALFRED's trajectories of `splits` on the rebuilt floor plans (what is missing or stale)."""
    from moca_jax.env.grounded_data import GroundingError, format_report, prepare_grounded_root
    from moca_jax.env.scene import SceneError

    counts = {s: int(cfg.data.alfred_trajectories.get(s, 0)) for s in splits}
    try:
        report = prepare_grounded_root(cfg.data.alfred_root, root, counts, frame_size=cfg.env.frame_size,
                                       layouts=cfg.data.alfred_layouts, progress=progress)
    except (GroundingError, SceneError) as e:
        raise PipelineError(str(e)) from None
    if progress:
        print(format_report(report), flush=True)
    return report


def _check_alfred_root(cfg: Config, root: Path, splits: Sequence[str]) -> None:
    if not root.is_dir():
        raise PipelineError(
            f"config key 'data.root' is {str(root)!r}, which does not exist; with "
            f"data.source='alfred' nothing is generated: point it at ALFRED's json_feat_2.1.0 "
            f"(the trajectories with their feat_conv.pt: <root>/<split>/<task>/<trial>/), or train "
            f"on the simulator with --set data.source=sim")
    missing = [s for s in splits if not (root / s).is_dir()]
    if missing:
        raise PipelineError(f"ALFRED root {str(root)!r} has no split folder {', '.join(missing)}; "
                            f"expected <root>/<split>/<task>/<trial>/traj_data.json")


def _examples(paths: Sequence[str], n: int = 3) -> str:
    return ", ".join(paths[:n]) + (f" (and {len(paths) - n} more)" if len(paths) > n else "")


def _drop_hint(root: Path) -> str:
    return (f"drop the trajectory: delete its folder, then write the split file of the trajectories left with "
            f"`python -m moca_jax.data subset-splits --root {root}` (<root>/splits.json, which training reads first)")


def _check_alfred_features(cfg: Config, root: Path, samples: Sequence[Any]) -> None:
    """Every feature file the samples need exists; else one error saying what to run, or which
    switch to turn (ALFRED ships the original frames' features only: no DA variants), and, for
    a file convert-feat could not convert, which source failed and why."""
    from moca_jax.data.features import FeatureStore
    from moca_jax.util import plural

    missing: dict[str, set[str]] = {}
    failed: dict[str, str] = {}  # feature file -> why its conversion failed
    for x in samples:
        if not x.features.is_file():
            missing.setdefault(x.variant, set()).add(str(x.features))
            if str(x.features) not in failed:
                why = FeatureStore(x.traj_dir).failure(x.variant)
                if why:
                    failed[str(x.features)] = why
    if not missing:
        return
    convert = f"python -m moca_jax.perception convert-feat --root {root} --workers 4"
    weights = cfg.perception.encoder_weights or "<ImageNet ResNet-18 .npz, from convert-weights>"
    raw = (f"python -m moca_jax.perception raw-features --root {root} --config <this config> "
           f"--set perception.encoder_weights={weights}")
    parts = []
    if failed:
        example = sorted(failed)[0]
        parts.append(f"convert-feat could not make {plural(len(failed), 'feature file')}: "
                     f"{'e.g. ' if len(failed) > 1 else ''}{example}, because {failed[example]}; converting again "
                     f"fails the same way: replace the feat_conv file, or {_drop_hint(root)}")
    orig = sorted(f for f in missing.pop("orig", ()) if f not in failed)
    if orig:
        parts.append(f"no features/orig.npy for {plural(len(orig), 'trajectory', 'trajectories')}, e.g. "
                     f"{_examples(orig, 1)}: convert ALFRED's feat_conv.pt of every trajectory with `{convert}` "
                     f"(resumable; each file's T+1 frames are picked from its layout), or encode the full "
                     f"release's raw images with `{raw}`")
    missing = {v: {f for f in files if f not in failed} for v, files in missing.items()}
    missing = {v: files for v, files in missing.items() if files}
    if missing:
        variants = sorted(missing)
        files = sorted(f for v in variants for f in missing[v])
        have = [v for v in cfg.data.feature_variants if v not in missing]
        parts.append(
            f"data.da is on and data.feature_variants asks for {', '.join(variants)}, but {len(files)} of those "
            f"feature files are missing, e.g. {_examples(files, 1)}. ALFRED ships only the original frames' "
            f"features (feat_conv.pt); MOCA made its augmented ones from ALFRED's raw images. Make them so "
            f"from the full release's <traj>/raw_images/*.jpg with `{raw}` (every variant, resumable), or "
            f"train without augmentation with `--set data.da=false` (the paper's 'w/o DA' row), or, with "
            f"augmented feat_conv files at hand (MOCA's feat_conv_colorSwapK.pt, ABP's *_panoramic.pt), "
            f"convert them with `{convert}` and keep only the variants you have (`--set data.feature_variants="
            f"{','.join(have)}`)")
    raise PipelineError("; ".join(parts))


def expected_feature_shape(cfg: Config, encoder: Any = None) -> tuple[tuple[int, int, int] | None, str]:
    """The per-frame (h, w, C) every feature file must have, and whose it is: the encoder's that
    made them (the simulator's sources), or, for ALFRED's own features (`data.source='alfred'`),
    the ResNet-18's of the config (perception.image_size, perception.encoder_width: 224 and 64
    give ALFRED's 7 x 7 x 512). (None, ''): not known (an encoder without `feature_shape`)."""
    if cfg.data.source == "alfred":
        from moca_jax.perception.resnet import feature_channels, output_grid

        p = cfg.perception
        g = output_grid(p.image_size)
        return ((g, g, feature_channels(p.encoder_width)),
                f"as this config's ResNet-18 makes them (perception.image_size={p.image_size}, "
                f"perception.encoder_width={p.encoder_width}; ALFRED's are 7 x 7 x 512 at 224 and 64)")
    shape = getattr(encoder, "feature_shape", None)
    if shape is None:
        return None, ""
    return tuple(int(v) for v in shape), f"as the encoder of perception.mode={cfg.perception.mode!r} makes them"


def check_feature_headers(samples: Sequence[Any], *, limit: int = 20, grid: tuple[int, int, int] | None = None,
                          grid_source: str = "", hint: str = "") -> None:
    """Every sample's feature file has the right header: T+1 frames, float16/float32, one
    per-frame shape for all (`grid`, `grid_source` saying whose, e.g. `expected_feature_shape`;
    default: the most common one); all bad files in one `PipelineError` that ends with `hint`
    (what to do; default: the commands that rebuild features), read from the `.npy` headers:
    milliseconds for thousands of files, so before the first step rather than mid-epoch."""
    from moca_jax.data.features import check_feature_files
    from moca_jax.util import plural

    problems = check_feature_files(((x.features, x.length) for x in samples), grid=grid, grid_source=grid_source)
    if problems:
        shown = "\n  ".join(problems[:limit])
        more = f"\n  ... and {len(problems) - limit} more" if len(problems) > limit else ""
        hint = hint or ("Rebuild them: simulator data with `python -m moca_jax.perception features --config C`; "
                        "ALFRED's with `python -m moca_jax.perception convert-feat --root ROOT`.")
        raise PipelineError(f"{plural(len(problems), 'feature file')} cannot be used:\n  {shown}{more}\n{hint}")


def _feature_hint(cfg: Config, root: Path) -> str:
    """What to do about bad feature files, by where they come from."""
    if cfg.data.source != "alfred":
        return (f"Rebuild them with `python -m moca_jax.perception features --config <this config> --set "
                f"data.root={root}` (a rerun rebuilds what is stale).")
    return (f"`python -m moca_jax.perception convert-feat --root {root}` converts again every file that differs "
            f"from what its feat_conv file gives (cut, cast, transposed). A per-frame shape other than the "
            f"expected one comes from another encoder: set perception.image_size / perception.encoder_width "
            f"to what made the features, or {_drop_hint(root)}.")


def prepare(cfg: Config, progress: bool = True) -> Prepared:
    """Build what is missing for `cfg` (see the module docstring) and return its samples."""
    from moca_jax.data.batching import Collator, split_samples
    from moca_jax.data.preprocess import VOCAB_FILE, options_from_config, preprocess_root
    from moca_jax.data.schema import DataError
    from moca_jax.perception.convert import WeightsError

    d = cfg.data
    root = Path(d.root)
    splits = (d.train_split, *d.valid_splits)
    timings: dict[str, float] = {}

    def stage(name: str, fn: Callable[[], Any]) -> Any:
        t0 = time.perf_counter()
        try:
            return fn()
        except (DataError, WeightsError, FileNotFoundError) as e:
            raise PipelineError(str(e)) from None
        finally:
            timings[name] = time.perf_counter() - t0

    if d.source == "sim":
        stage("simulator data", lambda: _sim_data(cfg, root, progress))
    elif d.source == "alfred_grounded":
        stage("grounded data", lambda: _grounded_data(cfg, root, splits, progress))
    else:
        _check_alfred_root(cfg, root, splits)
    pre = stage("preprocessing", lambda: preprocess_root(
        root, d.splits_file or None, splits, progress=progress, vocab_from=d.vocab_from,
        train_split=d.train_split, options=options_from_config(d)))

    train = split_samples(d, pre.splits[d.train_split], train=True)
    valid = {s: split_samples(d, pre.splits[s], train=False) for s in d.valid_splits}

    if d.source in ("sim", "alfred_grounded"):  # frames the simulator renders
        def encoder():
            from moca_jax.perception.encoder import config_encoder

            return config_encoder(cfg, progress=progress)

        enc = stage("encoder", encoder)

        def features():
            from moca_jax.perception.features import extract_features

            return extract_features(cfg, root, splits, progress=progress, encoder=enc)

        stage("features", features)
    else:  # ALFRED's frames are not here to encode: the features must have been converted
        enc = None
        _check_alfred_features(cfg, root, [*train, *(x for v in valid.values() for x in v)])
    if not train:
        raise PipelineError(f"{root / d.train_split}: the training split has no annotations")
    t0 = time.perf_counter()
    grid, grid_source = expected_feature_shape(cfg, enc)
    check_feature_headers([*train, *(x for v in valid.values() for x in v)], grid=grid, grid_source=grid_source,
                          hint=_feature_hint(cfg, root))
    timings["feature check"] = time.perf_counter() - t0
    vocab_path = root / VOCAB_FILE  # written by preprocessing
    if not vocab_path.is_file():
        pre.vocab.save(vocab_path)
    return Prepared(root=root, vocab_path=vocab_path, vocab_size=len(pre.vocab),
                    train_samples=train, valid_samples=valid, collate=Collator.from_config(cfg),
                    seed=cfg.train.seed, timings=timings, length_grouping=cfg.data.length_grouping)


__all__ = ["PipelineError", "Prepared", "prepare", "check_feature_headers", "expected_feature_shape"]
