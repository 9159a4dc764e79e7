"""docs/alfred.md's recipe "ALFRED's trajectories and features", end to end, on real ALFRED annotations
(../shared/alfred) with synthetic feat_conv files of the published shape: convert a root, write
the subset's split file, train configs/alfred_feat_quick.py (tiny sizes), and every refusal
on the way one clean message with exit code 2 that says what to do."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

import evaluate as evaluate_cli
import train as train_cli
from moca_jax.data.__main__ import main as data_main
from moca_jax.data.features import FeatureError
from moca_jax.perception.__main__ import main as perception_main
from moca_jax.training import loop

from .helpers import REPO

CONFIG = str(REPO / "configs" / "alfred_feat_quick.py")
# valid_seen, 31 low actions and 151 images: the trajectory the misalignment was reported on
# (its full-release feat_conv.pt has 151 + 10 = 161 rows).
REAL_31 = "pick_and_place_simple-Knife-None-SideTable-3/trial_T20190918_184236_557252"

pytestmark = pytest.mark.slow


def _make_feat_conv(rows: int, rng: np.random.Generator) -> np.ndarray:
    """(rows, 512, 7, 7) float32: row i holds i in channel 0 (to tell rows apart), the rest noise."""
    x = np.maximum(rng.standard_normal((rows, 512, 7, 7), dtype=np.float32), 0)
    x[:, 0] = np.arange(rows, dtype=np.float32)[:, None, None]
    return x


@pytest.fixture(scope="module")
def root(alfred_valid_root, tmp_path_factory) -> Path:
    """json_feat_2.1.0 as a researcher has it: a few real trajectories, each with a feat_conv
    (json_feat's T+1 rows or the full release's rows per image + 10, alternately), and ALFRED's
    split file at ../splits/oct21.json. (`.npy` in the .pt's layout: no PyTorch needed.)"""
    data = tmp_path_factory.mktemp("researcher") / "data"
    root = data / "json_feat_2.1.0"
    splits_file = alfred_valid_root.parent / "splits" / "oct21.json"
    splits = json.loads(splits_file.read_text())
    chosen = {"valid_seen": [REAL_31], "valid_unseen": []}
    for split, n in (("valid_seen", 6), ("valid_unseen", 2)):
        for e in splits[split]:
            if len(chosen[split]) < n and e["task"] not in chosen[split]:
                chosen[split].append(e["task"])
    rng = np.random.default_rng(0)
    k = 0
    for split, tasks in chosen.items():
        for task in tasks:
            d = root / split / task
            d.mkdir(parents=True)
            (d / "traj_data.json").symlink_to(alfred_valid_root / split / task / "traj_data.json")
            traj = json.loads((d / "traj_data.json").read_text())
            T, n_images = len(traj["plan"]["low_actions"]), len(traj["images"])
            rows = n_images + 10 if task == REAL_31 or k % 2 else T + 1
            np.save(d / "feat_conv.npy", _make_feat_conv(rows, rng))
            k += 1
    (data / "splits").mkdir()
    (data / "splits" / "oct21.json").symlink_to(splits_file)
    # the recipe's two commands
    assert perception_main(["convert-feat", "--root", str(root), "--quiet"]) == 0
    assert data_main(["subset-splits", "--root", str(root)]) == 0
    return root


def _make_overrides(root: Path, tmp: Path) -> list[str]:
    sets = [f"data.root={root}", "data.train_split=valid_seen", "data.valid_splits=valid_unseen",
            f"train.runs_dir={tmp / 'runs'}",
            f"train.compilation_cache={os.environ.get('MOCA_TEST_JAX_CACHE', tmp / 'jax_cache')}",
            "train.epochs=1", "train.batch_size=2", "train.max_steps_per_epoch=2",
            "data.time_buckets=256", "data.lang_buckets=512", "data.max_valid_annotations=2",
            "model.fpp=false", "model.demb=16", "model.dhid=16", "model.attn_dim=8", "model.ipm_hidden=16"]
    return ["--config", CONFIG, "--no-progress", *(a for s in sets for a in ("--set", s))]


def test_the_misaligned_trajectory_gets_its_own_frames(root):
    traj_dir = root / "valid_seen" / REAL_31
    traj = json.loads((traj_dir / "traj_data.json").read_text())
    first: dict[int, int] = {}
    for i, im in enumerate(traj["images"]):
        first.setdefault(im["low_idx"], i)
    want = [first[k] for k in range(31)] + [160]
    got = np.load(traj_dir / "features" / "orig.npy")
    assert got.shape == (32, 7, 7, 512) and got.dtype == np.float16
    assert list(got[:, 0, 0, 0].astype(int)) == want  # not rows 0..31
    assert json.loads((root / "splits.json").read_text())["valid_seen"][0]["task"] != ""


def test_da_and_bad_files_are_one_message_before_training(root, tmp_path, capsys):
    args = _make_overrides(root, tmp_path)
    assert train_cli.main([*args, "--set", "data.da=true", "--prepare-only"]) == 2
    err = capsys.readouterr().err
    assert "ALFRED ships only the original frames' features" in err and "--set data.da=false" in err
    # a channels-first copy in the validation split and a cut one in training: both at once
    unseen = sorted(root.glob("valid_unseen/*/*/features/orig.npy"))[0]
    seen = sorted(root.glob("valid_seen/*/*/features/orig.npy"))[-1]
    np.save(unseen, np.load(unseen).transpose(0, 3, 1, 2))
    np.save(seen, np.load(seen)[:-1])
    assert train_cli.main(args) == 2
    err = capsys.readouterr().err
    assert "2 feature files cannot be used" in err and "Traceback" not in err
    assert f"{unseen}: shape" in err and "channels-first?" in err and f"{seen}: " in err
    assert not (tmp_path / "runs").exists()  # refused before the run folder is made
    # the conversion, rerun, mends exactly those two
    assert perception_main(["convert-feat", "--root", str(root), "--quiet"]) == 0
    assert json.loads(capsys.readouterr().out)["converted"] == 2
    assert train_cli.main([*args, "--prepare-only"]) == 0


def test_trains_then_says_it_is_finished_and_evaluation_refuses_cleanly(root, tmp_path, capsys):
    args = _make_overrides(root, tmp_path)
    assert train_cli.main(args) == 0
    run = tmp_path / "runs" / "alfred_feat_quick"
    valid = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    valid = [r for r in valid if r["kind"] == "valid"]
    assert len(valid) == 1 and np.isfinite(valid[0]["valid_unseen"]["loss"])
    capsys.readouterr()
    assert train_cli.main(args) == 0  # the same command again: finished, and what next
    out = capsys.readouterr().out
    assert "has finished training: 1 of 1 epochs" in out and "--set train.epochs=N" in out
    # ALFRED's episodes need AI2-THOR: refused, and nothing written (so a retry is refused alike)
    for _ in range(2):
        assert evaluate_cli.main(["--run", str(run), "--no-progress"]) == 2
        assert "AI2-THOR" in capsys.readouterr().err
        assert evaluate_cli.main(["--agent", "expert", "--data", str(root), "--split", "valid_unseen",
                                  "--no-progress"]) == 2
        assert "cannot set up this episode" in capsys.readouterr().err
    assert not (run / "eval").exists() and not (root / "eval").exists()


def test_a_feature_error_mid_run_is_one_line_and_exit_2(monkeypatch, tmp_path, capsys):
    def bad_batch(*args, **kwargs):
        raise FeatureError("x/features/orig.npy: feature array has shape (3, 7, 7, 8), expected (4, 7, 7, 8)")

    monkeypatch.setattr(loop, "train", bad_batch)
    assert train_cli.main(["--config", CONFIG, "--set", f"train.runs_dir={tmp_path}", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["train.py: error: x/features/orig.npy: feature array has shape (3, 7, 7, 8), expected (4, 7, 7, 8)"]
