"""The region segmenter: proposals, descriptors, instances, learning, robustness, the learned
features of perception.mode='predicted', and that nothing at inference reads the instance map."""

import json

import numpy as np
import pytest

from moca_jax.config import ConfigError
from moca_jax.env import objects as catalogue
from moca_jax.perception import masks, pretrain
from moca_jax.perception.frames import class_map, synthetic_frames
from moca_jax.perception.predicted import PredictedEncoder, predicted_grid
from moca_jax.perception.segmenter import (SMALL_PICKUPABLES, RegionSegmenter, evaluate_detections,
                                           evaluate_robustness, open_segmenter, perturb)
from moca_jax.perception.segmenter.classifier import (instances_from_regions, load_region_segmenter, region_data,
                                                      save_region_segmenter, train_classifier)
from moca_jax.perception.segmenter.regions import N_FEATURES, describe, propose, region_targets
from moca_jax.perception.semantic import semantic_grid


def _two_boxes(noise: float = 0.0, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rgb = np.full((40, 40, 3), 120, np.uint8)
    inst = np.zeros((40, 40), np.int32)
    rgb[5:20, 5:15], inst[5:20, 5:15] = (220, 40, 40), 1
    rgb[25:35, 20:38], inst[25:35, 20:38] = (40, 40, 220), 2
    if noise:
        rgb = np.clip(rgb + np.random.default_rng(seed).normal(0, noise, rgb.shape), 0, 255).astype(np.uint8)
    return rgb, inst


@pytest.mark.parametrize("noise", [0.0, 4.0])
def test_proposals_follow_the_outlines_also_in_noise(noise):
    rgb, inst = _two_boxes(noise)
    labels = propose(rgb)
    assert labels.shape == inst.shape and labels.min() == 1
    assert set(np.unique(labels)) == set(range(1, labels.max() + 1))  # consecutive, every pixel labelled
    target, purity = region_targets(labels, inst, 3)
    # each box is covered by regions of its own (majority) label with at most its outline's pixels lost
    for k in (1, 2):
        covered = np.isin(labels, np.flatnonzero(target == k) + 1)
        iou = (covered & (inst == k)).sum() / (covered | (inst == k)).sum()
        assert iou > 0.85, (k, iou)
    assert purity.min() > 0.5


def test_descriptors_shape_and_geometry():
    rgb, inst = _two_boxes()
    labels = inst + 1  # regions = background, box 1, box 2
    x = describe(rgb, labels)
    assert x.shape == (3, N_FEATURES) and x.dtype == np.float32 and np.isfinite(x).all()
    # centroid rows / cols (features 1, 2) and bounding boxes (3..6) of box 1, as fractions of the frame
    np.testing.assert_allclose(x[1, 1:7], [12 / 40, 9.5 / 40, 5 / 40, 5 / 40, 20 / 40, 15 / 40], atol=1e-6)
    np.testing.assert_allclose(x[1, 15:18], np.array([220, 40, 40]) / 255, atol=1e-6)  # its mean colour


def test_adjacent_regions_of_a_class_are_one_instance_with_secondary_classes():
    labels = np.array([[1, 1, 2, 2, 3],
                       [1, 1, 2, 2, 3],
                       [4, 4, 4, 4, 3]], np.int32)
    probs = np.zeros((4, 119), np.float32)
    probs[0, 5], probs[1, 5] = 1.0, 0.8  # two regions of class 5, side by side
    probs[1, 7] = 0.2  # ... one of them also a little class 7
    probs[2, 9] = 1.0  # class 9 alone
    probs[3, 0] = 1.0  # background
    dets = instances_from_regions(labels, probs, min_pixels=1, secondary=0.1)
    by_class = {c: (m, s) for c, m, s in dets}
    assert sorted(by_class) == [5, 7, 9]
    np.testing.assert_array_equal(by_class[5][0], np.isin(labels, [1, 2]))
    assert by_class[5][1] == pytest.approx(0.9) and by_class[7][1] == pytest.approx(0.1)
    np.testing.assert_array_equal(by_class[7][0], by_class[5][0])  # the same mask under its second class
    assert [d[2] for d in dets] == sorted((d[2] for d in dets), reverse=True)
    assert sorted(c for c, _, _ in instances_from_regions(labels, probs, min_pixels=1, secondary=0)) == [5, 9]
    assert [c for c, _, _ in instances_from_regions(labels, probs, min_pixels=5)] == [5, 7]  # class 9: 3 px


def test_small_pickupables_are_the_catalogue_s_small_ones():
    small = tuple(k for k, v in catalogue.CATALOGUE.items()
                  if v.pickupable and sorted(v.size)[2] <= 0.3 and sorted(v.size)[1] <= 0.12)
    assert SMALL_PICKUPABLES == small


class _InstancesForbidden:
    """An observation whose instance map cannot be read: inference must use the RGB only."""

    def __init__(self, frame):
        self.rgb = frame.rgb

    @property
    def instances(self):
        raise AssertionError("the learned segmenter read the instance map")

    @property
    def objects(self):
        raise AssertionError("the learned segmenter read the object list")


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A region segmenter trained on synthetic frames (seconds), and held-out frames. At 96 px
    their objects span several of JPEG's 8 px blocks, as the simulator's do at 300 px (at 48 px
    the compression's colour subsampling alone takes 14 % of the mean IoU)."""
    work = tmp_path_factory.mktemp("regions")
    data = region_data(synthetic_frames(40, 96, seed=1), 6.0, augment=0.5, progress=False)
    weights = train_classifier(data, hidden=32, layers=2, steps=300, batch=256, lr=1e-2, balance=0.5, seed=0,
                               work_dir=work / "w", progress=False)
    path = save_region_segmenter(work / "seg.npz", weights, {"threshold": 6.0})
    return path, synthetic_frames(12, 96, seed=2)


def test_region_segmenter_learns_and_round_trips(trained):
    path, held_out = trained
    seg = open_segmenter(path, min_pixels=4, secondary=0.1)
    assert isinstance(seg, RegionSegmenter)
    r = evaluate_detections(held_out, seg.detect(np.stack([f.rgb for f in held_out])))
    assert r["mean_iou"] > 0.6 and r["ap50"] > 0.5, r
    # the mask generator reads the RGB only
    gen = masks.LearnedMasks(path, min_pixels=4, secondary=0.1)
    d1 = gen(_InstancesForbidden(held_out[0]))
    d2 = [masks.Detection(c, m, s) for c, m, s in seg.detect(held_out[0].rgb[None])[0]]
    assert d1 == d2 and d1 and all(d.mask.shape == (96, 96) for d in d1)
    weights, meta = load_region_segmenter(path)
    assert meta["threshold"] == 6.0 and len(weights["layers"]) == 3


def test_region_segmenter_is_robust_to_noise_and_jpeg(trained):
    """Mean IoU on noisy (sigma 4) and JPEG-90 frames within 10 % of the clean frames'."""
    path, held_out = trained
    seg = open_segmenter(path, min_pixels=4)
    r = evaluate_robustness(seg.detect, held_out)
    assert r["clean"]["mean_iou"] > 0.6
    for kind in ("noise4", "jpeg90"):
        assert r[kind]["mean_iou_vs_clean"] >= 0.9, (kind, r)


def test_perturbations():
    rgb = np.full((16, 16, 3), 100, np.uint8)
    rng = np.random.default_rng(0)
    assert perturb(rgb, "clean", rng) is rgb
    noisy = perturb(rgb, "noise4", rng).astype(float)
    assert 3.0 < noisy.std() < 5.0 and perturb(rgb, "jpeg90", rng).shape == rgb.shape
    with pytest.raises(ValueError, match="blur"):
        perturb(rgb, "blur", rng)


def test_predicted_grid_of_perfect_regions_is_the_semantic_grid():
    """Regions that are the instances, each given its true class with certainty, give exactly
    the privileged semantic features: the two modes share their grid and channels."""
    f = synthetic_frames(1, 50, seed=4)[0]
    labels = f.instances + 1
    cls = class_map(f.instances, f.objects)
    probs = np.zeros((labels.max(), 119), np.float32)
    for r in range(1, labels.max() + 1):
        if (labels == r).any():
            probs[r - 1, cls[labels == r][0]] = 1.0
    np.testing.assert_allclose(predicted_grid(f.rgb, labels, probs, 7, 20.0),
                               semantic_grid(f.rgb, f.instances, f.objects, 7, 20.0), atol=1e-4)


def test_predicted_encoder_reads_pixels_only(trained):
    path, held_out = trained
    enc = PredictedEncoder(open_segmenter(path), 7, 20.0, 96, weights_digest="x")
    feats = enc.encode([_InstancesForbidden(f) for f in held_out[:3]])
    assert feats.shape == (3, 7, 7, 122) and np.isfinite(feats).all()
    np.testing.assert_allclose(feats, enc.encode(np.stack([f.rgb for f in held_out[:3]])))
    # the occupancy channels of a cell are a distribution (in square root, times the scale)
    np.testing.assert_allclose((feats[..., :119] / 20.0) ** 2 @ np.ones(119), 1.0, atol=1e-4)


def test_default_region_segmenter_is_cached_with_a_report(tmp_path, tiny_cfg):
    cfg = tiny_cfg.replace(f"data.root={tmp_path / 'data'}", "perception.region_steps=30",
                           "perception.region_hidden=16", "perception.region_batch=64")
    frames = synthetic_frames(10, 48, seed=3)
    out = pretrain.train_default_segmenter(cfg, progress=False, train_frames=frames, eval_frames=frames[:3])
    report = json.loads(out.with_suffix(".json").read_text())
    assert out == pretrain.default_segmenter_path(cfg) and report["kind"] == "regions"
    assert report["unseen_frames"] == 3 and set(report["unseen_robustness"]) == {"clean", "noise4", "jpeg90"}
    assert "unseen_small_mean_iou" in report and report["timings"]["detect_ms_per_frame"] > 0
    assert pretrain.ensure_segmenter(cfg) == out  # cached
    assert pretrain.default_segmenter_path(cfg.replace("perception.region_hidden=8")) != out
    assert pretrain.default_segmenter_path(cfg.replace("perception.region_augment=0")) != out
    # the regions of the training frames are cached: a rerun (e.g. after a crash) skips them
    assert (out.with_suffix(".work") / "regions.npz").is_file()
    gen = masks.load_learned_masks(cfg)
    assert isinstance(gen.segmenter, RegionSegmenter) and gen.segmenter.secondary == cfg.perception.region_secondary


def test_predicted_mode_needs_the_region_segmenter(tiny_cfg):
    with pytest.raises(ConfigError, match="segmenter_kind"):
        tiny_cfg.replace("perception.mode=predicted", "perception.segmenter_kind=unet")
    assert tiny_cfg.replace("perception.mode=predicted").perception.mode == "predicted"


def test_small_group_in_the_metrics():
    f = synthetic_frames(1, 40, seed=5, classes=("Apple", "Fridge"))[0]
    oracle = [(d.class_id, d.mask, d.score) for d in masks.OracleMasks()(f)]
    r = evaluate_detections([f], [oracle])
    has_apple = any(cls == "Apple" for _, cls in f.objects.values())
    assert r["small_classes"] == int(has_apple) and r["detections_per_instance"] == 1.0
    assert r["small_mean_iou"] == (1.0 if has_apple else 0.0)


def test_predicted_features_of_a_data_root_and_the_run_s_record(tmp_path, tiny_cfg):
    """perception.mode=predicted end to end on a data root: the config's segmenter (made once)
    gives every trajectory's features in the semantic layout; a run names that segmenter and an
    evaluation finds it by digest, never training another."""
    from moca_jax.data import schema
    from moca_jax.data.features import FeatureStore
    from moca_jax.perception import weights
    from moca_jax.perception.encoder import config_encoder
    from moca_jax.perception.features import extract_features

    from .conftest import make_root, synthetic_source

    root = make_root(tmp_path / "data", {"train": 2, "valid_seen": 1, "valid_unseen": 1})
    cfg = tiny_cfg.replace("perception.mode=predicted", "perception.region_steps=30", "perception.region_hidden=16",
                           "perception.region_batch=64", "perception.eval_max_frames=0")
    with pytest.raises(weights.WeightsMissing, match="default weights"):
        config_encoder(cfg, build=False)  # loading never trains
    path = pretrain.train_default_segmenter(cfg, progress=False, train_frames=synthetic_frames(8, 48, seed=6))
    enc = config_encoder(cfg, build=False)
    assert isinstance(enc, PredictedEncoder) and enc.feature_shape == (7, 7, 122)
    stats = extract_features(cfg, root, progress=False, encoder=enc, frame_source=synthetic_source)
    assert stats["files_written"] == 2 * 3 + 1 + 1 and not stats["errors"]
    ref = next(schema.iter_split(root, root / "splits.json", "train"))
    store = FeatureStore(ref.dir)
    orig, swapped = np.array(store.read("orig")), np.array(store.read("colorswap1"))
    assert orig.shape == (len(ref.load()["plan"]["low_actions"]) + 1, 7, 7, 122)
    assert not np.array_equal(orig, swapped)  # the segmenter sees the augmented colours
    run = tmp_path / "run"
    run.mkdir()
    weights.write_encoder_record(cfg, run)
    record = json.loads((run / weights.RUN_ENCODER_FILE).read_text())
    assert record["mode"] == "predicted" and record["path"] == str(path)
    assert weights.run_encoder_config(cfg, run).perception.segmenter_weights == str(path)
    path.write_bytes(b"another segmenter")
    with pytest.raises(weights.WeightsMissing, match="segmenter .* is not the one the run was trained with"):
        weights.run_encoder_config(cfg, run)


def test_bad_segmenter_files_are_one_clear_error(tmp_path, trained):
    from moca_jax.perception.convert import WeightsError

    with pytest.raises(WeightsError, match="segmenter weights .*missing.npz.* does not exist .*segmenter --config"):
        open_segmenter(tmp_path / "missing.npz")
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(WeightsError, match="could not be read"):
        open_segmenter(tmp_path / "bad.npz")
    path, _ = trained
    with pytest.raises(WeightsError, match="expected 'moca_jax.segmenter.v2'"):  # a region file is not a U-Net's
        from moca_jax.perception.segmenter import load_segmenter
        load_segmenter(path)
