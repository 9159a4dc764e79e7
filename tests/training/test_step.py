"""Train state, optimiser schedule, the train/eval steps: determinism, deferred == plain
gradients, a one-step regression against reference numbers, and overfitting 4 trajectories."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from moca_jax.config import load_config
from moca_jax.models import build_model
from moca_jax.models.fake_batch import random_batch
from moca_jax.training.step import (TrainState, init_params, loss_and_grads, lr_schedule,
                                    make_eval_step, make_optimizer, make_train_step)
from tests.conftest import CONFIGS

VOCAB = 30


def _make_cfg(*extra):
    return load_config(CONFIGS / "tiny.py", ["train.lr=3e-3", "model.dhid=32", "model.demb=16",
                                              *extra])


def _make_batch(seed=0):
    return random_batch(seed, B=4, T=8, Lg=3, Li=5, vocab_size=VOCAB, hw=3, C=8)


class Run:
    def __init__(self):
        self.cfg = _make_cfg()
        self.model = build_model(self.cfg.model, VOCAB)
        self.batch = _make_batch()
        self.tx = make_optimizer(self.cfg.train, steps_per_epoch=100)
        params = init_params(self.model, self.batch, 0)
        self.state = TrainState.create(params, self.tx)
        self.step = jax.jit(make_train_step(self.model, self.tx, self.cfg))
        self.eval = jax.jit(make_eval_step(self.model, self.cfg))


@pytest.fixture(scope="module")
def run():
    return Run()


def test_lr_schedule_is_moca_step_decay():
    cfg = load_config(CONFIGS / "paper_code.py").train  # 1e-4, x0.1 every 10 epochs
    sched = lr_schedule(cfg, steps_per_epoch=7)
    np.testing.assert_allclose(sched(jnp.asarray(0)), 1e-4, rtol=1e-6)
    np.testing.assert_allclose(sched(jnp.asarray(69)), 1e-4, rtol=1e-6)  # epoch 9
    np.testing.assert_allclose(sched(jnp.asarray(70)), 1e-5, rtol=1e-5)  # epoch 10
    np.testing.assert_allclose(sched(jnp.asarray(7 * 25)), 1e-6, rtol=1e-5)  # epoch 25


def test_adam_matches_torch_update_rule():
    """torch.optim.Adam: m, v with bias correction, eps added to sqrt(v_hat), no weight decay."""
    cfg = load_config(CONFIGS / "paper_code.py").train
    tx = make_optimizer(cfg, steps_per_epoch=1000)
    w = jnp.asarray([0.5, -1.0])
    state = tx.init(w)
    m = v = np.zeros(2)
    ref = np.asarray(w, np.float64)
    for t, g in enumerate([np.array([0.1, -0.3]), np.array([0.2, 0.05]), np.array([-0.4, 0.0])], 1):
        upd, state = tx.update(jnp.asarray(g, jnp.float32), state, w)
        w = optax.apply_updates(w, upd)
        m = 0.9 * m + 0.1 * g
        v = 0.999 * v + 0.001 * g * g
        ref = ref - 1e-4 * (m / (1 - 0.9 ** t)) / (np.sqrt(v / (1 - 0.999 ** t)) + 1e-8)
    np.testing.assert_allclose(w, ref, rtol=1e-5)


def test_deferred_gradients_equal_plain_autodiff():
    """Deferred == plain autodiff, and the decoder's two ways of reading the attended language
    (projected tokens or the per-step matmul, `language_projected`) give the same numbers."""
    cfg = _make_cfg("model.vis_dropout=0.2", "model.hstate_dropout=0.2")
    model = build_model(cfg.model, VOCAB)
    batch = random_batch(3, B=2, T=5, Lg=3, Li=4, vocab_size=VOCAB, hw=3, C=8)
    rngs = {"dropout": jax.random.key(7)}
    variants = [(path, deferred) for path in ("direct", "projected") for deferred in (False, True)]

    @jax.jit
    def all_variants(batch):
        params = init_params(model, batch, 0)
        return [loss_and_grads(model.clone(lang_path=path), cfg, deferred_grads=deferred)(
            params, batch, rngs) for path, deferred in variants]

    results = all_variants(batch)
    (l1, _), g1 = results[0]  # plain autodiff of the per-step matmul: the reference
    flat1 = jax.tree_util.tree_leaves_with_path(g1)
    for (path, deferred), ((l2, _), g2) in zip(variants[1:], results[1:]):
        what = f"lang_path={path}, deferred={deferred}"
        np.testing.assert_allclose(l1, l2, rtol=1e-6, err_msg=what)
        for (key, a), b in zip(flat1, jax.tree_util.tree_leaves(g2)):
            np.testing.assert_allclose(a, b, atol=1e-6 * max(1.0, float(np.abs(a).max())),
                                       rtol=1e-4, err_msg=f"{what}: {jax.tree_util.keystr(key)}")


def test_train_step_is_deterministic_and_advances(run):
    rng = jax.random.key(0)
    s1, m1 = run.step(run.state, run.batch, rng)
    s2, m2 = run.step(run.state, run.batch, rng)
    assert int(s1.step) == 1
    np.testing.assert_array_equal(m1["loss"], m2["loss"])
    for a, b in zip(jax.tree_util.tree_leaves(s1.params), jax.tree_util.tree_leaves(s2.params)):
        np.testing.assert_array_equal(a, b)
    # Dropout keys come from fold_in(rng, step): another step number, other masks.
    # Dropout keys come from fold_in(rng, step): the same params at another step number see
    # other dropout masks, hence another loss.
    later = run.step(run.state.replace(step=s1.step), run.batch, rng)[1]
    assert float(later["loss"]) != float(m1["loss"])
    assert set(m1) >= {"loss", "loss_action", "loss_class", "loss_subgoal", "loss_progress",
                       "action_acc", "class_acc", "grad_norm"}


# One train step from seed 0 on `_make_batch(0)` with `_make_cfg()`. These numbers change only when the
# model, the losses, the initialisation, the optimiser or the fake batch change ON PURPOSE:
# then rerun this test, check that the change explains the difference, and paste the new
# values (print them with `pytest tests/training/test_step.py -k regression -s`).
REFERENCE = {
    "loss": 7.40850830078125,
    "loss_action": 2.5679423809051514,
    "loss_class": 4.7852091789245605,
    "loss_subgoal": 0.20670868456363678,
    "loss_progress": 0.07007546722888947,
    "grad_norm": 4.261138439178467,
    "param_abs_sum_after": 8964.7900390625,
}


def test_one_step_regression(run):
    state, metrics = run.step(run.state, run.batch, jax.random.key(0))
    got = {k: float(metrics[k]) for k in REFERENCE if k in metrics}
    got["param_abs_sum_after"] = float(sum(np.abs(np.asarray(x)).sum()
                                           for x in jax.tree_util.tree_leaves(state.params)))
    print("REFERENCE =", got)
    for k, ref in REFERENCE.items():
        np.testing.assert_allclose(got[k], ref, rtol=2e-4, err_msg=(
            f"{k} moved from its reference; if the change is intended, update REFERENCE "
            "(see the comment above it)"))


def test_overfits_four_trajectories(run):
    state, rng = run.state, jax.random.key(1)
    for _ in range(120):
        state, _ = run.step(state, run.batch, rng)
    metrics = run.eval(state.params, run.batch)
    assert float(metrics["action_acc"]) == 1.0
    assert float(metrics["class_acc"]) == 1.0
    assert float(metrics["loss"]) < 1.0
