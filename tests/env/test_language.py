"""Templated language: annotations per trajectory, alignment with subgoals, paths in words."""

from __future__ import annotations

import re

import numpy as np

from moca_jax import alfred_spec
from moca_jax.env.language import (StepInfo, annotate, describe_path, names_for,
                                   path_segments, tokenize)
from moca_jax.env import language
from moca_jax.env.tasks import Task

L, R, F, D, U = "RotateLeft_90", "RotateRight_90", "MoveAhead_25", "LookDown_15", "LookUp_15"


def _make_steps(nav0=(L, F, F, R, F), nav1=(R, R, F, F, F, F, F, F)):
    return [StepInfo("GotoLocation", "CounterTop", nav=tuple(nav0)),
            StepInfo("PickupObject", "Apple", recep="CounterTop"),
            StepInfo("GotoLocation", "Fridge", nav=tuple(nav1)),
            StepInfo("CoolObject", "Apple"),
            StepInfo("GotoLocation", "DiningTable", nav=(L, F, F, F, D)),
            StepInfo("PutObject", "Apple", recep="DiningTable")]


TASK = Task("pick_cool_then_place_in_recep", "Apple", "DiningTable")


def test_three_annotations_one_sentence_per_subgoal():
    steps = _make_steps()
    anns = annotate(TASK, steps, n=3, seed=7)
    assert len(anns) == 3
    for a in anns:
        assert set(a) >= {"assignment_id", "task_desc", "high_descs", "votes"}
        assert len(a["high_descs"]) == len(steps)
        assert all(d and d[0].isupper() and d.endswith(".") for d in a["high_descs"])
    # annotators differ (paraphrases, names, precision) but the call is deterministic
    assert len({tuple(a["high_descs"]) for a in anns}) == 3
    assert annotate(TASK, steps, n=3, seed=7) == anns
    assert annotate(TASK, steps, n=3, seed=8) != anns


def test_path_segments_compress_turns_and_runs():
    assert path_segments([L, F, F, R, F]) == [("left", 0), ("forward", 2), ("right", 0), ("forward", 1)]
    assert path_segments([R, R, F]) == [("around", 0), ("forward", 1)]
    assert path_segments([D, D, F]) == [("down", 2), ("forward", 1)]


def _turn_words(text):
    return re.findall(r"\b(left|right|around|u-turn|other way)\b", text)


def test_navigation_descriptions_follow_the_actual_turns():
    for seed in range(20):
        ann = language._Annotator(np.random.default_rng(seed), precise=bool(seed % 2))
        t = describe_path(ann, (L, F, F, F, R, F, F), "SinkBasin")
        assert _turn_words(t) == ["left", "right"], t
        t = describe_path(ann, (R, R, F, F, F, F, F, F, F, F, F, F, F), "Fridge")
        words = _turn_words(t)
        assert words and words[0] in ("around", "u-turn", "other way"), t
        assert any(n in t for n in names_for("Fridge")), t
    # a precise annotator counts the steps
    ann = language._Annotator(np.random.default_rng(0), precise=True)
    assert "three" in describe_path(ann, (F, F, F), "Desk")


def test_goal_sentence_does_not_determine_the_path():
    """Same task, different walks: same goal sentences, different step instructions."""
    a = annotate(TASK, _make_steps(), n=3, seed=1)
    b = annotate(TASK, _make_steps(nav0=(R, F, L, F, F), nav1=(L, F, F)), n=3, seed=1)
    assert [x["task_desc"] for x in a] == [x["task_desc"] for x in b]
    assert [x["high_descs"][0] for x in a] != [x["high_descs"][0] for x in b]


def test_names_people_use():
    assert {"counter", "countertop"} <= set(names_for("CounterTop"))
    assert {"fridge", "refrigerator"} <= set(names_for("Fridge"))
    assert names_for("AppleSliced")[0] == "apple slice"
    assert names_for("AlarmClock")[0] == "alarm clock"
    assert language.camel_words("TVStand") == "tv stand"
    seen = set()
    for seed in range(30):
        for ann in annotate(TASK, _make_steps(), n=3, seed=seed):
            seen.update(tokenize(" ".join(ann["high_descs"] + [ann["task_desc"]])))
    assert {"fridge", "refrigerator"} <= seen


def test_every_task_type_has_a_goal_sentence():
    for tt in alfred_spec.TASK_TYPES:
        task = Task(tt, "Apple", "" if tt.startswith("look") else "CounterTop",
                        "Bowl" if "movable" in tt else "", "DeskLamp" if tt.startswith("look") else "",
                        object_sliced=not tt.startswith("look"))
        for ann in annotate(task, _make_steps(), n=3, seed=0):
            assert len(tokenize(ann["task_desc"])) >= 4


def test_a_landmark_tells_the_instance_apart():
    step = StepInfo("PickupObject", "Mug", recep="CounterTop", landmark=("left of", "CoffeeMachine"))
    texts = [a["high_descs"][0] for seed in range(10) for a in annotate(TASK, [step], n=3, seed=seed)]
    named = [t for t in texts if "to the left of the coffee" in t]
    assert len(named) >= len(texts) // 2, texts
    assert not any("right" in t for t in texts)


def test_names_class_takes_whole_names_and_plurals():
    assert language.names_class("Chill the apple in the refrigerator.", "Fridge")
    assert language.names_class("Put two apples on the table.", "Apple")
    assert language.names_class("Put a slice of apple in the bowl.", "AppleSliced")
    assert not language.names_class("Put a pineapple on the table.", "Apple")  # a word inside another
    assert not language.names_class("Put a warm apple on the table.", "Microwave")


def _ann(goal: str, *steps: str) -> dict:
    return {"task_desc": goal, "high_descs": list(steps)}


def _low(action: str, high_idx: int, object_id: str, recep: str = "") -> dict:
    api = {"action": action, "objectId": object_id}
    if recep:
        api["receptacleObjectId"] = recep
    return {"api_action": api, "discrete_action": {"action": action, "args": {}}, "high_idx": high_idx}


def test_interaction_naming_and_its_table_count_by_hand():
    """A heating: the goal names the apple and the table, not the microwave; the second annotator's
    step for the put is one sentence short (ALFRED's merge case), so it names nothing."""
    micro = "Microwave|+00.50|+00.92|+00.25"
    apple = "Apple|+01.20|+00.92|+00.30"
    traj = {"plan": {"low_actions": [
        {"api_action": {"action": "MoveAhead"}, "discrete_action": {"action": "MoveAhead_25"}, "high_idx": 0},
        _low("PickupObject", 0, apple),
        _low("OpenObject", 1, micro),
        _low("PutObject", 1, apple, recep=micro),
        _low("PutObject", 2, apple, recep="DiningTable|+02.00|+00.00|+02.50"),
    ]}, "turk_annotations": {"anns": [
        _ann("Put a heated apple on the table.", "Pick up the apple.", "Heat the apple in the microwave.",
             "Put the apple on the dining table."),
        _ann("Place a warm apple on the dining table.", "Take the apple.", "Warm it up."),
    ]}}
    got = language.interaction_naming(traj)
    assert got == [
        ("PickupObject", "Apple", True, True), ("PickupObject", "Apple", True, True),
        ("OpenObject", "Microwave", False, True), ("OpenObject", "Microwave", False, False),
        ("PutObject", "Microwave", False, True), ("PutObject", "Microwave", False, False),
        ("PutObject", "DiningTable", True, True), ("PutObject", "DiningTable", True, False),
    ]
    rows = {r["action"]: r for r in language.naming_table([traj, traj])}
    assert list(rows) == ["OpenObject", "PickupObject", "PutObject", "all"]
    assert rows["PutObject"]["pairs"] == 8
    assert rows["PutObject"]["goal names %"] == 50.0
    assert rows["PutObject"]["step names %"] == 50.0
    assert rows["PutObject"]["neither %"] == 25.0
    assert rows["all"]["pairs"] == 16
    assert rows["all"]["goal names %"] == 50.0 and rows["all"]["step names %"] == 62.5
    assert language.naming_table([]) == []
