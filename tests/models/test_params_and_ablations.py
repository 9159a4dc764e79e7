"""The paper config's parameter count, and every ablation switch builds, runs and trains."""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from moca_jax.config import load_config
from moca_jax.models import build_model, count_params, torch_equivalent_count
from moca_jax.models.layers import Conv, UpConv2x
from moca_jax.models.fake_batch import random_batch
from moca_jax.models.moca import language_projected, upgrade_params
from moca_jax.training.losses import compute_losses, step_masks, weighted_mask_bce
from moca_jax.training.step import init_params, loss_and_grads
from tests.conftest import CONFIGS

# MOCA's PyTorch model with a 2,360-word vocabulary: 26,743,401 used parameters.
# torch's LSTMs keep two biases (b_ih, b_hh) whose sum is all that matters; here each LSTM has
# one: 2 decoder cells x 4*1024 + 2 encoders x 2 directions x 4*512 = 16,384 fewer.
TORCH_PARAMS = 26_743_401
REDUNDANT_TORCH_BIASES = 2 * 4 * 1024 + 2 * 2 * 4 * 512


def test_paper_config_parameter_count():
    cfg = load_config(CONFIGS / "paper.py")
    model = build_model(cfg.model, 2360)
    batch = random_batch(0, B=1, T=2, Lg=3, Li=3, vocab_size=2360)
    shapes = jax.eval_shape(lambda: init_params(model, batch, cfg.train.seed))
    assert count_params(shapes) == TORCH_PARAMS - REDUNDANT_TORCH_BIASES  # 26,727,017
    assert torch_equivalent_count(shapes) == TORCH_PARAMS
    d = shapes["decoder"]
    # torch's W_ih (1271 rows: visual 147, language 1024, action 100) and W_hh (1024): the
    # language rows are their own matrix (DecoderCell.lang_gates), the rest one fused kernel.
    assert d["lstm_ipm"]["kernel"].shape == (147 + 100 + 1024, 4096)
    assert d["lang_gates_ipm"]["kernel"].shape == (1024, 4096)
    assert d["actor"]["kernel"].shape == (2295, 100)
    assert d["dyn_filters"]["heads"]["kernel"].shape == (1024, 3 * 512)
    assert shapes["class_out"]["kernel"].shape == (512, 119)


def test_language_path_rule_and_old_layout_upgrade():
    cfg = load_config(CONFIGS / "paper.py").model
    D = 2 * cfg.dhid
    # Training: 4*B*L < 2*D. Batch 4: instructions (50) and goal (10) projected; batch 16: goal only.
    assert language_projected(cfg, True, 4, 50, D) and language_projected(cfg, True, 4, 10, D)
    assert not language_projected(cfg, True, 16, 50, D) and language_projected(cfg, True, 16, 10, D)
    assert language_projected(cfg, False, 1, 50, D)  # acting: B*L < D
    assert not language_projected(cfg, True, 4, 50, D, "direct")
    dropped = load_config(CONFIGS / "paper.py", ["model.input_dropout=0.1"]).model
    assert not language_projected(dropped, True, 4, 50, D)  # only the direct path is exact
    with pytest.raises(ValueError, match="input_dropout"):
        language_projected(dropped, True, 4, 50, D, "projected")
    # Parameters saved with W_ih's language rows inside the fused kernel load unchanged.
    rng = np.random.default_rng(0)
    new = {"decoder": {"lstm_apm": {"kernel": rng.normal(size=(147 + 100 + 1024, 8)),
                                    "bias": np.zeros(8)},
                       "lang_gates_apm": {"kernel": rng.normal(size=(1024, 8))}}}
    k, w = new["decoder"]["lstm_apm"]["kernel"], new["decoder"]["lang_gates_apm"]["kernel"]
    old = {"decoder": {"lstm_apm": {"kernel": np.concatenate([k[:147], w, k[147:]]),
                                    "bias": np.zeros(8)}}}
    up = upgrade_params(cfg, old)
    np.testing.assert_array_equal(up["decoder"]["lstm_apm"]["kernel"], k)
    np.testing.assert_array_equal(up["decoder"]["lang_gates_apm"]["kernel"], w)
    assert upgrade_params(cfg, new) is new


# Table 3 (a)-(h) of the paper: (FPP, OCL, DF); DA is a data switch. (c), (d) are (a), (b)
# without DA. Input and stream ablations (Tables 1, 2) and the faithfulness switches ride along,
# two or three per case, to keep the number of compiles small.
CASES = {
    "b_one_stream": ["model.fpp=false"],
    "e_no_df_no_language": ["model.df=false", "model.ipm_lang=none", "model.apm_lang=none",
                            "model.torch_init=false"],
    "f_one_stream_no_df": ["model.fpp=false", "model.df=false", "model.use_vision=false"],
    "g_no_ocl_gi_streams": ["model.ocl=false", "model.ipm_lang=goal_instr",
                            "model.apm_lang=goal_instr", "model.mask_padding=true"],
    "h_one_stream_no_ocl": ["model.fpp=false", "model.ocl=false"],
    "goal_only_3x3_teacher": ["model.apm_lang=goal", "model.df_kernel=3",
                              "model.teacher_forcing=true", "train.loss_norm=steps"],
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_ablation_builds_and_trains(name):
    cfg = load_config(CONFIGS / "tiny.py", CASES[name])
    model = build_model(cfg.model, 30, train=True)
    batch = random_batch(1, B=2, T=5, Lg=3, Li=4, vocab_size=30, hw=3, C=8,
                         mask_size=None if cfg.model.ocl else cfg.model.mask_size)
    fn = jax.jit(lambda b: loss_and_grads(model, cfg)(init_params(model, b, 0), b,
                                                      {"dropout": jax.random.key(0)}))
    (loss, metrics), grads = fn(batch)
    assert np.isfinite(float(loss))
    leaves = jax.tree_util.tree_leaves(grads)
    assert all(np.all(np.isfinite(g)) for g in leaves)
    # The decoder cells learn (their gradient comes from the deferred path).
    cells = {k: v for k, v in grads["decoder"].items() if k.startswith("lstm_")}
    assert len(cells) == (2 if cfg.model.fpp else 1)
    assert all(np.abs(np.asarray(c["kernel"])).sum() > 0 for c in cells.values())
    assert ("loss_class" in metrics) == cfg.model.ocl and ("loss_mask" in metrics) != cfg.model.ocl
    if not cfg.model.df:
        assert "vis_encoder" in grads
    if cfg.model.ipm_lang == cfg.model.apm_lang == "none":
        # No language: the word embedding gets no gradient at all.
        assert float(np.abs(np.asarray(grads["emb_word"]["embedding"])).sum()) == 0.0


def test_mask_loss_on_packed_interaction_steps_equals_every_step():
    """ocl=false decodes masks only at `mask_steps`; the loss is the one over every step's
    mask weighted by the interaction steps (ALFRED's formulation)."""
    cfg = load_config(CONFIGS / "tiny.py", ["model.ocl=false"])
    model = build_model(cfg.model, 30, train=False)
    T = 12
    batch = random_batch(0, B=3, T=T, Lg=3, Li=4, vocab_size=30, hw=3, C=8,
                         mask_size=cfg.model.mask_size)
    _, interact, _ = step_masks(batch)
    assert batch["mask_steps"].shape[1] == 8 and np.sum(interact, 1).tolist() == [3, 5, 8]
    params = init_params(model, batch, 0)
    apply = jax.jit(lambda p, b: model.apply({"params": p}, b))
    _, metrics = compute_losses(apply(params, batch), batch, cfg)
    # The same model decoding all T steps, against the unpacked gold masks.
    every = dict(batch, mask_steps=np.tile(np.arange(T, dtype=np.int32), (3, 1)))
    logits = np.asarray(apply(params, every)["mask_logits"])
    S = cfg.model.mask_size
    gold = np.zeros((3, T, S, S), bool)
    for b in range(3):
        n = int(np.sum(interact[b]))
        gold[b, batch["mask_steps"][b, :n]] = batch["masks"][b, :n]
    want = weighted_mask_bce(logits.reshape(-1, S, S), gold.reshape(-1, S, S),
                             np.asarray(interact).reshape(-1))
    np.testing.assert_allclose(float(metrics["loss_mask"]), float(want), rtol=1e-5)


def test_bfloat16_matmuls_train_close_to_float32_and_act_in_float32():
    """model.matmul_dtype=bfloat16 rounds the recurrent matmuls' operands in training only: the
    loss and gradients stay close to float32's; acting is float32's very program."""
    batch = random_batch(1, B=2, T=5, Lg=3, Li=4, vocab_size=30, hw=3, C=8)
    params, results, acting = None, {}, {}
    for dt in ("float32", "bfloat16"):
        cfg = load_config(CONFIGS / "tiny.py", [f"model.matmul_dtype={dt}"])
        model = build_model(cfg.model, 30, train=True)
        params = params if params is not None else init_params(model, batch, 0)
        (loss, _), grads = jax.jit(lambda p, b: loss_and_grads(model, cfg)(  # noqa: B023 (traced here)
            p, b, {"dropout": jax.random.key(0)}))(params, batch)
        results[dt] = float(loss), jax.tree_util.tree_leaves(grads)
        agent = build_model(cfg.model, 30, train=False)
        acting[dt] = jax.jit(lambda p, b: agent.apply({"params": p}, b)).lower(params, batch).as_text()  # noqa: B023
    (l32, g32), (l16, g16) = results["float32"], results["bfloat16"]
    assert l16 != l32 and abs(l16 - l32) < 1e-3 * abs(l32)
    err = sum(float(np.sum((np.asarray(a) - np.asarray(b)) ** 2)) for a, b in zip(g32, g16))
    assert 0 < err ** 0.5 < 1e-2 * sum(float(np.sum(np.asarray(a) ** 2)) for a in g32) ** 0.5
    assert acting["bfloat16"] == acting["float32"] and "bf16" not in acting["float32"]


def test_subpixel_transposed_conv_equals_flax_conv_transpose():
    """The mask decoder's ConvTranspose2d(k=4, s=2, p=1), computed as a sub-pixel conv: the
    same parameters, outputs and gradients as nn.ConvTranspose on odd and even sizes."""
    for shape in ((3, 7, 7, 5), (2, 6, 9, 4)):
        x = jax.random.normal(jax.random.key(1), shape)
        ref = nn.ConvTranspose(6, (4, 4), strides=(2, 2), padding=((2, 2), (2, 2)),
                               bias_init=nn.initializers.normal(1.0))
        params = ref.init(jax.random.key(0), x)
        ours = UpConv2x(6)
        assert jax.tree.map(np.shape, ours.init(jax.random.key(0), x)) == jax.tree.map(np.shape, params)
        y_ours, y_ref = jax.jit(ours.apply)(params, x), jax.jit(ref.apply)(params, x)
        np.testing.assert_allclose(y_ours, y_ref, rtol=1e-5, atol=1e-5)
        assert y_ours.shape == (shape[0], 2 * shape[1], 2 * shape[2], 6)
        g_ours, g_ref = (jax.jit(jax.grad(lambda p, xs, m=m: (m.apply(p, xs) ** 2 * jnp.arange(6)).sum(),
                                          argnums=(0, 1)))(params, x) for m in (ours, ref))
        for a, b in zip(jax.tree.leaves(g_ours), jax.tree.leaves(g_ref)):
            np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-4)
    with pytest.raises(ValueError, match="ConvTranspose2d"):
        Conv(4, 3, transpose=True, stride=2, padding="SAME").init(jax.random.key(0), x)
