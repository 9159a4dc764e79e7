"""ALFRED's RLE masks: round trip, bounds, and agreement with the real files' bounding boxes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from moca_jax.data import rle
from moca_jax.data.schema import DataError, iter_split, load_splits


@settings(max_examples=60, deadline=None, database=None)  # no .hypothesis folder in the checkout
@given(st.integers(1, 12).flatmap(lambda n: st.tuples(
    st.just(n), st.lists(st.booleans(), min_size=n * n, max_size=n * n))))
def test_round_trip_on_random_masks(case):
    n, bits = case
    mask = np.array(bits, bool).reshape(n, n)
    runs = rle.encode(mask)
    assert np.array_equal(rle.decode(runs, n), mask)
    assert rle.area(runs) == mask.sum()
    # Runs are increasing, non-empty and separated by at least one False pixel.
    assert all(length > 0 for _, length in runs)
    assert all(s1 + l1 < s2 for (s1, l1), (s2, _) in zip(runs, runs[1:]))


def test_decode_is_row_major():
    mask = rle.decode([[301, 2], [899, 1]], 300)
    assert set(zip(*np.nonzero(mask))) == {(1, 1), (1, 2), (2, 299)}


@pytest.mark.parametrize("runs, match", [
    ([[89999, 2]], r"mask\[0\]: run \[89999, 2\] lies outside the 300x300 grid"),
    ([[0, 1], [-1, 1]], r"mask\[1\]: run \[-1, 1\] lies outside"),
    ([[0, 1, 2]], r"expected an RLE mask"),
    ([[0, "a"]], r"expected an RLE mask"),
])
def test_bad_runs_are_errors(runs, match):
    with pytest.raises(DataError, match=match):
        rle.decode(runs, 300)


def test_real_masks_match_their_bboxes(alfred_valid_root, alfred_splits_file):
    """On ALFRED's files a mask's columns span exactly bbox x1..x2, its rows bbox y1-1..y2-1
    (ALFRED's boxes are one row below its masks, consistently), and encode(decode(m)) == m."""
    splits = load_splits(alfred_splits_file)
    checked = 0
    for ref in list(iter_split(alfred_valid_root, splits, "valid_unseen"))[:25]:
        for a in ref.load()["plan"]["low_actions"]:
            args = a["discrete_action"]["args"]
            if "mask" not in args:
                continue
            mask = rle.decode(args["mask"])
            ys, xs = np.nonzero(mask)
            x1, y1, x2, y2 = args["bbox"]
            assert (xs.min(), xs.max(), ys.min() + 1, ys.max() + 1) == (x1, x2, y1, y2)
            assert mask.sum() == rle.area(args["mask"])
            assert rle.encode(mask) == args["mask"]
            checked += 1
    assert checked > 100
