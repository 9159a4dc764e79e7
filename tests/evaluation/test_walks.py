"""First walks against the expert's: the counts on hand-made episodes, the data root, the CLI."""

import json

import pytest

from moca_jax.evaluation.store import ResultsLog
from moca_jax.evaluation.walks import WalksError, counts_steps, first_walk, main, move_bin, walk_tables

from tests.evaluation.fakes import make_traj, write_dataset

M, L, P = "MoveAhead_25", "RotateLeft_90", "PickupObject"
# the expert walks 3 steps ahead, turns, 1 more, then picks up
EXPERT = [(M, 0), (M, 0), (M, 0), (L, 0), (M, 0), (P, 1)]


def _episode(task, actions, success):
    """A log record; `actions` are (action, succeeded) pairs."""
    return {"task": task, "repeat_idx": 0, "task_type": "pick_and_place_simple", "success": success,
            "actions": [[a, "Obj|0" if a == P else None, ok] for a, ok in actions]}


def test_bins_and_first_walk():
    assert first_walk([M, L, P, M]) == [M, L] and first_walk([M, M]) == [M, M] and first_walk([P]) == []
    assert [move_bin(a, 4) for a in (3, 4, 5, 8, 9)] == ["fewer", "as many", "1-4 more", "1-4 more", "5+ more"]


def test_counts_per_outcome(tmp_path):
    trajs = [make_traj(f"e{i}", EXPERT) for i in range(5)]
    root = write_dataset(tmp_path / "data", {"valid_seen": trajs})
    tasks = [e["task"] for e in json.loads((root / "splits.json").read_text())["valid_seen"][::2]]
    ok, bad = True, False
    episodes = [
        _episode(tasks[0], [(M, ok)] * 3 + [(L, ok), (M, ok), (P, ok)], True),  # the expert's walk
        _episode(tasks[1], [(M, ok)] * 4 + [(L, ok), (M, ok), (P, bad)], False),  # 1 more; pickup fails
        _episode(tasks[2], [(M, ok)] * 9 + [(M, bad), (P, bad)], False),  # 6 more (one blocked), no turn
        _episode(tasks[3], [(M, ok), (L, ok), (P, ok)], False),  # fewer; its pickup worked
        _episode(tasks[4], [(M, ok)] * 3 + [(L, ok)] * 2 + [(M, ok)], False),  # as many, never interacts
    ]
    out = tmp_path / "eval"
    out.mkdir()
    ResultsLog(out / "valid_seen.jsonl").append(episodes)
    (table,) = walk_tables(out, root)
    assert len(table.succeeded) == 1 and len(table.failed) == 4
    failed, succeeded = table.rows()
    assert failed["episodes"] == "failed 4" and failed["walk as the expert's"] == 0
    assert [failed[f"MoveAheads: {b}"] for b in ("fewer", "as many", "1-4 more", "5+ more")] == [1, 1, 1, 1]
    assert failed["first interaction failed"] == 2
    assert succeeded["walk as the expert's"] == 1 and succeeded["MoveAheads: as many"] == 1

    # the data root from the evaluated run's config, and the CLI
    run = tmp_path / "runs" / "r"
    run.mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"data": {"root": str(root)}}))
    (out / "eval_meta.json").write_text(json.dumps({"run_dir": str(run)}))
    assert walk_tables(out)[0].rows() == table.rows()
    assert main([str(out), "--json", str(tmp_path / "w.json")]) == 0
    assert json.loads((tmp_path / "w.json").read_text())[0]["MoveAheads: 5+ more"] == 1


def test_split_by_instruction(tmp_path):
    assert counts_steps("Take three steps forward, then turn left.") and counts_steps("go 12 steps ahead")
    assert counts_steps("Walk forward one step.") and not counts_steps("Walk forward a bit, then a few steps.")
    trajs = [make_traj(f"e{i}", EXPERT) for i in range(2)]
    trajs[0]["turk_annotations"]["anns"] = [{"task_desc": "do it", "high_descs": ["Go nine steps ahead."]},
                                            {"task_desc": "do it", "high_descs": ["Walk forward a bit."]}]
    root = write_dataset(tmp_path / "data", {"valid_seen": trajs})
    task = json.loads((root / "splits.json").read_text())["valid_seen"][0]["task"]
    overshoot = [(M, True)] * 4 + [(L, True), (M, True), (P, False)]
    episodes = [dict(_episode(task, overshoot, False), repeat_idx=r) for r in (0, 1)]  # the two annotations
    out = tmp_path / "eval"
    out.mkdir()
    ResultsLog(out / "valid_seen.jsonl").append(episodes)
    (table,) = walk_tables(out, root)
    counted, uncounted, *succeeded = table.rows(by_instruction=True)
    for row, kind in ((counted, "counts steps"), (uncounted, "no count")):
        assert (row["instruction"], row["episodes"], row["MoveAheads: 1-4 more"]) == (kind, "failed 1", 1)
    assert [r["episodes"] for r in succeeded] == ["succeeded 0", "succeeded 0"]
    assert "instruction" not in table.rows()[0] and table.rows()[0]["episodes"] == "failed 2"


def test_errors_name_the_folder(tmp_path, capsys):
    with pytest.raises(WalksError, match="no such evaluation folder"):
        walk_tables(tmp_path / "missing", tmp_path)
    (tmp_path / "eval").mkdir()
    with pytest.raises(WalksError, match="no episode logs"):
        walk_tables(tmp_path / "eval", tmp_path)
    ResultsLog(tmp_path / "eval" / "valid_seen.jsonl").append([_episode("gone/trial_x", [(M, True)], False)])
    with pytest.raises(WalksError, match="cannot tell its data root"):
        walk_tables(tmp_path / "eval")
    assert main([str(tmp_path / "eval"), "--data", str(tmp_path)]) == 2
    assert "gone/trial_x" in capsys.readouterr().err
