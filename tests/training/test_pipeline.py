"""pipeline.prepare with data.source='alfred': nothing is generated, missing inputs are one
clear error saying what to run."""

from __future__ import annotations

import pytest

from moca_jax import pipeline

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
