"""ALFRED's pp numericalisation: real valid files, the known irregularities, cache staleness."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from moca_jax.alfred_spec import ACTION_TO_ID, CLASS_TO_ID, STOP_ID, class_label_from_object_id
from moca_jax.data import preprocess as pp
from moca_jax.data.batching import make_samples
from moca_jax.data.schema import DataError
from moca_jax.data.vocab import GOAL_ID, STOP_ID as WORD_STOP_ID, WordVocab

from tests.data.synth import make_random_segments, make_traj, write_root

MERGE_TASK = "pick_two_obj_and_place-AppleSliced-None-CounterTop-10/trial_T20190907_061009_396474"
NO_END_TASK = "pick_clean_then_place_in_recep-Cloth-None-CounterTop-424/trial_T20190908_100512_362932"
VALID = ("valid_seen", "valid_unseen")


def _record(root: Path, split: str, task: str, r: int) -> dict:
    return json.loads(pp.pp_path(root / split / task, r).read_text())


def test_every_valid_annotation_is_numericalised(valid_copy, valid_pp):
    assert {s: len(i) for s, i in valid_pp.splits.items()} == {"valid_seen": 820, "valid_unseen": 821}
    assert valid_pp.rebuilt == 820 + 821
    for split in VALID:
        for row in valid_pp.splits[split].rows:
            num = json.loads((valid_copy / row["pp"]).read_text())["num"]
            n = len(num["action_low"])
            assert n == row["length"] and num["action_low"][-1] == STOP_ID
            for key in ("low_to_high_idx", "valid_interact", "action_class", "mask", "subgoal", "progress"):
                assert len(num[key]) == n, key
            assert num["lang_goal"][-1] == GOAL_ID and num["lang_instr"][-1] == [WORD_STOP_ID]
            # Subgoal indices run 0..(sentences incl. stop - 1) without gaps (End appended, merges fixed).
            l2h = num["low_to_high_idx"]
            assert l2h[0] == 0 and all(0 <= b - a <= 1 for a, b in zip(l2h, l2h[1:]))
            assert l2h[-1] == len(num["lang_instr"]) - 1
            assert [c > 0 for c in num["action_class"]] == [bool(v) for v in num["valid_interact"]]
            assert [m is not None for m in num["mask"]] == [bool(v) for v in num["valid_interact"]]
            assert num["progress"][-1] == 1.0 and num["subgoal"][-1] == l2h[-1] / 25


def test_end_is_appended(valid_copy, valid_pp, alfred_valid_root):
    raw = json.loads((alfred_valid_root / "valid_unseen" / NO_END_TASK / "traj_data.json").read_text())
    assert raw["plan"]["high_pddl"][-1]["planner_action"]["action"] != "End"  # the irregular case
    rec = _record(valid_copy, "valid_unseen", NO_END_TASK, 0)
    num = rec["num"]
    assert rec["fixes"] == {"appended_end": True, "merged_last_two": False}
    assert num["low_to_high_idx"] == [0] * 6 + [1] + [2] * 7 + [3] * 4 + [4] * 3 + [5] + [6]
    assert len(num["action_low"]) == 23 and num["progress"][0] == pytest.approx(1 / 23)
    assert num["subgoal"][-1] == pytest.approx(6 / 25)
    # MOCA's class labels: PutObject -> the receptacle, otherwise the object.
    for t, a in enumerate(raw["plan"]["low_actions"]):
        name = a["discrete_action"]["action"]
        assert num["action_low"][t] == ACTION_TO_ID[name]
        if "objectId" in a["api_action"]:
            oid = a["api_action"]["receptacleObjectId" if name == "PutObject" else "objectId"]
            assert num["action_class"][t] == CLASS_TO_ID[class_label_from_object_id(oid)]
    put = [t for t, a in enumerate(raw["plan"]["low_actions"]) if a["discrete_action"]["action"] == "PutObject"]
    assert put and all(num["action_class"][t] == CLASS_TO_ID["CounterTop"] for t in put[-1:])


def test_one_short_annotation_merges_the_last_two_segments(valid_copy, valid_pp, alfred_valid_root):
    raw = json.loads((alfred_valid_root / "valid_unseen" / MERGE_TASK / "traj_data.json").read_text())
    assert len(raw["plan"]["high_pddl"]) == 14 and len(raw["turk_annotations"]["anns"][0]["high_descs"]) == 12
    plan_l2h = [a["high_idx"] for a in raw["plan"]["low_actions"]]
    assert plan_l2h[-2:] == [11, 12]
    rec = _record(valid_copy, "valid_unseen", MERGE_TASK, 0)
    assert rec["fixes"] == {"appended_end": False, "merged_last_two": True}
    l2h = rec["num"]["low_to_high_idx"]
    # The last subgoal's actions join subgoal 11; the stop takes 12 (= the [<<stop>>] sentence).
    assert l2h == [11 if h == 12 else h for h in plan_l2h] + [12]
    assert len(rec["num"]["lang_instr"]) == 13

    # MOCA's fork keeps the plan's indices (config data.fix_merged_high_idx=false).
    traj = json.loads((alfred_valid_root / "valid_unseen" / MERGE_TASK / "traj_data.json").read_text())
    kept = pp.numericalize(traj, 0, valid_pp.vocab, options=pp.PPOptions(fix_merged_high_idx=False))
    assert kept["num"]["low_to_high_idx"] == plan_l2h + [13]


def test_language_fields_by_hand():
    traj = make_traj([["MoveAhead_25"], ["PickupObject"]], task_desc="Put the apple, now!")
    traj["turk_annotations"]["anns"][0]["high_descs"] = ["Go left.", "Don't drop it"]
    vocab = WordVocab.build([["put", "the", "apple", "go", "left", "don", "t", "drop", "it"]])
    rec = pp.numericalize(traj, 0, vocab)
    assert rec["ann"]["goal"] == ["put", "the", "apple", ",", "now", "!", "<<goal>>"]
    assert rec["ann"]["instr"] == [["go", "left", "."], ["don", "'", "t", "drop", "it"], ["<<stop>>"]]
    unk, w = 4, vocab.index
    assert rec["num"]["lang_goal"] == [w("put"), w("the"), w("apple"), unk, unk, unk, GOAL_ID]
    assert rec["num"]["action_low"] == [ACTION_TO_ID["MoveAhead_25"], ACTION_TO_ID["PickupObject"], STOP_ID]
    assert rec["num"]["valid_interact"] == [0, 1, 0] and rec["num"]["action_class"] == [0, CLASS_TO_ID["Apple"], 0]
    assert rec["num"]["progress"] == pytest.approx([1 / 3, 2 / 3, 1.0])
    assert rec["num"]["subgoal"] == pytest.approx([0, 1 / 25, 2 / 25])


def test_irregular_annotations_are_named():
    vocab = WordVocab.build([])
    traj = make_traj([["MoveAhead_25"], ["MoveAhead_25"], ["PickupObject"]], n_descs=1)
    with pytest.raises(DataError,
                       match=r"t\.json: turk_annotations\.anns\[0\]\.high_descs: has 1 sentences for 3 subgoals"):
        pp.numericalize(traj, 0, vocab, source="t.json")
    traj = make_traj([["PickupObject"]])
    traj["plan"]["low_actions"][0]["api_action"]["objectId"] = "Spaceship|1|2|3"
    with pytest.raises(DataError, match=r"plan\.low_actions\[0\]\.api_action\.objectId: "
                                        r"'Spaceship\|1\|2\|3' gives class 'Spaceship'"):
        pp.numericalize(traj, 0, vocab, source="t.json")


# ----------------------------------------------------------------------------------------------
# caching


@pytest.fixture
def sim_root(tmp_path):
    rng = np.random.default_rng(0)
    trajs = {"train": [make_traj(make_random_segments(rng), n_anns=2, seed=i) for i in range(3)],
             "valid_seen": [make_traj(make_random_segments(rng), seed=10)]}
    return write_root(tmp_path / "sim", trajs)


def _run(root, **kw):
    return pp.preprocess_root(root, None, ["train", "valid_seen"], progress=False, **kw)


def test_caches_are_reused_and_stale_ones_rebuilt(sim_root, monkeypatch):
    first = _run(sim_root)
    assert first.rebuilt == 7 and (sim_root / "vocab.json").is_file()
    assert _run(sim_root).rebuilt == 0

    # A new format version invalidates every record.
    monkeypatch.setattr(pp, "PP_VERSION", pp.PP_VERSION + 1)
    assert _run(sim_root).rebuilt == 7
    assert _run(sim_root).rebuilt == 0

    # Another vocabulary (here: one word more) invalidates every record.
    words = list(first.vocab.words) + ["zebra"]
    assert _run(sim_root, vocab=WordVocab(words)).rebuilt == 7

    # Other options invalidate every record.
    assert _run(sim_root, options=pp.PPOptions(fix_merged_high_idx=False)).rebuilt == 7

    # A changed source file invalidates only its own annotations; a corrupt record is rebuilt.
    assert _run(sim_root).rebuilt == 7
    path = sim_root / "train" / first.splits["train"].rows[0]["task"] / "traj_data.json"
    traj = json.loads(path.read_text())
    traj["turk_annotations"]["anns"][0]["task_desc"] = "A different goal."
    path.write_text(json.dumps(traj))
    assert _run(sim_root).rebuilt == 2
    (sim_root / first.splits["train"].rows[3]["pp"]).write_text('{"stamp": ')
    assert _run(sim_root).rebuilt == 1


def test_vocab_is_built_from_train_and_rebuilt_when_splits_change(sim_root):
    res = _run(sim_root)
    train_words = set()
    for row in res.splits["train"].rows:
        rec = json.loads((sim_root / row["pp"]).read_text())
        train_words |= {w for s in [rec["ann"]["goal"], *rec["ann"]["instr"]] for w in s}
    assert set(res.vocab.words) == train_words | {"<<pad>>", "<<seg>>", "<<unk>>"}
    mtime = (sim_root / "vocab.json").stat().st_mtime_ns
    _run(sim_root)
    assert (sim_root / "vocab.json").stat().st_mtime_ns == mtime  # reused
    splits = json.loads((sim_root / "splits.json").read_text())
    splits["train"] = splits["train"][:2]
    (sim_root / "splits.json").write_text(json.dumps(splits))
    res2 = _run(sim_root)
    assert res2.vocab.meta["splits"] == ["train"] and len(res2.splits["train"]) == 2
    assert res2.vocab.meta["splits_sha1"] != res.vocab.meta["splits_sha1"]
    # 'all' (MOCA's pp.vocab) also covers the validation language.
    res3 = _run(sim_root, vocab_from="all")
    assert res3.vocab.meta["splits"] == ["train", "valid_seen"]


def test_index_round_trips(sim_root):
    res = _run(sim_root)
    again = pp.SplitIndex.load(sim_root, "train")
    assert again.rows == res.splits["train"].rows and again.vocab_hash == res.vocab.hash


def test_test_splits_get_language_only(tmp_path):
    traj = make_traj([["MoveAhead_25"], ["PickupObject"]])
    test_traj = {k: traj[k] for k in ("task_id", "scene", "turk_annotations")}
    root = write_root(tmp_path / "r", {"train": [traj], "tests_seen": [test_traj]})
    res = pp.preprocess_root(root, None, ["tests_seen"], progress=False)
    (row,) = res.splits["tests_seen"].rows
    rec = json.loads((root / row["pp"]).read_text())
    assert set(rec["num"]) == {"lang_goal", "lang_instr"} and "length" not in row
    with pytest.raises(DataError, match="has no expert actions"):
        make_samples(res.splits["tests_seen"])
