"""perception.mode='semantic': per-cell class occupancy + mean colour, equal to a grid worked
out by hand; the same features from frames in extraction and from observations when acting."""

from __future__ import annotations

import numpy as np
import pytest

from moca_jax.alfred_spec import CLASS_TO_ID
from moca_jax.config import Config, config_hash
from moca_jax.env import Env
from moca_jax.env.scene import AgentPose, build_scene, new_object
from moca_jax.perception.encoder import config_encoder
from moca_jax.perception.frames import Frame, class_map
from moca_jax.perception.semantic import DEPTH_RANGE, N_CLASSES, SemanticEncoder, semantic_grid


def _make_hand_frame() -> Frame:
    """A 6x6 frame, cut 2x2 into 3x3 cells. Top-left cell: an Apple on 4 of its 9 pixels (a
    2x2 square); top-right: one Mug pixel; bottom-left: a Fridge on all 9; bottom-right: empty.
    The RGB is 90 on the Apple, 180 on the Fridge, 0 elsewhere (all three channels)."""
    inst = np.zeros((6, 6), np.int32)
    inst[0:2, 0:2] = 1
    inst[0, 5] = 2
    inst[3:6, 0:3] = 3
    rgb = np.zeros((6, 6, 3), np.uint8)
    rgb[inst == 1] = 90
    rgb[inst == 3] = 180
    objects = {1: ("Apple|1|0|0", "Apple"), 2: ("Mug|2|0|0", "Mug"), 3: ("Fridge|3|0|0", "Fridge")}
    return Frame(rgb, inst, objects)


def test_grid_equals_the_hand_computation():
    f = _make_hand_frame()
    s = 20.0
    got = semantic_grid(f.rgb, f.instances, f.objects, grid=2, scale=s)
    assert got.shape == (2, 2, N_CLASSES + 3) and got.dtype == np.float32
    want = np.zeros((2, 2, N_CLASSES + 3), np.float32)
    bg, apple, mug, fridge = 0, CLASS_TO_ID["Apple"], CLASS_TO_ID["Mug"], CLASS_TO_ID["Fridge"]
    want[0, 0, apple], want[0, 0, bg] = s * np.sqrt(4 / 9), s * np.sqrt(5 / 9)
    want[0, 1, mug], want[0, 1, bg] = s * np.sqrt(1 / 9), s * np.sqrt(8 / 9)
    want[1, 0, fridge] = s
    want[1, 1, bg] = s
    want[0, 0, -3:] = s * (4 * 90 / 9) / 255  # mean colour of the cell, each channel
    want[1, 0, -3:] = s * 180 / 255
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6)


def test_depth_channels_equal_the_hand_computation():
    """The hand frame with a depth map: 1 m on the Apple, 2 m on the Mug pixel, 4 m on the
    Fridge, 8 m (beyond DEPTH_RANGE, read as 5) elsewhere."""
    f = _make_hand_frame()
    depth = np.full((6, 6), 8.0, np.float32)
    depth[f.instances == 1], depth[f.instances == 2], depth[f.instances == 3] = 1.0, 2.0, 4.0
    s, R = 20.0, DEPTH_RANGE
    got = semantic_grid(f.rgb, f.instances, f.objects, grid=2, scale=s, depth=depth)
    assert got.shape == (2, 2, N_CLASSES + 5)
    np.testing.assert_array_equal(got[..., :-2], semantic_grid(f.rgb, f.instances, f.objects, 2, s))
    mean = np.array([[(4 * 1 + 5 * R) / 9, (2 + 8 * R) / 9], [4.0, R]]) / R
    nearest = np.array([[1.0, 2.0], [4.0, R]]) / R  # an object's nearest pixel; none: R
    np.testing.assert_allclose(got[..., -2], s * mean, rtol=1e-6)
    np.testing.assert_allclose(got[..., -1], s * nearest, rtol=1e-6)
    enc = SemanticEncoder(2, s, 6, depth=True)
    assert enc.feature_shape == (2, 2, N_CLASSES + 5) and enc.meta != SemanticEncoder(2, s, 6).meta
    np.testing.assert_array_equal(enc.encode([Frame(f.rgb, f.instances, f.objects, depth)])[0], got)
    with pytest.raises(ValueError, match="rendered depth"):
        enc.encode([f])  # a frame without depth
    with pytest.raises(ValueError, match="differ in size"):
        semantic_grid(f.rgb, f.instances, f.objects, 2, s, depth=depth[:5])


def test_uneven_cells_and_errors():
    # 7 pixels into 2 cells: rows 0-2 and 3-6 (edges 0, 3, 7), so each pixel counts once.
    inst = np.zeros((7, 7), np.int32)
    inst[3:, 3:] = 1
    g = semantic_grid(np.zeros((7, 7, 3), np.uint8), inst, {1: ("Apple|1|0|0", "Apple")}, 2, 1.0)
    assert g[1, 1, CLASS_TO_ID["Apple"]] == pytest.approx(1.0) and g[0, 0, 0] == pytest.approx(1.0)
    assert np.allclose((g[..., :N_CLASSES] ** 2).sum(-1), 1.0)  # the fractions of a cell sum to 1
    with pytest.raises(ValueError, match="cannot be cut"):
        semantic_grid(np.zeros((3, 3, 3), np.uint8), np.zeros((3, 3), np.int32), {}, 7, 1.0)
    with pytest.raises(TypeError, match="instance frames"):
        SemanticEncoder(2, 1.0, 6).encode(np.zeros((1, 6, 6, 3), np.uint8))


def test_simulator_observation_features():
    """On a hand-built scene: the encoder reads an env Observation, and a class that fills part
    of the view shows up in exactly the cells its pixels are in."""
    counter = new_object("CounterTop", 1.0, 0.0, 0.31, size=(2.0, 0.92, 0.62))
    apple = new_object("Apple", 1.2, 0.92, 0.3, parent=counter.object_id)
    scene = build_scene([counter, apple], width=3.0, depth=3.0, scene_num=1, start=AgentPose(1.0, 1.25, 180, 30))
    env = Env(84)
    obs = env.reset_scene(scene)
    enc = SemanticEncoder(7, 20.0, 84)
    (feats,) = enc.encode([obs])
    classes = class_map(np.asarray(obs.instances), obs.objects)
    cid = CLASS_TO_ID["CounterTop"]
    assert (classes == cid).any()
    for r in range(7):
        for c in range(7):
            in_cell = (classes[r * 12:(r + 1) * 12, c * 12:(c + 1) * 12] == cid).mean()
            assert feats[r, c, cid] == pytest.approx(20.0 * np.sqrt(in_cell), abs=1e-4)
    # extraction hands over Frames, acting hands over Observations: the same features
    frame = Frame(np.asarray(obs.rgb), np.asarray(obs.instances), dict(obs.objects))
    np.testing.assert_array_equal(enc.encode([frame])[0], feats)


def test_depth_features_from_replay_equal_those_when_acting():
    """Extraction re-renders a trajectory (replay with depth); the agent encodes the Env's
    observations: with perception.semantic_depth both give the same features, frame by frame."""
    from moca_jax.alfred_spec import has_interaction
    from moca_jax.env import expert_trajectory
    from moca_jax.perception.frames import replay

    size = 64
    traj = expert_trajectory("train", 0, 0, frame_size=size)
    enc = SemanticEncoder(4, 20.0, size, depth=True)
    frames = replay(traj, size, depth=True)
    env = Env(size, depth=True)
    live = [env.reset(traj)]
    for low in traj["plan"]["low_actions"][:8]:  # the walk up to the first interaction
        action = low["discrete_action"]["action"]
        if has_interaction(action):
            break
        live.append(env.step(action)[0])
    assert len(live) > 2
    np.testing.assert_array_equal(enc.encode(live), enc.encode(frames[:len(live)]))
    with pytest.raises(ValueError, match="rendered depth"):
        enc.encode(replay(traj, size)[:1])


def test_config_switch():
    cfg = Config().replace("perception.mode=semantic", "perception.semantic_grid=5", "env.frame_size=100")
    enc = config_encoder(cfg)
    assert isinstance(enc, SemanticEncoder) and enc.feature_shape == (5, 5, N_CLASSES + 3)
    assert enc.image_size == 100  # frames are used as rendered, no resize
    # the new keys at their defaults leave earlier configs' cache keys as they were
    base = Config()
    assert config_hash(base) == config_hash(base.replace("perception.mode=resnet"))
    assert config_hash(base) != config_hash(base.replace("perception.mode=semantic"))
    assert config_hash(base) == config_hash(base.replace("perception.semantic_depth=false"))


def test_depth_switch():
    from moca_jax.config import ConfigError, validate
    from moca_jax.evaluation.runner import env_kwargs

    cfg = Config().replace("perception.mode=semantic", "perception.semantic_grid=5", "env.frame_size=100",
                           "perception.semantic_depth=true")
    validate(cfg)
    enc = config_encoder(cfg)
    assert enc.needs_depth and enc.feature_shape == (5, 5, N_CLASSES + 5)
    assert env_kwargs(cfg, "unused") == {"depth": True}  # evaluation's envs render depth
    assert env_kwargs(cfg.replace("perception.semantic_depth=false"), "unused") == {}
    with pytest.raises(ConfigError, match="semantic_depth"):
        validate(cfg.replace("perception.mode=resnet"))


def _reference_grid(rgb, instances, objects, grid, scale, depth=None):
    """`semantic_grid` as first written (a per-pixel class map, float64 sums): the fast one must
    give the same bits."""
    from moca_jax.perception.semantic import cell_edges

    H, W = instances.shape
    rows = np.searchsorted(cell_edges(H, grid), np.arange(H), side="right") - 1
    cols = np.searchsorted(cell_edges(W, grid), np.arange(W), side="right") - 1
    cell = ((rows[:, None] * grid + cols[None, :]) * N_CLASSES).ravel()
    classes = class_map(instances, objects)
    counts = np.bincount(cell + classes.ravel(), minlength=grid * grid * N_CLASSES)
    counts = counts.reshape(grid, grid, N_CLASSES).astype(np.float64)
    pixels = counts.sum(-1, keepdims=True)

    def reduce(ufunc, a):
        return ufunc.reduceat(ufunc.reduceat(a, cell_edges(H, grid)[:-1], axis=0), cell_edges(W, grid)[:-1], axis=1)

    parts = [np.sqrt(counts / pixels), reduce(np.add, rgb.astype(np.float64)) / pixels / 255.0]
    if depth is not None:
        d = np.minimum(np.asarray(depth, np.float64), DEPTH_RANGE) / DEPTH_RANGE
        parts.append(reduce(np.add, d)[..., None] / pixels)
        parts.append(reduce(np.minimum, np.where(classes > 0, d, 1.0))[..., None])
    return (np.concatenate(parts, -1) * scale).astype(np.float32)


def _random_frames(n, size, seed=0, depth=True):
    """Frames with ids that `objects` does not name (background), objects out of view, and depth."""
    from moca_jax.perception.frames import synthetic_frames

    rng = np.random.default_rng(seed)
    out = []
    for f in synthetic_frames(n, size, seed=seed):
        inst = f.instances.copy()
        inst[rng.random(inst.shape) < 0.01] = 97  # an id with no object
        objects = {**f.objects, 200: ("Apple|200|0|0", "Apple")}  # an object not in view
        d = rng.uniform(0.2, 7.0, inst.shape).astype(np.float32) if depth else None
        out.append(Frame(f.rgb, inst, objects, d))
    return out


@pytest.mark.parametrize("size,grid", [(64, 7), (61, 5), (300, 7)])
def test_grid_is_bit_identical_to_the_definition(size, grid):
    for f in _random_frames(3, size, seed=size):
        np.testing.assert_array_equal(semantic_grid(f.rgb, f.instances, f.objects, grid, 20.0),
                                      _reference_grid(f.rgb, f.instances, f.objects, grid, 20.0))
        np.testing.assert_array_equal(semantic_grid(f.rgb, f.instances, f.objects, grid, 20.0, f.depth),
                                      _reference_grid(f.rgb, f.instances, f.objects, grid, 20.0, f.depth))
        rgb = f.rgb.astype(np.float32) / 3  # not uint8: summed as floats, as ever
        np.testing.assert_array_equal(semantic_grid(rgb, f.instances, f.objects, grid, 20.0),
                                      _reference_grid(rgb, f.instances, f.objects, grid, 20.0))


@pytest.mark.parametrize("depth", [False, True])
def test_encode_variants_equal_each_variant_s_frames_encoded(depth):
    """Feature extraction's path (`encode_variants`: the colour swaps from the original's colour
    channels, the rest shared) gives the bits of encoding each variant's augmented frames."""
    from moca_jax.data.augment import augment_frames

    frames = _random_frames(9, 48, seed=4, depth=depth)
    enc = SemanticEncoder(4, 20.0, 48, depth=depth)
    variants = ("orig", "colorswap1", "colorswap2", "autoaug1", "autoaug2")
    got = enc.encode_variants(frames, variants, seed=3, trajectory="t/trial_0")
    assert list(got) == list(variants)
    rgb = np.stack([f.rgb for f in frames])
    for v in variants:
        aug = augment_frames(rgb, v, seed=3, trajectory="t/trial_0")
        want = enc.encode([Frame(c, f.instances, f.objects, f.depth) for c, f in zip(aug, frames)])
        plain = np.stack([_reference_grid(c, f.instances, f.objects, 4, 20.0, f.depth) for c, f in zip(aug, frames)])
        assert got[v].dtype == np.float32
        np.testing.assert_array_equal(got[v], want)
        np.testing.assert_array_equal(got[v], plain)
    assert not np.array_equal(got["orig"], got["colorswap1"])  # really augmented
    empty = enc.encode_variants([], variants, seed=3, trajectory="t")
    assert all(e.shape == (0, *enc.feature_shape) for e in empty.values())
