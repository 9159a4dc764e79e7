"""FeatureStore: atomic writes, memory-mapped reads, clear errors; ALFRED feat_conv conversion."""

import numpy as np
import pytest

from moca_jax.data.features import FeatureError, FeatureStore, convert_feat_conv, read_feat_conv


def test_write_read_roundtrip_mmap_and_keys(tmp_path):
    store = FeatureStore(tmp_path / "traj")
    x = np.random.default_rng(0).normal(size=(5, 7, 7, 16)).astype(np.float32)
    path = store.write("orig", x, dtype="float16", key="k1")
    assert path == tmp_path / "traj" / "features" / "orig.npy"
    got = store.read("orig", length=5, grid=(7, 7, 16), dtype="float16")
    assert isinstance(got, np.memmap)
    np.testing.assert_array_equal(got, x.astype(np.float16))
    assert store.has("orig") and store.has("orig", "k1") and not store.has("orig", "k2")
    assert not store.has("colorswap1")
    store.write("colorswap1", x, dtype="float32")
    assert store.variants() == ["colorswap1", "orig"] and store.key("colorswap1") is None
    assert not list(store.dir.glob("*.tmp*"))  # nothing half-written left behind
    with pytest.raises(ValueError, match="feature variant"):
        store.path("flipped")


def test_wrong_shape_or_dtype_names_file_and_expectation(tmp_path):
    store = FeatureStore(tmp_path / "traj")
    store.write("orig", np.zeros((4, 7, 7, 8), np.float32), dtype="float32")
    with pytest.raises(FeatureError, match=r"orig\.npy.*shape \(4, 7, 7, 8\), expected \(5, 7, 7, 8\)"):
        store.read("orig", length=5, grid=(7, 7, 8))
    with pytest.raises(FeatureError, match=r"expected \(T\+1, 4, 4, 8\)"):
        store.read("orig", grid=(4, 4, 8))
    with pytest.raises(FeatureError, match="dtype float32, expected float16"):
        store.read("orig", dtype="float16")
    # ALFRED's channels-first layout gets a hint on how to convert it
    np.save(store.path("orig"), np.zeros((4, 8, 7, 7), np.float32))
    with pytest.raises(FeatureError, match="channels-first"):
        store.read("orig", grid=(7, 7, 8))
    store.path("orig").write_bytes(b"garbage")
    with pytest.raises(FeatureError, match="not a readable"):
        store.read("orig")
    with pytest.raises(FeatureError, match="does not exist"):
        store.read("autoaug1")


def test_feat_conv_conversion(tmp_path):
    chw = np.random.default_rng(0).normal(size=(6, 512, 7, 7)).astype(np.float32)
    np.save(tmp_path / "feat_conv.npy", chw)
    out = convert_feat_conv(tmp_path / "feat_conv.npy", tmp_path / "orig.npy", length=6, dtype="float32")
    got = np.load(out)
    assert got.shape == (6, 7, 7, 512)
    np.testing.assert_array_equal(got, chw.transpose(0, 2, 3, 1))
    # more row counts: tests/perception/test_convert_feat.py
    with pytest.raises(FeatureError, match="6 rows for a trajectory of 4 low actions"):
        convert_feat_conv(tmp_path / "feat_conv.npy", tmp_path / "orig.npy", length=5)
    pano = np.stack([chw * k for k in range(5)])  # (views, N, C, h, w): view 2 is the front one
    np.save(tmp_path / "pano.npy", pano)
    np.testing.assert_array_equal(read_feat_conv(tmp_path / "pano.npy"), (chw * 2).transpose(0, 2, 3, 1))
    with pytest.raises(FeatureError, match="6 rows for a trajectory of 8 low actions"):
        convert_feat_conv(tmp_path / "feat_conv.npy", tmp_path / "x.npy", length=9)
    try:  # torch is optional: only where it is absent is the message checked
        import torch  # noqa: F401
    except ImportError:
        (tmp_path / "feat_conv.pt").write_bytes(b"x")
        with pytest.raises(FeatureError, match="pip install torch"):
            read_feat_conv(tmp_path / "feat_conv.pt")
