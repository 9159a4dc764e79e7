"""Two evaluations compared episode by episode: counts, the paired interval, the CLI."""

import json

import pytest

from moca_jax.config import Config
from moca_jax.evaluation.compare import CompareError, compare, format_comparison, main
from moca_jax.evaluation.runner import evaluate
from moca_jax.evaluation.store import ResultsLog
from moca_jax.intervals import paired_proportion_difference_interval

from tests.evaluation.fakes import make_traj, write_dataset

PLAN = [("MoveAhead_25", 0), ("PickupObject", 1), ("RotateLeft_90", 2), ("PutObject", 3)]
HIGH = ["GotoLocation", "PickupObject", "GotoLocation", "PutObject"]


def _record(task, repeat, success, task_type="pick_and_place_simple", **kw):
    r = {"task": task, "repeat_idx": repeat, "task_type": task_type, "success": success,
         "goal_conditions_met": int(success), "goal_conditions_total": 1, "path_len_weight": 4,
         "steps": 5, "fails": 0 if success else 10, "no_instance": 0, "end_reason": "stop" if success else "max_fails"}
    r.update(kw)
    return r


def _write(folder, name, records, meta=None):
    ResultsLog(folder / f"{name}.jsonl").append(records)
    if meta is not None:
        (folder / "eval_meta.json").write_text(json.dumps(meta))


def test_paired_counts_interval_and_types(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    # A succeeds on 0-2, B on 1-5: B gains 3, 4, 5 and loses 0; episode 9 only A ran
    _write(a, "valid_seen", [_record(f"t{i}", 0, i < 3, "pick_cool_then_place_in_recep" if i % 2 else
                                     "pick_and_place_simple", no_instance=2) for i in range(10)],
           meta={"agent": "model", "eval": {"class_choice": "argmax", "ia": True}})
    _write(b, "valid_seen", [_record(f"t{i}", 0, 1 <= i <= 5, "pick_cool_then_place_in_recep" if i % 2 else
                                     "pick_and_place_simple") for i in range(9)],
           meta={"agent": "model", "eval": {"class_choice": "visible", "ia": True}})
    _write(a, "valid_unseen", [_record("u0", 1, True)])
    _write(b, "valid_unseen", [_record("u0", 1, False)])
    c = compare(a, b)
    seen, unseen = c.logs
    assert (seen.name, seen.episodes, seen.gained, seen.lost, seen.only_in_a, seen.only_in_b) == \
        ("valid_seen", 9, 3, 1, 1, 0)
    assert seen.a.successes == 3 and seen.b.successes == 5
    assert seen.a.no_instance == 18 and seen.b.no_instance == 0
    assert seen.a.endings == {"stop": 3, "max_fails": 6} and seen.b.endings == {"stop": 5, "max_fails": 4}
    assert seen.difference() == pytest.approx(paired_proportion_difference_interval(3, 1, 9))
    assert (unseen.episodes, unseen.gained, unseen.lost) == (1, 0, 1)
    assert (c.pooled.episodes, c.pooled.gained, c.pooled.lost) == (10, 3, 2)
    cool = {p.name: p for p in c.by_type["valid_seen"]}["pick_cool_then_place_in_recep"]
    assert (cool.episodes, cool.gained, cool.lost) == (4, 2, 0)  # t1, t3, t5, t7: B gains t3, t5
    assert c.settings == {"eval.class_choice": ("argmax", "visible")}
    text = format_comparison(c, ("argmax", "visible"))
    assert "eval.class_choice" in text and "+22.22 ±" in text and "1 only in A" in text


def test_two_real_evaluations_of_the_same_episodes(tmp_path):
    """The expert against random actions, through the runner's own logs (and subgoal logs)."""
    trajs = {"valid_seen": [make_traj(f"s{i}", PLAN, high=HIGH) for i in range(3)]}
    data = write_dataset(tmp_path / "data", trajs)
    cfg = Config()
    cfg.env.frame_size, cfg.eval.max_steps = 16, 12
    for agent in ("expert", "random"):
        evaluate(cfg, agent=agent, data_root=data, splits=["valid_seen"], out_dir=tmp_path / agent,
                 progress=False, env_factory="tests.evaluation.fakes:FakeEnv", subgoals=True)
    c = compare(tmp_path / "random", tmp_path / "expert")
    assert [p.name for p in c.logs] == ["valid_seen", "valid_seen.subgoals"]
    tasks, subgoals = c.logs
    assert (tasks.episodes, tasks.b.successes, tasks.lost) == (6, 6, 0)
    assert tasks.gained == 6 - tasks.a.successes  # random actions may complete one by chance
    assert tasks.b.endings == {"stop": 6}
    assert subgoals.episodes == 24 and subgoals.b.successes == 24
    assert {p.name for p in c.by_type["valid_seen.subgoals"]} == set(HIGH)
    assert c.pooled is None  # one task log: nothing to pool
    assert c.settings["agent"] == ("random", "expert")


def test_cli_prints_and_writes_json(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    _write(a, "valid_seen", [_record("t0", 0, False), _record("t1", 0, True)])
    _write(b, "valid_seen", [_record("t0", 0, True), _record("t1", 0, True)])
    assert main([str(a), str(b), "--label", "base", "--label", "new", "--json", str(tmp_path / "c.json")]) == 0
    out = capsys.readouterr().out
    assert "A = base" in out and "+50.00 ±" in out
    saved = json.loads((tmp_path / "c.json").read_text())
    assert saved["logs"][0]["gained"] == 1 and saved["logs"][0]["difference"] == pytest.approx(0.5)


def test_bad_input_is_one_clear_error(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    _write(a, "valid_seen", [_record("t0", 0, True)])
    _write(b, "valid_unseen", [_record("u0", 0, True)])
    with pytest.raises(CompareError, match="no split in common"):
        compare(a, b)
    with pytest.raises(CompareError, match=r"no episodes in valid_seen\.jsonl"):
        compare(a, b, ["valid_seen"])
    _write(b, "valid_seen", [_record("other", 0, True)])
    with pytest.raises(CompareError, match="share no episode"):
        compare(a, b, ["valid_seen"])
    (b / "valid_seen.jsonl").write_text("not json\n")
    with pytest.raises(CompareError, match="line 1 is not an episode record"):
        compare(a, b, ["valid_seen"])
    assert main([str(a), str(tmp_path / "missing")]) == 2
    assert "no such evaluation folder" in capsys.readouterr().err


def test_folder_pairs_pool_their_episodes(tmp_path, capsys):
    """Two validation sets evaluated by both sides: the pairs' episodes pool per split, an episode
    two folders of one side hold counts once, and settings that differ within a side are listed."""
    a1, b1, a2, b2 = (tmp_path / n for n in ("a1", "b1", "a2", "b2"))
    _write(a1, "valid_seen", [_record("t0", 0, False), _record("t1", 0, True)],
           meta={"run_dir": "runs/a", "eval": {"oe": "code"}})
    _write(b1, "valid_seen", [_record("t0", 0, True), _record("t1", 0, True)],
           meta={"run_dir": "runs/b", "eval": {"oe": "code"}})
    # the second set repeats t1 (a larger set holding the first): it counts once per side
    _write(a2, "valid_seen", [_record("t1", 0, True), _record("s0", 0, False), _record("s1", 0, False)],
           meta={"run_dir": "runs/a", "eval": {"oe": "paper"}})
    _write(b2, "valid_seen", [_record("t1", 0, True), _record("s0", 0, True), _record("s1", 0, False)],
           meta={"run_dir": "runs/b", "eval": {"oe": "paper"}})
    c = compare([a1, a2], [b1, b2])
    (seen,) = c.logs
    assert (seen.episodes, seen.a.successes, seen.b.successes, seen.gained, seen.lost) == (4, 1, 3, 2, 0)
    assert c.settings == {"run_dir": ("runs/a", "runs/b")}  # eval.oe differs within each side alike
    assert main([str(a1), str(b1), str(a2), str(b2)]) == 0
    assert "+50.00 ±" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main([str(a1), str(b1), str(a2)])
    assert "come in pairs" in capsys.readouterr().err
    # one side's folders holding the same episode with another ending: two models, not more episodes
    _write(tmp_path / "other", "valid_seen", [_record("t0", 0, True)])
    with pytest.raises(CompareError, match="ended differently"):
        compare([a1, tmp_path / "other"], [b1, b2])
