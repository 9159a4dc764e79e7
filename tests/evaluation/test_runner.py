"""The runner: results per episode as JSON lines, a killed run resumes to identical results."""

import json

import pytest

from moca_jax.config import Config
from moca_jax.evaluation.export import export_actions
from moca_jax.evaluation.report import format_report
from moca_jax.evaluation.runner import EvalError, evaluate, load_records
from moca_jax.evaluation.store import ResultsLog, ResultsLogError

from tests.evaluation.fakes import make_traj, write_dataset

FAKE = "tests.evaluation.fakes:FakeEnv"
PLAN = [("MoveAhead_25", 0), ("PickupObject", 1), ("RotateLeft_90", 2), ("PutObject", 3)]
HIGH = ["GotoLocation", "PickupObject", "GotoLocation", "PutObject"]


@pytest.fixture()
def data(tmp_path):
    trajs = {"valid_seen": [make_traj(f"s{i}", PLAN, high=HIGH) for i in range(3)]
             + [make_traj("boom", PLAN, high=HIGH, raise_at_step=2)],
             "valid_unseen": [make_traj(f"u{i}", PLAN, high=HIGH, task_type="pick_cool_then_place_in_recep")
                              for i in range(2)]}
    return write_dataset(tmp_path / "data", trajs)


def _make_cfg(**eval_kw):
    c = Config()
    c.env.frame_size = 16
    c.eval.max_steps = 12
    for k, v in eval_kw.items():
        setattr(c.eval, k, v)
    return c


SPLITS = ["valid_seen", "valid_unseen"]


def _run(data, out, agent="random", **kw):
    return evaluate(_make_cfg(), agent=agent, data_root=data, splits=SPLITS, out_dir=out, progress=False,
                    env_factory=FAKE, **kw)


def test_expert_baseline_counts_the_raising_episode(data, tmp_path):
    res = _run(data, tmp_path / "out", agent="expert", batch_episodes=3)
    seen = res["valid_seen"]["all"]
    assert seen["episodes"] == 8 and seen["errors"] == 2  # 4 trajectories x 2 annotations
    assert seen["success_rate"] == pytest.approx(6 / 8)
    assert res["valid_unseen"]["all"]["success_rate"] == 1.0
    assert res["valid_unseen"]["pick_cool_then_place_in_recep"]["episodes"] == 4
    saved = json.loads((tmp_path / "out" / "results.json").read_text())
    assert saved["results"] == json.loads(json.dumps(res)) and saved["complete"]
    lines = (tmp_path / "out" / "valid_seen.jsonl").read_text().splitlines()
    assert len(lines) == 8
    bad = [json.loads(line) for line in lines if json.loads(line)["error"]]
    assert {b["task_id"] for b in bad} == {"boom"} and "RuntimeError" in bad[0]["traceback"]
    failures = (tmp_path / "out" / "failures.md").read_text()  # the failure table, beside results.json
    assert "## valid_seen: 8 episodes, 6 succeeded (75.0 %)" in failures and "## valid_unseen: 4 episodes" in failures
    assert "| error      | 2        | 25.0    | 0         |" in failures


def test_killed_and_resumed_equals_uninterrupted(data, tmp_path):
    full = _run(data, tmp_path / "full", batch_episodes=2, subgoals=True)
    # a kill after two groups, then a kill mid-line: the file holds k lines and half of one more
    out = tmp_path / "killed"
    _run(data, out, batch_episodes=2, subgoals=True, _stop_after_groups=2)
    path = out / "valid_seen.jsonl"
    lines = path.read_text().splitlines(keepends=True)
    assert len(lines) == 4
    path.write_text("".join(lines[:3]) + lines[3][: len(lines[3]) // 2])
    resumed = _run(data, out, batch_episodes=2, subgoals=True)
    assert resumed == full
    for split in SPLITS:
        a, b = load_records(tmp_path / "full", split), load_records(out, split)
        assert a == b  # record by record: nothing lost, duplicated or changed
        assert len(b) == len((out / f"{split}.jsonl").read_text().splitlines())
        assert load_records(tmp_path / "full", split, subgoals=True) == load_records(out, split, subgoals=True)
    # a finished evaluation run again does nothing and gives the same numbers
    assert _run(data, out, batch_episodes=2, subgoals=True) == full


def test_parallel_workers_equal_serial(data, tmp_path):
    serial = _run(data, tmp_path / "a", batch_episodes=2)
    parallel = _run(data, tmp_path / "b", batch_episodes=2, workers=2)
    assert parallel == serial
    assert load_records(tmp_path / "a", "valid_seen") == load_records(tmp_path / "b", "valid_seen")


def test_resume_with_other_settings_is_an_error(data, tmp_path):
    _run(data, tmp_path / "o", agent="expert")
    with pytest.raises(EvalError, match="agent"):
        _run(data, tmp_path / "o", agent="random")
    res = _run(data, tmp_path / "o", agent="random", fresh=True)
    assert res["valid_seen"]["all"]["episodes"] == 8


def test_corrupt_line_in_the_middle_is_a_clear_error(tmp_path):
    path = tmp_path / "x.jsonl"
    path.write_text('{"task": "a", "repeat_idx": 0}\nnot json\n{"task": "b", "repeat_idx": 0}\n')
    with pytest.raises(ResultsLogError, match="line 2"):
        ResultsLog(path).load()
    path.write_text('{"task": "a", "repeat_idx": 0}\n{"task": "a", "repeat_idx": 0}\n')
    with pytest.raises(ResultsLogError, match="repeats"):
        ResultsLog(path).load()


def test_bad_requests(data, tmp_path):
    with pytest.raises(EvalError, match="run folder"):
        evaluate(_make_cfg(), agent="model", run_dir=tmp_path / "nope", data_root=data, splits=SPLITS)
    with pytest.raises(EvalError, match="valid_unknown"):
        evaluate(_make_cfg(), agent="expert", data_root=data, splits=["valid_unknown"],
                 out_dir=tmp_path / "o", env_factory=FAKE, progress=False)


def test_videos_and_leaderboard_export(data, tmp_path):
    out = tmp_path / "v"
    _run(data, out, agent="expert", video=2, batch_episodes=3)
    videos = sorted((out / "videos").iterdir())
    assert len(videos) == 2 and all(v.stat().st_size > 0 for v in videos)
    dump = export_actions({"tests_seen": load_records(out, "valid_seen")}, tmp_path / "actions.json")
    assert json.loads((tmp_path / "actions.json").read_text()) == dump
    assert len(dump["tests_seen"]) == 8 and all(len(d) == 1 for d in dump["tests_seen"])
    actions = [d["s0"] for d in dump["tests_seen"] if "s0" in d][0]
    assert actions == [
        {"action": "MoveAhead", "forceAction": True},
        {"action": "PickupObject", "objectId": "Obj|0"},
        {"action": "RotateLeft", "forceAction": True},
        {"action": "PutObject", "objectId": "Obj|0", "receptacleObjectId": "Obj|0", "forceAction": True,
         "placeStationary": True},
    ]


def test_test_split_runs_unscored_for_the_leaderboard(tmp_path):
    t = make_traj("t0", PLAN, high=HIGH)
    test_traj = {k: t[k] for k in ("task_id", "scene", "turk_annotations", "images")}  # ALFRED's test format
    data = write_dataset(tmp_path / "d", {"tests_seen": [test_traj]})
    res = evaluate(_make_cfg(), agent="random", data_root=data, splits=["tests_seen"], out_dir=tmp_path / "o",
                   progress=False, env_factory=FAKE, subgoals=True)
    m = res["tests_seen"]["all"]
    assert m["episodes"] == 2 and m["errors"] == 0 and m["scored"] is False
    assert "n/a" in format_report(res, "random")
    dump = export_actions({"tests_seen": load_records(tmp_path / "o", "tests_seen")}, tmp_path / "a.json")
    assert [list(d) for d in dump["tests_seen"]] == [["t0"], ["t0"]]
    assert all(len(d["t0"]) > 0 for d in dump["tests_seen"])


def test_learned_masks_train_the_segmenter_once_and_say_so(data, tmp_path, monkeypatch, capsys):
    """eval.mask_generator=learned with no segmenter: the evaluation trains it once (in the data
    root), saying so and how long it took; the next evaluation names the one it loads."""
    import numpy as np

    from moca_jax.perception import pretrain
    from moca_jax.perception.segmenter import save_region_segmenter
    from moca_jax.perception.segmenter.classifier import init_mlp
    from moca_jax.perception.segmenter.regions import N_FEATURES

    trained = []

    def fake_ensure(cfg, progress=True):
        path = pretrain.default_segmenter_path(cfg)
        if not path.is_file():
            trained.append(path)
            path.parent.mkdir(parents=True, exist_ok=True)
            weights = {"layers": init_mlp([N_FEATURES, 8, 119], 0), "mean": np.zeros(N_FEATURES, np.float32),
                       "std": np.ones(N_FEATURES, np.float32)}
            save_region_segmenter(path, weights, {"threshold": 6.0})
        return path

    monkeypatch.setattr(pretrain, "ensure_segmenter", fake_ensure)
    cfg = _make_cfg(mask_generator="learned")
    cfg.data.root = str(tmp_path / "root")
    for out in ("a", "b"):
        evaluate(cfg, agent="expert_ocl", data_root=data, splits=["valid_unseen"], out_dir=tmp_path / out,
                 progress=False, env_factory=FAKE)
    printed = capsys.readouterr().out
    assert len(trained) == 1 and str(tmp_path / "root" / "perception") in str(trained[0])
    assert "no segmenter at" in printed and "segmenter trained in" in printed
    assert f"learned masks: segmenter {trained[0]}" in printed
