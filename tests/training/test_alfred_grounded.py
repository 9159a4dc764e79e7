"""data.source=alfred_grounded end to end on real ALFRED files (../shared/alfred; skipped without
the archive): train.py with configs/alfred_cpu.py at tiny sizes on a handful of ALFRED's
trajectories replayed on their rebuilt floor plans, then evaluate.py rolling valid_seen's
annotations out in those scenes (the expert: every one succeeds; the trained model: ALFRED's
metrics and leaderboard dump)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

import evaluate as evaluate_cli
import train as train_cli
from moca_jax.config import ConfigError, load_config

from .helpers import REPO

CONFIG = str(REPO / "configs" / "alfred_cpu.py")

pytestmark = pytest.mark.slow


def _make_args(alfred_root: Path, tmp: Path) -> list[str]:
    sets = [f"data.alfred_root={alfred_root}", f"data.root={tmp / 'data'}", f"train.runs_dir={tmp / 'runs'}",
            f"train.compilation_cache={os.environ.get('MOCA_TEST_JAX_CACHE', tmp / 'jax_cache')}",
            "data.alfred_trajectories=train=0,valid_seen=2,valid_unseen=1",
            "train.epochs=1", "train.batch_size=2", "train.max_steps_per_epoch=2", "data.max_valid_annotations=2",
            "data.time_buckets=256", "data.lang_buckets=512", "data.feature_variants=orig", "model.fpp=false",
            "model.demb=16", "model.dhid=16", "model.attn_dim=8", "model.ipm_hidden=16"]
    return ["--config", CONFIG, "--no-progress", *(a for s in sets for a in ("--set", s))]


def test_trains_and_evaluates_on_alfred_splits_in_rebuilt_scenes(alfred_mini_root, tmp_path, capsys):
    args = _make_args(alfred_mini_root, tmp_path)
    assert train_cli.main(args) == 0
    data, run = tmp_path / "data", tmp_path / "runs" / "alfred_cpu"
    report = json.loads((data / "grounding.json").read_text())
    assert {k: (v["kept"], v["annotations"]) for k, v in report["splits"].items()} == {
        "train": (5, 15), "valid_seen": (2, 6), "valid_unseen": (1, 3)}
    assert (data / "vocab.json").is_file() and (data / "scenes" / "FloorPlan207.json").is_file()
    feats = sorted(data.glob("*/*/*/features/orig.npy"))
    assert len(feats) == 8 and np.load(feats[0]).shape[1:] == (7, 7, 122)  # semantic: 119 classes + RGB
    valid = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert np.isfinite([r["valid_seen"]["loss"] for r in valid if r["kind"] == "valid"]).all()

    # the expert on its own trajectories' initial states: every valid_seen annotation succeeds
    expert_out = tmp_path / "expert"
    assert evaluate_cli.main(["--agent", "expert", "--config", CONFIG, "--set", f"data.alfred_root={alfred_mini_root}",
                              "--data", str(data), "--split", "valid_seen", "--out", str(expert_out),
                              "--no-progress"]) == 0
    res = json.loads((expert_out / "results.json").read_text())["results"]["valid_seen"]["all"]
    assert (res["episodes"], res["success_rate"], res["goal_condition_rate"]) == (6, 1.0, 1.0)

    # the tiny model: a few annotations rolled out, ALFRED's metrics and leaderboard action dump
    dump = tmp_path / "actions.json"
    assert evaluate_cli.main(["--run", str(run), "--split", "valid_seen", "--max-episodes", "2",
                              "--set", "eval.max_steps=5", "--export-actions", str(dump), "--no-progress"]) == 0
    assert "Valid Seen Task" in capsys.readouterr().out
    out = json.loads((run / "eval" / "results.json").read_text())
    assert out["complete"] and out["results"]["valid_seen"]["all"]["episodes"] == 2
    records = [json.loads(line) for line in (run / "eval" / "valid_seen.jsonl").read_text().splitlines()]
    assert all(r["end_reason"] != "error" and r["goal_conditions_total"] >= 1 for r in records), records
    assert len(json.loads(dump.read_text())["valid_seen"]) == 2


def test_bad_source_settings_are_one_clear_error(tmp_path):
    with pytest.raises(ConfigError, match="expected one of sim, alfred, alfred_grounded"):
        load_config(CONFIG, ["data.source=alfred_grounds"])
    with pytest.raises(ConfigError, match="data.alfred_root"):
        load_config(CONFIG, ["data.alfred_root="])
    with pytest.raises(ConfigError, match="data.splits_file"):
        load_config(CONFIG, ["data.splits_file=oct21.json"])
    with pytest.raises(ConfigError, match="data.alfred_trajectories"):
        load_config(CONFIG, ["data.alfred_trajectories=train=-1"])
    # a missing ALFRED folder: exit 2 and one line, before a run folder is made
    assert train_cli.main(["--config", CONFIG, "--no-progress", "--set", f"data.alfred_root={tmp_path / 'none'}",
                           "--set", f"data.root={tmp_path / 'data'}", "--set", f"train.runs_dir={tmp_path}/runs"]) == 2
    assert not (tmp_path / "runs").exists()
