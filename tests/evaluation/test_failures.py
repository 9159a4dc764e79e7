"""The failure table: counts on hand-made episode records with known answers (old records
without `first_fail_error` included), its Markdown, the CLI."""

import json

import pytest

from moca_jax.evaluation.failures import (NO_FAILED_ACTION, UNKNOWN, error_category, failure_summary,
                                          format_failures, main)
from moca_jax.evaluation.store import ResultsLog

M, L, P, T, PUT = "MoveAhead_25", "LookDown_15", "PickupObject", "ToggleObjectOn", "PutObject"
REACH = "PickupObject failed: Apple|1 is out of reach (1.80 m > 1.50 m)"
EMPTY_HAND = "PutObject failed: the agent holds nothing"


def _episode(n, task_type, success, end_reason, actions, **extra):
    """A log record; `actions` are (action, succeeded) pairs."""
    return {"task": f"t{n}", "repeat_idx": 0, "task_type": task_type, "success": success, "end_reason": end_reason,
            "steps": len(actions), "goal_conditions_met": int(success), "goal_conditions_total": 1,
            "path_len_weight": 5, "actions": [[a, None, ok] for a, ok in actions], **extra}


SIMPLE, LIGHT = "pick_and_place_simple", "look_at_obj_in_light"
RECORDS = [
    _episode(0, SIMPLE, True, "stop", [(M, False), (M, True), (P, True)], first_fail_error="blocked"),
    _episode(1, SIMPLE, False, "max_fails", [(M, True), (P, False), (P, False), (M, False)], first_fail_error=REACH),
    _episode(2, LIGHT, False, "stop", [(M, True), (M, True)], first_fail_error=""),  # stopped short, nothing failed
    _episode(3, LIGHT, False, "max_steps", [(M, False), (P, True), (T, False)]),  # an old record: no error text
    _episode(4, "", False, "error", [], error="RuntimeError: boom"),  # raised before it could act
    _episode(5, SIMPLE, False, "max_fails", [(PUT, False)], first_fail_error=EMPTY_HAND),
]


def test_error_category_names_the_env_text_and_unknown_without_one():
    assert error_category(REACH) == "out of reach" and error_category(EMPTY_HAND) == "nothing held"
    assert error_category(None) == error_category("") == UNKNOWN


def test_summary_counts():
    s = failure_summary(RECORDS)
    assert (s["episodes"], s["successes"], s["scored"]) == (6, 1, True)
    assert s["end_reasons"] == {"stop": {"episodes": 2, "successes": 1}, "max_fails": {"episodes": 2, "successes": 0},
                                "max_steps": {"episodes": 1, "successes": 0}, "error": {"episodes": 1, "successes": 0}}
    # the failed episodes' first failed actions: the success's failed MoveAhead is not among them
    assert s["first_failures"] == {M: {UNKNOWN: 1}, P: {"out of reach": 1}, PUT: {"nothing held": 1},
                                   NO_FAILED_ACTION: {"": 2}}
    assert list(s["first_failures"])[-1] == NO_FAILED_ACTION
    # every failed action of every episode: M (0), P P M (1), M T (3), PUT (5)
    assert s["failed_action_kinds"] == {"navigation": 3, "interaction": 4}
    assert s["first_failure_kinds"] == {"navigation": 1, "interaction": 2}
    assert s["task_types"] == {
        SIMPLE: {"episodes": 3, "successes": 1, "end_reasons": {"stop": 1, "max_fails": 2}},
        LIGHT: {"episodes": 2, "successes": 0, "end_reasons": {"stop": 1, "max_steps": 1}},
        UNKNOWN: {"episodes": 1, "successes": 0, "end_reasons": {"error": 1}}}


def _row(text, first_cell):
    """The cells of the Markdown row whose first cell is `first_cell`."""
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if line.startswith("|") and cells[0] == first_cell:
            return cells
    raise AssertionError(f"no row {first_cell!r} in\n{text}")


def test_markdown_tables():
    text = format_failures({"valid_seen": failure_summary(RECORDS)})
    assert text.startswith("## valid_seen: 6 episodes, 1 succeeded (16.7 %)")
    assert _row(text, "max_fails") == ["max_fails", "2", "33.3", "0"]
    assert _row(text, P) == [P, "interaction", "1", "20.0", "out of reach 1"]
    assert _row(text, NO_FAILED_ACTION) == [NO_FAILED_ACTION, "-", "2", "40.0", "-"]
    assert _row(text, "every failed action (all episodes)")[1:] == ["7", "3 (42.9 %)", "4 (57.1 %)"]
    assert _row(text, "first failed action (failed episodes)")[1:] == ["3", "1 (33.3 %)", "2 (66.7 %)"]
    assert _row(text, LIGHT) == [LIGHT, "2", "0.0", "1", "0", "1", "0"]  # stop, max_fails, max_steps, error
    assert _row(text, "all") == ["all", "6", "16.7", "2", "2", "1", "1"]


def test_a_test_split_shows_only_its_endings():
    unscored = [dict(r, success=False, goal_conditions_total=0, path_len_weight=0) for r in RECORDS]
    text = format_failures({"tests_seen": failure_summary(unscored)})
    assert "not scored" in text and "First failed action" not in text and _row(text, "stop")[1] == "2"


def test_cli_reads_committed_style_logs(tmp_path, capsys):
    out = tmp_path / "eval"
    out.mkdir()
    ResultsLog(out / "valid_seen.jsonl").append(RECORDS)
    ResultsLog(out / "valid_seen.subgoals.jsonl").append([dict(RECORDS[0], subgoal_idx=0)])  # not a task log
    assert main([str(out), "--json", str(tmp_path / "f.json")]) == 0
    printed = capsys.readouterr().out
    assert "## valid_seen: 6 episodes" in printed and "subgoals" not in printed
    saved = json.loads((tmp_path / "f.json").read_text())
    assert saved[str(out)]["valid_seen"] == json.loads(json.dumps(failure_summary(RECORDS)))
    assert main([str(tmp_path / "missing")]) == 2
    assert main([str(out), "--split", "valid_unseen"]) == 2


@pytest.mark.parametrize("records", [[], [dict(RECORDS[1], success=True)]])
def test_no_failed_episode_has_no_failure_tables(records):
    text = format_failures({"s": failure_summary(records)})
    assert "First failed action" not in text
