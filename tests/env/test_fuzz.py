"""Thousands of actions across many scenes, nothing raises and the world's invariants hold
after every step: random actions with random masks, then guided ones (teleport to a pose that
sees an object, act on it with its true mask), slicing inside capacity-limited containers."""

from __future__ import annotations

import numpy as np

from moca_jax import alfred_spec
from moca_jax.env import Env, Task, generate_scene, goal_conditions_met
from moca_jax.env import objects as cat

SCENES = (1, 10, 17, 28, 203, 219, 226, 302, 308, 321, 404, 424)
STEPS = 220
S = 80


def _random_mask(rng, obs, world):
    r = rng.random()
    if r < 0.55 and obs.objects:
        near = [i for i, (oid, _) in obs.objects.items() if oid in world.visible_ids]
        pool = near if near and rng.random() < 0.8 else list(obs.objects)
        m = obs.instances == pool[rng.integers(len(pool))]
        if rng.random() < 0.3:  # a sloppy mask: its box, like a Mask R-CNN soft mask
            ys, xs = np.nonzero(m)
            m = np.zeros_like(m)
            m[ys.min():ys.max() + 1, xs.min():xs.max() + 1] = True
        return m
    if r < 0.75:
        m = np.zeros((S, S), bool)
        y, x = rng.integers(0, S, 2)
        m[y:y + rng.integers(1, S), x:x + rng.integers(1, S)] = True
        return m
    if r < 0.9:
        return rng.random((S, S)) < rng.random() * 0.2
    if r < 0.95:
        return np.zeros((S, S), bool)
    return rng.random((S // 2, S)) < 0.5  # wrong shape


def _plausible_action(world, oid, rng):
    o = world.objects[oid]
    c = o.cls
    options = []
    if c.pickupable and world.held is None:
        options.append("PickupObject")
    if c.receptacle and world.held is not None:
        options.append("PutObject")
    if c.openable:
        options.append("CloseObject" if o.is_open else "OpenObject")
    if c.toggleable:
        options.append("ToggleObjectOff" if o.is_toggled else "ToggleObjectOn")
    if c.sliceable:
        options.append("SliceObject")
    return options[rng.integers(len(options))] if options else "PickupObject"


def _scripted_slice(env):
    """Yield (action, target) to pick up a knife and slice something, teleporting between."""
    w = env.world
    knives = [k for k, o in w.objects.items() if o.object_type in ("Knife", "ButterKnife") and not w.is_hidden(k)]
    food = [k for k, o in w.objects.items() if o.cls.sliceable and not w.is_hidden(k)]
    for knife in knives:
        poses = env.interaction_poses(knife, max_renders=6)
        if not poses:
            continue
        env.teleport(poses[0])
        yield "PickupObject", knife
        if w.held != knife:
            return
        for f in food:
            poses = env.interaction_poses(f, max_renders=6)
            if poses:
                env.teleport(poses[0])
                yield "SliceObject", f
                return
        return


def _check_invariants(world, obs, before_ids):
    objs = world.objects
    ids = set(objs)
    # nothing lost or duplicated: only slicing replaces an object by its pieces
    removed, added = before_ids - ids, ids - before_ids
    assert all(world.sliced_from.get(a) in removed for a in added), (removed, added)
    for r in removed:
        assert any(world.sliced_from.get(a) == r for a in ids), r
    assert len(world.instance_of) == len(set(world.instance_of.values()))
    # at most one held object, outside every receptacle; parents exist, no cycles
    if world.held is not None:
        assert world.held in objs and objs[world.held].cls.pickupable and objs[world.held].parent is None
    for k, o in objs.items():
        if o.parent is not None:
            assert o.parent in objs and objs[o.parent].cls.receptacle, (k, o.parent)
            assert len(world.parent_receptacles(k)) < 10
        x, y, z = o.position
        assert -0.1 <= x <= world.scene.width + 0.1 and -0.1 <= z <= world.scene.depth + 0.1
        # no receptacle holds more than its capacity (the rule PutObject and the sampler use)
        assert o.cls.room(len(world.contents(k))) >= 0, (k, world.contents(k))
    # contents of closed containers are never in the frame; every id in the frame is known
    shown = {oid for oid, _ in obs.objects.values()}
    assert not any(world.is_hidden(k) for k in shown)
    assert set(np.unique(obs.instances)) - {0} == set(obs.objects)
    assert world.visible_ids <= shown


def test_random_actions_keep_the_invariants():
    rng = np.random.default_rng(1234)
    env = Env(S)
    n_success = {a: 0 for a in alfred_spec.LOW_ACTIONS}
    for num in SCENES:
        scene = generate_scene(num, int(rng.integers(1000)))
        obs = env.reset_scene(scene)
        kinds = sorted({o.object_type for o in scene.objects if o.cls.pickupable})
        receps = sorted({o.object_type for o in scene.objects if o.cls.receptacle})
        tasks = [Task(tt, kinds[rng.integers(len(kinds))], receps[rng.integers(len(receps))], "Bowl", "DeskLamp",
                      bool(rng.random() < 0.3)) for tt in alfred_spec.TASK_TYPES]
        for step in range(STEPS):
            world = env.world
            if step == STEPS // 2 and world.held is None:
                # once per scene a scripted knife -> slice episode, so slicing is always exercised
                for a, oid in _scripted_slice(env):
                    before_ids = set(world.objects)
                    obs, info = env.step(a, env.observation().mask_of(oid))
                    if info.success:
                        n_success[a] += 1
                    _check_invariants(world, obs, before_ids)
            before_ids = set(world.objects)
            before = obs
            if rng.random() < 0.05:  # jump next to a random object so that interactions happen
                pool = [k for k, o in world.objects.items() if o.cls.interactable and not world.is_hidden(k)
                        and not world.is_held(k)]
                holding = world.objects[world.held].object_type if world.held else None
                # now and then go for a knife, or with a knife for something to slice
                want = [k for k in pool if (world.objects[k].object_type in ("Knife", "ButterKnife")
                                            if holding is None else
                                            holding in ("Knife", "ButterKnife") and world.objects[k].cls.sliceable)]
                if want and rng.random() < 0.5:
                    pool = want
                poses = env.interaction_poses(pool[rng.integers(len(pool))], max_renders=4)
                if poses:
                    obs = env.teleport(poses[0])
                    before = obs
            r = rng.random()
            near = sorted(k for k in world.visible_ids if k != world.held)
            if r < 0.4:
                a = alfred_spec.NAV_ACTIONS[rng.integers(5)]
            elif r < 0.7 or not near:
                a = alfred_spec.INTERACT_ACTIONS[rng.integers(7)]
            else:  # an action that suits a visible object, with its exact mask
                oid = near[rng.integers(len(near))]
                a = _plausible_action(world, oid, rng)
            mask = None
            if alfred_spec.has_interaction(a):
                mask = obs.mask_of(oid) if r >= 0.7 and near else _random_mask(rng, obs, world)
            if rng.random() < 0.01:
                a = "<<seg>>"
            obs, info = env.step(a, mask)
            assert isinstance(info.error, str) and info.success == (info.error == "")
            if info.success:
                n_success[a] += 1
            else:  # a failed action changes nothing: the next frame is pixel-identical
                assert np.array_equal(obs.rgb, before.rgb)
            _check_invariants(world, obs, before_ids)
            for t in tasks:
                s, ts = goal_conditions_met(world, t)
                assert 0 <= s <= ts
    # the fuzz reached the interesting states, not only failures
    for a in ("PickupObject", "PutObject", "OpenObject", "CloseObject", "MoveAhead_25", "ToggleObjectOn"):
        assert n_success[a] > 0, (a, n_success)
    assert n_success["SliceObject"] > 0
    assert sum(n_success.values()) > len(SCENES) * STEPS * 0.3


GUIDED_SCENES = (1, 5, 10, 17, 22, 28, 219, 424)  # kitchens (slicing), seen and unseen, and others
GUIDED_STEPS = 15


def _guided_step(env, action, oid):
    """Teleport to the best pose that sees `oid`, act on it with its true mask, check the
    invariants: the StepInfo, or None when no pose sees it."""
    w = env.world
    poses = env.interaction_poses(oid, max_renders=4)
    if not poses:
        return None
    before_ids = set(w.objects)
    obs = env.teleport(poses[0])
    obs, info = env.step(action, obs.mask_of(oid))
    assert isinstance(info.error, str) and info.success == (info.error == "")
    _check_invariants(w, obs, before_ids)
    return info


def _slice_in_a_container(env, rng):
    """Slice something sliceable inside a capacity-limited container (Pan, Bowl, Plate, Pot,
    Microwave), putting it into an empty one first if it is in none: how many pieces the
    container kept and how many went next to it, or None when the poses did not allow it."""
    w = env.world
    free = [k for k, o in w.objects.items() if not w.is_hidden(k) and not w.is_held(k)]
    knives = [k for k in free if w.objects[k].object_type in cat.KNIVES]
    pairs = [(f, b) for b in free if w.objects[b].cls.capacity for f in free if w.objects[f].cls.sliceable
             and (w.objects[f].parent == b or not w.contents(b)
                  and cat.can_hold(w.objects[b].object_type, w.objects[f].object_type))]

    def done(action, oid):
        info = _guided_step(env, action, oid)
        return info is not None and info.success

    for n in rng.permutation(len(pairs))[:3]:
        f, box = pairs[n]
        if not (env.interaction_poses(f, max_renders=4) and env.interaction_poses(box, max_renders=4)):
            continue  # no pose sees one of them: try another pair
        steps = [("OpenObject", box)] if w.objects[box].cls.openable and not w.objects[box].is_open else []
        if w.objects[f].parent != box:
            steps += [("PickupObject", f), ("PutObject", box)]
        if not (all(done(a, oid) for a, oid in steps) and any(done("PickupObject", k) for k in knives[:3])
                and done("SliceObject", f)):
            return None
        pieces = [k for k in w.objects if w.sliced_from.get(k) == f]
        inside = sum(w.objects[k].parent == box for k in pieces)
        return inside, len(pieces) - inside
    return None


def test_guided_actions_with_true_masks_keep_the_invariants():
    rng = np.random.default_rng(77)
    env = Env(S)
    n_success = {a: 0 for a in alfred_spec.INTERACT_ACTIONS}
    sliced_in = []
    for num in GUIDED_SCENES:
        env.reset_scene(generate_scene(num, int(rng.integers(1000))))
        w = env.world
        if w.scene.room_kind == "kitchen":
            sliced_in.append(_slice_in_a_container(env, rng))
        for _ in range(GUIDED_STEPS):
            pool = [k for k, o in w.objects.items() if o.cls.interactable and not w.is_hidden(k)
                    and not w.is_held(k)]
            if w.held is not None and rng.random() < 0.6:  # somewhere the held object can go, or a slice
                held = w.objects[w.held].object_type
                pool = [k for k in pool if cat.can_hold(w.objects[k].object_type, held)
                        or (held in cat.KNIVES and w.objects[k].cls.sliceable)] or pool
            oid = pool[rng.integers(len(pool))]
            action = _plausible_action(w, oid, rng)
            info = _guided_step(env, action, oid)
            if info is not None and info.success:
                n_success[action] += 1
    # the guided half reaches what random masks rarely do
    for a in ("PickupObject", "PutObject", "OpenObject", "CloseObject", "ToggleObjectOn"):
        assert n_success[a] > 0, (a, n_success)
    done = [s for s in sliced_in if s is not None]
    assert len(done) >= 3 and sum(beside > 0 for _, beside in done) >= 2, sliced_in  # pieces that did not fit
