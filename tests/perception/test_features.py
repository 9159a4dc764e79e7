"""Feature extraction: variants per split, deterministic, resumable, stale caches rebuilt."""

import json

import numpy as np

from moca_jax.data import schema
from moca_jax.data.features import FeatureStore
from moca_jax.perception.encoder import random_encoder
from moca_jax.perception.features import extract_features

from .conftest import make_root, synthetic_source


def _all(root):
    out = {}
    for split in schema.load_splits(root / "splits.json"):
        for ref in schema.iter_split(root, root / "splits.json", split):
            store = FeatureStore(ref.dir)
            for v in store.variants():
                out[(split, ref.task, v)] = np.array(store.read(v))
    return out


def test_extract_deterministic_and_resumes(tmp_path, tiny_cfg):
    enc = random_encoder(32, width=4, batch_size=8)
    roots = [make_root(tmp_path / f"r{i}", {"train": 3, "valid_seen": 1, "valid_unseen": 1}) for i in range(2)]
    stats = [extract_features(tiny_cfg, r, progress=False, encoder=enc, frame_source=synthetic_source) for r in roots]
    assert stats[0]["files_written"] == 3 * 3 + 1 + 1  # train: orig + 2 DA variants; valid: orig only
    a, b = _all(roots[0]), _all(roots[1])
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
    k_orig = next(k for k in a if k[0] == "train" and k[2] == "orig")
    k_cs = (k_orig[0], k_orig[1], "colorswap1")
    ref = next(schema.iter_split(roots[0], roots[0] / "splits.json", "train"))
    n = len(ref.load()["plan"]["low_actions"]) + 1
    assert a[k_orig].shape[0] in range(4, 8) and a[k_orig].shape[1:] == (1, 1, 32)
    assert not np.array_equal(a[k_orig], a[k_cs])  # the variant is really augmented
    assert all(v.dtype == np.float32 for v in a.values())

    # A crash: one variant missing, a half-written temp file left behind. The rerun redoes only that.
    store = FeatureStore(ref.dir)
    assert store.read("orig").shape[0] == n
    store.path("autoaug1").unlink()
    (store.dir / "autoaug1.tmp.npy").write_bytes(b"partial")
    again = extract_features(tiny_cfg, roots[0], progress=False, encoder=enc, frame_source=synthetic_source)
    assert again["files_written"] == 1 and again["files_cached"] == 10
    assert not list(store.dir.glob("*.tmp*"))
    c = _all(roots[0])
    assert c.keys() == a.keys() and all(np.array_equal(a[k], c[k]) for k in a)

    # Nothing left to do; a rewritten trajectory gets new features; other weights make every
    # file stale.
    def written(encoder):
        return extract_features(tiny_cfg, roots[0], progress=False, encoder=encoder,
                                frame_source=synthetic_source)["files_written"]

    assert written(enc) == 0
    traj = ref.load()
    traj["task_id"] += "_regenerated"
    ref.path.write_text(json.dumps(traj))
    assert written(enc) == 3
    other = random_encoder(32, width=4, seed=1, batch_size=8)
    assert written(other) == 11


def test_da_off_extracts_orig_only(tmp_path, tiny_cfg):
    root = make_root(tmp_path / "r", {"train": 1, "valid_unseen": 1})
    cfg = tiny_cfg.replace("data.da=false", "data.valid_splits=valid_unseen")
    extract_features(cfg, root, progress=False, encoder=random_encoder(32, width=4, batch_size=8),
                     frame_source=synthetic_source)
    assert {k[2] for k in _all(root)} == {"orig"}


def test_processes_write_the_same_features(tmp_path):
    """The semantic features run one process per core: the files are those of one process."""
    import shutil
    from pathlib import Path

    import pytest

    from moca_jax.config import load_config
    from moca_jax.data.features import FeatureError
    from moca_jax.env.generate import generate_dataset
    from moca_jax.perception.semantic import SemanticEncoder

    one = tmp_path / "one"
    generate_dataset(one, {"train": 3, "valid_seen": 1, "valid_unseen": 1}, seed=0, frame_size=64, progress=False)
    two = tmp_path / "two"
    shutil.copytree(one, two)
    tiny = str(Path(__file__).resolve().parents[2] / "configs" / "tiny.py")
    cfg = load_config(tiny, ["perception.mode=semantic", "data.da=true", "data.feature_variants=orig,colorswap1",
                             "env.frame_size=64"])
    serial = extract_features(cfg, one, progress=False, processes=1)
    parallel = extract_features(cfg, two, progress=False, processes=2)
    assert serial["processes"] == 1 and parallel["processes"] == 2
    assert serial["files_written"] == parallel["files_written"] == 3 * 2 + 1 + 1
    a, b = _all(one), _all(two)
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
    assert extract_features(cfg, two, progress=False)["files_written"] == 0  # and it resumes as ever

    with pytest.raises(FeatureError, match="processes > 1"):
        extract_features(cfg, two, progress=False, frame_source=synthetic_source, processes=2)
    with pytest.raises(FeatureError, match="another feature key"):  # each process makes the config's own encoder
        other = SemanticEncoder(5, 1.0, 64)
        for f in two.rglob("features/*.npy"):
            f.unlink()
        extract_features(cfg, two, progress=False, encoder=other, processes=2)


def test_semantic_variants_are_the_plain_per_frame_grids(tmp_path, tiny_cfg):
    """The semantic encoder makes its variants itself (`encode_variants`, no colour-swapped frames):
    each file must hold the bits of `semantic_grid` of every augmented frame, one by one."""
    from moca_jax.data.augment import augment_frames
    from moca_jax.perception.semantic import SemanticEncoder, semantic_grid

    root = make_root(tmp_path / "sem", {"train": 2, "valid_seen": 1})
    cfg = tiny_cfg.replace("perception.mode=semantic", "perception.semantic_grid=5", "data.valid_splits=valid_seen",
                           "data.feature_variants=orig,colorswap1,colorswap2,autoaug1")
    enc = SemanticEncoder(5, 20.0, 48)
    stats = extract_features(cfg, root, progress=False, encoder=enc, frame_source=synthetic_source, processes=1)
    assert stats["files_written"] == 2 * 4 + 1
    got = _all(root)
    for (split, task, v), feats in got.items():
        ref = next(r for r in schema.iter_split(root, root / "splits.json", split) if r.task == task)
        frames = synthetic_source(ref.load(), 48)
        rgb = augment_frames(np.stack([f.rgb for f in frames]), v, seed=cfg.perception.augment_seed, trajectory=task)
        want = np.stack([semantic_grid(c, f.instances, f.objects, 5, 20.0) for c, f in zip(rgb, frames)])
        np.testing.assert_array_equal(feats, want.astype(np.float32))
    train = next(k[1] for k in got if k[0] == "train")
    assert not np.array_equal(got[("train", train, "orig")], got[("train", train, "colorswap1")])
