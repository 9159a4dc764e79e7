"""Mask generators: oracle == ground truth without noise, precomputed round trip, learned segmenter."""

import json

import numpy as np
import pytest

from moca_jax.alfred_spec import class_id
from moca_jax.perception import masks
from moca_jax.perception.frames import synthetic_frames
from moca_jax.perception.segmenter import (Segmenter, evaluate_detections, instances_from_maps, load_segmenter,
                                           save_segmenter, train_segmenter)


def test_oracle_zero_noise_is_ground_truth():
    for f in synthetic_frames(5, 48, seed=3):
        dets = masks.OracleMasks()(f)
        want = {iid: (class_id(cls), f.instances == iid) for iid, (_, cls) in f.objects.items()}
        assert len(dets) == len(want)
        for d, (iid, (cid, m)) in zip(dets, sorted(want.items())):
            assert d.class_id == cid and d.score == 1.0 and np.array_equal(d.mask, m)


def test_oracle_noise_knobs():
    frames = synthetic_frames(20, 48, seed=4)
    n_gt = sum(len(f.objects) for f in frames)
    jit = [d.score for f in frames for d in masks.OracleMasks(score_jitter=0.5, seed=1)(f)]
    assert len(jit) == n_gt and min(jit) >= 0.5 and max(jit) <= 1.0 and len(set(jit)) > 1
    missed = sum(len(masks.OracleMasks(small_pixels=10 ** 6, miss_small=1.0)(f)) for f in frames)
    assert missed == 0
    confused = [d for f in frames for d, g in zip(masks.OracleMasks(confusion=1.0)(f), masks.OracleMasks()(f))
                if d.class_id != g.class_id]
    assert len(confused) == n_gt and all(0 < d.class_id < 119 for d in confused)
    with pytest.raises(ValueError, match="confusion"):
        masks.OracleMasks(confusion=2.0)


def test_precomputed_roundtrip_and_errors(tmp_path):
    frames = synthetic_frames(4, 40, seed=5)
    gen = masks.OracleMasks(score_jitter=0.3, seed=2)
    expected = [gen(f) for f in frames]
    replay = iter(expected)
    path = masks.write_precomputed(tmp_path / "dets", frames, lambda obs: next(replay))
    assert path.name == "detections.jsonl" and not list(path.parent.glob("*.tmp"))
    pre = masks.PrecomputedMasks(tmp_path / "dets")
    assert len(pre) == 4
    for f, want in zip(frames, expected):
        assert pre(f) == want
    unseen = synthetic_frames(1, 40, seed=99)[0]
    assert pre(unseen) == [] and pre.misses == 1
    with pytest.raises(KeyError, match="no precomputed"):
        masks.PrecomputedMasks(tmp_path / "dets", strict=True)(unseen)
    with pytest.raises(FileNotFoundError, match="no precomputed"):
        masks.PrecomputedMasks(tmp_path / "empty")
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "x.jsonl").write_text(json.dumps({"frame": "k", "size": [4, 4], "detections": [{"score": 1}]}) + "\n")
    with pytest.raises(ValueError, match=r"x\.jsonl:1: bad detection record"):
        masks.PrecomputedMasks(tmp_path / "bad")


def test_instances_split_at_boundaries():
    classes = np.zeros((16, 16), np.int32)
    classes[2:8, 2:14] = 5  # two touching instances of one class, split by a boundary column
    edge = np.zeros((16, 16), np.float32)
    edge[2:8, 7] = 1.0
    conf = np.full((16, 16), 0.9, np.float32)
    dets = instances_from_maps(classes, conf, edge, (32, 32), min_pixels=1, score_threshold=0.05)
    assert len(dets) == 2 and all(c == 5 for c, _, _ in dets)
    assert sum(m.sum() for _, m, _ in dets) == (classes == 5).sum() * 4  # boundary grown back, upsampled
    assert instances_from_maps(classes, conf * 0.01, edge, (32, 32), 1, 0.05) == []


def test_segmenter_learns_tiny_set(tmp_path):
    frames = synthetic_frames(12, 32, seed=7, n_objects=4)
    size = 32
    kw = dict(size=size, width=8, batch=8, lr=3e-3, seed=0, fg_weight=3.0, progress=False)
    untrained = train_segmenter(frames, steps=0, work_dir=tmp_path / "w0", **kw)
    params = train_segmenter(frames, steps=300, work_dir=tmp_path / "w1", checkpoint_every=100, **kw)
    rgb = np.stack([f.rgb for f in frames])
    before = evaluate_detections(frames, Segmenter(untrained, size=size, width=8, min_pixels=4).detect(rgb))
    seg = Segmenter(params, size=size, width=8, min_pixels=4)
    after = evaluate_detections(frames, seg.detect(rgb))
    # chance: ~1/9 classes per pixel; a trained tiny net should be far above
    assert after["mean_iou"] > 0.5 and after["mean_iou"] > before["mean_iou"] + 0.3
    assert after["ap50"] > 0.3
    # weights round trip, and the learned generator gives the same detections
    path = save_segmenter(tmp_path / "seg.npz", params, {"size": size, "width": 8})
    gen = masks.LearnedMasks(path, min_pixels=4)
    d1, d2 = gen(frames[0]), [masks.Detection(c, m, s) for c, m, s in seg.detect(rgb[:1])[0]]
    assert d1 == d2 and all(d.mask.shape == (32, 32) for d in d1)
    assert load_segmenter(path)[1]["width"] == 8
