"""traj_data.json reading/writing: clear errors for bad files, test splits, split-file walking."""

from __future__ import annotations

import copy
import json
import re

import numpy as np
import pytest

from moca_jax.data import schema
from moca_jax.data.preprocess import numericalize
from moca_jax.data.schema import DataError, iter_split, load_splits, load_traj, save_traj, validate_traj
from moca_jax.data.vocab import WordVocab

from tests.data.synth import make_traj, write_root


@pytest.fixture
def traj():
    return make_traj([["MoveAhead_25", "RotateLeft_90"], ["PickupObject"], ["MoveAhead_25"], ["PutObject"]])


def _write(tmp_path, obj, name="traj_data.json"):
    path = tmp_path / name
    path.write_text(obj if isinstance(obj, str) else json.dumps(obj))
    return path


def test_valid_trajectory_loads_and_round_trips(tmp_path, traj):
    path = tmp_path / "t" / "traj_data.json"
    save_traj(path, traj)
    assert load_traj(path) == traj
    assert [p.name for p in path.parent.iterdir()] == ["traj_data.json"]  # no temp file left


def test_truncated_json_names_the_file(tmp_path, traj):
    text = json.dumps(traj)
    path = _write(tmp_path, text[: len(text) // 2])
    with pytest.raises(DataError,
                       match=r"traj_data\.json: invalid JSON at line 1 column \d+ \(the file looks truncated\)"):
        load_traj(path)


@pytest.mark.parametrize("mutate, field, expected", [
    (lambda t: t["plan"]["low_actions"][3]["discrete_action"].pop("action"),
     r"plan\.low_actions\[3\]\.discrete_action\.action", "missing required field"),
    (lambda t: t["turk_annotations"]["anns"][0].pop("task_desc"),
     r"turk_annotations\.anns\[0\]\.task_desc", "missing required field"),
    (lambda t: t.pop("task_type"), r"task_type", "missing required field"),
    (lambda t: t["plan"]["low_actions"][2]["discrete_action"]["args"].pop("mask"),
     r"plan\.low_actions\[2\]\.discrete_action\.args\.mask", "missing required field"),
    (lambda t: t["plan"]["low_actions"][4]["api_action"].pop("receptacleObjectId"),
     r"plan\.low_actions\[4\]\.api_action\.receptacleObjectId", "missing required field"),
])
def test_missing_field_names_file_and_field(tmp_path, traj, mutate, field, expected):
    mutate(traj)
    path = _write(tmp_path, traj)
    with pytest.raises(DataError) as e:
        load_traj(path)
    msg = str(e.value)
    assert msg.startswith(str(path) + ": ")
    assert re.search(field + ": " + expected + "; expected ", msg), msg


def test_unknown_action_lists_the_valid_ones(tmp_path, traj):
    traj["plan"]["low_actions"][1]["discrete_action"]["action"] = "Jump_25"
    path = _write(tmp_path, traj)
    with pytest.raises(DataError, match=r"plan\.low_actions\[1\]\.discrete_action\.action: unknown action "
                                        r"'Jump_25'; expected one of MoveAhead_25, .*ToggleObjectOff"):
        load_traj(path)


@pytest.mark.parametrize("mutate, pattern", [
    (lambda t: t["plan"]["low_actions"][0].__setitem__("high_idx", "0"),
     r"plan\.low_actions\[0\]\.high_idx: has type str \('0'\); expected an integer"),
    (lambda t: t["plan"]["low_actions"][0].__setitem__("high_idx", True),
     r"plan\.low_actions\[0\]\.high_idx: has type bool"),
    (lambda t: t["turk_annotations"]["anns"][0]["high_descs"].__setitem__(1, 7),
     r"turk_annotations\.anns\[0\]\.high_descs\[1\]: has type int \(7\); expected a string"),
    (lambda t: t["plan"]["low_actions"][2]["discrete_action"]["args"]["mask"].__setitem__(0, [1, 2, 3]),
     r"args\.mask\[0\]: is \[1, 2, 3\]; expected a run \[start, length\]"),
    (lambda t: t["plan"]["low_actions"][3].__setitem__("high_idx", 0),
     r"plan\.low_actions\[3\]\.high_idx: is 0; expected a subgoal index in \[1, 4\]"),
    (lambda t: t["plan"]["low_actions"][0]["api_action"].__setitem__("action", "RotateLeft"),
     r"plan\.low_actions\[0\]\.api_action\.action: is 'RotateLeft' but discrete_action\.action is 'MoveAhead_25'"),
    (lambda t: t.__setitem__("task_type", "make_coffee"), r"task_type: unknown task type 'make_coffee'"),
])
def test_wrong_values_are_named(tmp_path, traj, mutate, pattern):
    mutate(traj)
    with pytest.raises(DataError, match=pattern):
        load_traj(_write(tmp_path, traj))


def test_save_of_an_invalid_trajectory_leaves_the_old_file(tmp_path, traj):
    path = tmp_path / "traj_data.json"
    save_traj(path, traj)
    before = path.read_bytes()
    bad = copy.deepcopy(traj)
    del bad["plan"]["low_actions"][0]["api_action"]
    with pytest.raises(DataError, match=r"plan\.low_actions\[0\]\.api_action: missing"):
        save_traj(path, bad)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["traj_data.json"]


def test_test_format_loads_with_the_fields_it_has(tmp_path, traj):
    test = {k: traj[k] for k in ("task_id", "scene", "turk_annotations")}
    assert load_traj(_write(tmp_path, test)) == test
    # A train-style file missing only one of plan/task_type is an error, not a test file.
    half = {**test, "task_type": "pick_and_place_simple", "pddl_params": traj["pddl_params"]}
    with pytest.raises(DataError, match=r": plan: missing required field"):
        load_traj(_write(tmp_path, half))
    # Forcing the test format ignores the plan (as for ALFRED's tests_* splits).
    assert load_traj(_write(tmp_path, traj), test=True)["task_id"] == traj["task_id"]


def test_split_walk_and_bare_test_entries(tmp_path, traj):
    root = write_root(tmp_path / "root", {"train": [traj, make_traj([["MoveAhead_25"]], n_anns=3)]})
    test_dir = root / "tests_seen" / "trial_T20190909_042500_949430"
    test_dir.mkdir(parents=True)
    (test_dir / "traj_data.json").write_text(json.dumps({k: traj[k] for k in ("task_id", "scene", "turk_annotations")}))
    splits = json.loads((root / "splits.json").read_text())
    splits["tests_seen"] = [{"repeat_idx": 0, "task": "trial_T20190909_042500_949430"}]
    (root / "splits.json").write_text(json.dumps(splits))

    assert schema.resolve_splits_file(root) == root / "splits.json"
    parsed = load_splits(root / "splits.json")
    refs = list(iter_split(root, parsed, "train"))
    assert [r.repeat_idxs for r in refs] == [[0], [0, 1, 2]]
    assert refs[1].load()["plan"]["high_pddl"][0]["high_idx"] == 0
    (test_ref,) = iter_split(root, parsed, "tests_seen")
    assert test_ref.path == test_dir / "traj_data.json" and "plan" not in test_ref.load()
    with pytest.raises(DataError, match="split 'valid_seen' is not in the split file; it has train, tests_seen"):
        list(iter_split(root, parsed, "valid_seen"))


def test_split_file_errors(tmp_path):
    path = _write(tmp_path, {"train": [{"repeat_idx": 0}]}, "splits.json")
    with pytest.raises(DataError, match=r"splits\.json: train\[0\]\.task: missing required field"):
        load_splits(path)
    with pytest.raises(DataError, match="no split file found"):
        schema.resolve_splits_file(tmp_path / "nowhere")


def test_repeat_idx_beyond_the_annotations_is_named(tmp_path, traj):
    root = write_root(tmp_path / "root", {"train": [traj]})
    splits = load_splits(root / "splits.json")
    splits["train"].append(schema.SplitEntry(splits["train"][0].task, 4))
    (ref,) = iter_split(root, splits, "train")
    with pytest.raises(DataError,
                       match=r"turk_annotations\.anns: the split file lists repeat_idx 4 but the file has 1"):
        ref.load()


def test_alfred_test_split_loads(alfred_valid_root, alfred_splits_file, tmp_path):
    # The valid fixture has no tests_* folders: take one test entry's format from the real split
    # file and check a real valid file stripped to the test fields loads as test format.
    entries = json.loads(alfred_splits_file.read_text())["tests_unseen"]
    assert all("/" not in e["task"] and e["task"].startswith("trial_T") for e in entries)
    (ref,) = list(iter_split(alfred_valid_root, load_splits(alfred_splits_file), "valid_seen"))[:1]
    real = ref.load()
    test = {k: real[k] for k in ("task_id", "scene", "turk_annotations")}
    assert schema.is_test_format(load_traj(_write(tmp_path, test)))


def _paths(obj, prefix=()):
    """Every (container, key) position of a JSON tree."""
    items = obj.items() if isinstance(obj, dict) else enumerate(obj) if isinstance(obj, list) else ()
    for k, v in items:
        yield prefix + (k,)
        yield from _paths(v, prefix + (k,))


def test_any_corruption_is_a_data_error_or_harmless(tmp_path, traj):
    """Deleting or retyping any single field never crashes the reader or the preprocessing with
    anything but a DataError (the one clear error a user should see)."""
    rng = np.random.default_rng(0)
    positions = [p for p in _paths(traj) if "mask" not in p or len(p) <= p.index("mask") + 2]
    vocab = WordVocab.build([])
    for k in rng.permutation(len(positions))[:300]:
        bad = copy.deepcopy(traj)
        *parent, key = positions[k]
        node = bad
        for p in parent:
            node = node[p]
        if isinstance(node, dict) and rng.random() < 0.5:
            del node[key]
        else:
            node[key] = [None, "x", -1, 2.5, [], {}, True][int(rng.integers(7))]
        try:
            loaded = validate_traj(bad, "t.json")
            if "plan" in loaded:
                numericalize(loaded, 0, vocab, source="t.json")
        except DataError as e:
            assert str(e).startswith("t.json: "), e
