"""ALFRED's feat_conv.pt -> the feature store: layouts told apart, frames picked as ALFRED's
loader picks them, whole roots converted resumably. Synthetic tensors (`.npy` in the `.pt`'s
layout, so no PyTorch is needed); the `.pt` path itself is tested where torch is installed."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from moca_jax.data.features import (FeatureError, FeatureStore, check_feature_files, convert_feat_conv,
                                    convert_root, feat_conv_rows, feat_conv_sources, read_header)
from moca_jax.perception.__main__ import main as perception_main
from tests.data.synth import make_images

C, H = 8, 2  # channels and grid side of the synthetic tensors (ALFRED: 512, 7)
SHAPE = (C, H, H)  # their frame_shape (ALFRED's: FEAT_CONV_SHAPE)
SHAPE_ARGS = ["--frame-shape", f"{C},{H},{H}"]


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
    out = convert_feat_conv(traj / "feat_conv.npy", traj / "features" / "orig.npy", length=32, dtype="float32",
                            frame_shape=SHAPE)
    got = np.load(out)
    assert got.shape == (32, H, H, C)
    # each action's first image, then the last row (rows 0..31 would match 1 frame in 32)
    assert list(got[:, 0, 0, 0].astype(int)) == _first_rows(counts) + [160]
    # no traj_data.json at hand: --length alone refuses a file of other than T+1 rows
    (traj / "traj_data.json").rename(tmp_path / "elsewhere.json")
    with pytest.raises(FeatureError, match=r"feat_conv.npy: 161 rows .* accepted: 32"):
        convert_feat_conv(traj / "feat_conv.npy", tmp_path / "x.npy", length=32, frame_shape=SHAPE)
    with pytest.raises(FeatureError, match="frame count is unknown"):
        convert_feat_conv(traj / "feat_conv.npy", tmp_path / "x.npy", frame_shape=SHAPE)
    convert_feat_conv(traj / "feat_conv.npy", tmp_path / "y.npy", traj=tmp_path / "elsewhere.json", frame_shape=SHAPE)
    np.testing.assert_array_equal(np.load(tmp_path / "y.npy"), got.astype(np.float16))
    with pytest.raises(FeatureError, match="--length 40 but its trajectory"):
        convert_feat_conv(traj / "feat_conv.npy", tmp_path / "z.npy", traj=tmp_path / "elsewhere.json", length=40,
                          frame_shape=SHAPE)
    assert not (tmp_path / "x.npy").exists() and not (tmp_path / "z.npy").exists()


def test_cli_one_file_refuses_with_exit_code_2(tmp_path, capsys):
    traj = _make_traj(tmp_path / "traj", [2, 3, 1], 9)  # 6 images: 6 or 16 rows, or T+1 = 4
    assert perception_main(["convert-feat", str(traj / "feat_conv.npy"), str(tmp_path / "o.npy"), *SHAPE_ARGS]) == 2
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
    s = convert_root(root, progress=False, frame_shape=SHAPE)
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

    s = convert_root(root, progress=False, frame_shape=SHAPE)  # resumed: nothing is done twice
    assert (s["converted"], s["cached"], len(s["errors"])) == (0, 3, 1)
    src = t["full"] / "feat_conv.npy"  # a source that changed is converted again
    os.utime(src, ns=(src.stat().st_atime_ns, src.stat().st_mtime_ns + 10**9))
    s = convert_root(root, progress=False, dtype="float32", frame_shape=SHAPE)  # and everything, in another dtype
    assert (s["converted"], s["cached"]) == (3, 0)
    assert read_header(FeatureStore(t["full"]).path("orig")) == ((4, H, H, C), np.dtype("float32"))


def test_convert_root_in_worker_processes_and_cli(tmp_path, capsys):
    root = tmp_path / "json_feat_2.1.0"
    t = _make_root(root)
    code = perception_main(["convert-feat", "--root", str(root), "--workers", "2", "--quiet", *SHAPE_ARGS])
    out, err = capsys.readouterr()
    assert code == 2 and "error: 1 feature file not converted; the others were done" in err
    assert "trial_3/feat_conv.npy: 7 rows" in err and "subset-splits --root" in err
    assert json.loads(out)["converted"] == 3 and json.loads(out)["workers"] == 2
    np.testing.assert_array_equal(FeatureStore(t["full"]).read("orig", length=4)[:, 0, 0, 0], [0, 3, 4, 15])
    (t["bad"] / "feat_conv.npy").unlink()
    assert perception_main(["convert-feat", "--root", str(root), "--quiet", *SHAPE_ARGS]) == 0
    assert json.loads(capsys.readouterr().out)["cached"] == 3
    assert perception_main(["convert-feat", "--root", str(tmp_path / "nowhere"), "--quiet"]) == 2
    assert "no such folder" in capsys.readouterr().err
    assert perception_main(["convert-feat", "--root", str(root), "--length", "5"]) == 2


def test_a_frame_of_another_shape_than_the_encoders_is_refused_at_conversion(tmp_path):
    root = tmp_path / "root"
    traj = _make_traj(root / "train" / "task-a" / "trial_1", [1, 1], None)
    np.save(traj / "feat_conv.npy", np.zeros((3, 512, 14, 14), np.float32))  # T+1 rows, but 14 x 14 each
    # converted before the shape was checked: a rerun drops that file and keeps why
    assert convert_root(root, progress=False, frame_shape=None)["converted"] == 1
    s = convert_root(root, progress=False)
    want = (f"{traj / 'feat_conv.npy'}: 512 x 14 x 14 (C x h x w) per frame, expected 512 x 7 x 7 (ALFRED's "
            "ResNet-18 features of 224 x 224 frames")
    assert (s["converted"], s["failed_files"], s["failed_trajectories"]) == (0, 1, 0)
    assert s["errors"][0].startswith(want), s["errors"]
    store = FeatureStore(traj)
    assert not store.path("orig").exists() and store.failure("orig") == s["errors"][0]
    with pytest.raises(FeatureError, match=re.escape(want)):  # one file alike, nothing written
        convert_feat_conv(traj / "feat_conv.npy", tmp_path / "o.npy")
    assert not (tmp_path / "o.npy").exists()
    # mended: converted, and the reason is gone
    np.save(traj / "feat_conv.npy", np.zeros((3, 512, 7, 7), np.float32))
    assert convert_root(root, progress=False)["converted"] == 1 and store.failure("orig") is None
    assert read_header(store.path("orig"))[0] == (3, 7, 7, 512)


def test_cli_counts_feature_files_and_unreadable_trajectories_apart(tmp_path, capsys):
    root = tmp_path / "json_feat_2.1.0"
    _make_traj(root / "train" / "task-a" / "trial_1", [1, 1, 1, 1], 5)
    cut = _make_traj(root / "train" / "task-b" / "trial_2", [1, 1], 3)
    (cut / "traj_data.json").write_text((cut / "traj_data.json").read_text()[:20])  # truncated JSON
    bad = _make_traj(root / "valid_seen" / "task-c" / "trial_3", [2, 2], 7)
    assert perception_main(["convert-feat", "--root", str(root), "--quiet", *SHAPE_ARGS]) == 2
    out, err = capsys.readouterr()
    assert json.loads(out)["converted"] == 1
    assert f"{cut / 'traj_data.json'}: not a readable traj_data.json" in err
    assert f"{bad / 'feat_conv.npy'}: 7 rows" in err
    assert ("error: 1 feature file not converted and 1 trajectory with an unreadable traj_data.json; the others were "
            "done. Converting again fails the same way") in err
    assert f"subset-splits --root {root}`" in err
    assert perception_main(["convert-feat", "--root", str(root), "--frame-shape", "8,2"]) == 2
    assert "--frame-shape '8,2': expected three positive integers" in capsys.readouterr().err


def _alive(proc) -> bool:
    import psutil

    try:
        return proc.status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs named pipes (POSIX)")
def test_the_workers_end_when_convert_feat_is_killed(tmp_path):
    psutil = pytest.importorskip("psutil")
    root = tmp_path / "root"
    for k in range(2):  # each worker blocks reading a traj_data.json that is a named pipe: busy until killed
        d = root / "train" / f"task-{k}" / "trial_1"
        d.mkdir(parents=True)
        np.save(d / "feat_conv.npy", _make_rows_tensor(2))
        os.mkfifo(d / "traj_data.json")
    cmd = [sys.executable, "-m", "moca_jax.perception", "convert-feat", "--root", str(root), "--workers", "2",
           "--quiet", *SHAPE_ARGS]
    proc = subprocess.Popen(cmd, cwd=Path(__file__).resolve().parents[2], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    children = []
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:  # the 2 workers (and multiprocessing's resource tracker)
            children = psutil.Process(proc.pid).children(recursive=True)
            if sum("resource_tracker" not in " ".join(c.cmdline()) for c in children if _alive(c)) >= 2:
                break
            assert proc.poll() is None, "convert-feat ended before its workers started"
            time.sleep(0.05)
        else:
            pytest.fail(f"convert-feat started no 2 workers in 60 s: {children}")
        proc.kill()  # SIGKILL: no cleanup of its own
        proc.wait()
        deadline = time.monotonic() + 5
        while any(_alive(c) for c in children) and time.monotonic() < deadline:
            time.sleep(0.05)
        left = [(c.pid, c.cmdline()) for c in children if _alive(c)]
        assert not left, f"still running 5 s after convert-feat was killed: {left}"
    finally:
        for c in children:  # a failed run leaves nothing behind either
            if _alive(c):
                c.kill()
        if proc.poll() is None:
            proc.kill()
            proc.wait()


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
    s = convert_root(tmp_path / "root", progress=False, frame_shape=SHAPE)
    assert (s["converted"], s["errors"], s["layouts"]) == (2, [], {"full": 1, "panoramic": 1})
    store = FeatureStore(traj)
    assert list(store.read("orig", length=32)[:, 0, 0, 0].astype(int)) == _first_rows(counts) + [160]
    np.testing.assert_array_equal(store.read("colorswap2", length=32)[:, 0, 0, 0], np.arange(32) * 2)
