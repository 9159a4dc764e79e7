"""The hand-built test kitchen of the env tests (and of tests/agent/test_ocl_ia.py).

Both kitchens stand on the same fixtures: a countertop with a microwave, a fridge and a sink
with its basin and faucet. `make_kitchen_scene` puts the small objects on the counter and in the
fridge (the world-rule tests); `make_kitchen_world` adds a second counter and a dining table that
holds them (the goal-condition tests).
"""

from __future__ import annotations

from moca_jax.env import World
from moca_jax.env.scene import AgentPose, Scene, SceneObject, build_scene, new_object


def _make_kitchen_fixtures() -> tuple[SceneObject, ...]:
    """(counter, microwave, fridge, sink, basin, faucet), at the same places in both kitchens."""
    counter = new_object("CounterTop", 1.0, 0.0, 0.31, size=(2.0, 0.92, 0.62))
    micro = new_object("Microwave", 0.5, 0.92, 0.25, support=counter.object_id)
    fridge = new_object("Fridge", 3.5, 0.0, 0.4)
    sink = new_object("Sink", 2.5, 0.0, 0.31, size=(0.75, 0.92, 0.62))
    basin = new_object("SinkBasin", 2.5, 0.76, 0.35, size=(0.5, 0.16, 0.4), support=sink.object_id,
                       object_id=sink.object_id + "|SinkBasin")
    faucet = new_object("Faucet", 2.5, 0.92, 0.08, support=sink.object_id)
    return counter, micro, fridge, sink, basin, faucet


def make_kitchen_scene() -> Scene:
    """The fixtures, a window, an apple, a knife and a dirty mug on the counter, an egg in the
    fridge; the agent starts facing the counter."""
    counter, micro, fridge, sink, basin, faucet = _make_kitchen_fixtures()
    window = new_object("Window", 2.0, 1.2, 3.99, size=(1.0, 0.9, 0.02), facing=180)
    t = counter.object_id
    objs = [counter, micro, fridge, sink, basin, faucet, window,
            new_object("Apple", 1.2, 0.92, 0.3, parent=t), new_object("Knife", 1.5, 0.92, 0.3, parent=t),
            new_object("Mug", 1.75, 0.92, 0.35, parent=t, is_dirty=True),
            new_object("Egg", 3.5, 0.98, 0.4, parent=fridge.object_id)]
    return build_scene(objs, width=4.5, depth=4.0, scene_num=1, start=AgentPose(1.5, 1.25, 180, 30))


def make_kitchen_world() -> World:
    """The fixtures, a second counter and a dining table with two apples, a knife, two mugs, a
    bowl and a potato on it."""
    counter, micro, fridge, sink, basin, faucet = _make_kitchen_fixtures()
    counter2 = new_object("CounterTop", 4.19, 0.0, 2.0, size=(0.62, 0.92, 1.5))
    table = new_object("DiningTable", 2.0, 0.0, 2.5)
    t = table.object_id
    objs = [counter, counter2, micro, fridge, sink, basin, faucet, table,
            new_object("Apple", 1.7, 0.76, 2.4, parent=t), new_object("Apple", 1.9, 0.76, 2.7, parent=t),
            new_object("Knife", 2.3, 0.76, 2.3, parent=t), new_object("Mug", 2.1, 0.76, 2.3, parent=t),
            new_object("Mug", 2.5, 0.76, 2.6, parent=t), new_object("Bowl", 1.6, 0.76, 2.75, parent=t),
            new_object("Potato", 2.4, 0.76, 2.75, parent=t)]
    return World(build_scene(objs, width=4.5, depth=4.0, scene_num=1))


def the(w: World, cls: str) -> str:
    """The objectId of the (first) object of class `cls` in `w`."""
    return next(k for k, o in w.objects.items() if o.object_type == cls)
