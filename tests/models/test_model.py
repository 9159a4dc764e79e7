"""MOCA model behaviour: shapes, padding, causality, step-by-step decoding, dynamic filters."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from moca_jax.config import load_config
from moca_jax.models import build_model
from moca_jax.models.dynamic_filters import DynamicFilters, per_sample_conv, pointwise_filters
from moca_jax.models.encoders import LanguageEncoder
from moca_jax.models.fake_batch import random_batch
from moca_jax.models.layers import dropout_multipliers
from moca_jax.training.losses import compute_losses
from moca_jax.training.step import init_params
from tests.conftest import CONFIGS

VOCAB, HW, C = 40, 3, 8
B, T, LG, LI = 3, 7, 4, 6


def _make_cfg(*overrides):
    return load_config(CONFIGS / "tiny.py", list(overrides))


def _make_batch(seed=0, **kw):
    args = dict(B=B, T=T, Lg=LG, Li=LI, vocab_size=VOCAB, hw=HW, C=C, lengths=[T, T - 2, 3],
                goal_len=[LG, 2, 3], instr_len=[LI, 3, 5])
    args.update(kw)
    return random_batch(seed, **args)


def _pad_time(batch, extra):
    """The same batch with `extra` more padded steps."""
    out = dict(batch)
    for k in ("frames", "actions", "interact", "classes", "subgoal", "progress"):
        v = batch[k]
        out[k] = np.concatenate([v, np.zeros((v.shape[0], extra) + v.shape[2:], v.dtype)], axis=1)
    return out


def _pad_language(batch, extra):
    out = dict(batch)
    for k in ("goal", "instr", "goal_instr"):
        out[k] = np.pad(batch[k], ((0, 0), (0, extra)))
    return out


class Setup:
    def __init__(self, cfg):
        self.cfg = cfg
        self.model = build_model(cfg.model, VOCAB, train=False)
        self.params = init_params(self.model, _make_batch(), seed=0)
        self.apply = jax.jit(lambda p, b: self.model.apply({"params": p}, b))
        self.encode = jax.jit(lambda p, b: self.model.apply({"params": p}, b,
                                                            method=self.model.encode))
        self.decode_step = jax.jit(lambda p, e, c, f, a: self.model.apply(
            {"params": p}, e, c, f, a, method=self.model.decode_step))


@pytest.fixture(scope="module")
def faithful():
    return Setup(_make_cfg())


@pytest.fixture(scope="module")
def masked():
    return Setup(_make_cfg("model.mask_padding=true"))


def _real(out, batch):
    """Outputs at real steps only, as a list per sample."""
    return [{k: np.asarray(v[b, : batch["length"][b]]) for k, v in out.items()}
            for b in range(len(batch["length"]))]


def _assert_real_equal(out1, b1, out2, b2, atol=1e-5):
    for r1, r2 in zip(_real(out1, b1), _real(out2, b2)):
        for k in r1:
            np.testing.assert_allclose(r1[k], r2[k], atol=atol, rtol=1e-5, err_msg=k)


def test_shapes_jitted_and_eager(faithful):
    batch = _make_batch()
    jitted = faithful.apply(faithful.params, batch)
    eager = faithful.model.apply({"params": faithful.params}, batch)
    c = faithful.cfg.model
    assert jitted["action_logits"].shape == (B, T, c.n_actions)
    assert jitted["class_logits"].shape == (B, T, c.n_classes)
    assert jitted["subgoal"].shape == jitted["progress"].shape == (B, T)
    for k in jitted:
        assert eager[k].shape == jitted[k].shape
        np.testing.assert_allclose(eager[k], jitted[k], atol=1e-5, rtol=1e-5)


def test_buckets_change_neither_outputs_nor_loss(faithful, masked):
    """A batch padded past its longest rows (what `data.time_buckets` / `lang_buckets` do)
    gives the unpadded batch's outputs at real steps and its loss, faithful or masked: MOCA's
    softmaxes and loss denominator end at the batch's longest real sequence."""
    batch = _make_batch()
    bucketed = _pad_language(_pad_time(batch, 4), 5)
    for setup in (faithful, masked):
        o1, o2 = setup.apply(setup.params, batch), setup.apply(setup.params, bucketed)
        _assert_real_equal(o1, batch, o2, bucketed)
        l1, l2 = compute_losses(o1, batch, setup.cfg)[1], compute_losses(o2, bucketed, setup.cfg)[1]
        for k in l1:
            np.testing.assert_allclose(l2[k], l1[k], rtol=1e-5, err_msg=k)


def test_faithful_softmaxes_cover_shorter_rows_pads(faithful, masked):
    """Row 0 is the longest in every language input: no pad, so MOCA's softmaxes and masked
    ones agree there; the shorter rows' pads get weight in MOCA's."""
    batch = _make_batch()
    f, m = faithful.apply(faithful.params, batch), masked.apply(faithful.params, batch)
    np.testing.assert_allclose(f["action_logits"][0], m["action_logits"][0], atol=1e-5, rtol=1e-5)
    assert not np.allclose(f["action_logits"][1:], m["action_logits"][1:], atol=1e-6)


def test_bilstm_packed_semantics():
    """Encoder outputs at real tokens do not depend on the padding; they are 0 at pads; the
    backward direction starts at each sequence's own last token."""
    enc = LanguageEncoder(dhid=6)
    rng = np.random.default_rng(0)
    emb = jnp.asarray(rng.standard_normal((2, 5, 4)), jnp.float32)
    lengths = jnp.asarray([5, 3])
    variables = jax.jit(enc.init)(jax.random.key(0), emb, lengths)
    apply = jax.jit(lambda e, n: enc.apply(variables, e, n)[0])
    out = apply(emb, lengths)
    longer = jnp.concatenate([emb, jnp.asarray(rng.standard_normal((2, 4, 4)), jnp.float32)], 1)
    out2 = apply(longer, lengths)
    np.testing.assert_allclose(out2[:, :5], out, atol=1e-6)
    assert np.all(np.asarray(out2[1, 3:]) == 0.0) and np.all(np.asarray(out2[0, 5:]) == 0.0)
    # Sample 1 alone (length 3, no padding) gives the same outputs as inside the padded batch.
    alone = apply(emb[1:, :3], jnp.asarray([3]))
    np.testing.assert_allclose(alone[0], out[1, :3], atol=1e-6)


def test_padded_steps_get_zero_gradient(faithful):
    cfg = faithful.cfg
    model = faithful.model.clone(train=True)
    batch = _make_batch()

    def loss(frames):
        out = model.apply({"params": faithful.params}, {**batch, "frames": frames},
                          rngs={"dropout": jax.random.key(1)})
        return compute_losses(out, batch, cfg)[0]

    g = np.asarray(jax.jit(jax.grad(loss))(jnp.asarray(batch["frames"])))
    for b, n in enumerate(batch["length"]):
        assert np.all(g[b, n:] == 0.0), f"sample {b}: padded steps got gradient"
        assert np.any(g[b, :n] != 0.0)


def test_future_frames_do_not_change_past_outputs(faithful):
    batch = _make_batch()
    k = 3
    changed = dict(batch)
    changed["frames"] = batch["frames"].copy()
    changed["frames"][:, k:] = np.random.default_rng(5).random(changed["frames"][:, k:].shape)
    o1, o2 = faithful.apply(faithful.params, batch), faithful.apply(faithful.params, changed)
    for key in o1:
        np.testing.assert_allclose(o1[key][:, :k], o2[key][:, :k], atol=1e-6, err_msg=key)
    assert not np.allclose(o1["action_logits"][:, k:], o2["action_logits"][:, k:])


def test_step_by_step_decoding_equals_scan(faithful):
    params = faithful.params
    batch = _make_batch()
    scanned = faithful.apply(params, batch)
    enc = faithful.encode(params, batch)
    carry, prev = enc["carry"], jnp.full((B,), -1, jnp.int32)
    for t in range(T):
        carry, out = faithful.decode_step(params, enc, carry, jnp.asarray(batch["frames"][:, t]),
                                          prev)
        for k in out:
            np.testing.assert_allclose(out[k], scanned[k][:, t], atol=1e-5, rtol=1e-5,
                                       err_msg=f"{k} at t={t}")
        prev = jnp.argmax(out["action_logits"], -1).astype(jnp.int32)


def test_vmapped_conv_equals_matmul_form():
    rng = np.random.default_rng(0)
    frames = jnp.asarray(rng.standard_normal((4, 5, 6, 16)), jnp.float32)
    filters = jnp.asarray(rng.standard_normal((4, 16, 3)), jnp.float32)
    conv = per_sample_conv(frames, filters[:, None, None])  # (B, 1, 1, C, N) kernels
    np.testing.assert_allclose(conv, pointwise_filters(frames, filters), atol=1e-4, rtol=1e-5)
    # Each sample is convolved with its OWN filters.
    swapped = per_sample_conv(frames, filters[::-1, None, None])
    assert not np.allclose(swapped, conv)
    # A 3x3 kernel runs and keeps the grid ('SAME').
    k3 = jnp.asarray(rng.standard_normal((4, 3, 3, 16, 3)), jnp.float32)
    assert per_sample_conv(frames, k3).shape == (4, 5, 6, 3)


def test_position_major_flattening():
    """MOCA's flat index is position * n_df + filter."""
    mod = DynamicFilters(n_df=3, kernel=1)
    frames = jnp.asarray(np.random.default_rng(1).random((2, 3, 3, 8)), jnp.float32)
    lang = jnp.ones((2, 10))
    v = mod.init_with_output(jax.random.key(0), frames, lang)[0]
    assert v.shape == (2, 27)
    # Zeroing one position changes exactly its n_df consecutive outputs.
    frames2 = frames.at[:, 1, 2].set(0.0)
    v2 = mod.init_with_output(jax.random.key(0), frames2, lang)[0]
    pos = 1 * 3 + 2
    diff = np.flatnonzero(np.any(np.asarray(v) != np.asarray(v2), axis=0))
    assert diff.tolist() == [pos * 3, pos * 3 + 1, pos * 3 + 2]


def test_go_vector_and_prev_action_embedding(faithful):
    """prev_action -1 feeds the learned `go` vector (init U(-0.1, 0.1))."""
    go = np.asarray(faithful.params["decoder"]["go"])
    assert go.shape == (faithful.cfg.model.demb,) and np.all(np.abs(go) <= 0.1)
    params = faithful.params
    batch = _make_batch()
    enc = faithful.encode(params, batch)
    frame = jnp.asarray(batch["frames"][:, 0])
    _, a = faithful.decode_step(params, enc, enc["carry"], frame, jnp.full((B,), -1, jnp.int32))
    _, b = faithful.decode_step(params, enc, enc["carry"], frame, jnp.full((B,), 4, jnp.int32))
    assert not np.allclose(a["action_logits"], b["action_logits"])


def test_dropout_multipliers_match_dropout_statistics():
    m = np.asarray(dropout_multipliers(jax.random.key(3), 0.3, (400, 500)))
    np.testing.assert_allclose(np.unique(m), [0.0, 1 / 0.7], rtol=1e-6)
    assert abs((m > 0).mean() - 0.7) < 0.005  # 200k draws: 5 sigma ~ 0.005
    assert abs(m.mean() - 1.0) < 0.01  # inverted dropout keeps the expectation
    again = np.asarray(dropout_multipliers(jax.random.key(3), 0.3, (400, 500)))
    other = np.asarray(dropout_multipliers(jax.random.key(4), 0.3, (400, 500)))
    np.testing.assert_array_equal(m, again)
    # Independent keys: agreement 0.7^2 + 0.3^2 = 0.58, not 1.
    assert abs(((m > 0) == (other > 0)).mean() - 0.58) < 0.01
