"""The linear feature probes: targets worked out by hand, fits that find a known rule, and the
probe (library and CLI) on a tiny simulator root with semantic features."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from moca_jax.alfred_spec import CLASS_TO_ID, LOW_ACTIONS
from moca_jax.config import load_config
from moca_jax.data import schema
from moca_jax.env.generate import generate_dataset
from moca_jax.perception import probe as P
from moca_jax.perception.__main__ import main
from moca_jax.perception.features import extract_features
from moca_jax.perception.frames import replay

from .conftest import make_root

REPO = Path(__file__).resolve().parents[2]
TINY = str(REPO / "configs" / "tiny.py")
FAST = P.ProbeSettings(steps=60, batch_size=256, l2=(0.01, 1.0))


def _make_low(action: str, object_id: str = "", receptacle: str = "") -> dict:
    api = {"action": action, **({"objectId": object_id} if object_id else {}),
           **({"receptacleObjectId": receptacle} if receptacle else {})}
    return {"discrete_action": {"action": action, "args": {}}, "api_action": api}


def test_targets_by_hand():
    """Frame t's next action is low action t (stop for the last frame); its target class is
    the object of the first interaction at or after t (the receptacle for PutObject)."""
    traj = {"task_id": "t", "plan": {"low_actions": [
        _make_low("MoveAhead_25"),
        _make_low("PickupObject", "Apple|1|0|0"),
        _make_low("RotateLeft_90"),
        _make_low("PutObject", "Apple|1|0|0", "Sink|2|0|0|SinkBasin"),
        _make_low("LookUp_15")]}}
    names = [P.ACTION_LABELS[i] for i in P.frame_actions(traj)]
    assert names == ["MoveAhead_25", "PickupObject", "RotateLeft_90", "PutObject", "LookUp_15", "<<stop>>"]
    assert len(P.ACTION_LABELS) == len(LOW_ACTIONS) + 1 == 13
    apple, basin = CLASS_TO_ID["Apple"], CLASS_TO_ID["SinkBasin"]
    assert P.next_interaction_classes(traj).tolist() == [apple, apple, basin, basin, -1, -1]
    with pytest.raises(P.ProbeError, match=r"low_actions\[0\] is 'Jump'"):
        P.frame_actions({"task_id": "t", "plan": {"low_actions": [_make_low("Jump")]}})


def test_scores_and_baselines():
    truth = np.array([0, 0, 0, 1])
    sc = P.scores(truth, np.array([0, 0, 1, 1]), ("no", "yes"))
    assert sc["accuracy"] == 0.75 and sc["majority_accuracy"] == 0.75 and sc["majority_label"] == "no"
    assert sc["balanced_accuracy"] == pytest.approx((2 / 3 + 1) / 2)
    assert P.balanced_accuracy(truth, np.zeros(4, int)) == 0.5  # a constant answer: 1 / classes


def test_visibility_probe_reads_the_asked_class():
    """Visible iff the asked class's own channel is positive: no class prior and no shared
    weights can tell, the per-class weights (features x one-hot) can."""
    rng = np.random.default_rng(0)
    n, c = 3000, 6
    Z = rng.normal(size=(n, c)).astype(np.float32)
    cls = rng.integers(0, c, n)
    vis = Z[np.arange(n), cls] > 0
    p = P.fit_visible_probes(Z, cls, vis, [1e-3], P.ProbeSettings(steps=200, batch_size=512, lr=5e-2))
    acc = ((P.visible_logits(p, Z, cls)[0] > 0) == vis).mean()
    assert acc > 0.95, acc
    # the action probe on a linear rule, for several L2 strengths at once
    X = rng.normal(size=(n, 20)).astype(np.float32)
    y = (X[:, :13] * 3).argmax(1)
    grid = P.fit_action_probes(X, y, [1e-3, 10.0], P.ProbeSettings(steps=200, batch_size=512))
    accs = [(z.argmax(-1) == y).mean() for z in P.action_logits(grid, X)]
    assert accs[0] > 0.9 and accs[0] > accs[1], accs  # strong L2 pulls towards the majority


@pytest.fixture(scope="module")
def sim_root(tmp_path_factory):
    """A tiny simulator root (64-px frames) with semantic 'orig' features, and a replay cache
    that the probe shares (each trajectory is rendered once)."""
    root = tmp_path_factory.mktemp("probe") / "data"
    generate_dataset(root, {"train": 5, "valid_seen": 1, "valid_unseen": 1}, seed=0, frame_size=64,
                     progress=False)
    cfg = load_config(TINY, [f"data.root={root}", "perception.mode=semantic", "data.da=false"])
    cache = {}

    def frames(traj, size):
        key = (traj["task_id"], size)
        if key not in cache:
            cache[key] = replay(traj, size)
        return cache[key]

    extract_features(cfg, root, progress=False, frame_source=frames)
    return cfg, root, frames


def test_probe_on_semantic_features(sim_root):
    cfg, root, frames = sim_root
    report = P.run_probe(cfg, FAST, progress=False, frame_source=frames)
    assert report["perception_mode"] == "semantic" and report["feature_shape"] == [7, 7, 122]
    act, vis = report["probes"]["next_action"], report["probes"]["target_visible"]
    assert set(act["splits"]) == set(vis["splits"]) == {"train", "valid_seen", "valid_unseen"}
    assert act["l2"] in FAST.l2 and len(act["l2_grid"]) == len(FAST.l2)

    # the majority baselines, recomputed from the trajectory files
    split_file = schema.resolve_splits_file(root)
    for split in ("train", "valid_seen"):
        labels = np.concatenate([P.frame_actions(r.load()) for r in schema.iter_split(root, split_file, split)])
        counts = np.bincount(labels)
        sc = act["splits"][split]
        assert sc["frames"] == len(labels) == report["frames"][split]
        assert sc["majority_accuracy"] == pytest.approx(counts.max() / len(labels))
        assert sc["majority_label"] == P.ACTION_LABELS[counts.argmax()]

    # the features hold the classes: the visibility probe beats the majority on its own frames
    train = vis["splits"]["train"]
    assert 0 < train["positive_rate"] < 1
    assert train["accuracy"] > train["majority_accuracy"] + 0.05, train
    assert train["balanced_accuracy"] > 0.6, train
    assert "class_prior_accuracy" in train and train["frames_of_classes_not_in_train"] == 0

    text = P.format_report(report)
    assert "target visible" in text and "majority %" in text and "valid_unseen" in text

    # a frame budget cuts the training split
    small = P.run_probe(cfg, P.ProbeSettings(max_train=40, steps=20, l2=(0.1,)), progress=False,
                        frame_source=frames)
    assert small["frames"]["train"] == 40 and small["probes"]["next_action"]["l2_grid"] == []


def test_cli_writes_json(sim_root, tmp_path, capsys):
    _, root, _ = sim_root
    out = tmp_path / "probe.json"
    rc = main(["probe", "--config", TINY, "--set", "perception.mode=semantic", "--data", str(root), "--quiet",
               "--steps", "20", "--l2", "0.1", "--max-valid", "30", "--out", str(out)])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "| next action" in printed and f"wrote {out}" in printed
    report = json.loads(out.read_text())
    assert report["frames"]["valid_seen"] <= 30 and report["settings"]["l2_grid"] == [0.1]
    assert [p.name for p in tmp_path.iterdir()] == ["probe.json"]  # written atomically: no temporary left
    assert main(["probe", "--config", TINY, "--data", str(root), "--l2", "x"]) == 2
    assert "--l2 'x'" in capsys.readouterr().err


def test_missing_features_name_the_file_and_the_command(tmp_path, capsys):
    root = make_root(tmp_path / "data", {"train": 1, "valid_seen": 1, "valid_unseen": 1})
    rc = main(["probe", "--config", TINY, "--set", "perception.mode=semantic", "--data", str(root), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "features/orig.npy" in err and "does not exist" in err
    command = f"python train.py --config {TINY} --set perception.mode=semantic --set data.root={root} --prepare-only"
    assert command in err
