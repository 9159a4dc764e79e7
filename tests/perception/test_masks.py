"""Mask generators: oracle == ground truth without noise, precomputed round trip, learned segmenter."""

import json

import cv2
import numpy as np
import pytest

from moca_jax.alfred_spec import class_id
from moca_jax.perception import masks
from moca_jax.perception.frames import Interaction, synthetic_frames
from moca_jax.perception.segmenter import (Segmenter, augment_sample, class_weights, evaluate_detections,
                                           evaluate_interactions, instance_boundary, instances_from_maps,
                                           load_segmenter, save_segmenter, train_segmenter)


def test_oracle_zero_noise_is_ground_truth():
    for f in synthetic_frames(5, 48, seed=3):
        dets = masks.OracleMasks()(f)
        want = {iid: (class_id(cls), f.instances == iid) for iid, (_, cls) in f.objects.items()}
        assert len(dets) == len(want)
        for d, (_iid, (cid, m)) in zip(dets, sorted(want.items())):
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
    assert path.name == "detections.jsonl" and not list(path.parent.glob("*.tmp*"))
    # A writer interrupted by an error leaves nothing, not a half-written file.
    with pytest.raises(RuntimeError, match="stop"):
        with masks.PrecomputedWriter(tmp_path / "broken") as w:
            w.add(frames[0].rgb, expected[0])
            raise RuntimeError("stop")
    assert list((tmp_path / "broken").iterdir()) == []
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
    record = {"frame": "k", "size": [4, 4], "detections": [{"score": 1}]}
    (tmp_path / "bad" / "x.jsonl").write_text(json.dumps(record) + "\n")
    with pytest.raises(ValueError, match=r"x\.jsonl:1: bad detection record"):
        masks.PrecomputedMasks(tmp_path / "bad")


def test_instances_split_at_boundaries():
    classes = np.zeros((16, 16), np.int32)
    classes[2:8, 2:14] = 5  # two touching instances of one class, split by a boundary column
    edge = np.zeros((16, 16), np.float32)
    edge[2:8, 7] = 1.0
    classes[12:14, 3:5] = 9  # a thin object that is all boundary still becomes an instance
    edge[12:14, 3:5] = 1.0
    conf = np.full((16, 16), 0.9, np.float32)
    dets = instances_from_maps(classes, conf, edge, (32, 32), min_pixels=1, score_threshold=0.05)
    assert sorted(c for c, _, _ in dets) == [5, 5, 9]
    assert sum(m.sum() for c, m, _ in dets if c == 5) == (classes == 5).sum() * 4  # boundary grown back, upsampled
    assert instances_from_maps(classes, conf * 0.01, edge, (32, 32), 1, 0.05) == []
    assert [c for c, _, _ in instances_from_maps(classes, conf, edge, (32, 32), 17, 0.05)] == [5, 5]  # 16 px < 17


def test_boundary_marks_only_touching_instances():
    inst = np.zeros((8, 8), np.int32)
    inst[1:4, 1:4] = 1  # alone on the background: no boundary
    inst[5:7, 1:3], inst[5:7, 3:5] = 2, 3  # two touching instances
    edge = instance_boundary(inst)
    assert not edge[:4].any()
    assert edge[5:7, 2].all() and edge[5:7, 3].all() and edge.sum() == 4
    np.testing.assert_array_equal(instance_boundary(inst[None])[0], edge)  # batched


def test_class_weights_favour_rare_classes():
    counts = np.zeros(119, np.int64)
    counts[0], counts[1], counts[2], counts[3] = 10 ** 6, 10 ** 4, 100, 1
    w = class_weights(counts, balance=0.5, fg_weight=3.0)
    assert w[0] == 1.0 and w[1] < w[2] < w[3] and w[3] == 3.0 * 4.0  # clipped at 4x
    assert np.allclose(class_weights(counts, balance=0.0, fg_weight=3.0)[1:], 3.0)


def test_augmentation_keeps_pixels_and_labels_aligned():
    rng = np.random.default_rng(0)
    inst = np.zeros((60, 60), np.uint8)
    inst[10:40, 5:25], inst[30:55, 35:58] = 1, 2
    rgb = np.full((60, 60, 3), 128, np.uint8)
    rgb[inst == 1], rgb[inst == 2] = (230, 20, 20), (20, 20, 230)
    for _ in range(20):
        x, m = augment_sample(rng, rgb, inst, 32)
        assert x.shape == (32, 32, 3) and m.shape == (32, 32) and x.dtype == np.uint8
        red, blue = x[..., 0].astype(int) - x[..., 2], x[..., 2].astype(int) - x[..., 0]
        inside = lambda k: cv2.erode((m == k).astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)  # noqa: B023
        assert (red[inside(1)] > 40).all() and (blue[inside(2)] > 40).all()  # jitter never swaps the colours


def test_eval_metrics_perfect_and_empty():
    frames = synthetic_frames(6, 40, seed=8)
    oracle = [[(d.class_id, d.mask, d.score) for d in masks.OracleMasks()(f)] for f in frames]
    focus = {class_id(cls) for f in frames for _, cls in f.objects.values()}
    perfect = evaluate_detections(frames, oracle, focus=focus)
    assert perfect["mean_iou"] == 1.0 and perfect["ap50"] == 1.0 and perfect["focus_mean_iou"] == 1.0
    assert all(v["iou"] == 1.0 and v["gt_instances"] > 0 for v in perfect["per_class"].values())
    empty = evaluate_detections(frames, [[] for _ in frames])
    assert empty["mean_iou"] == 0.0 and empty["ap50"] == 0.0
    its = [Interaction(f, iid, class_id(cls), "PickupObject") for f in frames for iid, (_, cls) in f.objects.items()]
    dets = [[(d.class_id, d.mask, d.score) for d in masks.OracleMasks()(it.frame)] for it in its]
    r = evaluate_interactions(its, dets)
    # ties between same-class instances (score 1.0 each): the first detection wins, as in IA
    assert r["class_found"] == 1.0 and r["target_recall50"] == 1.0 and 0 < r["target_hit"] <= 1.0
    one = [[(it.class_id, it.frame.instances == it.target, 1.0)] for it in its]
    assert evaluate_interactions(its, one)["target_hit"] == 1.0
    none = evaluate_interactions(its, [[] for _ in its])
    assert none["class_found"] == 0.0 and none["target_hit"] == 0.0
    assert none["by_action"]["PickupObject"]["n"] == len(its)


def test_segmenter_learns_tiny_set(tmp_path):
    frames = synthetic_frames(12, 32, seed=7, n_objects=4)
    size = 32
    kw = dict(size=size, width=8, levels=3, stem=1, batch=8, lr=1e-2, seed=0, fg_weight=1.0, progress=False)
    untrained = train_segmenter(frames, steps=0, work_dir=tmp_path / "w0", **kw)
    variables = train_segmenter(frames, steps=150, work_dir=tmp_path / "w1", checkpoint_every=100, **kw)
    rgb = np.stack([f.rgb for f in frames])
    before = evaluate_detections(frames, Segmenter(untrained, size=size, width=8, levels=3, stem=1,
                                                   min_pixels=4).detect(rgb))
    seg = Segmenter(variables, size=size, width=8, levels=3, stem=1, min_pixels=4)
    after = evaluate_detections(frames, seg.detect(rgb))
    # chance: ~1/9 classes per pixel; a trained tiny net should be far above
    assert after["mean_iou"] > 0.5 and after["mean_iou"] > before["mean_iou"] + 0.3
    assert after["ap50"] > 0.3
    # weights round trip, and the learned generator gives the same detections
    path = save_segmenter(tmp_path / "seg.npz", variables, {"size": size, "width": 8, "levels": 3, "stem": 1})
    gen = masks.LearnedMasks(path, min_pixels=4)
    d1, d2 = gen(frames[0]), [masks.Detection(c, m, s) for c, m, s in seg.detect(rgb[:1])[0]]
    assert d1 == d2 and all(d.mask.shape == (32, 32) for d in d1)
    assert load_segmenter(path)[1]["width"] == 8
