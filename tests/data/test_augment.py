"""Each augmentation operation does what it says on a known image; the policy is deterministic."""

import itertools

import numpy as np
import pytest

from moca_jax.data import augment as A


def _make_ramp(h=16, w=16):
    """A known image: distinct values per pixel and channel."""
    y, x = np.mgrid[:h, :w]
    return np.stack([(x * 16) % 256, (y * 16) % 256, (x + y * w) % 256], -1).astype(np.uint8)


def test_invert_posterize_solarize():
    img = _make_ramp()
    assert np.array_equal(A.invert(img), 255 - img)
    for bits in (1, 4, 7, 8):
        out = A.posterize(img, bits)
        assert np.array_equal(out, (img >> (8 - bits)) << (8 - bits))
        assert len(np.unique(out)) <= 2 ** bits
    out = A.solarize(img, 128)
    assert np.array_equal(out[img < 128], img[img < 128])
    assert np.array_equal(out[img >= 128], 255 - img[img >= 128])
    assert np.array_equal(A.solarize(img, 256), img)  # magnitude index 0 is the identity
    with pytest.raises(ValueError, match="posterize"):
        A.posterize(img, 0)


def test_autocontrast_and_equalize():
    img = (_make_ramp() // 4 + 40).astype(np.uint8)  # values in [40, 103]
    out = A.autocontrast(img)
    for c in range(3):
        assert out[..., c].min() == 0 and out[..., c].max() == 255
    # the order of values is kept
    assert np.all(np.diff(out[0, :, 0].astype(int)) >= 0)

    rng = np.random.default_rng(0)
    skewed = np.clip(rng.normal(60, 10, (64, 64, 3)), 0, 255).astype(np.uint8)
    eq = A.equalize(skewed)
    hist = np.histogram(eq[..., 0], bins=8, range=(0, 256))[0]
    orig_hist = np.histogram(skewed[..., 0], bins=8, range=(0, 256))[0]
    # flattened: the mass spreads over the whole range, close to uniform
    assert (hist > 0).sum() == 8 and (orig_hist > 0).sum() <= 3
    assert hist.max() < 2.0 * hist.mean()
    flat = np.full((8, 8, 3), 77, np.uint8)
    assert np.array_equal(A.equalize(flat), flat)  # one level: unchanged, as PIL


def test_enhance_operations():
    img = _make_ramp()
    grey = A.color(img, 0.0)
    assert np.array_equal(grey[..., 0], grey[..., 1]) and np.array_equal(grey[..., 1], grey[..., 2])
    assert np.array_equal(A.color(img, 1.0), img)
    flat = A.contrast(img, 0.0)
    assert len(np.unique(flat)) == 1
    assert np.array_equal(A.contrast(img, 1.0), img)
    assert np.all(A.brightness(img, 0.0) == 0)
    assert np.array_equal(A.brightness(img, 0.5), (img.astype(np.float32) * 0.5).astype(np.uint8))
    assert np.array_equal(A.sharpness(img, 1.0), img)
    dot = np.zeros((9, 9, 3), np.uint8)
    dot[4, 4] = 130
    blurred = A.sharpness(dot, 0.0)
    assert blurred[4, 4, 0] == 50 and blurred[4, 5, 0] == 10  # SMOOTH kernel 5/13 and 1/13


def test_geometric_operations():
    img = _make_ramp()
    assert np.array_equal(A.rotate(img, 90), np.rot90(img, 1))  # counter-clockwise
    assert np.array_equal(A.rotate(img, 0), img)
    t = A.translate_x(img, 3)
    assert np.array_equal(t[:, :-3], img[:, 3:]) and np.all(t[:, -3:] == 128)
    t = A.translate_y(img, -2)
    assert np.array_equal(t[2:], img[:-2]) and np.all(t[:2] == 128)
    s = A.shear_x(img, 0.5)
    assert np.array_equal(s[0], img[0])  # row 0 does not move
    assert np.array_equal(s[4, :-2], img[4, 2:])  # row y moves by 0.5 * y
    assert np.all(s[4, -2:] == 128)
    s = A.shear_y(img, 0.5)
    assert np.array_equal(s[:, 0], img[:, 0]) and np.array_equal(s[:-2, 4], img[2:, 4])


def test_color_swap_permutes_channels_and_covers_all_perms():
    img = _make_ramp()
    seen = set()
    for i in range(60):
        out = A.color_swap(img, np.random.default_rng(i))
        perm = tuple(next(c for c in range(3) if np.array_equal(out[..., k], img[..., c])) for k in range(3))
        seen.add(perm)
    assert seen == set(itertools.permutations(range(3)))  # identity included



def test_channel_orders_are_the_swaps_of_augment_frames():
    """What an encoder of per-channel sums reads instead of the frames: frame i of a colour-swap
    variant is the original's channels in the order `channel_orders` gives."""
    frames = np.random.default_rng(2).integers(0, 256, (40, 8, 8, 3), dtype=np.uint8)
    for v in ("colorswap1", "colorswap3"):
        orders = A.channel_orders(40, v, seed=5, trajectory="t/0")
        swapped = A.augment_frames(frames, v, seed=5, trajectory="t/0")
        assert orders.shape == (40, 3)
        assert all(np.array_equal(swapped[i], frames[i][..., orders[i]]) for i in range(40))
        assert len({tuple(o) for o in orders}) == 6
        assert np.array_equal(A.channel_orders(10, v, seed=5, trajectory="t/0", start=30), orders[30:])
    assert np.array_equal(A.channel_orders(4, "orig", seed=5, trajectory="t/0"), np.tile(np.arange(3), (4, 1)))
    assert A.channel_orders(4, "autoaug1", seed=5, trajectory="t/0") is None
    with pytest.raises(ValueError, match="feature variant"):
        A.channel_orders(4, "flip1", seed=5, trajectory="t/0")

def test_policy_is_deterministic_and_varies_per_frame():
    rng = np.random.default_rng(1)
    frames = rng.integers(0, 256, (6, 24, 24, 3), dtype=np.uint8)
    a = A.augment_frames(frames, "autoaug1", seed=3, trajectory="t/0")
    b = A.augment_frames(frames, "autoaug1", seed=3, trajectory="t/0")
    c = A.augment_frames(frames, "autoaug2", seed=3, trajectory="t/0")
    assert a.dtype == np.uint8 and a.shape == frames.shape
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    # frame i does not depend on which other frames are in the call (resumable in chunks)
    tail = A.augment_frames(frames[3:], "autoaug1", seed=3, trajectory="t/0", start=3)
    assert np.array_equal(tail, a[3:])
    assert A.augment_frames(frames, "orig", seed=3, trajectory="t/0") is frames


def test_every_subpolicy_runs_and_keeps_shape():
    img = _make_ramp(20, 28)
    for i in range(len(A.IMAGENET_POLICY)):
        out = A.apply_subpolicy(img, i, np.random.default_rng(i))
        assert out.shape == img.shape and out.dtype == np.uint8
    assert set(op for sp in A.IMAGENET_POLICY for op, _, _ in sp) <= set(A.OPERATIONS)


def test_variant_names_are_checked():
    for ok in ("orig", "colorswap1", "autoaug12"):
        assert A.check_variant(ok) == ok
    for bad in ("colorswap", "autoaug0", "flip1", ""):
        with pytest.raises(ValueError, match="feature variant"):
            A.check_variant(bad)


def test_matches_pillow_where_installed():
    """The operations are PIL's (ImageOps/ImageEnhance/transform), bit for bit; runs where Pillow is."""
    Image = pytest.importorskip("PIL.Image")
    from PIL import ImageEnhance, ImageOps  # optional: only once importorskip found Pillow

    img = (np.random.default_rng(0).integers(0, 256, (40, 52, 3)) // 2 + 40).astype(np.uint8)
    P = Image.fromarray(img)
    same = lambda mine, pil: np.testing.assert_array_equal(mine, np.asarray(pil))  # noqa: E731
    same(A.equalize(img), ImageOps.equalize(P))
    same(A.autocontrast(img), ImageOps.autocontrast(P))
    same(A.posterize(img, 3), ImageOps.posterize(P, 3))
    same(A.solarize(img, 100), ImageOps.solarize(P, 100))
    for f in (0.1, 0.5, 1.7):
        same(A.color(img, f), ImageEnhance.Color(P).enhance(f))
        same(A.contrast(img, f), ImageEnhance.Contrast(P).enhance(f))
        same(A.brightness(img, f), ImageEnhance.Brightness(P).enhance(f))
        same(A.sharpness(img, f), ImageEnhance.Sharpness(P).enhance(f))
    grey = (128, 128, 128)
    same(A.shear_x(img, -0.27), P.transform(P.size, Image.AFFINE, (1, -0.27, 0, 0, 1, 0), fillcolor=grey))
    same(A.shear_y(img, 0.25), P.transform(P.size, Image.AFFINE, (1, 0, 0, 0.25, 1, 0), fillcolor=grey))
    same(A.translate_x(img, 7.3), P.transform(P.size, Image.AFFINE, (1, 0, 7.3, 0, 1, 0), fillcolor=grey))
