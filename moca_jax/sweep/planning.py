"""What a sweep computes and where it is cached: one `Unit` per (row, seed), keyed by hashes.

The training part of a run is keyed by the hash of every config section but `eval`, less the
segmenter's `perception.segmenter_*` keys (so evaluation-only ablations, or a retrained segmenter,
reuse the trained model); the evaluation part by the `eval` section and the segmenter's keys.
A run lives at `<cache>/<train hash>-s<seed>`, its evaluations at `sweep_eval/<eval hash>`.

The cache holds checkpoints and is not meant for version control. A second, small copy of each
finished run, its *kept results* (`KEPT_RUN_FILES`, `KEPT_EVAL_FILES`; never a checkpoint), goes
to the same layout under a keep folder that is: a checkout that has them but no cache still has
every finished row, and `--collect` reads them where the cache lacks a run.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from moca_jax.config import Config, ConfigError, identity_dict, stable_hash
from moca_jax.evaluation.store import SplitLogs
from moca_jax.sweep.presets import Preset, Row
from moca_jax.util import copy_file, write_json

# Sections that determine a trained model (everything but evaluation).
TRAIN_SECTIONS = ("data", "env", "model", "train", "perception")
# Sections that determine the dataset and features (shared by all rows; prepared once up front).
DATA_SECTIONS = ("data", "env", "perception")

TRAIN_DONE = "sweep_train_done.json"
EVAL_DONE = "sweep_eval_done.json"
EVAL_RESULTS = "sweep_results.json"
# Each episode's success, per split: what pairs two rows' evaluations episode by episode.
EVAL_EPISODES = "sweep_episodes.json"
# What the kept results of a run hold: enough to print its table row and plot its curves.
KEPT_RUN_FILES = (TRAIN_DONE, "sweep_config.json", "metrics.jsonl")
KEPT_EVAL_FILES = (EVAL_DONE, EVAL_RESULTS, EVAL_EPISODES)


class SweepError(RuntimeError):
    """A bad sweep request (unknown preset or row, unusable folder, ...)."""


@dataclass
class Unit:
    """One (row, seed): a trained model (maybe shared with other rows) and one evaluation."""
    row: Row
    seed: int
    cfg: Config
    train_key: str
    eval_key: str
    run_dir: Path
    eval_dir: Path
    keep_dir: Path | None = None  # <keep>/<train_key>: the kept results, None = none kept

    @property
    def keep_eval_dir(self) -> Path | None:
        return None if self.keep_dir is None else self.keep_dir / self.eval_dir.relative_to(self.run_dir)

    @property
    def trained(self) -> bool:
        """The model is trained and its checkpoints are in the cache."""
        return (self.run_dir / TRAIN_DONE).is_file()

    def finished_eval_dir(self) -> Path | None:
        """The folder holding this unit's finished evaluation: the cache's, else the kept copy."""
        for d in (self.eval_dir, self.keep_eval_dir):
            if d is not None and (d / EVAL_DONE).is_file() and (d / EVAL_RESULTS).is_file():
                return d
        return None

    @property
    def evaluated(self) -> bool:
        return self.finished_eval_dir() is not None

    def run_file(self, name: str) -> Path:
        """The run's file `name`: the cache's where it has one, else the kept copy's path."""
        path = self.run_dir / name
        if path.is_file() or self.keep_dir is None:
            return path
        return self.keep_dir / name

    def keep(self) -> None:
        """Copy the run's and its evaluation's result files (those that exist) to the keep folder;
        a finished evaluation's episode outcomes are first written from its episode logs where
        it has none (evaluations finished before the sweep wrote them)."""
        if (self.eval_dir / EVAL_DONE).is_file() and not (self.eval_dir / EVAL_EPISODES).is_file():
            write_episode_outcomes(self.eval_dir, self.cfg.data.valid_splits)
        if self.keep_dir is None:
            return
        for src_dir, dst_dir, names in ((self.run_dir, self.keep_dir, KEPT_RUN_FILES),
                                        (self.eval_dir, self.keep_eval_dir, KEPT_EVAL_FILES)):
            for name in names:
                if (src_dir / name).is_file():
                    copy_file(src_dir / name, dst_dir / name)


def write_episode_outcomes(eval_dir: Path, splits) -> dict:
    """EVAL_EPISODES of an evaluation folder, from its per-episode logs (<split>.jsonl):
    {"splits": {split: {"<task>#<repeat_idx>": 1 or 0}}}."""
    out = {}
    for split in splits:  # keyed as the logs key them (evaluation.store.task_key)
        out[split] = {"#".join(map(str, key)): int(bool(r.get("success")))
                      for key, r in SplitLogs(eval_dir, split).load().items()}
    doc = {"splits": out}
    write_json(Path(eval_dir) / EVAL_EPISODES, doc, indent=None)
    return doc


# The instance segmenter is trained apart from the policy (lazily, for evaluations with learned
# masks): its settings key the evaluation, not the trained model, unless the policy's features
# come from it too (perception.mode='predicted').
SEGMENTER_PREFIXES = ("segmenter_", "region_")


def _is_segmenter_key(key: str) -> bool:
    return key.startswith(SEGMENTER_PREFIXES)


def train_hash(cfg: Config) -> str:
    """What determines a trained model: every section but `eval`, less the segmenter's keys
    (kept with perception.mode='predicted', whose features the segmenter makes)."""
    d = {k: v for k, v in identity_dict(cfg).items() if k in TRAIN_SECTIONS}
    if cfg.perception.mode != "predicted":
        d["perception"] = {k: v for k, v in d["perception"].items() if not _is_segmenter_key(k)}
    return stable_hash(d)


def eval_hash(cfg: Config) -> str:
    """What determines an evaluation of a trained model: `eval` and the segmenter's keys."""
    d = identity_dict(cfg)
    per = d["perception"]
    return stable_hash({"eval": d["eval"],
                        "segmenter": {k: v for k, v in per.items() if _is_segmenter_key(k)}})


def seeds_for(base_seed: int, n: int) -> list[int]:
    """Seed k of a sweep is the config's train.seed + k (seed 0 of a sweep = the config's own run)."""
    return [base_seed + k for k in range(n)]


def plan(preset: Preset, base: Config, seeds: list[int], cache: Path,
         rows: list[str] | None = None, keep: Path | None = None) -> list[Unit]:
    """One Unit per (row, seed) of the chosen rows (all by default); `keep`: the kept-results
    folder (None: keep none)."""
    chosen = list(preset.rows)
    if rows:
        known = {r.key: r for r in preset.rows}
        unknown = [k for k in rows if k not in known]
        if unknown:
            raise SweepError(f"--rows: unknown row(s) {', '.join(unknown)} for preset {preset.name!r}; "
                             f"expected some of {', '.join(known)}")
        chosen = [known[k] for k in rows]
    units = []
    for row in chosen:
        for seed in seeds:
            try:
                cfg = base.replace(*row.overrides, f"train.seed={seed}")
            except ConfigError as e:
                raise SweepError(f"row {row.key!r} of preset {preset.name!r} does not apply to this config: {e}") from e
            train_key = f"{train_hash(cfg)}-s{seed}"
            eval_key = eval_hash(cfg)
            run_dir = cache / train_key
            units.append(Unit(row, seed, cfg, train_key, eval_key, run_dir, run_dir / "sweep_eval" / eval_key,
                              None if keep is None else keep / train_key))
    return units

