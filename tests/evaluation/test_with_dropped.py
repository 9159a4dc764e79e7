"""A grounded data root's headline: the trajectories its replay dropped count as failed episodes
(results[split]["with_dropped"], report.table1), on a small hand-made root and grounding.json."""

import json

import pytest

from moca_jax.config import Config
from moca_jax.env.grounded_data import GroundingError, dropped_annotations
from moca_jax.evaluation import metrics
from moca_jax.evaluation.report import format_report, table1
from moca_jax.evaluation.runner import EvalError, collect, evaluate, grounded_drops

from tests.evaluation.fakes import SIZE, FakeEnv, make_traj, write_dataset

ENV = "tests.evaluation.test_with_dropped:GroundedFakeEnv"
PLAN = [("MoveAhead_25", 0), ("PickupObject", 1), ("RotateLeft_90", 2), ("PutObject", 3)]  # L* = 4
HIGH = ["GotoLocation", "PickupObject", "GotoLocation", "PutObject"]
W = 4 / (4 + metrics.PLW_EPS)  # the expert's path weight: 4 steps for L* = 4


class GroundedFakeEnv(FakeEnv):
    """FakeEnv taking the grounded source's env argument (runner.env_kwargs)."""

    def __init__(self, frame_size: int = SIZE, grounded_scenes=None):
        super().__init__(frame_size)


def _record(kept, **kw):
    return {"key": "k", "kept": kept, "floor_plan": 1, "category": "" if kept else "target not in scene",
            "failure": None, **kw}


@pytest.fixture()
def grounded_root(tmp_path):
    """valid_seen: 3 kept trajectories (6 episodes), 2 dropped: one record with its counts (3
    annotations, L* = 10), one older record without them, counted from its ALFRED source (2
    annotations, 5 low actions); valid_unseen: 1 kept (2 episodes), nothing dropped."""
    kept = {"valid_seen": [make_traj(f"s{i}", PLAN, high=HIGH) for i in range(3)],
            "valid_unseen": [make_traj("u0", PLAN, high=HIGH)]}
    root = write_dataset(tmp_path / "data", kept)
    alfred = tmp_path / "alfred"
    old = make_traj("old", PLAN + [("MoveAhead_25", 3)], high=HIGH)  # 2 annotations, 5 low actions
    src = alfred / "valid_seen" / "pick_and_place_simple-X-None-Y-1" / "trial_old" / "traj_data.json"
    src.parent.mkdir(parents=True)
    src.write_text(json.dumps(old))
    records = {split: {f"pick_and_place_simple-X-None-Y-1/trial_{t['task_id']}": _record(True, annotations=2,
                                                                                        path_len_weight=4)
                       for t in trajs} for split, trajs in kept.items()}
    records["valid_seen"]["pick_and_place_simple-X-None-Y-1/trial_new"] = _record(False, annotations=3,
                                                                                  path_len_weight=10)
    records["valid_seen"]["pick_and_place_simple-X-None-Y-1/trial_old"] = _record(False)
    (root / "grounding.json").write_text(json.dumps({"format": "moca_jax.grounded_data.v1",
                                                     "alfred_root": str(alfred), "trajectories": records}))
    return root


def _cfg(root):
    c = Config()
    c.env.frame_size = SIZE
    c.eval.max_steps = 12
    c.data.source, c.data.root, c.data.alfred_root = "alfred_grounded", str(root), str(root / "alfred")
    return c


def _run(root, out, **kw):
    return evaluate(_cfg(root), agent="expert", data_root=root, splits=["valid_seen", "valid_unseen"], out_dir=out,
                    progress=False, env_factory=ENV, **kw)


def test_dropped_annotations_from_records_and_older_records_sources(grounded_root):
    assert dropped_annotations(grounded_root) == {
        "valid_seen": {"trajectories": 2, "annotations": 5, "path_len_weight": 3 * 10 + 2 * 5},
        "valid_unseen": {"trajectories": 0, "annotations": 0, "path_len_weight": 0}}


def test_missing_grounding_report_or_source_is_one_clear_error(grounded_root, tmp_path):
    src = tmp_path / "alfred" / "valid_seen" / "pick_and_place_simple-X-None-Y-1" / "trial_old" / "traj_data.json"
    src.unlink()
    with pytest.raises(GroundingError, match=f"{src}: the source of dropped trajectory valid_seen/"):
        dropped_annotations(grounded_root)
    (grounded_root / "grounding.json").unlink()
    with pytest.raises(GroundingError, match=f"{grounded_root / 'grounding.json'}: cannot read"):
        dropped_annotations(grounded_root)
    # the evaluation stops before running any episode, with the same message
    with pytest.raises(EvalError, match="grounding.json: cannot read"):
        _run(grounded_root, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_headline_counts_dropped_episodes_as_failures(grounded_root, tmp_path):
    res = _run(grounded_root, tmp_path / "out")
    seen = res["valid_seen"]
    assert (seen["all"]["episodes"], seen["all"]["success_rate"], seen["all"]["goal_condition_rate"]) == (6, 1.0, 1.0)
    assert seen["all"]["plw_success_rate"] == pytest.approx(W)
    wd = seen["with_dropped"]
    assert (wd["complete"], wd["episodes"], wd["dropped_episodes"], wd["successes"]) == (True, 11, 5, 6)
    assert wd["success_rate"] == pytest.approx(6 / 11)
    # sum(success * w * L*) / sum(L*) with the dropped episodes' L* in the denominator
    assert wd["plw_success_rate"] == pytest.approx(6 * 4 * W / (6 * 4 + 3 * 10 + 2 * 5))
    assert "goal_condition_rate" not in wd  # unknown for dropped episodes: kept-only, in "all"
    unseen = res["valid_unseen"]["with_dropped"]
    assert (unseen["episodes"], unseen["dropped_episodes"], unseen["success_rate"]) == (2, 0, 1.0)
    saved = json.loads((tmp_path / "out" / "results.json").read_text())["results"]
    assert saved["valid_seen"]["with_dropped"] == json.loads(json.dumps(wd))
    # collect recomputes it from the logs given the drops; without them, no block
    drops = grounded_drops(_cfg(grounded_root), grounded_root, ["valid_seen"])
    assert collect(tmp_path / "out", ["valid_seen"], drops=drops)["valid_seen"]["with_dropped"] == wd
    assert "with_dropped" not in collect(tmp_path / "out", ["valid_seen"])["valid_seen"]

    text = format_report(res, "expert")
    row = table1(res, "expert").splitlines()
    assert "Valid Seen Task (kept)" in row[0] and "Valid Seen Goal-Cond (kept)" in row[0]
    cells = [c.strip() for c in row[2].split("|")[1:-1]]
    header = [c.strip() for c in row[0].split("|")[1:-1]]
    got = dict(zip(header, cells))
    assert got["Valid Seen Task"] == f"54.55 ({100 * 24 * W / 64:.2f})"
    assert got["Valid Seen Task (kept)"] == f"100.00 ({100 * W:.2f})"
    assert got["Valid Seen n"] == "6 + 5 dropped" and got["Valid Unseen n"] == "2 + 0 dropped"
    assert "dropped as failed episodes" in text and "Per task type (kept episodes only)" in text


def test_partial_evaluation_marks_the_block_and_the_report_says_why(grounded_root, tmp_path):
    cfg = _cfg(grounded_root)
    cfg.eval.max_episodes = 4
    res = evaluate(cfg, agent="expert", data_root=grounded_root, splits=["valid_seen"], out_dir=tmp_path / "out",
                   progress=False, env_factory=ENV)
    assert res["valid_seen"]["all"]["episodes"] == 4
    assert res["valid_seen"]["with_dropped"] == {"complete": False, "dropped_episodes": 5,
                                                 "dropped_trajectories": 2, "kept_episodes": 6,
                                                 "evaluated_episodes": 4}
    text = format_report(res, "expert")
    assert "| partial " in text and "100.00" in text
    assert "valid_seen: 4 of 6 kept episodes evaluated" in text


def test_simulator_results_are_unchanged(tmp_path):
    root = write_dataset(tmp_path / "data", {"valid_seen": [make_traj("s0", PLAN, high=HIGH)]})
    c = Config()
    c.env.frame_size, c.eval.max_steps = SIZE, 12
    res = evaluate(c, agent="expert", data_root=root, splits=["valid_seen"], out_dir=tmp_path / "out",
                   progress=False, env_factory="tests.evaluation.fakes:FakeEnv")
    assert "with_dropped" not in res["valid_seen"]
    text = format_report(res, "expert")
    assert "Valid Seen Goal-Cond |" in text and "(kept)" not in text and "dropped" not in text
