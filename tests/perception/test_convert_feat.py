"""ALFRED's feat_conv.pt -> the feature store: layouts told apart, frames picked as ALFRED's
loader picks them, whole roots converted resumably. Synthetic tensors (`.npy` in the `.pt`'s
layout, so no PyTorch is needed); the `.pt` path itself is tested where torch is installed."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from moca_jax.data.features import (FeatureError, FeatureStore, check_feature_files, convert_feat_conv,
                                    convert_root, feat_conv_rows, feat_conv_sources, read_header)
from moca_jax.perception.__main__ import main as perception_main
from tests.data.synth import make_images

C, H = 8, 2  # channels and grid side of the synthetic tensors (ALFRED: 512, 7)


def _make_counts_31_actions() -> list[int]:
    """31 low actions with 151 images, as the real trajectory the misalignment was seen on
    (valid_seen pick_and_place_simple-Knife-None-SideTable-3): its full-release feat_conv.pt has
    151 + 10 = 161 rows."""
    counts = [1 + k % 8 for k in range(31)]
    counts[0] += 151 - sum(counts)
    assert sum(counts) == 151 and min(counts) >= 1
    return counts


def _make_rows_tensor(n: int) -> np.ndarray:
    """(n, C, H, H): row i is filled with the value i, so a picked row is known by its value."""
    return np.broadcast_to(np.arange(n, dtype=np.float32)[:, None, None, None], (n, C, H, H)).copy()


def _make_traj(dirpath: Path, counts: list[int] | None, rows: int | None, name: str = "feat_conv.npy",
               plan: bool = True) -> Path:
    dirpath.mkdir(parents=True, exist_ok=True)
    traj: dict = {"task_id": dirpath.name, "images": make_images(counts) if counts else []}
    if plan:
        traj["plan"] = {"low_actions": [{"api_action": {"action": "MoveAhead"}} for _ in counts]}
    (dirpath / "traj_data.json").write_text(json.dumps(traj))
    if rows is not None:
        np.save(dirpath / name, _make_rows_tensor(rows))
    return dirpath


def _first_rows(counts: list[int]) -> list[int]:
    return list(np.cumsum([0] + counts[:-1]))


# ----------------------------------------------------------------------------------------------
# the layouts, on plain numbers


def test_feat_conv_rows_tells_the_layouts_apart():
    counts = _make_counts_31_actions()
    imgs = make_images(counts)
    idx, layout = feat_conv_rows(32, 32, imgs)
    assert layout == "json_feat" and list(idx) == list(range(32))
    for rows in (151, 161):  # one row per image; with the FAQ's 10 copies of the last frame
        idx, layout = feat_conv_rows(rows, 32, imgs)
        assert layout == "full" and list(idx) == _first_rows(counts) + [rows - 1]
    idx, layout = feat_conv_rows(40, 32, None, panoramic=True)
    assert layout == "panoramic" and list(idx) == list(range(32))


@pytest.mark.parametrize("rows", [31, 33, 100, 150, 162])
def test_feat_conv_rows_refuses_counts_it_cannot_map(rows):
    imgs = make_images(_make_counts_31_actions())
    with pytest.raises(FeatureError, match=rf"x/feat_conv.pt: {rows} rows for a trajectory of 31 low actions; "
                                           r"accepted: 32 .*json_feat_2.1.0.*151 / 161"):
        feat_conv_rows(rows, 32, imgs, where="x/feat_conv.pt")


def test_feat_conv_rows_without_images_accepts_only_T_plus_1():
    with pytest.raises(FeatureError, match=r"161 rows .* accepted: 32 .*give the trajectory's traj_data.json"):
        feat_conv_rows(161, 32, None)
    with pytest.raises(FeatureError, match=r"no image for low action\(s\) \[3\]"):
        feat_conv_rows(8, 6, make_images([2, 2, 2, 0, 2]))
    with pytest.raises(FeatureError, match="at least 32"):
        feat_conv_rows(20, 32, None, panoramic=True)


# ----------------------------------------------------------------------------------------------
# one file of the full release: its rows are frames, not low actions


def test_full_release_file_gets_the_right_frames_not_the_first_rows(tmp_path):
    counts = _make_counts_31_actions()
    traj = _make_traj(tmp_path / "traj", counts, 161)
    out = convert_feat_conv(traj / "feat_conv.npy", traj / "features" / "orig.npy", length=32, dtype="float32")
    got = np.load(out)
    assert got.shape == (32, H, H, C)
    # each action's first image, then the last row (rows 0..31 would match 1 frame in 32)
    assert list(got[:, 0, 0, 0].astype(int)) == _first_rows(counts) + [160]
    # no traj_data.json at hand: --length alone refuses a file of other than T+1 rows
    (traj / "traj_data.json").rename(tmp_path / "elsewhere.json")
    with pytest.raises(FeatureError, match=r"feat_conv.npy: 161 rows .* accepted: 32"):
        convert_feat_conv(traj / "feat_conv.npy", tmp_path / "x.npy", length=32)
    with pytest.raises(FeatureError, match="frame count is unknown"):
        convert_feat_conv(traj / "feat_conv.npy", tmp_path / "x.npy")
    convert_feat_conv(traj / "feat_conv.npy", tmp_path / "y.npy", traj=tmp_path / "elsewhere.json")
    np.testing.assert_array_equal(np.load(tmp_path / "y.npy"), got.astype(np.float16))
    with pytest.raises(FeatureError, match="--length 40 but its trajectory"):
        convert_feat_conv(traj / "feat_conv.npy", tmp_path / "z.npy", traj=tmp_path / "elsewhere.json", length=40)
    assert not (tmp_path / "x.npy").exists() and not (tmp_path / "z.npy").exists()


def test_cli_one_file_refuses_with_exit_code_2(tmp_path, capsys):
    traj = _make_traj(tmp_path / "traj", [2, 3, 1], 9)  # 6 images: 6 or 16 rows, or T+1 = 4
    assert perception_main(["convert-feat", str(traj / "feat_conv.npy"), str(tmp_path / "o.npy")]) == 2
    err = capsys.readouterr().err
    assert "feat_conv.npy: 9 rows for a trajectory of 3 low actions; accepted: 4" in err and "6 / 16" in err
    assert not (tmp_path / "o.npy").exists()
    assert perception_main(["convert-feat"]) == 2
    assert "needs SRC OUT" in capsys.readouterr().err


# ----------------------------------------------------------------------------------------------
# a whole root


def _make_root(root: Path) -> dict[str, Path]:
    t = {
        "feat": _make_traj(root / "train" / "task-a" / "trial_1", [1, 1, 1, 1], 5),  # json_feat: T+1 rows
        "full": _make_traj(root / "train" / "task-b" / "trial_2", [3, 1, 2], 16),  # 6 images + 10
        "bad": _make_traj(root / "valid_seen" / "task-c" / "trial_3", [2, 2], 7),  # maps to nothing
        "none": _make_traj(root / "valid_seen" / "task-d" / "trial_4", [1, 1], None),  # no feat_conv
        "test": _make_traj(root / "tests_seen" / "task-e" / "trial_5", [1, 1], 3, plan=False),
    }
    np.save(t["feat"] / "feat_conv_colorSwap1.npy", _make_rows_tensor(5) + 100)
    return t


def test_convert_root_converts_resumes_and_reports_every_bad_file(tmp_path):
    root = tmp_path / "json_feat_2.1.0"
    t = _make_root(root)
    assert set(feat_conv_sources(t["feat"])) == {"orig", "colorswap1"}
    s = convert_root(root, progress=False)
    assert (s["trajectories"], s["converted"], s["cached"], s["no_feat_conv"], s["no_plan"]) == (5, 3, 0, 1, 1)
    assert s["layouts"] == {"json_feat": 2, "full": 1}
    assert len(s["errors"]) == 1 and "trial_3/feat_conv.npy: 7 rows for a trajectory of 2 low actions" in s["errors"][0]
    feat = FeatureStore(t["feat"])
    np.testing.assert_array_equal(feat.read("orig", length=5)[:, 0, 0, 0], np.arange(5))
    np.testing.assert_array_equal(feat.read("colorswap1", length=5)[:, 0, 0, 0], np.arange(5) + 100)
    full = FeatureStore(t["full"]).read("orig", length=4)
    assert full.dtype == np.float16 and list(full[:, 0, 0, 0]) == [0, 3, 4, 15]
    assert not FeatureStore(t["bad"]).path("orig").exists() and not (t["test"] / "features").exists()
    assert not list(root.rglob("*.tmp*"))

    s = convert_root(root, progress=False)  # resumed: nothing is done twice
    assert (s["converted"], s["cached"], len(s["errors"])) == (0, 3, 1)
    src = t["full"] / "feat_conv.npy"  # a source that changed is converted again
    os.utime(src, ns=(src.stat().st_atime_ns, src.stat().st_mtime_ns + 10**9))
    s = convert_root(root, progress=False, dtype="float32")  # and so is everything, in another dtype
    assert (s["converted"], s["cached"]) == (3, 0)
    assert read_header(FeatureStore(t["full"]).path("orig")) == ((4, H, H, C), np.dtype("float32"))


def test_convert_root_in_worker_processes_and_cli(tmp_path, capsys):
    root = tmp_path / "json_feat_2.1.0"
    t = _make_root(root)
    code = perception_main(["convert-feat", "--root", str(root), "--workers", "2", "--quiet"])
    out, err = capsys.readouterr()
    assert code == 2 and "1 feature file(s) not converted" in err and "trial_3/feat_conv.npy: 7 rows" in err
    assert json.loads(out)["converted"] == 3 and json.loads(out)["workers"] == 2
    np.testing.assert_array_equal(FeatureStore(t["full"]).read("orig", length=4)[:, 0, 0, 0], [0, 3, 4, 15])
    (t["bad"] / "feat_conv.npy").unlink()
    assert perception_main(["convert-feat", "--root", str(root), "--quiet"]) == 0
    assert json.loads(capsys.readouterr().out)["cached"] == 3
    assert perception_main(["convert-feat", "--root", str(tmp_path / "nowhere"), "--quiet"]) == 2
    assert "no such folder" in capsys.readouterr().err
    assert perception_main(["convert-feat", "--root", str(root), "--length", "5"]) == 2


# ----------------------------------------------------------------------------------------------
# the start-up check of the headers


def test_check_feature_files_reports_every_bad_file_at_once(tmp_path):
    ok = [tmp_path / f"ok{i}.npy" for i in range(3)]
    for p in ok:
        np.save(p, np.zeros((5, 7, 7, 16), np.float16))
    np.save(tmp_path / "short.npy", np.zeros((4, 7, 7, 16), np.float16))
    np.save(tmp_path / "f64.npy", np.zeros((5, 7, 7, 16), np.float64))
    np.save(tmp_path / "chw.npy", np.zeros((5, 16, 7, 7), np.float16))
    (tmp_path / "junk.npy").write_bytes(b"not an npy")
    bad = ("short.npy", "f64.npy", "chw.npy", "junk.npy", "gone.npy")
    files = [(p, 5) for p in ok] + [(tmp_path / n, 5) for n in bad]
    problems = check_feature_files(files + [(ok[0], 5)])
    assert len(problems) == 5
    text = "\n".join(problems)
    for fragment in ("short.npy: 4 frames, expected 5", "f64.npy: dtype float64", "chw.npy: shape (5, 16, 7, 7)",
                     "channels-first?", "junk.npy: not a readable .npy", "gone.npy: missing"):
        assert fragment in text
    assert check_feature_files([(p, 5) for p in ok]) == []
    assert "expected (5, 4, 4, 16)" in check_feature_files([(ok[0], 5)], grid=(4, 4, 16))[0]


# ----------------------------------------------------------------------------------------------
# PyTorch's own files, where torch is installed


def test_pt_files_where_torch_is_installed(tmp_path):
    torch = pytest.importorskip("torch")
    counts = _make_counts_31_actions()
    traj = _make_traj(tmp_path / "root" / "train" / "task" / "trial", counts, None)
    torch.save(torch.from_numpy(_make_rows_tensor(161)), traj / "feat_conv.pt")
    pano = np.stack([_make_rows_tensor(40) * v for v in range(5)])  # (views, N, C, h, w), view 2 = front
    torch.save(torch.from_numpy(pano), traj / "feat_conv_colorSwap2_panoramic.pt")
    s = convert_root(tmp_path / "root", progress=False)
    assert (s["converted"], s["errors"], s["layouts"]) == (2, [], {"full": 1, "panoramic": 1})
    store = FeatureStore(traj)
    assert list(store.read("orig", length=32)[:, 0, 0, 0].astype(int)) == _first_rows(counts) + [160]
    np.testing.assert_array_equal(store.read("colorswap2", length=32)[:, 0, 0, 0], np.arange(32) * 2)
