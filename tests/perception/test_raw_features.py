"""ALFRED's raw images -> the features of every DA variant (`raw-features`): the JPEGs picked as
convert-feat picks feat_conv rows, colour-swapped / AutoAugmented as MOCA, encoded, stored
resumably; every bad trajectory named, the others done. Synthetic JPEGs written with OpenCV into
an ALFRED-layout root (tests/data/synth.py), a tiny random encoder at 32 x 32."""

from __future__ import annotations

import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from moca_jax.data.augment import augment_frames, frame_rng
from moca_jax.data.features import FeatureStore, convert_root
from moca_jax.perception.__main__ import main as perception_main
from moca_jax.perception.convert import save_variables
from moca_jax.perception.encoder import random_encoder, resize_frames
from moca_jax.perception.features import extract_features
from moca_jax.pipeline import PipelineError, prepare
from tests.data.synth import make_images, make_traj, write_root

JPEG_SIZE = 40  # ALFRED's are 300 x 300; resized to perception.image_size (32) before augmentation
SEGMENTS = [["MoveAhead_25", "RotateLeft_90"], ["PickupObject"], ["MoveAhead_25"], ["PutObject"]]  # T = 5
TASK = "pick_and_place_simple-Apple-None-CounterTop-1/trial_{split}_{k:04d}"  # write_root's names
# Per trajectory: images per low action (traj_data['images']) and the JPEGs in raw_images/.
LAYOUTS = {
    ("train", 0): ([3, 1, 2, 1, 2], 9 + 10),  # the full release: one per image, then 10 copies of the last
    ("train", 1): ([1, 1, 1, 1, 1], 6),  # T+1 JPEGs: taken as they are
    ("valid_seen", 0): ([2, 2, 1, 1, 1], 7),  # one per image, without the 10 copies
}
# The rule, by hand: the first image of each low action, then the last JPEG for the stop.
PICKED = {("train", 0): [0, 3, 4, 6, 7, 18], ("train", 1): [0, 1, 2, 3, 4, 5], ("valid_seen", 0): [0, 2, 4, 5, 6, 6]}


@pytest.fixture
def raw_root(tmp_path) -> Path:
    trajs: dict[str, list[dict]] = {}
    for i, ((split, _), (counts, _)) in enumerate(LAYOUTS.items()):
        traj = make_traj(SEGMENTS, seed=i)
        traj["images"] = make_images(counts)
        trajs.setdefault(split, []).append(traj)
    root = write_root(tmp_path / "alfred", trajs)
    rng = np.random.default_rng(0)
    for (split, k), (_, n_jpegs) in LAYOUTS.items():
        folder = root / split / TASK.format(split=split, k=k) / "raw_images"
        folder.mkdir()
        for i in range(n_jpegs):  # ALFRED's names: 000000000.jpg, ... (traj_data says .png)
            cv2.imwrite(str(folder / f"{i:09d}.jpg"), rng.integers(0, 256, (JPEG_SIZE, JPEG_SIZE, 3), np.uint8))
    return root


@pytest.fixture
def cfg(tiny_cfg, raw_root):
    return tiny_cfg.replace(f"data.root={raw_root}", "data.source=alfred", "data.valid_splits=valid_seen")


def _decoded(root: Path, split: str, k: int, picked: list[int]) -> np.ndarray:
    """The picked JPEGs as RGB at the encoder's size: what the features must be made of."""
    folder = root / split / TASK.format(split=split, k=k) / "raw_images"
    rgb = [cv2.cvtColor(cv2.imread(str(folder / f"{i:09d}.jpg")), cv2.COLOR_BGR2RGB) for i in picked]
    return resize_frames(np.stack(rgb), 32)


def _stored(root: Path) -> dict:
    return {(p.parts[-5], p.parts[-3][-4:], p.stem): np.load(p) for p in root.glob("*/*/*/features/*.npy")}


def test_every_variant_is_the_encoder_on_the_picked_jpegs_and_reruns_skip_it(raw_root, cfg):
    enc = random_encoder(32, width=4, batch_size=8)
    # an orig converted from a feat_conv (json_feat's T+1 rows) before: replaced, so that all
    # variants come from one encoder
    valid_dir = raw_root / "valid_seen" / TASK.format(split="valid_seen", k=0)
    np.save(valid_dir / "feat_conv.npy", np.ones((6, 32, 1, 1), np.float32))
    assert convert_root(raw_root, progress=False, frame_shape=(32, 1, 1))["converted"] == 1

    summary = extract_features(cfg, progress=False, encoder=enc, raw_images=True, workers=2)
    assert summary["errors"] == [] and summary["files_written"] == 2 * 3 + 1 and summary["frames"] == 7 * 6
    got = _stored(raw_root)
    assert sorted(got) == sorted([("train", f"{k:04d}", v) for k in (0, 1) for v in ("orig", "colorswap1", "autoaug1")]
                                 + [("valid_seen", "0000", "orig")])  # validation: 'orig' only, as MOCA
    for (split, k), picked in PICKED.items():
        frames = _decoded(raw_root, split, k, picked)
        np.testing.assert_array_equal(got[(split, f"{k:04d}", "orig")], enc.encode(frames))
        if split != "train":
            continue
        task = TASK.format(split=split, k=k)
        # colour swap: frame i's channels permuted by its own draw, after the resize
        perms = [frame_rng(cfg.perception.augment_seed, task, "colorswap1", i).permutation(3) for i in range(6)]
        swapped = np.stack([f[..., p] for f, p in zip(frames, perms)])
        assert any(list(p) != [0, 1, 2] for p in perms)
        np.testing.assert_array_equal(got[(split, f"{k:04d}", "colorswap1")], enc.encode(swapped))
        auto = augment_frames(frames, "autoaug1", seed=cfg.perception.augment_seed, trajectory=task)
        np.testing.assert_array_equal(got[(split, f"{k:04d}", "autoaug1")], enc.encode(auto))
    # the full release's rows are not its first T+1 JPEGs
    assert not np.array_equal(got[("train", "0000", "orig")],
                              enc.encode(_decoded(raw_root, "train", 0, list(range(6)))))

    # resumable: nothing to do; a lost file (and a crashed writer's temporary) is all a rerun redoes
    again = extract_features(cfg, progress=False, encoder=enc, raw_images=True)
    assert again["files_written"] == 0 and again["files_cached"] == 7
    store = FeatureStore(raw_root / "train" / TASK.format(split="train", k=1))
    store.path("autoaug1").unlink()
    (store.dir / "autoaug1.npy.tmp123-0").write_bytes(b"partial")
    again = extract_features(cfg, progress=False, encoder=enc, raw_images=True)
    assert again["files_written"] == 1 and again["files_cached"] == 6 and not list(store.dir.glob("*.tmp*"))
    after = _stored(raw_root)
    assert all(np.array_equal(after[k], got[k]) for k in got)
    # convert-feat, rerun, leaves the files made from the raw images alone
    assert convert_root(raw_root, progress=False, frame_shape=(32, 1, 1))["cached"] == 1
    np.testing.assert_array_equal(np.load(valid_dir / "features" / "orig.npy"), got[("valid_seen", "0000", "orig")])


def test_cli_names_every_bad_trajectory_and_training_finds_the_variants(raw_root, cfg, tmp_path, capsys):
    # DA on, only the raw images there: the training's one error names the command
    with pytest.raises(PipelineError, match=re.escape(f"raw-features --root {raw_root} --config <this config>")):
        prepare(cfg, progress=False)
    weights = save_variables(tmp_path / "encoder.npz", random_encoder(32, width=4).variables,
                             {"width": 4, "source": "test"})
    args = ["raw-features", "--root", str(raw_root), "--config", "configs/tiny.py", "--quiet", "--workers", "1",
            *(a for s in ("data.feature_variants=orig,colorswap1,autoaug1", "data.valid_splits=valid_seen",
                          "data.da=false", "perception.image_size=32", "perception.encoder_width=4",
                          "perception.feature_batch_size=8", "perception.feature_dtype=float32",
                          f"perception.encoder_weights={weights}") for a in ("--set", s))]
    # three broken trajectories, each named: no raw_images/, a count that maps to no layout, a bad JPEG
    train0, train1, valid0 = (raw_root / s / TASK.format(split=s, k=k) / "raw_images"
                              for s, k in (("train", 0), ("train", 1), ("valid_seen", 0)))
    (train0 / "000000003.jpg").write_bytes(b"not a jpeg")
    cv2.imwrite(str(train1 / "000000006.jpg"), np.zeros((JPEG_SIZE, JPEG_SIZE, 3), np.uint8))
    for p in valid0.iterdir():
        p.unlink()
    valid0.rmdir()
    assert perception_main(args) == 2
    out, err = capsys.readouterr()
    assert json.loads(out)["files_written"] == 0 and "Traceback" not in err
    assert f"{train0 / '000000003.jpg'}: not a readable JPEG" in err
    assert f"{train1}: 7 JPEGs for a trajectory of 5 low actions; accepted: 6" in err
    assert f"{valid0}: no such folder" in err and "error: 3 trajectory(ies) without features" in err

    # mended (the stray JPEG gone, the others back): every variant, with DA off in the config
    (train1 / "000000006.jpg").unlink()
    cv2.imwrite(str(train0 / "000000003.jpg"), np.zeros((JPEG_SIZE, JPEG_SIZE, 3), np.uint8))
    valid0.mkdir()
    for i in range(7):
        cv2.imwrite(str(valid0 / f"{i:09d}.jpg"), np.zeros((JPEG_SIZE, JPEG_SIZE, 3), np.uint8))
    assert perception_main(args) == 0
    assert json.loads(capsys.readouterr().out)["files_written"] == 7
    prepared = prepare(cfg, progress=False)  # DA on: the 3 variants of both training trajectories
    assert sorted(x.variant for x in prepared.train_samples) == sorted(["orig", "colorswap1", "autoaug1"] * 2)
