"""pipeline.prepare with data.source='alfred': nothing is generated, missing inputs are one
clear error saying what to run."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from moca_jax import pipeline
from moca_jax.data.__main__ import main as data_main
from moca_jax.data.features import convert_root
from tests.data.synth import make_traj, write_root

from .helpers import make_tiny_config


def test_alfred_root_missing_is_one_clear_error(tmp_path):
    cfg = make_tiny_config(tmp_path, "data.source=alfred", f"data.root={tmp_path / 'nowhere'}")
    with pytest.raises(pipeline.PipelineError, match="data.root.*does not exist.*json_feat_2.1.0"):
        pipeline.prepare(cfg, progress=False)
    assert not (tmp_path / "nowhere").exists()  # nothing generated


def test_alfred_root_without_split_folder(tmp_path):
    (tmp_path / "alfred" / "train").mkdir(parents=True)
    cfg = make_tiny_config(tmp_path, "data.source=alfred", f"data.root={tmp_path / 'alfred'}")
    with pytest.raises(pipeline.PipelineError, match="no split folder valid_seen, valid_unseen"):
        pipeline.prepare(cfg, progress=False)


# ----------------------------------------------------------------------------------------------
# ALFRED's features converted from feat_conv files (tests/data/synth.py trajectories)

SEGMENTS = [["MoveAhead_25", "RotateLeft_90"], ["PickupObject"], ["MoveAhead_25"], ["PutObject"]]  # T = 5


def _make_converted_root(tmp_path, frame_CHW) -> tuple:
    """Two training trajectories and one of valid_seen, each with a feat_conv of T+1 frames of
    `frame_CHW`, converted; and a tiny config on them (its ResNet-18 makes 2 x 2 x 64)."""
    root = write_root(tmp_path / "alfred", {"train": [make_traj(SEGMENTS, seed=0), make_traj(SEGMENTS, seed=1)],
                                            "valid_seen": [make_traj(SEGMENTS, seed=2)]})
    for path in sorted(root.glob("*/*/*/traj_data.json")):
        np.save(path.parent / "feat_conv.npy", np.ones((6, *frame_CHW), np.float32))
    cfg = make_tiny_config(tmp_path, "data.source=alfred", f"data.root={root}", "data.valid_splits=valid_seen",
                           "data.da=false")
    return root, cfg


def test_a_file_convert_feat_could_not_convert_is_named_with_why_and_how_to_drop_it(tmp_path):
    root, cfg = _make_converted_root(tmp_path, (64, 2, 2))
    bad = sorted(root.glob("train/*/*/feat_conv.npy"))[0]
    np.save(bad, np.ones((4, 64, 2, 2), np.float32))  # 4 rows for 5 low actions: no layout
    assert convert_root(root, progress=False, frame_shape=(64, 2, 2))["failed_files"] == 1
    with pytest.raises(pipeline.PipelineError) as e:
        pipeline.prepare(cfg, progress=False)
    text = str(e.value)
    assert (f"convert-feat could not make 1 feature file: {bad.parent / 'features' / 'orig.npy'}, because "
            f"{bad}: 4 rows for a trajectory of 5 low actions") in text
    assert "converting again fails the same way" in text and f"subset-splits --root {root}`" in text
    assert "1 trajectories" not in text
    # dropped as it says: training starts on the others
    shutil.rmtree(bad.parent)
    assert data_main(["subset-splits", "--root", str(root)]) == 0
    assert len(pipeline.prepare(cfg, progress=False).train_samples) == 1


def test_alfred_features_are_checked_against_the_config_not_the_most_common_shape(tmp_path):
    root, cfg = _make_converted_root(tmp_path, (64, 4, 4))  # all alike, but 4 x 4: not what the config makes
    assert convert_root(root, progress=False, frame_shape=(64, 4, 4))["converted"] == 3
    with pytest.raises(pipeline.PipelineError) as e:
        pipeline.prepare(cfg, progress=False)
    text = str(e.value)
    assert text.startswith("3 feature files cannot be used")
    assert ("shape (6, 4, 4, 64), expected (6, 2, 2, 64) as this config's ResNet-18 makes them "
            "(perception.image_size=64, perception.encoder_width=8") in text
    assert "--force" not in text and "set perception.image_size / perception.encoder_width" in text
    # the config that says what made them takes them (its ResNet-18 at 128 makes 4 x 4)
    assert len(pipeline.prepare(cfg.replace("perception.image_size=128"), progress=False).train_samples) == 2
