"""MOCA's losses against hand computations."""

from __future__ import annotations

import numpy as np
import pytest

from moca_jax.config import load_config
from moca_jax.training.losses import compute_losses, weighted_mask_bce
from tests.conftest import CONFIGS


def _ce(logits, label):
    z = logits - logits.max()
    return float(np.log(np.exp(z).sum()) - z[label])


def _make_case(seed=0):
    rng = np.random.default_rng(seed)
    B, T, A, K = 2, 4, 5, 6
    batch = {
        "actions": np.array([[3, 4, 2, 0], [4, 2, 0, 0]], np.int32),
        "length": np.array([3, 2], np.int32),
        "interact": np.array([[0, 1, 0, 0], [1, 0, 0, 0]], bool),
        "classes": np.array([[0, 5, 0, 0], [2, 0, 0, 0]], np.int32),
        "subgoal": rng.random((B, T)).astype(np.float32),
        "progress": rng.random((B, T)).astype(np.float32),
        "sample_valid": np.ones(B, bool),
    }
    out = {
        "action_logits": rng.standard_normal((B, T, A)).astype(np.float32),
        "class_logits": rng.standard_normal((B, T, K)).astype(np.float32),
        "subgoal": rng.random((B, T)).astype(np.float32),
        "progress": rng.random((B, T)).astype(np.float32),
    }
    return out, batch


def test_losses_match_hand_computation():
    cfg = load_config(CONFIGS / "tiny.py")
    out, batch = _make_case()
    total, terms = compute_losses(out, batch, cfg)
    real = [(0, 0), (0, 1), (0, 2), (1, 0), (1, 1)]
    # Action CE: sum over real steps, divided by B x the longest length = 2 x 3 entries (MOCA's
    # .mean() over its batch, which ends at the longest row; the 4th step is bucket padding).
    action = sum(_ce(out["action_logits"][b, t], batch["actions"][b, t]) for b, t in real) / 6
    cls = (_ce(out["class_logits"][0, 1], 5) + _ce(out["class_logits"][1, 0], 2)) / 2
    sub = sum((out["subgoal"][b, t] - batch["subgoal"][b, t]) ** 2 for b, t in real) / 6
    prog = sum((out["progress"][b, t] - batch["progress"][b, t]) ** 2 for b, t in real) / 6
    np.testing.assert_allclose(terms["loss_action"], action, rtol=1e-5)
    np.testing.assert_allclose(terms["loss_class"], cls, rtol=1e-5)
    np.testing.assert_allclose(terms["loss_subgoal"], sub, rtol=1e-5)
    np.testing.assert_allclose(terms["loss_progress"], prog, rtol=1e-5)
    np.testing.assert_allclose(total, action + cls + 0.2 * sub + 0.2 * prog, rtol=1e-5)
    hits = [np.argmax(out["action_logits"][b, t]) == batch["actions"][b, t] for b, t in real]
    np.testing.assert_allclose(terms["action_acc"], np.mean(hits), rtol=1e-6)
    assert float(terms["n_steps"]) == 5 and float(terms["n_interact"]) == 2


def test_loss_norm_steps_normalises_by_real_steps_alone():
    """`train.loss_norm=steps` divides by the 5 real steps; `model.mask_padding` (the
    softmaxes' switch) leaves the loss alone."""
    out, batch = _make_case()
    faithful = compute_losses(out, batch, load_config(CONFIGS / "tiny.py"))[1]
    steps = compute_losses(out, batch, load_config(CONFIGS / "tiny.py", ["train.loss_norm=steps"]))[1]
    masked = compute_losses(out, batch, load_config(CONFIGS / "tiny.py", ["model.mask_padding=true"]))[1]
    for k in ("loss_action", "loss_subgoal", "loss_progress"):
        np.testing.assert_allclose(steps[k], faithful[k] * 6 / 5, rtol=1e-5)
    np.testing.assert_allclose(steps["loss_class"], faithful["loss_class"], rtol=1e-6)
    for k in faithful:
        np.testing.assert_array_equal(masked[k], faithful[k], err_msg=k)


@pytest.mark.parametrize("loss_norm", ["batch", "steps"])
def test_filler_rows_contribute_nothing(loss_norm):
    cfg = load_config(CONFIGS / "tiny.py", [f"train.loss_norm={loss_norm}"])
    out, batch = _make_case()
    ref = compute_losses(out, batch, cfg)[1]
    # Append a filler row with garbage targets and outputs.
    rng = np.random.default_rng(9)
    out2 = {k: np.concatenate([v, rng.standard_normal((1,) + v.shape[1:]).astype(v.dtype) * 5])
            for k, v in out.items()}
    batch2 = {k: np.concatenate([v, np.ones((1,) + v.shape[1:], v.dtype)])
              for k, v in batch.items()}
    batch2["sample_valid"][-1] = False
    batch2["length"][-1] = 4
    got = compute_losses(out2, batch2, cfg)[1]
    for k in ref:
        np.testing.assert_allclose(got[k], ref[k], rtol=1e-5, err_msg=k)


def test_weighted_mask_bce_hand_case():
    logits = np.array([[[2.0, -1.0], [0.5, 0.0]]], np.float32)
    gold = np.array([[[1, 0], [0, 1]]], bool)
    bce = lambda x, y: np.log1p(np.exp(-x)) if y else np.log1p(np.exp(x))
    inside = (bce(2.0, 1) + bce(0.0, 1)) / 2
    outside = (bce(-1.0, 0) + bce(0.5, 0)) / 2
    got = weighted_mask_bce(np.concatenate([logits, logits]), np.concatenate([gold, gold]),
                            np.array([1.0, 0.0]))
    np.testing.assert_allclose(got, inside + outside, rtol=1e-5)


def test_no_interaction_steps_give_zero_class_loss():
    cfg = load_config(CONFIGS / "tiny.py")
    out, batch = _make_case()
    batch["interact"][:] = False
    terms = compute_losses(out, batch, cfg)[1]
    assert float(terms["loss_class"]) == 0.0 and np.isfinite(float(terms["loss"]))
