"""The training loop: epochs of jitted, donated train steps over padded trajectory batches,
validation losses each epoch, orbax checkpoints, exact resume, data parallel over all devices.

Run folder `<train.runs_dir>/<cfg.name>` (or the one given):
  config.json      the resolved config (a resume must match it)
  vocab.json       the word vocabulary the model was trained with
  encoder.json     the frame encoder its features came from (mode, weights path and digest)
  metrics.jsonl    one JSON record per log step ({"kind": "train", ...}) and per epoch
                   ({"kind": "valid", ...})
  tensorboard/     with train.tensorboard=true, the same scalars as event files (tensorboard.py)
  checkpoints/     latest (full state), best_seen, best_unseen (params), see checkpoints.py

Exact resume: data order is a pure function of (seed, epoch), the dropout key of step s is
fold_in(key(seed), s), and `latest` stores the state plus the position in the epoch, the best
losses and the partial log window, so a killed and resumed run writes the same parameters and
the same metrics (timings aside) as one that never stopped.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from moca_jax import pipeline
from moca_jax.config import Config, ConfigError, read_config_json, save_config, to_dict
from moca_jax.jit_maps import MapGuard
from moca_jax.perception.weights import write_encoder_record
from moca_jax.training import sharding, tensorboard
from moca_jax.training.checkpoints import CheckpointError, RunCheckpoints
from moca_jax.util import copy_file, progress_bar

# Keys that may change between a run and its resume without changing what is computed.
RESUME_SAFE_KEYS = ("name", "train.epochs", "train.log_every", "train.checkpoint_every",
                    "train.runs_dir", "train.compilation_cache", "train.eval_batch_size",
                    "train.tensorboard")
RESUME_SAFE_SECTIONS = ("eval",)  # evaluation settings do not touch training


class ResumeError(CheckpointError):
    """A run folder whose checkpoint cannot be resumed with this config."""


# ----------------------------------------------------------------------------------------------
# small helpers


def run_dir_for(cfg: Config, run_dir: str | Path | None = None) -> Path:
    return Path(run_dir) if run_dir is not None else Path(cfg.train.runs_dir) / cfg.name


def learning_rate(cfg: Config, epoch: int) -> float:
    """MOCA's step schedule: lr * factor ** (epoch // decay_epochs)."""
    t = cfg.train
    if t.lr_decay_epochs <= 0:
        return t.lr
    return t.lr * t.lr_decay_factor ** (epoch // t.lr_decay_epochs)


def _flatten(d: dict, prefix: str = "") -> dict[str, Any]:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict) and not (prefix == "data." and k == "sim_trajectories"):
            out.update(_flatten(v, prefix + k + "."))
        else:
            out[prefix + k] = v
    return out


def config_differences(old: Config, new: Config) -> list[str]:
    """Keys whose values differ, ignoring those that do not change the computation."""
    a, b = _flatten(to_dict(old)), _flatten(to_dict(new))
    diffs = []
    for key in sorted(set(a) | set(b)):
        if key in RESUME_SAFE_KEYS or key.split(".")[0] in RESUME_SAFE_SECTIONS:
            continue
        if a.get(key) != b.get(key):
            diffs.append(f"{key}: {a.get(key)!r} -> {b.get(key)!r}")
    return diffs


_is_primary = sharding.is_primary


class MetricsWriter:
    """Appends JSON lines; the byte size after each flush is the resume point. `events` (a
    `tensorboard.EventWriter`, if set) gets every record too."""

    def __init__(self, path: Path, truncate_to: int | None):
        self.path = path
        self.events = None
        self.enabled = _is_primary()
        if not self.enabled:
            return
        if truncate_to is None:
            path.write_text("")
        else:  # drop what the interrupted run logged after its last checkpoint
            with open(path, "r+b") if path.exists() else open(path, "wb") as f:
                f.truncate(truncate_to)

    def write(self, record: dict) -> None:
        if self.enabled:
            with open(self.path, "a") as f:
                f.write(json.dumps(record, sort_keys=True) + "\n")
        if self.events is not None:
            self.events.write(record)

    def size(self) -> int:
        return self.path.stat().st_size if self.path.exists() else 0


def _to_float(tree: dict) -> dict[str, float]:
    return {k: float(v) for k, v in tree.items()}


# ----------------------------------------------------------------------------------------------
# model, state and the jitted steps


@dataclass
class Components:
    """What the loop needs from the model and step packages, already jitted and sharded."""

    state: Any  # the TrainState, replicated over the mesh
    train_step: Callable  # (state, batch, key) -> (state, metrics); state donated
    eval_step: Callable  # (params, batch) -> metrics (means over the batch's real rows/steps)
    abstract_state: Any  # restore target for orbax
    batch_keys: tuple[str, ...]  # the batch entries the steps read (the rest stay on the host)


# Jitted steps per (computation-relevant config, vocab size, steps per epoch, devices): a
# second run in the same process (a sweep, a resume, the tests) reuses the compiled steps.
_STEP_CACHE: dict[tuple, tuple] = {}


def _computation_key(cfg: Config) -> str:
    d = _flatten(to_dict(cfg))
    return json.dumps({k: v for k, v in d.items() if k not in RESUME_SAFE_KEYS
                       and k.split(".")[0] not in RESUME_SAFE_SECTIONS}, sort_keys=True)


def build_components(cfg: Config, vocab_size: int, steps_per_epoch: int,
                     example_batch: dict[str, np.ndarray], mesh, *,
                     initialise: bool = True) -> Components:
    """Initialise the model directly on the mesh (replicated) and jit the train/eval steps with
    the batch sharded along its first axis and the state replicated. `initialise=False` (a
    resume) gives only the state's shapes, without compiling or running the initialiser."""
    from moca_jax.models import build_model  # Flax: loaded when the components are built
    from moca_jax.training import step as step_lib

    repl, batch_sh = sharding.replicated(mesh), sharding.batch_sharding(mesh)
    keys = tuple(k for k in step_lib.BATCH_KEYS if k in example_batch)
    cache_key = (_computation_key(cfg), vocab_size, steps_per_epoch, keys,
                 tuple(d.id for d in mesh.devices.flat))
    if cache_key not in _STEP_CACHE:
        model = build_model(cfg.model, vocab_size, train=True)
        tx = step_lib.make_optimizer(cfg.train, steps_per_epoch)

        def init(batch):
            return step_lib.TrainState.create(step_lib.init_params(model, batch, cfg.train.seed), tx)

        _STEP_CACHE[cache_key] = (
            jax.jit(init, out_shardings=repl),
            jax.jit(step_lib.make_train_step(model, tx, cfg), in_shardings=(repl, batch_sh, repl),
                    out_shardings=(repl, repl), donate_argnums=(0,)),
            jax.jit(step_lib.make_eval_step(model, cfg), in_shardings=(repl, batch_sh),
                    out_shardings=repl))
    init, train_step, eval_step = _STEP_CACHE[cache_key]
    example = {k: jnp.asarray(example_batch[k]) for k in keys}
    state = init(example) if initialise else None
    abstract = sharding.abstract_like(state if initialise else jax.eval_shape(init, example), mesh)
    return Components(state, train_step, eval_step, abstract, keys)


# ----------------------------------------------------------------------------------------------
# validation

# How each eval metric is averaged over a split: accuracies per step / interaction step, the
# losses per sample (the per-batch means MOCA averages; our batches differ only in their last).
_EVAL_WEIGHT = {"action_acc": "n_steps", "class_acc": "n_interact"}
_EVAL_SUM = ("n_steps", "n_interact")


def evaluate_split(comp: Components, state, prepared, split: str, batch_size: int, mesh,
                   progress: bool, guard: MapGuard | None = None) -> dict[str, float]:
    """Validation losses and accuracies over a split (filler rows excluded)."""
    sums: dict[str, float] = {}
    weights: dict[str, float] = {}

    def absorb(out, rows: float) -> None:
        out = _to_float(jax.device_get(out))
        for k, v in out.items():
            if k in _EVAL_SUM:
                sums[k] = sums.get(k, 0.0) + v
                continue
            w = out.get(_EVAL_WEIGHT[k], 0.0) if k in _EVAL_WEIGHT else rows
            if w > 0:
                sums[k] = sums.get(k, 0.0) + v * w
                weights[k] = weights.get(k, 0.0) + w

    bar = progress_bar(prepared.valid_batches(split, batch_size),
               total=prepared.num_valid_batches(split, batch_size), leave=False,
               desc=f"eval {split}", disable=not (progress and _is_primary()))
    pending = None
    for batch in bar:
        rows = float(np.sum(batch["sample_valid"]))
        out = comp.eval_step(state.params, sharding.shard_batch(
            {k: batch[k] for k in comp.batch_keys}, mesh))
        if guard is not None:
            guard.check()
        if pending is not None:  # fetch one batch late, keeping the device busy
            absorb(*pending)
        pending = (out, rows)
    if pending is not None:
        absorb(*pending)
    return {k: (v / weights[k] if k in weights else v) for k, v in sums.items()}


# ----------------------------------------------------------------------------------------------
# the loop


# How long the other processes wait for process 0 to build the data (the quick config's takes
# minutes); a peer that dies meanwhile ends the others through JAX's heartbeat, much sooner.
PREPARE_TIMEOUT_S = 6 * 3600


def prepare_once(cfg: Config, progress: bool):
    """`pipeline.prepare`; with several processes the first builds what is missing while the
    others wait, then they read the cached result (no two writers on a shared data root). When
    process 0 fails, the others stop too, saying so (its own error is the one to read)."""
    if jax.process_count() == 1:
        return pipeline.prepare(cfg, progress=progress)
    from jax.experimental import multihost_utils

    prepared = None
    if _is_primary():
        try:
            prepared = pipeline.prepare(cfg, progress=progress)
        finally:
            sharding.barrier("prepare", PREPARE_TIMEOUT_S)
            multihost_utils.broadcast_one_to_all(np.int32(prepared is not None))
        return prepared
    sharding.barrier("prepare", PREPARE_TIMEOUT_S)
    if not int(multihost_utils.broadcast_one_to_all(np.int32(0))):
        raise pipeline.PipelineError(f"process 0 could not prepare the data of {cfg.data.root!r}; "
                                     "its error says why")
    return pipeline.prepare(cfg, progress=False)


def _prepare_run_dir(cfg: Config, run_dir: Path, fresh: bool, vocab_path: Path) -> dict | None:
    """Create or check the run folder; returns the `latest` meta to resume from, or None."""
    ckpt_dir = run_dir / "checkpoints"
    if fresh and _is_primary() and run_dir.exists():
        for name in ("checkpoints", "metrics.jsonl", "config.json", "vocab.json",
                     tensorboard.SUBDIR):
            p = run_dir / name
            shutil.rmtree(p) if p.is_dir() else p.unlink(missing_ok=True)
    sharding.barrier("run_dir_cleared")  # no process reads a checkpoint that is being deleted
    resume_meta = None
    if not fresh and (ckpt_dir / "latest").is_dir():
        ckpts = RunCheckpoints(run_dir, create=False)
        try:
            resume_meta = ckpts.meta("latest")
        finally:
            ckpts.close()
    if resume_meta is not None:
        try:
            old = read_config_json(run_dir / "config.json")
        except ConfigError as e:
            raise ResumeError(f"cannot resume {str(run_dir)!r}: {e}; start fresh with --fresh") from None
        diffs = config_differences(old, cfg)
        run_vocab = run_dir / "vocab.json"
        if run_vocab.is_file() and run_vocab.read_bytes() != Path(vocab_path).read_bytes():
            diffs.append(f"the data's vocabulary {str(vocab_path)!r} differs from the run's "
                         f"vocab.json (the data was rebuilt)")
        if diffs:
            raise ResumeError(
                f"{str(run_dir)!r} holds a run of another config or data, refusing to resume; "
                f"differences: {'; '.join(diffs)}. Run with the same config to resume, or "
                f"start over with --fresh (train(..., fresh=True)) or another --run-dir")
    if _is_primary():
        run_dir.mkdir(parents=True, exist_ok=True)
        save_config(cfg, run_dir / "config.json")
        copy_file(vocab_path, run_dir / "vocab.json")
        write_encoder_record(cfg, run_dir)  # encoder.json: evaluation loads this encoder, never another
    return resume_meta


def train(cfg: Config, run_dir: str | Path | None = None, progress: bool = True, *,
          fresh: bool = False, prepared=None,
          on_step: Callable[[int], None] | None = None) -> Path:
    """Train `cfg` into `run_dir` (default `<train.runs_dir>/<cfg.name>`), resuming from its
    `latest` checkpoint when there is one. Returns the run folder.

    `prepared`: a `moca_jax.pipeline.Prepared` (default: `pipeline.prepare(cfg)`, which builds
    the data, encoder and features that are missing). `on_step(global_step)` is called after
    every step (after any checkpoint of that step); an exception raised there stops training as
    a kill would, and `KeyboardInterrupt` saves `latest` before stopping."""
    t = cfg.train
    if t.tensorboard:
        tensorboard.require_tensorboardx()  # fail before any work, not after the data is built
    sharding.enable_compilation_cache(t.compilation_cache)
    run_dir = run_dir_for(cfg, run_dir)
    if prepared is None:
        prepared = prepare_once(cfg, progress)

    mesh = sharding.make_mesh()
    sharding.check_batch_size(t.batch_size, mesh)
    eval_bs = t.eval_batch_size or t.batch_size
    sharding.check_batch_size(eval_bs, mesh, key="train.eval_batch_size")

    resume_meta = _prepare_run_dir(cfg, run_dir, fresh, prepared.vocab_path)
    if progress and _is_primary():
        state_note = f"resuming at step {resume_meta['step']}" if resume_meta else "new run"
        tqdm.write(f"run folder {run_dir} ({state_note}); "
                   f"{mesh.devices.size} device(s), {jax.process_count()} process(es); "
                   f"{prepared.num_train_samples()} training samples")
    steps_per_epoch = prepared.num_train_batches(t.batch_size)
    if t.max_steps_per_epoch:
        steps_per_epoch = min(steps_per_epoch, t.max_steps_per_epoch)
    if steps_per_epoch == 0:
        raise ConfigError(f"no training batches: the training split of {prepared.root!s} has "
                          f"{prepared.num_train_samples()} samples for batch size {t.batch_size}")

    comp = build_components(cfg, prepared.vocab_size, steps_per_epoch,
                            prepared.example_batch(t.batch_size), mesh,
                            initialise=resume_meta is None)
    ckpts = RunCheckpoints(run_dir)
    state = comp.state
    ls = LoopState(steps_per_epoch)
    if resume_meta is not None:
        try:
            state, resume_meta = ckpts.restore("latest", comp.abstract_state)
        except (ValueError, KeyError) as e:  # e.g. a parameter layout of an older version
            raise ResumeError(f"{str(run_dir / 'checkpoints' / 'latest')!r} does not fit this "
                              f"model's train state ({e}); start over with --fresh") from e
        ls = LoopState.resumed(resume_meta, steps_per_epoch)
    metrics = MetricsWriter(run_dir / "metrics.jsonl",
                            None if resume_meta is None else resume_meta["metrics_bytes"])
    # Event files mirror metrics.jsonl: rewritten from its (resumed, so cut) records, then fed alongside.
    events = metrics.events = tensorboard.EventWriter(run_dir) if t.tensorboard and _is_primary() else None
    # Dropout key of step s: fold_in(base_key, s) (inside the step).
    base_key = sharding.replicate(jax.random.key(t.seed + 1), mesh)

    def save_latest() -> None:
        ckpts.save("latest", ls.step, state, ls.meta(metrics.size(), t.seed))

    # every batch shape compiles its own steps: keep their code under the kernel's mapping limit
    guard = MapGuard()
    start_epoch, start_index = ls.epoch, ls.index
    try:
        for epoch in range(start_epoch, t.epochs):
            ls.epoch, ls.index = epoch, start_index if epoch == start_epoch else 0
            bar = progress_bar(total=steps_per_epoch, initial=ls.index, desc=f"epoch {epoch + 1}/{t.epochs}",
                               disable=not (progress and _is_primary()), dynamic_ncols=True)
            ls.restart_timer()
            epoch_start = time.perf_counter()
            for batch in prepared.train_batches(epoch, t.batch_size, start=ls.index,
                                                limit=steps_per_epoch):
                batch = sharding.shard_batch({k: batch[k] for k in comp.batch_keys}, mesh)
                state, step_metrics = comp.train_step(state, batch, base_key)
                guard.check()
                ls.step, ls.index, ls.timer_steps = ls.step + 1, ls.index + 1, ls.timer_steps + 1
                _flush(ls, cfg, metrics, bar)  # the previous step's metrics: it has finished by now
                ls.pending = (step_metrics, ls.step)
                bar.update(1)
                if t.checkpoint_every and ls.step % t.checkpoint_every == 0 \
                        and ls.index < steps_per_epoch:
                    _flush(ls, cfg, metrics, bar)
                    save_latest()
                if on_step is not None:
                    on_step(ls.step)
            _flush(ls, cfg, metrics, bar)
            bar.close()
            train_time = time.perf_counter() - epoch_start

            record = {"kind": "valid", "epoch": epoch, "step": ls.step,
                      "train_time_s": train_time}
            for split in prepared.valid_splits:
                record[split] = evaluate_split(comp, state, prepared, split, eval_bs, mesh, progress, guard=guard)
            for split, slot in (("valid_seen", "best_seen"), ("valid_unseen", "best_unseen")):
                score = _selection_score(record.get(split, {}), t.best_by)
                if split in record and score < ls.best[split]:
                    ls.best[split] = score
                    record[slot] = True
                    ckpts.save(slot, ls.step, state.params,
                               {"epoch": epoch, "step": ls.step, "loss": record[split].get("loss", math.nan),
                                "split": split, "best_by": t.best_by,
                                "action_acc": record[split].get("action_acc", math.nan)})
            record["eval_time_s"] = time.perf_counter() - epoch_start - train_time
            metrics.write(record)
            if progress and _is_primary():
                tqdm.write(_epoch_line(epoch, t.epochs, record, prepared.valid_splits))
            ls.epoch, ls.index = epoch + 1, 0
            save_latest()
    except KeyboardInterrupt:
        # Save where we are, unless the interrupt hit inside a step (its input was donated).
        if not any(getattr(x, "is_deleted", lambda: False)() for x in jax.tree.leaves(state)):
            _flush(ls, cfg, metrics, None)  # the pending step is in `state`: log it too
            save_latest()
            if _is_primary():
                tqdm.write(f"interrupted: saved {run_dir / 'checkpoints' / 'latest'} at step "
                           f"{ls.step}; run the same command again to resume")
        raise
    finally:
        ckpts.close()
        if events is not None:
            events.close()
    return run_dir


def _selection_score(valid: dict, best_by: str) -> float:
    """What best_seen / best_unseen minimise (`train.best_by`): the validation loss, or minus the
    action accuracy; NaN (never better) when the split has no such figure."""
    if best_by == "action_acc":
        return -valid.get("action_acc", math.nan)
    return valid.get("loss", math.nan)


@dataclass
class LoopState:
    """What the loop carries from step to step besides the TrainState, and `latest` saves with it:
    where it is (epoch, steps done in the epoch, global step), the best selection scores
    (`_selection_score`: the validation losses, as MOCA), the open
    log window and its timer, and the last step's metrics, fetched one step late."""

    steps_per_epoch: int
    epoch: int = 0
    index: int = 0
    step: int = 0
    best: dict[str, float] = field(default_factory=lambda: {"valid_seen": math.inf, "valid_unseen": math.inf})
    window: dict[str, float] = field(default_factory=dict)  # summed metrics since the last record
    window_steps: int = 0
    pending: tuple | None = None  # (metrics on the device, global step) of the last step
    timer_start: float = field(default_factory=time.perf_counter)  # the steps-per-second window
    timer_steps: int = 0

    @classmethod
    def resumed(cls, meta: dict, steps_per_epoch: int) -> "LoopState":
        """The state a `latest` checkpoint's meta describes (see `meta`)."""
        return cls(steps_per_epoch, meta["epoch"], meta["index"],
                   meta["epoch"] * steps_per_epoch + meta["index"],
                   {k: (math.inf if v is None else v) for k, v in meta["best"].items()},
                   meta["window"], meta["window_steps"])

    def meta(self, metrics_bytes: int, seed: int) -> dict:
        return {"epoch": self.epoch, "index": self.index, "step": self.step,
                "steps_per_epoch": self.steps_per_epoch,
                "best": {k: (None if math.isinf(v) else v) for k, v in self.best.items()},
                "window": self.window, "window_steps": self.window_steps,
                "metrics_bytes": metrics_bytes, "seed": seed}

    def restart_timer(self) -> None:
        self.timer_start, self.timer_steps = time.perf_counter(), 0

    def take_record(self, step: int, lr: float) -> dict:
        """The train record of the open window (means over its steps) at `step`; opens a new window."""
        elapsed = time.perf_counter() - self.timer_start
        sps = self.timer_steps / elapsed if elapsed > 0 and self.timer_steps else 0.0
        record = {"kind": "train", "step": step, "epoch": self.epoch, "lr": lr,
                  "steps_per_s": sps, **{k: v / self.window_steps for k, v in self.window.items()}}
        self.window, self.window_steps = {}, 0
        self.restart_timer()
        return record


def _flush(ls: LoopState, cfg: Config, metrics: MetricsWriter, bar) -> None:
    """Fetch the pending step's metrics into the log window; at a log step (every
    `train.log_every` steps and at the end of an epoch) write the window's train record."""
    if ls.pending is None:
        return
    (device_metrics, step), ls.pending = ls.pending, None
    for k, v in _to_float(jax.device_get(device_metrics)).items():
        ls.window[k] = ls.window.get(k, 0.0) + v
    ls.window_steps += 1
    if step % cfg.train.log_every and step % ls.steps_per_epoch:
        return
    record = ls.take_record(step, learning_rate(cfg, ls.epoch))
    metrics.write(record)
    if bar is not None:
        bar.set_postfix(loss=f"{record.get('loss', float('nan')):.4f}", sps=f"{record['steps_per_s']:.2f}")


def _epoch_line(epoch: int, epochs: int, record: dict, splits) -> str:
    parts = [f"epoch {epoch + 1}/{epochs}"]
    for split in splits:
        r = record.get(split, {})
        parts.append(f"{split}: loss {r.get('loss', float('nan')):.4f}"
                     + (f" act-acc {r['action_acc']:.3f}" if "action_acc" in r else ""))
    return "  ".join(parts)


__all__ = ["train", "prepare_once", "learning_rate", "config_differences", "evaluate_split",
           "run_dir_for", "build_components", "Components", "LoopState", "ResumeError", "RESUME_SAFE_KEYS"]
