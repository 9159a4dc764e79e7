"""Padded batches: the contract's keys/dtypes/shapes, padding, buckets, shuffling, resume, variants."""

from __future__ import annotations

import json

import numpy as np
import pytest

from moca_jax.config import Config
from moca_jax.data import batching as bt
from moca_jax.data import preprocess as pp
from moca_jax.data.features import FeatureStore
from moca_jax.data.schema import DataError

from tests.data.synth import make_random_segments, make_traj, write_root

GRID = (2, 2, 3)  # tiny (h, w, C) features
VARIANTS = ("orig", "colorswap1", "autoaug1")


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    rng = np.random.default_rng(1)
    trajs = {"train": [make_traj(make_random_segments(rng, max_len=14), n_anns=int(rng.integers(1, 3)), seed=i,
                                 task_desc=" ".join(["put the apple"] * int(rng.integers(1, 4))))
                       for i in range(9)],
             "valid_seen": [make_traj(make_random_segments(rng), seed=100 + i) for i in range(3)]}
    root = write_root(tmp_path_factory.mktemp("batching") / "sim", trajs)
    res = pp.preprocess_root(root, None, ["train", "valid_seen"], progress=False)
    # Feature value = 1000 * variant + row, so every frame says where it came from.
    for index in res.splits.values():
        for row in index.rows:
            store = FeatureStore((root / row["pp"]).parent.parent)
            for v, variant in enumerate(VARIANTS):
                if not store.has(variant):
                    rows = np.arange(row["length"], dtype=np.float32)[:, None, None, None] + 1000 * v
                    store.write(variant, np.broadcast_to(rows, (row["length"], *GRID)), dtype="float32")
    return root


@pytest.fixture(scope="module")
def index(root):
    return pp.SplitIndex.load(root, "train")


CONTRACT = {  # key: (dtype, shape as a function of (B, T, Lg, Li, Lgi))
    "goal": (np.int32, lambda d: (d.B, d.Lg)), "goal_len": (np.int32, lambda d: (d.B,)),
    "instr": (np.int32, lambda d: (d.B, d.Li)), "instr_len": (np.int32, lambda d: (d.B,)),
    "goal_instr": (np.int32, lambda d: (d.B, d.Lgi)), "goal_instr_len": (np.int32, lambda d: (d.B,)),
    "frames": (np.float32, lambda d: (d.B, d.T, *GRID)),
    "actions": (np.int32, lambda d: (d.B, d.T)), "length": (np.int32, lambda d: (d.B,)),
    "interact": (np.bool_, lambda d: (d.B, d.T)), "classes": (np.int32, lambda d: (d.B, d.T)),
    "subgoal": (np.float32, lambda d: (d.B, d.T)), "progress": (np.float32, lambda d: (d.B, d.T)),
    "sample_valid": (np.bool_, lambda d: (d.B,)),
}


def test_batch_matches_the_contract_and_the_records(index):
    samples = bt.make_samples(index, ["orig"])[:3]
    collate = bt.Collator()
    batch = collate(samples, 4)
    d = collate.dims(samples, 4)
    assert set(batch) == set(CONTRACT)
    for key, (dtype, shape) in CONTRACT.items():
        assert batch[key].dtype == dtype and batch[key].shape == shape(d), key
    assert d.T == max(s.length for s in samples) and d.Lgi == max(s.goal_instr_len for s in samples)
    for i, s in enumerate(samples):
        num = json.loads(s.pp.read_text())["num"]
        n, goal = s.length, num["lang_goal"]
        instr = [w for sent in num["lang_instr"] for w in sent]
        assert batch["length"][i] == n and batch["goal_len"][i] == len(goal)
        assert batch["goal"][i].tolist() == goal + [0] * (d.Lg - len(goal))
        assert batch["instr"][i].tolist() == instr + [0] * (d.Li - len(instr))
        assert batch["goal_instr"][i].tolist()[:batch["goal_instr_len"][i]] == goal + instr
        assert batch["actions"][i, :n].tolist() == num["action_low"] and not batch["actions"][i, n:].any()
        assert batch["actions"][i, n - 1] == 2  # <<stop>>
        assert batch["interact"][i, :n].tolist() == [bool(v) for v in num["valid_interact"]]
        assert batch["classes"][i, :n].tolist() == num["action_class"]
        np.testing.assert_allclose(batch["progress"][i, :n], num["progress"], rtol=1e-6)
        np.testing.assert_allclose(batch["subgoal"][i, :n], num["subgoal"], rtol=1e-6)
        # Frame t is feature row t; padded frames are zero.
        assert batch["frames"][i, :n, 0, 0, 0].tolist() == list(range(n))
        assert not batch["frames"][i, n:].any() and not batch["progress"][i, n:].any()
    # The filler row completing the batch is all zeros and marked invalid.
    assert batch["sample_valid"].tolist() == [True, True, True, False]
    assert all(not batch[k][3].any() for k in batch)


def test_buckets_bound_the_shapes(index):
    samples = bt.make_samples(index, VARIANTS)
    free = bt.Batches(samples, 2, bt.Collator(), seed=0, prefetch=0)
    bucketed = bt.Batches(samples, 2, bt.Collator(time_buckets=(16, 32), lang_buckets=(8, 16, 32, 64)), seed=0,
                          prefetch=0)
    free_shapes, shapes = free.epoch_shapes(0), bucketed.epoch_shapes(0)
    assert sum(shapes.values()) == len(bucketed) == -(-len(samples) // 2)
    assert len(shapes) <= 2 * 4 ** 3 and len(shapes) < len(free_shapes)
    assert all(d.T in (16, 32) and {d.Lg, d.Li, d.Lgi} <= {8, 16, 32, 64} for d in shapes)
    # The shapes listed are the shapes produced.
    produced = {bucketed.collate.dims(bucketed.batch_samples(0, s), 2) for s in range(len(bucketed))}
    assert produced == set(shapes)
    batch = bt.Collator(time_buckets=(16, 32), lang_buckets=(8, 16, 32, 64))(bucketed.batch_samples(0, 0), 2)
    assert batch["actions"].shape[1] in (16, 32) and batch["goal"].shape[1] in (8, 16, 32, 64)
    assert "1 distinct" in bt.describe_shapes({bt.BatchDims(2, 16, 8, 8, 16): 3})


@pytest.mark.parametrize("n, buckets, out",
                         [(5, (), 5), (5, (8, 4), 8), (8, (4, 8), 8), (9, (4, 8), 16), (17, (8,), 24)])
def test_bucket_length(n, buckets, out):
    assert bt.bucket_length(n, buckets) == out


def test_shuffle_is_deterministic_and_resume_is_exact(index):
    samples = bt.make_samples(index, VARIANTS)
    a = bt.Batches(samples, 3, seed=7)
    b = bt.Batches(samples, 3, seed=7)
    assert np.array_equal(a.epoch_order(2), b.epoch_order(2))
    assert not np.array_equal(a.epoch_order(0), a.epoch_order(1))
    assert not np.array_equal(a.epoch_order(0), bt.Batches(samples, 3, seed=8).epoch_order(0))
    assert sorted(a.epoch_order(0)) == list(range(len(samples)))

    n = len(a)
    full = [(e, s, batch) for e, s, batch in a.iterate(0, 0, num_epochs=2)]
    assert [(e, s) for e, s, _ in full] == [(e, s) for e in range(2) for s in range(n)]
    resumed = list(b.iterate(1, 2, num_epochs=1))
    assert [(e, s) for e, s, _ in resumed] == [(1, s) for s in range(2, n)]
    for (_, _, x), (_, _, y) in zip(full[n + 2:], resumed):
        assert x.keys() == y.keys() and all(np.array_equal(x[k], y[k]) for k in x)


def test_length_grouping_batches_similar_lengths_and_resumes_exactly(index):
    samples = bt.make_samples(index, VARIANTS)
    lengths = np.array([s.length for s in samples])
    B = 2
    plain = bt.Batches(samples, B, seed=7)
    grouped = bt.Batches(samples, B, seed=7, length_grouping=3)
    order = grouped.epoch_order(0)
    assert sorted(order) == list(range(len(samples)))  # every sample once
    assert np.array_equal(order, bt.Batches(samples, B, seed=7, length_grouping=3).epoch_order(0))
    assert not np.array_equal(order, grouped.epoch_order(1))
    # Each batch of B is a run of one length-sorted pool of 3 batches of the shuffled order.
    shuffled = plain.epoch_order(0)
    pools = [set(shuffled[i:i + 3 * B]) for i in range(0, len(shuffled), 3 * B)]
    batches = [order[i:i + B] for i in range(0, len(order), B)]
    for b in batches:
        pool = next(p for p in pools if set(b) <= p)
        rest = [lengths[i] for i in pool - set(b)]
        assert all(lengths[b].max() <= x or lengths[b].min() >= x for x in rest), "a pool's batch is not a run"
    assert len(batches[-1]) == len(samples) % B or len(samples) % B == 0  # the short batch last
    # Less padding: the mean of each batch's longest trajectory falls.
    def mean_longest(o):
        return np.mean([lengths[o[i:i + B]].max() for i in range(0, len(o), B)])
    assert mean_longest(order) < mean_longest(shuffled)
    for (_, _, x), (_, _, y) in zip(list(grouped.iterate(0, 0, 1))[3:], grouped.iterate(0, 3, 1)):
        assert all(np.array_equal(x[k], y[k]) for k in x)
    with pytest.raises(ValueError, match="length_grouping"):
        bt.Batches(samples, B, length_grouping=-1)


def test_variants_are_separate_samples(root, index):
    cfg = Config()
    cfg.data.feature_variants = VARIANTS
    samples = bt.split_samples(cfg.data, index, train=True)
    assert len(samples) == 3 * len(index)
    assert [s.variant for s in samples[::len(index)]] == list(VARIANTS)
    batch = bt.Collator()([samples[0], samples[len(index)], samples[2 * len(index)]], 3)
    assert batch["frames"][:, 0, 0, 0, 0].tolist() == [0.0, 1000.0, 2000.0]  # each row its own file
    cfg.data.da = False
    assert {s.variant for s in bt.split_samples(cfg.data, index, train=True)} == {"orig"}
    valid = bt.split_samples(cfg.data, pp.SplitIndex.load(root, "valid_seen"), train=False)
    assert len(valid) == 3 and {s.variant for s in valid} == {"orig"}
    cfg.data.max_train_annotations = 4
    assert len(bt.split_samples(cfg.data, index, train=True)) == 4


def test_gold_masks_are_resized(index):
    samples = bt.make_samples(index, ["orig"])[:2]
    batch = bt.Collator(mask_size=30, frame_size=300)(samples, 2)
    counts = batch["interact"].sum(1)
    K = batch["mask_steps"].shape[1]
    assert K >= counts.max() and K < 2 * counts.max() and batch["masks"].shape == (2, K, 30, 30)
    assert batch["masks"].dtype == bool
    for b in range(2):  # each row's interaction steps in order, then filler entries
        n = counts[b]
        assert batch["mask_steps"][b, :n].tolist() == np.flatnonzero(batch["interact"][b]).tolist()
        assert batch["masks"][b, :n].any(axis=(1, 2)).all() and not batch["masks"][b, n:].any()
    # synth masks cover pixels x 10..14, y 20..23 of 300: rows 2, column 1 at 1/10 scale.
    assert set(zip(*np.nonzero(batch["masks"][0, 0]))) == {(2, 1)}


def test_mask_targets_pack_the_interaction_steps():
    interact = np.zeros((3, 10), bool)
    interact[0, [2, 5, 7]] = True
    interact[1, 9] = True
    masks = np.random.default_rng(0).random((3, 10, 4, 4)) < 0.5
    out = bt.mask_targets(interact, masks)
    assert out["mask_steps"].tolist() == [[2, 5, 7, 0], [9, 0, 0, 0], [0, 0, 0, 0]]
    assert np.array_equal(out["masks"][0, :3], masks[0, [2, 5, 7]]) and not out["masks"][0, 3].any()
    assert bt.mask_targets(np.ones((1, 6), bool), masks[:1, :6])["mask_steps"].shape == (1, 6)
    assert bt.mask_targets(np.zeros((2, 5), bool), masks[:2, :5])["mask_steps"].shape == (2, 1)


def test_feature_errors_name_the_file(root, index):
    sample = bt.make_samples(index, ["orig"])[0]
    store = FeatureStore(sample.traj_dir)
    good = np.load(store.path("autoaug1"))
    try:
        store.write("autoaug1", good[:-1], dtype="float32")
        bad = bt.make_samples(index, ["autoaug1"])[:1]
        with pytest.raises(DataError, match=rf"{sample.traj_dir.name}/features/autoaug1\.npy: feature array has shape"):
            bt.Collator()(bad, 1)
        with pytest.raises(DataError, match=r"colorswap9\.npy: feature file does not exist"):
            bt.Collator()(bt.make_samples(index, ["colorswap9"])[:1], 1)
    finally:
        store.write("autoaug1", good, dtype="float32")


def test_prefetch_propagates_errors_and_stops_early():
    def gen():
        yield 1
        yield 2
        raise RuntimeError("boom")

    it = bt.prefetch(gen(), 1)
    assert next(it) == 1 and next(it) == 2
    with pytest.raises(RuntimeError, match="boom"):
        next(it)
    it = bt.prefetch(iter(range(1000)), 2)
    assert next(it) == 0
    it.close()  # the worker thread stops instead of running on


def test_records_of_another_vocabulary_are_refused(index):
    samples = bt.make_samples(index, ["orig"])[:1]
    assert bt.Collator(vocab_hash=index.vocab_hash)(samples, 1)["sample_valid"].all()
    with pytest.raises(DataError, match=r"ann_0\.json: stamp\.vocab_hash is \w+, expected 0000"):
        bt.Collator(vocab_hash="0000")(samples, 1)


def test_collator_from_config(index):
    cfg = Config().replace("data.time_buckets=(64,)", "data.lang_buckets=(64,)", "model.ocl=false",
                           "model.mask_size=20")
    collate = bt.Collator.from_config(cfg)
    batch = collate(bt.make_samples(index, ["orig"])[:2], 2)
    assert batch["actions"].shape == (2, 64) and batch["goal"].shape == (2, 64)
    K = batch["mask_steps"].shape[1]
    assert batch["masks"].shape == (2, K, 20, 20) and K <= 64
    assert "masks" not in bt.Collator.from_config(Config())(bt.make_samples(index, ["orig"])[:1], 1)


def test_language_batch_is_the_collators_layout(index):
    samples = bt.make_samples(index, ["orig"])[:3]
    batch = bt.Collator(lang_buckets=(16, 64))(samples, 4)
    records = [json.loads(s.pp.read_text()) for s in samples]
    lang = bt.language_batch(records, (16, 64), batch_size=4)
    assert set(lang) == {"goal", "goal_len", "instr", "instr_len", "goal_instr", "goal_instr_len"}
    assert all(np.array_equal(lang[k], batch[k]) for k in lang)
    assert bt.language_batch(records[:1])["goal"].shape == (1, records[0]["num"]["lang_goal"].__len__())


def test_each_record_is_read_once_and_its_batches_stay_the_same(index):
    samples = bt.make_samples(index, ["orig"])[:2]
    collate = bt.Collator(mask_size=30, frame_size=300)
    first = collate(samples, 2)
    saved = {s.pp: s.pp.read_bytes() for s in samples}
    try:
        for s in samples:  # a record read again would now fail to parse
            s.pp.write_text("{")
        again = collate(samples, 2)
        with pytest.raises(DataError, match=r"ann_\d\.json"):  # a new collator does read them
            bt.Collator()(samples, 2)
    finally:
        for path, data in saved.items():
            path.write_bytes(data)
    assert first.keys() == again.keys()
    assert all(np.array_equal(first[k], again[k]) for k in first)
