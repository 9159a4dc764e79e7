"""Goal-condition counts of every task type on hand-built worlds, against ALFRED's rules."""

from __future__ import annotations

import pytest

from moca_jax.env import Task, TaskError, World, goal_conditions_met, goal_satisfied, subgoal_satisfied
from moca_jax.env.scene import build_scene, new_object

from tests.env.conftest import make_kitchen_world


def _ids(w: World, cls: str) -> list[str]:
    return sorted(k for k, o in w.objects.items() if o.object_type == cls)


def _put(w: World, obj: str, recep: str) -> None:
    w.objects[obj].parent = recep


def _slice(w: World, oid: str) -> list[str]:
    """Slice in place (the world rule needs a knife in hand and reach; bypassed here)."""
    w.held = _ids(w, "Knife")[0]
    w.objects[w.held].parent = None
    w.agent = w.agent.__class__(w.objects[oid].position[0], w.objects[oid].position[2] - 0.75, 0, 30)
    res = w._SliceObject(oid)
    assert res.success, res.error
    w.held = None
    return [k for k, v in w.sliced_from.items() if v == oid]


def _make_task(task_type, obj, parent="", mrecep="", toggle="", sliced=False):
    return Task(task_type, obj, parent, mrecep, toggle, sliced)


def test_pick_and_place_simple_and_sliced():
    w = make_kitchen_world()
    apple, counter = _ids(w, "Apple")[0], _ids(w, "CounterTop")[0]
    task = _make_task("pick_and_place_simple", "Apple", "CounterTop")
    assert goal_conditions_met(w, task) == (0, 1)
    _put(w, apple, counter)
    assert goal_conditions_met(w, task) == (1, 1) and goal_satisfied(w, task)

    w = make_kitchen_world()
    task = _make_task("pick_and_place_simple", "Apple", "CounterTop", sliced=True)
    assert goal_conditions_met(w, task) == (0, 2)
    pieces = _slice(w, _ids(w, "Apple")[0])
    assert len(pieces) == 3 and all("|AppleSliced_" in p for p in pieces)
    assert goal_conditions_met(w, task) == (1, 2)
    _put(w, pieces[0], _ids(w, "CounterTop")[0])
    assert goal_conditions_met(w, task) == (2, 2)
    # a whole (unsliced) apple on the counter does not count for a sliced target
    w = make_kitchen_world()
    _put(w, _ids(w, "Apple")[0], _ids(w, "CounterTop")[0])
    assert goal_conditions_met(w, task) == (0, 2)


def test_pick_two_counts_the_best_receptacle_capped_at_two():
    w = make_kitchen_world()
    m1, m2 = _ids(w, "Mug")
    c1, c2 = _ids(w, "CounterTop")
    task = _make_task("pick_two_obj_and_place", "Mug", "CounterTop")
    assert goal_conditions_met(w, task) == (0, 2)
    _put(w, m1, c1)
    _put(w, m2, c2)
    assert goal_conditions_met(w, task) == (1, 2)  # max over receptacles, not a sum
    _put(w, m2, c1)
    assert goal_conditions_met(w, task) == (2, 2)

    w = make_kitchen_world()
    task = _make_task("pick_two_obj_and_place", "Apple", "CounterTop", sliced=True)
    assert goal_conditions_met(w, task) == (0, 4)
    pieces = _slice(w, _ids(w, "Apple")[0])
    assert goal_conditions_met(w, task) == (2, 4)  # min(#sliced, 2)
    c = _ids(w, "CounterTop")[0]
    for p in pieces:
        _put(w, p, c)
    assert goal_conditions_met(w, task) == (4, 4)  # three slices in place still count 2


def test_look_at_obj_in_light():
    desk = new_object("Desk", 1.5, 0.0, 0.3)
    lamp = new_object("DeskLamp", 1.9, 0.76, 0.3, support=desk.object_id)
    book = new_object("Book", 1.2, 0.76, 0.3, parent=desk.object_id)
    pencil = new_object("Pencil", 1.5, 0.76, 0.35, parent=desk.object_id)
    w = World(build_scene([desk, lamp, book, pencil], width=3.5, depth=3.5, scene_num=301))
    task = _make_task("look_at_obj_in_light", "Book", toggle="DeskLamp")
    assert goal_conditions_met(w, task) == (0, 2)
    w.held = book.object_id
    w.objects[book.object_id].parent = None
    assert goal_conditions_met(w, task) == (1, 2)
    w.objects[lamp.object_id].is_toggled = True
    assert goal_conditions_met(w, task) == (1, 2)  # on, but not visible
    w.visible_ids = {lamp.object_id}
    assert goal_conditions_met(w, task) == (2, 2)
    w.objects[lamp.object_id].is_toggled = False
    assert goal_conditions_met(w, task) == (1, 2)  # visible, but off
    # ALFRED matches targets by substring of the objectId: 'Pen' also finds a Pencil
    w.held = pencil.object_id
    assert goal_conditions_met(w, _make_task("look_at_obj_in_light", "Pen", toggle="DeskLamp"))[0] == 1


@pytest.mark.parametrize("task_type,state", [("pick_heat_then_place_in_recep", "heated"),
                                             ("pick_cool_then_place_in_recep", "cooled"),
                                             ("pick_clean_then_place_in_recep", "cleaned")])
def test_state_change_then_place(task_type, state):
    w = make_kitchen_world()
    a1, a2 = _ids(w, "Apple")
    c = _ids(w, "CounterTop")[0]
    task = _make_task(task_type, "Apple", "CounterTop")
    assert goal_conditions_met(w, task) == (0, 3)
    getattr(w, state).add(a1)
    assert goal_conditions_met(w, task) == (1, 3)
    _put(w, a2, c)  # placed, but a different apple was changed
    assert goal_conditions_met(w, task) == (2, 3)
    _put(w, a1, c)
    assert goal_conditions_met(w, task) == (3, 3) and goal_satisfied(w, task)
    # the other sets do not count
    w = make_kitchen_world()
    other = {"heated": "cooled", "cooled": "cleaned", "cleaned": "heated"}[state]
    getattr(w, other).add(a1)
    _put(w, a1, c)
    assert goal_conditions_met(w, task) == (1, 3)
    # sliced variant: 4 conditions; the state travels to the pieces of a changed object
    w = make_kitchen_world()
    task = _make_task(task_type, "Apple", "CounterTop", sliced=True)
    getattr(w, state).add(a1)
    pieces = _slice(w, a1)
    _put(w, pieces[1], c)
    assert goal_conditions_met(w, task) == (4, 4)


def test_movable_receptacle():
    w = make_kitchen_world()
    apple, bowl, c = _ids(w, "Apple")[0], _ids(w, "Bowl")[0], _ids(w, "CounterTop")[0]
    task = _make_task("pick_and_place_with_movable_recep", "Apple", "CounterTop", mrecep="Bowl")
    assert goal_conditions_met(w, task) == (0, 3)
    _put(w, apple, bowl)
    assert goal_conditions_met(w, task) == (1, 3)
    _put(w, bowl, c)
    assert goal_conditions_met(w, task) == (3, 3)
    _put(w, apple, _ids(w, "DiningTable")[0])  # the bowl alone on the counter
    assert goal_conditions_met(w, task) == (1, 3)
    w = make_kitchen_world()
    task = _make_task("pick_and_place_with_movable_recep", "Apple", "CounterTop", mrecep="Bowl", sliced=True)
    pieces = _slice(w, _ids(w, "Apple")[0])
    _put(w, pieces[0], bowl)
    _put(w, bowl, c)
    assert goal_conditions_met(w, task) == (4, 4)


def test_totals_per_type_match_alfred():
    w = make_kitchen_world()
    base = {"pick_and_place_simple": 1, "pick_two_obj_and_place": 2, "look_at_obj_in_light": 2,
            "pick_clean_then_place_in_recep": 3, "pick_heat_then_place_in_recep": 3,
            "pick_cool_then_place_in_recep": 3, "pick_and_place_with_movable_recep": 3}
    for tt, n in base.items():
        extra = 2 if tt == "pick_two_obj_and_place" else 1
        assert goal_conditions_met(w, _make_task(tt, "Apple", "CounterTop", "Bowl", "DeskLamp"))[1] == n
        assert goal_conditions_met(w, _make_task(tt, "Apple", "CounterTop", "Bowl", "DeskLamp", True))[1] == n + extra


def test_task_from_traj_errors_name_the_field():
    with pytest.raises(TaskError, match="task_type"):
        Task.from_traj({"task_type": "make_coffee", "pddl_params": {"object_target": "Mug"}})
    with pytest.raises(TaskError, match="pddl_params.object_sliced"):
        Task.from_traj({"task_type": "pick_and_place_simple",
                        "pddl_params": {"object_target": "Mug", "object_sliced": "yes"}})
    t = Task.from_traj({"task_type": "pick_and_place_simple",
                        "pddl_params": {"object_target": "Mug", "parent_target": "CounterTop",
                                        "mrecep_target": "", "toggle_target": "", "object_sliced": False}})
    assert t.pddl_params()["parent_target"] == "CounterTop"


def test_subgoal_criteria():
    w = make_kitchen_world()
    apple, c = _ids(w, "Apple")[0], _ids(w, "CounterTop")[0]
    pick = {"discrete_action": {"action": "PickupObject", "args": ["apple"]},
            "planner_action": {"action": "PickupObject", "objectId": apple}}
    putg = {"discrete_action": {"action": "PutObject", "args": ["apple", "countertop"]},
            "planner_action": {"action": "PutObject", "objectId": apple, "receptacleObjectId": c}}
    heat = {"discrete_action": {"action": "HeatObject", "args": ["apple", "microwave"]},
            "planner_action": {"action": "HeatObject", "objectId": _ids(w, "Microwave")[0]}}
    assert not subgoal_satisfied(w, pick)
    w.held = apple
    w.objects[apple].parent = None
    assert subgoal_satisfied(w, pick) and not subgoal_satisfied(w, putg)
    w.held = None
    _put(w, apple, c)
    assert subgoal_satisfied(w, putg)
    assert not subgoal_satisfied(w, heat)
    w.heated.add(apple)
    assert subgoal_satisfied(w, heat)
    a = w.agent
    loc = f"loc|{a.cell[0]}|{a.cell[1]}|{a.rotation // 90}|{a.horizon}"
    goto = {"discrete_action": {"action": "GotoLocation", "args": ["countertop"]},
            "planner_action": {"action": "GotoLocation", "location": loc}}
    assert subgoal_satisfied(w, goto)  # at the location, no next target
    assert not subgoal_satisfied(w, goto, putg)  # the next target is not visible
    w.visible_ids = {c}
    assert subgoal_satisfied(w, goto, putg)
