"""Training loop resume equals an uninterrupted run; encoder pretraining writes loadable, cached weights."""

import json

import jax.numpy as jnp
import numpy as np
import pytest

from moca_jax.perception import pretrain
from moca_jax.perception.encoder import load_encoder
from moca_jax.perception.frames import synthetic_frames
from moca_jax.perception.segmenter import Segmenter
from moca_jax.perception.trainer import train_loop


def _step(state, x, y):
    w, = state
    grad = 2 * x.T @ (x @ w - y) / len(x)
    w = w - 0.1 * grad
    return (w,), {"loss": jnp.mean((x @ w - y) ** 2)}


def _make_sample(rng):
    x = rng.normal(size=(8, 3)).astype(np.float32)
    return x, x @ np.array([1.0, -2.0, 0.5], np.float32)


def test_resumed_training_equals_uninterrupted(tmp_path):
    kw = dict(step_fn=_step, sample=_make_sample, seed=0, checkpoint_every=2, desc="t", progress=False)
    full = train_loop(work_dir=tmp_path / "a", state=(np.zeros(3, np.float32),), steps=7, **kw)
    train_loop(work_dir=tmp_path / "b", state=(np.zeros(3, np.float32),), steps=4, **kw)  # "crash" after 4
    resumed = train_loop(work_dir=tmp_path / "b", state=(np.zeros(3, np.float32),), steps=7, **kw)
    np.testing.assert_array_equal(np.asarray(full[0]), np.asarray(resumed[0]))
    assert (tmp_path / "b" / "metrics.jsonl").read_text().count("\n") >= 2


def test_cell_targets_are_class_distributions():
    f = synthetic_frames(1, 40, seed=2)[0]
    t = pretrain.cell_targets([f], 4)
    assert t.shape == (1, 4, 4, 119)
    np.testing.assert_allclose(t.sum(-1), 1.0, rtol=1e-6)
    assert t[..., 0].min() >= 0 and (t[..., 1:].sum(-1) > 0).any()


def test_pretrain_writes_cached_loadable_encoder(tmp_path, tiny_cfg):
    cfg = tiny_cfg.replace("perception.pretrain_steps=3", "perception.pretrain_batch_size=4",
                           "perception.checkpoint_every=2")
    frames = synthetic_frames(8, 48, seed=1)
    # no eval frames: one compile less
    out = pretrain.pretrain_encoder(cfg, progress=False, train_frames=frames, eval_frames=[])
    assert out == pretrain.default_encoder_path(cfg) and out.is_file()
    report = json.loads(out.with_suffix(".json").read_text())
    assert report["train_frames"] == 8 and report["steps"] == 3
    assert pretrain.ensure_encoder(cfg) == out  # cached: no second training
    enc = load_encoder(cfg.perception, path=out)
    assert enc.encode(frames[0].rgb[None]).shape == (1, 1, 1, 32)
    # another setting is another cache entry
    assert pretrain.default_encoder_path(cfg.replace("perception.pretrain_steps=4")) != out
    with pytest.raises(FileNotFoundError, match="encoder_weights"):
        pretrain.ensure_encoder(cfg.replace("perception.encoder_weights=/nope.npz"))


def test_default_segmenter_is_cached_with_a_report(tmp_path, tiny_cfg):
    cfg = tiny_cfg.replace("perception.segmenter_kind=unet", "perception.segmenter_size=32",
                           "perception.segmenter_width=4", "perception.segmenter_levels=3",
                           "perception.segmenter_crop=16",
                           "perception.segmenter_steps=0", "perception.segmenter_batch_size=4",
                           "perception.checkpoint_every=1")
    frames = synthetic_frames(6, 48, seed=3)
    out = pretrain.train_default_segmenter(cfg, progress=False, train_frames=frames, eval_frames=frames[:2])
    # the objectness offset is calibrated on training frames and travels with the weights
    report = json.loads(out.with_suffix(".json").read_text())
    assert Segmenter.from_file(out).background_bias == report["background_bias"]
    assert out == pretrain.default_segmenter_path(cfg) and out.is_file()
    assert report["train_frames"] == 6 and report["crop"] == 16 and report["unseen_frames"] == 2
    assert 0.0 <= report["unseen_mean_iou"] <= 1.0 and "unseen_per_class" in report
    assert pretrain.ensure_segmenter(cfg) == out  # cached
    assert pretrain.default_segmenter_path(cfg.replace("perception.segmenter_class_balance=0")) != out
    with pytest.raises(ValueError, match="segmenter_crop=10"):
        pretrain.train_default_segmenter(cfg.replace("perception.segmenter_crop=10"), out=tmp_path / "x.npz",
                                         progress=False, train_frames=frames, eval_frames=[])
    with pytest.raises(ValueError, match="segmenter_background_bias='x'"):
        pretrain.train_default_segmenter(cfg.replace("perception.segmenter_background_bias=x"), out=tmp_path / "y.npz",
                                         progress=False, train_frames=frames, eval_frames=[])
