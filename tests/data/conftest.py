"""Fixtures of the data tests: a private, preprocessed view of ALFRED's valid files."""

from __future__ import annotations

from pathlib import Path

import pytest

from moca_jax.data import preprocess as pp
from moca_jax.data.schema import iter_split, load_splits

VALID = ("valid_seen", "valid_unseen")


@pytest.fixture(scope="session")
def valid_copy(alfred_valid_root, alfred_splits_file, tmp_path_factory) -> Path:
    """A root of symlinks to the real valid files: pp records land here, not in the shared fixture."""
    root = tmp_path_factory.mktemp("valid_pp") / "json"
    for split in VALID:
        for ref in iter_split(alfred_valid_root, load_splits(alfred_splits_file), split):
            (root / split / ref.task).mkdir(parents=True)
            (root / split / ref.task / "traj_data.json").symlink_to(ref.path)
    (root / "splits.json").symlink_to(alfred_splits_file)
    return root


@pytest.fixture(scope="session")
def valid_pp(valid_copy) -> pp.Preprocessed:
    """Every valid annotation numericalised, with a vocabulary of the valid language (no train here)."""
    splits = load_splits(valid_copy / "splits.json")
    vocab = pp.build_vocab(valid_copy, splits, VALID, progress=False)
    return pp.preprocess_root(valid_copy, None, VALID, vocab, progress=False)
