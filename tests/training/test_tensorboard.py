"""`train.tensorboard=true`: the loop writes metrics.jsonl's scalars as TensorBoard event files,
which still mirror metrics.jsonl after a kill and a resume; the learning-curve pictures of the
same real run."""

from __future__ import annotations

import sys

import pytest

from moca_jax import plot
from moca_jax.config import ConfigError
from moca_jax.training import loop, tensorboard
from moca_jax.training.checkpoints import read_metrics

from .helpers import make_synthetic_prepared, strip_timings


class Kill(Exception):
    """Stands for a kill -9."""


def _scalars_of(records):
    return [(step, tag, value) for record in records
            for step, scalars in [tensorboard.record_scalars(record)]
            for tag, value in scalars.items()]


def test_event_files_mirror_metrics_across_a_resume(uninterrupted, tmp_path):
    pytest.importorskip("tensorboardX")
    cfg, ref_run = uninterrupted
    # The switch changes nothing computed: the reference run's compiled steps are reused.
    cfg = cfg.replace("train.tensorboard=true", f"train.runs_dir={tmp_path / 'runs'}")
    prepared = make_synthetic_prepared(tmp_path)
    run = tmp_path / "run"

    def kill(step):
        if step == 7:  # the last checkpoint is the end of epoch 0 (step 4); step 6 was logged
            raise Kill()

    with pytest.raises(Kill):
        loop.train(cfg, run, progress=False, prepared=prepared, on_step=kill)
    assert (6, "train/loss") in {(s, t) for s, t, _ in tensorboard.read_scalars(run / "tensorboard")}
    loop.train(cfg, run, progress=False, prepared=prepared)

    records = read_metrics(run)
    assert strip_timings(records) == strip_timings(read_metrics(ref_run))
    # (the live records' keys are in the loop's order, the file's sorted: compare sorted)
    got = sorted(tensorboard.read_scalars(run / "tensorboard"))
    want = sorted(_scalars_of(records))
    assert [(s, t) for s, t, _ in got] == [(s, t) for s, t, _ in want]  # no step logged twice
    assert [v for *_, v in got] == pytest.approx([v for *_, v in want], rel=1e-6)
    assert {"train/loss", "train/action_acc", "valid_seen/loss", "valid_unseen/action_acc"} \
        <= {t for _, t, _ in got}
    assert len(list((run / "tensorboard").iterdir())) == 1

    # The pictures of this real run's records.
    pytest.importorskip("matplotlib")
    assert plot.main([str(run), str(ref_run), "--out", str(tmp_path / "plots"),
                      "--metrics", "loss,action_acc,class_acc"]) == 0
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == \
        ["action_acc.png", "class_acc.png", "curves.png", "loss.png"]


def test_switch_without_tensorboardx_fails_at_start(uninterrupted, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "tensorboardX", None)
    cfg = uninterrupted[0].replace("train.tensorboard=true")
    with pytest.raises(ConfigError, match=r"pip install 'moca-jax\[tensorboard\]'"):
        loop.train(cfg, tmp_path / "run", progress=False, prepared=object())
    assert not (tmp_path / "run").exists()
