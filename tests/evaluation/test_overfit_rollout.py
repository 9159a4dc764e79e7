"""No train/rollout mismatch: a model that reproduces its training trajectories step by step
must complete those tasks when it acts in the simulator.

The real pipeline end to end at the tiny size: simulator data, preprocessing, encoder, features,
the jitted train step overfitting a few training trajectories, then the agent (its own frames
through the frozen encoder, its own previous actions, OCL + IA on oracle instances, OE, STOP)
rolling out on those same episodes. For every episode whose teacher-forced predictions are all
correct, the rollout must execute exactly the expert's actions, and it must succeed wherever
the expert's actions with OCL masks (gold class) succeed; most episodes must qualify, so the
test cannot pass vacuously. A mismatch between training and acting (the frame paired with the
wrong action, other features or language, a wrong previous-action feed, STOP handling, class
ids) breaks the first property.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from moca_jax import pipeline
from moca_jax.agent.agents import Episode, ModelAgent, OCLExpertAgent
from moca_jax.agent.policy import ModelPolicy, encoder_for
from moca_jax.alfred_spec import ACTION_VOCAB
from moca_jax.config import load_config
from moca_jax.data.preprocess import pp_path
from moca_jax.data.vocab import WordVocab
from moca_jax.env import Env
from moca_jax.evaluation.rollout import run_group
from moca_jax.evaluation.runner import list_episodes, load_traj
from moca_jax.models import build_model
from moca_jax.perception.convert import save_variables
from moca_jax.perception.encoder import random_encoder
from moca_jax.perception.masks import OracleMasks
from moca_jax.training import step as step_lib

from tests.conftest import CONFIGS

MAX_STEPS = 400  # it reproduces every sample after about 140
CHECK_EVERY = 10
MAX_LEN = 40  # the shorter trajectories only: a short scan keeps the test fast


def _init_params(model, batch, seed):
    """The model's initial parameters, created through the agent's two methods (encode +
    decode_step make every parameter): much cheaper to compile than an init through the scan."""
    def init(m, batch, feats, prev):
        enc = m.encode(batch)
        return m.decode_step(enc, enc["carry"], feats, prev)

    keys = jax.random.split(jax.random.key(seed))
    B = batch["frames"].shape[0]
    fn = jax.jit(lambda b, f: model.init({"params": keys[0], "dropout": keys[1]}, b, f,
                                         jnp.full((B,), -1, jnp.int32), method=init)["params"])
    return fn({k: batch[k] for k in ("goal", "goal_len", "instr", "instr_len", "goal_instr",
                                     "goal_instr_len")}, batch["frames"][:, 0])


@pytest.fixture(scope="module")
def overfit(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("overfit")
    # A random frozen encoder (its features tell the frames apart; pretraining costs ~30 s)
    enc = random_encoder(64, width=8)
    weights = save_variables(tmp / "encoder.npz", jax.device_get(enc.variables), {"width": 8})
    cfg = load_config(CONFIGS / "tiny.py", [
        f"data.root={tmp / 'data'}", "data.sim_trajectories=train=3,valid_seen=1,valid_unseen=1",
        f"perception.encoder_weights={weights}",
        "data.da=false", "data.time_buckets=()", "data.lang_buckets=()",
        # big enough to memorise three trajectories quickly; no dropout (this is about the
        # pipeline, not regularisation)
        "model.dhid=64", "model.demb=32", "model.attn_dim=32", "model.ipm_hidden=64",
        "model.vis_dropout=0", "model.hstate_dropout=0", "train.lr=3e-3",
        # the softmaxes of training and acting agree: the policy masks each episode's own pads
        # (MOCA acts one episode at a time), MOCA's training covers the batch's longest
        "model.mask_padding=true",
        "train.lr_decay_epochs=0", "eval.tie_break=area", "eval.max_steps=150"])
    prep = pipeline.prepare(cfg, progress=False)
    samples = [s for s in prep.train_samples if s.length <= MAX_LEN]
    assert len({s.traj_dir for s in samples}) >= 2, [s.length for s in prep.train_samples]
    batch = prep.collate(samples, len(samples))
    jb = {k: jnp.asarray(batch[k]) for k in step_lib.BATCH_KEYS if k in batch}
    model = build_model(cfg.model, prep.vocab_size, train=True)
    tx = step_lib.make_optimizer(cfg.train, 1)
    state = step_lib.TrainState.create(_init_params(model, jb, cfg.train.seed), tx)
    train_step = jax.jit(step_lib.make_train_step(model, tx, cfg), donate_argnums=(0,))
    # teacher-forced predictions (the model's own argmax fed back, as in training)
    eval_model = build_model(cfg.model, prep.vocab_size, train=False)
    predict = jax.jit(lambda p, b: eval_model.apply({"params": p}, b))
    key = jax.random.key(0)
    for step in range(1, MAX_STEPS + 1):
        state, _m = train_step(state, jb, key)
        if step % CHECK_EVERY == 0 or step == MAX_STEPS:
            # trained until every sample is reproduced (or MAX_STEPS), not for a fixed count
            params = jax.device_get(state.params)
            out = jax.device_get(predict(params, jb))
            if _reproduced(batch, out).all():
                break
    return cfg, prep, samples, batch, params, out


def _reproduced(batch, out) -> np.ndarray:
    """Per sample: every teacher-forced action and interaction class is the expert's."""
    steps = np.arange(batch["actions"].shape[1])[None] < batch["length"][:, None]
    act_ok = (np.argmax(np.asarray(out["action_logits"]), -1) == batch["actions"]) | ~steps
    cls_ok = (np.argmax(np.asarray(out["class_logits"]), -1) == batch["classes"]) | ~batch["interact"]
    return act_ok.all(1) & cls_ok.all(1)


def test_overfit_model_completes_its_training_tasks(overfit):
    cfg, prep, samples, batch, params, out = overfit
    root = prep.root
    # the samples' episodes, in the same order (a sample's pp record is <traj>/pp/ann_<r>.json)
    by_pp = {pp_path(root / "train" / t, r).resolve(): (t, r)
             for t, r in list_episodes(root, "", "train")}
    entries = [by_pp[s.pp.resolve()] for s in samples]
    episodes = [Episode(load_traj(root, "train", t), r, t) for t, r in entries]

    L = batch["length"]
    perfect = _reproduced(batch, out)

    def rollout(agent):
        envs = [Env(frame_size=cfg.env.frame_size) for _ in episodes]
        return run_group(envs, agent, episodes, split="train", max_steps=cfg.eval.max_steps,
                         max_fails=cfg.eval.max_fails)

    bound = [r["success"] for r in rollout(OCLExpertAgent(OracleMasks(), tie_break=cfg.eval.tie_break))]
    vocab = WordVocab.load(prep.vocab_path)
    policy = ModelPolicy(cfg, vocab, params, encoder_for(cfg, len(episodes)), rows=len(episodes))
    recs = rollout(ModelAgent(policy, OracleMasks(), cfg.eval))

    qualify = perfect & np.asarray(bound)
    assert qualify.sum() >= len(episodes) // 2, (perfect, bound)
    stop = ["<<stop>>"]
    for i in np.flatnonzero(perfect):
        expert = [a["discrete_action"]["action"] for a in episodes[i].traj["plan"]["low_actions"]]
        taken = [a for a, _oid, _ok in recs[i]["actions"]]
        assert recs[i]["end_reason"] == "stop", recs[i]
        assert taken == expert, (f"episode {i}: first divergence at step "
                                 f"{next(t for t, (a, b) in enumerate(zip(taken + stop, expert + stop)) if a != b)}; "
                                 f"teacher-forced actions {[ACTION_VOCAB[a] for a in batch['actions'][i, :L[i]]]}")
        if bound[i]:
            assert recs[i]["success"], recs[i]
    assert sum(r["success"] for r in recs) >= qualify.sum()
