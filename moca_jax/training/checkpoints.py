"""Orbax checkpoints of a run: `checkpoints/latest` (the full train state, to resume) and
`checkpoints/best_seen` / `checkpoints/best_unseen` (parameters only, chosen by the lowest
valid_seen / valid_unseen total loss, as MOCA selects its models, or with `train.best_by=action_acc`
by the highest action accuracy).

Each slot is an orbax `CheckpointManager` keeping one step: orbax writes a step to a temporary
folder and renames it when complete, so a kill mid-save leaves the previous checkpoint intact.
Every checkpoint carries a JSON `meta` item (epoch, position in the epoch, losses, ...).

With several processes (`jax.distributed`), a writer (`create=True`) is collective: every process
saves the same steps and orbax writes each checkpoint once, in step. A reader (`create=False`)
is each process's own: it never writes and waits for no other process, so any process may open
one at any time (the evaluation's, `train.py`'s look at a finished run).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import jax
import orbax.checkpoint as ocp

from moca_jax.config import Config, read_config_json
from moca_jax.data.vocab import WordVocab  # the data package owns the vocabulary format

SLOTS = ("latest", "best_seen", "best_unseen")


class CheckpointError(RuntimeError):
    """A run folder or checkpoint that cannot be used as asked."""


def _manager(directory: Path, create: bool) -> ocp.CheckpointManager:
    kwargs = {}
    if not create and jax.distributed.is_initialized():
        # a reader: this process alone, as its own primary (no barrier with the others)
        me = jax.process_index()
        kwargs = dict(multiprocessing_options=ocp.options.MultiprocessingOptions(
            primary_host=me, active_processes={me}, barrier_sync_key_prefix=f"reader{me}"))
    options = ocp.CheckpointManagerOptions(max_to_keep=1, create=create,
                                           enable_async_checkpointing=False, **kwargs)
    handlers = {"state": ocp.StandardCheckpointHandler(), "params": ocp.StandardCheckpointHandler(),
                "meta": ocp.JsonCheckpointHandler()}
    return ocp.CheckpointManager(directory.resolve(), options=options, item_handlers=handlers)


class RunCheckpoints:
    """The three checkpoint slots of one run folder."""

    def __init__(self, run_dir: str | Path, create: bool = True):
        self.root = Path(run_dir) / "checkpoints"
        self._managers: dict[str, ocp.CheckpointManager] = {}
        self._create = create

    def _mgr(self, slot: str) -> ocp.CheckpointManager:
        if slot not in SLOTS:
            raise CheckpointError(f"unknown checkpoint {slot!r}; expected one of {', '.join(SLOTS)}")
        if slot not in self._managers:
            path = self.root / slot
            if not self._create and not path.is_dir():
                raise CheckpointError(f"{str(path)!r} does not exist (no {slot} checkpoint in this run)")
            self._managers[slot] = _manager(path, self._create)
        return self._managers[slot]

    def step(self, slot: str) -> int | None:
        """The stored step of a slot, or None when it holds no checkpoint."""
        if not (self.root / slot).is_dir():
            return None
        return self._mgr(slot).latest_step()

    def save(self, slot: str, step: int, item: Any, meta: dict) -> None:
        """Write `item` (the train state for `latest`, the params for the best slots) and meta."""
        name = "state" if slot == "latest" else "params"
        mgr = self._mgr(slot)
        if mgr.latest_step() == step:
            # Training is deterministic: the same step is the same state (a Ctrl-C right after
            # a periodic save, or a resumed run passing a step it had saved before the kill).
            return
        args = ocp.args.Composite(**{name: ocp.args.StandardSave(item),
                                     "meta": ocp.args.JsonSave(meta)})
        mgr.save(step, args=args, force=True)
        mgr.wait_until_finished()

    def meta(self, slot: str) -> dict | None:
        step = self.step(slot)
        if step is None:
            return None
        return self._mgr(slot).restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore())).meta

    def restore(self, slot: str, target: Any = None) -> tuple[Any, dict]:
        """(item, meta) of a slot; `target` is an abstract tree (ShapeDtypeStructs with
        shardings) to restore into, or None for plain host arrays in nested dicts."""
        step = self.step(slot)
        if step is None:
            raise CheckpointError(f"{str(self.root / slot)!r} holds no checkpoint")
        name = "state" if slot == "latest" else "params"
        if target is None:  # whatever mesh wrote it, restore onto this process's first device
            tree = self._mgr(slot).item_metadata(step)[name]
            tree = getattr(tree, "tree", tree)
            one = jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
            target = jax.tree.map(lambda m: jax.ShapeDtypeStruct(m.shape, m.dtype, sharding=one), tree)
        args = ocp.args.Composite(**{name: ocp.args.StandardRestore(target),
                                     "meta": ocp.args.JsonRestore()})
        out = self._mgr(slot).restore(step, args=args)
        return out[name], out.meta

    def close(self) -> None:
        for mgr in self._managers.values():
            mgr.close()
        self._managers.clear()


def load_for_inference(run_dir: str | Path, which: str = "best_seen") -> tuple[Config, Any, Any]:
    """(config, vocab, params) of a finished or running run, for evaluation and the agent.

    `which` is `best_seen`, `best_unseen` or `latest`. Parameters come back as host (NumPy)
    arrays in the model's nested-dict layout: pass `{'params': params}` to `model.apply`."""
    run_dir = Path(run_dir)
    if not (run_dir / "config.json").is_file():
        raise CheckpointError(f"{str(run_dir)!r} is not a run folder (no config.json); "
                              f"expected the folder `python train.py` wrote (e.g. runs/quick)")
    cfg = read_config_json(run_dir / "config.json")
    vocab_path = run_dir / "vocab.json"
    if not vocab_path.is_file():
        raise CheckpointError(f"{str(vocab_path)!r} is missing: the run folder is incomplete")
    vocab = WordVocab.load(vocab_path)
    ckpts = RunCheckpoints(run_dir, create=False)
    try:
        item, _meta = ckpts.restore(which)
    finally:
        ckpts.close()
    params = item["params"] if which == "latest" else item
    from moca_jax.models.moca import upgrade_params  # older runs' decoder layout (Flax: loaded here only)

    return cfg, vocab, upgrade_params(cfg.model, jax.device_get(params))


def read_metrics(run_dir: str | Path) -> list[dict]:
    """The records of a run's metrics.jsonl."""
    path = Path(run_dir) / "metrics.jsonl"
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


__all__ = ["SLOTS", "CheckpointError", "RunCheckpoints", "load_for_inference", "read_metrics"]
