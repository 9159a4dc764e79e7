"""ALFRED's metrics against hand-computed values."""

import pytest

from moca_jax.evaluation.metrics import aggregate, split_metrics, subgoal_metrics


def _make_ep(success, s, ts, L, t, task_type="pick_and_place_simple", **kw):
    return dict(success=success, goal_conditions_met=s, goal_conditions_total=ts,
                path_len_weight=L, steps=t, task_type=task_type, **kw)


RECORDS = [
    _make_ep(True, 2, 2, 10, 20),                             # twice the expert's length
    _make_ep(False, 1, 3, 5, 5),                              # expert length, 1 of 3 conditions
    _make_ep(False, 0, 1, 5, 0, "look_at_obj_in_light"),      # STOP at t = 0: no division by zero
]


def test_hand_computed_sr_gc_plw():
    m = aggregate(RECORDS)
    assert m["episodes"] == 3 and m["successes"] == 1
    assert m["success_rate"] == pytest.approx(1 / 3)
    # micro-average: (2 + 1 + 0) / (2 + 3 + 1) = 0.5; a mean of ratios would be 0.444...
    assert m["goal_condition_rate"] == pytest.approx(0.5)
    # PLW SR = 1 * min(1, 10 / 20.0001) * 10 / (10 + 5 + 5) = 4.9999750001 / 20
    assert m["plw_success_rate"] == pytest.approx(0.249998750006, rel=1e-9)
    # PLW GC = [1 * 10/20.0001 * 10 + (1/3) * 5/5.0001 * 5 + 0] / 20
    #        = (4.9999750001 + 1.6666333340) / 20
    assert m["plw_goal_condition_rate"] == pytest.approx(0.333330416705, rel=1e-9)


def test_path_weight_is_capped_at_one():
    m = aggregate([_make_ep(True, 1, 1, 10, 4)])  # shorter than the expert: weight 1, not 2.5
    assert m["plw_success_rate"] == pytest.approx(1.0)
    assert m["plw_goal_condition_rate"] == pytest.approx(1.0)


def test_per_task_type_and_empty_types():
    res = split_metrics(RECORDS)
    assert res["all"]["episodes"] == 3
    pp = res["pick_and_place_simple"]
    assert pp["episodes"] == 2 and pp["success_rate"] == pytest.approx(0.5)
    assert pp["goal_condition_rate"] == pytest.approx(3 / 5)
    look = res["look_at_obj_in_light"]
    assert look["success_rate"] == 0 and look["goal_condition_rate"] == 0 and look["episodes"] == 1
    assert res["pick_heat_then_place_in_recep"] == {}  # ALFRED: {} when a type has no episode


def test_errors_are_counted_as_failures():
    m = aggregate(RECORDS + [_make_ep(False, 0, 2, 10, 3, error="RuntimeError: boom")])
    assert m["episodes"] == 4 and m["errors"] == 1
    assert m["success_rate"] == pytest.approx(1 / 4)
    assert m["goal_condition_rate"] == pytest.approx(3 / 8)
    assert m["plw_success_rate"] == pytest.approx(4.9999750001 / 30, rel=1e-9)


def test_subgoal_sr_and_plw():
    recs = [dict(subgoal_type="PickupObject", success=True, path_len=2, expert_path_len=1),
            dict(subgoal_type="PickupObject", success=False, path_len=9, expert_path_len=3),
            dict(subgoal_type="GotoLocation", success=True, path_len=4, expert_path_len=8)]
    res = subgoal_metrics(recs)
    assert res["PickupObject"]["success_rate"] == pytest.approx(0.5)
    # (1 * min(1, 1/2) * 1 + 0) / (1 + 3)
    assert res["PickupObject"]["plw_success_rate"] == pytest.approx(0.125)
    assert res["GotoLocation"]["plw_success_rate"] == pytest.approx(1.0)
    assert res["all"]["evals"] == 3 and res["all"]["success_rate"] == pytest.approx(2 / 3)
    assert res["HeatObject"] == {}
