"""The training loop: exact resume, checkpoint selection, refused resumes, run-folder contents."""

from __future__ import annotations

import json

import numpy as np
import pytest

from moca_jax.training import loop
from moca_jax.training.checkpoints import RunCheckpoints, load_for_inference, read_metrics

from .helpers import flat_params, latest_checkpoint, make_synthetic_prepared, make_tiny_config, strip_timings


class Kill(Exception):
    """Stands for a kill -9: training stops wherever it is, nothing is saved."""


def test_run_folder_contents(uninterrupted):
    cfg, run = uninterrupted
    for name in ("config.json", "vocab.json", "metrics.jsonl"):
        assert (run / name).is_file(), name
    assert json.loads((run / "config.json").read_text())["train"]["epochs"] == 2
    records = read_metrics(run)
    train = [r for r in records if r["kind"] == "train"]
    valid = [r for r in records if r["kind"] == "valid"]
    # 16 samples / batch 4 = 4 steps per epoch; logs at steps 3, 6 and at each epoch end.
    assert [r["step"] for r in train] == [3, 4, 6, 8]
    assert [r["epoch"] for r in valid] == [0, 1]
    for r in train:
        assert {"loss", "lr", "steps_per_s"} <= set(r) and np.isfinite(r["loss"])
    for r in valid:
        for split in ("valid_seen", "valid_unseen"):
            assert np.isfinite(r[split]["loss"])
    _, meta = latest_checkpoint(run)
    assert (meta["epoch"], meta["index"], meta["step"]) == (2, 0, 8)
    cfg2, vocab, params = load_for_inference(run, "best_seen")
    assert cfg2 == cfg and len(vocab) == 24
    assert set(flat_params(params)) == set(latest_checkpoint(run)[0])


@pytest.mark.parametrize("interrupt", ["kill", "ctrl-c"])
def test_resume_equals_uninterrupted(uninterrupted, tmp_path, interrupt):
    """Stop mid-epoch 2 (a kill loses the steps after the last checkpoint, Ctrl-C saves first),
    run again: the parameters and the metrics equal those of the uninterrupted run."""
    cfg, ref_run = uninterrupted
    # checkpoint_every may differ between a run and its resume (it changes nothing computed).
    cfg = cfg.replace("train.checkpoint_every=5", f"train.runs_dir={tmp_path / 'runs'}")
    prepared = make_synthetic_prepared(tmp_path)
    stop_at = 7 if interrupt == "kill" else 5

    def stop(step):
        if step == stop_at:
            raise Kill() if interrupt == "kill" else KeyboardInterrupt()

    with pytest.raises(Kill if interrupt == "kill" else KeyboardInterrupt):
        loop.train(cfg, tmp_path / "run", progress=False, prepared=prepared, on_step=stop)
    _, meta = latest_checkpoint(tmp_path / "run")
    # kill at 7: the last checkpoint is step 5 (1 step into epoch 1, inside the log window
    # 5-6); Ctrl-C at 5: saved right there.
    assert (meta["step"], meta["index"], meta["window_steps"]) == (5, 1, 1)
    loop.train(cfg, tmp_path / "run", progress=False, prepared=prepared)

    got, ref = latest_checkpoint(tmp_path / "run")[0], latest_checkpoint(ref_run)[0]
    assert got.keys() == ref.keys()
    for k in ref:
        np.testing.assert_array_equal(got[k], ref[k], err_msg=k)
    assert strip_timings(read_metrics(tmp_path / "run")) == strip_timings(read_metrics(ref_run))


def test_resume_with_other_config_is_refused(uninterrupted, tmp_path):
    cfg, run = uninterrupted
    other = cfg.replace("train.lr=0.5", "model.hstate_dropout=0.1")
    with pytest.raises(loop.ResumeError) as e:
        loop.train(other, run, progress=False, prepared=make_synthetic_prepared(tmp_path))
    msg = str(e.value)
    assert "train.lr: 0.001 -> 0.5" in msg and "model.hstate_dropout" in msg and "--fresh" in msg
    assert "train.epochs" not in msg


def _train_with_scripted_validation(tmp_path, monkeypatch, scripted: dict, *overrides: str):
    """A 3-epoch run whose validation returns `scripted[split][epoch]` (a dict of figures);
    (the run folder, best_seen's meta, best_unseen's meta)."""
    calls = {"valid_seen": 0, "valid_unseen": 0}

    def fake_eval(comp, state, prepared, split, batch_size, mesh, progress, guard=None):
        figures = scripted[split][calls[split]]
        calls[split] += 1
        return figures

    monkeypatch.setattr(loop, "evaluate_split", fake_eval)
    cfg = make_tiny_config(tmp_path, "train.epochs=3", *overrides)
    run = loop.train(cfg, tmp_path / "run", progress=False, prepared=make_synthetic_prepared(tmp_path))
    ckpts = RunCheckpoints(run, create=False)
    try:
        return run, ckpts.meta("best_seen"), ckpts.meta("best_unseen")
    finally:
        ckpts.close()


def test_checkpoint_selection(tmp_path, monkeypatch):
    """best_seen / best_unseen follow the lowest valid_seen / valid_unseen total loss."""
    scripted = {"valid_seen": [3.0, 1.0, 2.0], "valid_unseen": [3.0, 4.0, 2.5]}
    run, seen, unseen = _train_with_scripted_validation(
        tmp_path, monkeypatch, {k: [{"loss": v} for v in vs] for k, vs in scripted.items()})
    assert (seen["epoch"], seen["loss"]) == (1, 1.0)
    assert (unseen["epoch"], unseen["loss"]) == (2, 2.5)
    valid = [r for r in read_metrics(run) if r["kind"] == "valid"]
    assert [r.get("best_seen", False) for r in valid] == [True, True, False]
    assert [r.get("best_unseen", False) for r in valid] == [True, False, True]
    p_seen = flat_params(load_for_inference(run, "best_seen")[2])
    p_unseen = flat_params(load_for_inference(run, "best_unseen")[2])
    p_latest = flat_params(load_for_inference(run, "latest")[2])
    k = next(iter(p_latest))
    assert not np.array_equal(p_seen[k], p_unseen[k])  # different epochs' weights
    for name in p_latest:  # best_unseen is the final epoch: the same weights as latest
        np.testing.assert_array_equal(p_unseen[name], p_latest[name])


def test_checkpoint_selection_by_action_accuracy(tmp_path, monkeypatch):
    """train.best_by=action_acc: best_seen / best_unseen follow the highest action accuracy,
    whatever the loss does."""
    scripted = {"valid_seen": [(3.0, 0.70), (1.0, 0.80), (2.0, 0.85)],
                "valid_unseen": [(3.0, 0.75), (4.0, 0.90), (2.5, 0.60)]}
    figures = {k: [{"loss": loss, "action_acc": acc} for loss, acc in vs] for k, vs in scripted.items()}
    run, seen, unseen = _train_with_scripted_validation(tmp_path, monkeypatch, figures, "train.best_by=action_acc")
    assert (seen["epoch"], seen["action_acc"], seen["best_by"]) == (2, 0.85, "action_acc")
    assert (unseen["epoch"], unseen["action_acc"], unseen["loss"]) == (1, 0.90, 4.0)
    valid = [r for r in read_metrics(run) if r["kind"] == "valid"]
    assert [r.get("best_seen", False) for r in valid] == [True, True, True]
    assert [r.get("best_unseen", False) for r in valid] == [True, True, False]
