"""Small inputs for the training-loop tests: trajectory batches in the contract's format
(docs/contracts.md §3) built from random numbers, so the loop is tested without the simulator,
preprocessing or the encoder."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np

from moca_jax.config import load_config
from moca_jax.data.batching import mask_targets
from moca_jax.data.vocab import SPECIALS, WordVocab
from moca_jax.pipeline import Prepared
from moca_jax.training.checkpoints import RunCheckpoints

REPO = Path(__file__).resolve().parents[2]
VOCAB_SIZE = 24
# The reference run's settings on top of make_tiny_config (see conftest.uninterrupted).
REFERENCE_OVERRIDES = ("train.log_every=3",)


def make_tiny_overrides(tmp_path: Path, *overrides: str) -> list[str]:
    """The overrides of `make_tiny_config` (also as `train.py --set` values)."""
    return [
        f"train.runs_dir={tmp_path / 'runs'}",
        # One cache for the whole test session: later runs skip the compiles.
        f"train.compilation_cache={os.environ.get('MOCA_TEST_JAX_CACHE', tmp_path / 'jax_cache')}",
        "train.epochs=2", "train.batch_size=4", "train.log_every=2", "train.checkpoint_every=0",
        "model.vis_dropout=0.3", "model.fpp=false", *overrides]


def make_tiny_config(tmp_path: Path, *overrides: str):
    """configs/tiny.py with the run and cache folders under tmp_path; CPU-fast settings.

    One stream (`model.fpp=false`) halves the compile time; the loop does not depend on the
    architecture (the ablation switches are checked end to end by `train.py` runs)."""
    return load_config(REPO / "configs" / "tiny.py", make_tiny_overrides(tmp_path, *overrides))


def _make_sample(rng: np.random.Generator, T: int, feat_shape) -> dict:
    n = int(rng.integers(3, T + 1))
    actions = rng.integers(3, 15, size=n)
    actions[-1] = 2  # <<stop>>
    interact = rng.random(n) < 0.4
    interact[-1] = False
    return {
        "goal": rng.integers(5, VOCAB_SIZE, size=int(rng.integers(2, 5))).tolist() + [2],
        "instr": rng.integers(5, VOCAB_SIZE, size=int(rng.integers(4, 9))).tolist() + [3],
        "actions": actions, "interact": interact,
        "classes": np.where(interact, rng.integers(1, 119, size=n), 0),
        "progress": (np.arange(n) + 1) / n, "subgoal": np.sort(rng.integers(0, 4, size=n)) / 25,
        "frames": rng.standard_normal((n, *feat_shape)).astype(np.float32),
    }


def _collate(samples, batch_size: int, T: int, Lg: int = 6, Li: int = 10,
             feat_shape=(2, 2, 8), mask_size: int = 16) -> dict:
    B = batch_size
    out = {
        "goal": np.zeros((B, Lg), np.int32), "goal_len": np.zeros(B, np.int32),
        "instr": np.zeros((B, Li), np.int32), "instr_len": np.zeros(B, np.int32),
        "goal_instr": np.zeros((B, Lg + Li), np.int32), "goal_instr_len": np.zeros(B, np.int32),
        "frames": np.zeros((B, T, *feat_shape), np.float32),
        "actions": np.zeros((B, T), np.int32), "length": np.zeros(B, np.int32),
        "interact": np.zeros((B, T), bool), "classes": np.zeros((B, T), np.int32),
        "subgoal": np.zeros((B, T), np.float32), "progress": np.zeros((B, T), np.float32),
        "sample_valid": np.zeros(B, bool),
    }
    if mask_size:  # as the data package's Collator: gold masks only for model.ocl=false
        out["masks"] = np.zeros((B, T, mask_size, mask_size), bool)
    for i, s in enumerate(samples):
        n, g, ins = len(s["actions"]), s["goal"], s["instr"]
        gi = g + ins
        out["goal"][i, :len(g)], out["goal_len"][i] = g, len(g)
        out["instr"][i, :len(ins)], out["instr_len"][i] = ins, len(ins)
        out["goal_instr"][i, :len(gi)], out["goal_instr_len"][i] = gi, len(gi)
        out["frames"][i, :n] = s["frames"]
        out["actions"][i, :n], out["length"][i] = s["actions"], n
        out["interact"][i, :n], out["classes"][i, :n] = s["interact"], s["classes"]
        out["subgoal"][i, :n], out["progress"][i, :n] = s["subgoal"], s["progress"]
        if mask_size:
            out["masks"][i, :n, 2:5, 3:7] = s["interact"][:, None, None]
        out["sample_valid"][i] = True
    if mask_size:
        out.update(mask_targets(out["interact"], out["masks"]))
    return out


def make_synthetic_prepared(tmp_path: Path, n_train: int = 16, n_valid: int = 5, T: int = 8,
                            seed: int = 0, valid_offset: float = 0.0, feat_shape=(2, 2, 8),
                            mask_size: int = 0) -> Prepared:
    """A Prepared of random trajectories. `valid_offset` shifts valid_unseen's features, so
    its loss differs from valid_seen's (for the checkpoint-selection test)."""
    rng = np.random.default_rng(seed)
    train = [_make_sample(rng, T, feat_shape) for _ in range(n_train)]
    seen = [_make_sample(rng, T, feat_shape) for _ in range(n_valid)]
    unseen = [_make_sample(rng, T, feat_shape) for _ in range(n_valid)]
    for s in unseen:
        s["frames"] = s["frames"] + valid_offset
    vocab_path = tmp_path / "vocab.json"
    WordVocab(list(SPECIALS) + [f"w{i}" for i in range(VOCAB_SIZE - len(SPECIALS))]).save(vocab_path)
    return Prepared(root=tmp_path, vocab_path=vocab_path, vocab_size=VOCAB_SIZE,
                    train_samples=train, valid_samples={"valid_seen": seen, "valid_unseen": unseen},
                    collate=lambda s, b: _collate(s, b, T, feat_shape=feat_shape, mask_size=mask_size),
                    seed=seed)


def strip_timings(records: list[dict]) -> list[dict]:
    """Metrics without the wall-clock fields (which differ between any two runs)."""
    drop = {"steps_per_s", "train_time_s", "eval_time_s"}
    return [{k: v for k, v in r.items() if k not in drop} for r in records]


def start_script(code: str, env_extra: dict | None = None) -> subprocess.Popen:
    """Start Python code in a fresh interpreter (for forced device counts)."""
    env = dict(os.environ, **(env_extra or {}))
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, cwd=REPO)


def finish_script(proc: subprocess.Popen, timeout: int = 600) -> str:
    """Wait for a started script; its stdout, or an AssertionError with its stderr."""
    out, err = proc.communicate(timeout=timeout)
    if proc.returncode:
        raise AssertionError(f"subprocess failed ({proc.returncode}):\n{err[-4000:]}")
    return out


def load_params_npz(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as f:
        return dict(f)


def flat_params(params) -> dict[str, np.ndarray]:
    leaves = jax.tree_util.tree_flatten_with_path(params)[0]
    return {jax.tree_util.keystr(k): np.asarray(v) for k, v in leaves}


def latest_checkpoint(run_dir: Path) -> tuple[dict[str, np.ndarray], dict]:
    """The flat parameters and the metadata of a run folder's latest checkpoint."""
    ckpts = RunCheckpoints(run_dir, create=False)
    try:
        state, meta = ckpts.restore("latest")
    finally:
        ckpts.close()
    return flat_params(state["params"]), meta


def assert_same_losses(got: list[dict], want: list[dict], rtol: float) -> None:
    """Two runs' metrics.jsonl records: train losses and each validation split's loss, to rtol."""
    for a, b in zip(want, got):
        if a["kind"] == "train":
            np.testing.assert_allclose(b["loss"], a["loss"], rtol=rtol)
        else:
            for split in ("valid_seen", "valid_unseen"):
                np.testing.assert_allclose(b[split]["loss"], a[split]["loss"], rtol=rtol)


__all__ = ["REFERENCE_OVERRIDES", "latest_checkpoint", "assert_same_losses",
           "make_tiny_overrides", "make_tiny_config", "make_synthetic_prepared", "strip_timings",
           "start_script", "finish_script",
           "flat_params", "load_params_npz", "json"]
