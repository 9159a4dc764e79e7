"""Agent step latency: frozen encoder + jitted decoder step + OCL/IA, per lockstep tick.

One tick steps N episodes: the encoder on N frames, one batched `decode_step`, and the NumPy
OCL + IA on synthetic detections (10 instances per frame, 3 of the predicted class) for every
row. The model has random weights (latency does not depend on them); the mask generator's own
network is not included (the `features` benchmark measures the segmenter). `per_episode_ms` =
tick / N: what lockstep batching buys per episode step.
"""

from __future__ import annotations

from pathlib import Path

import jax
import numpy as np

from moca_jax.bench import measure

REPO = Path(__file__).resolve().parents[2]
DEFAULT_CONFIGS = ("configs/quick.py", "configs/paper.py")
DEFAULT_BATCHES = (1, 4, 8)


def add_arguments(parser):
    g = parser.add_argument_group("agent benchmark")
    g.add_argument("--agent-vocab", type=int, default=2360, help="word vocabulary size (default 2360)")
    g.add_argument("--agent-lang", type=int, default=48, help="instruction tokens per episode (default 48)")
    g.add_argument("--agent-frame", type=int, default=300, help="simulator frame size (default 300, ALFRED's)")


class _Vocab:
    def __init__(self, n):
        self.n = n

    def __len__(self):
        return self.n


class _Obs:
    def __init__(self, rgb):
        self.rgb = rgb


class _Det:
    def __init__(self, class_id, mask, score):
        self.class_id, self.mask, self.score = class_id, mask, score


def _bench(path: str, n: int, args) -> list[dict]:
    from moca_jax.agent.agents import Episode, ModelAgent
    from moca_jax.agent.ocl import IAState, select_instance
    from moca_jax.agent.policy import ModelPolicy
    from moca_jax.config import EvalConfig, load_config
    from moca_jax.models import build_model
    from moca_jax.models.fake_batch import random_batch
    from moca_jax.perception.encoder import random_encoder
    from moca_jax.training.step import init_params

    cfg = load_config(path if Path(path).is_file() else REPO / path)
    enc = random_encoder(cfg.perception.image_size, width=cfg.perception.encoder_width, batch_size=n)
    h, w, C = enc.feature_shape
    L = args.agent_lang
    batch = random_batch(0, B=n, T=2, Lg=10, Li=L, vocab_size=args.agent_vocab, hw=h, C=C,
                         mask_size=None if cfg.model.ocl else cfg.model.mask_size,
                         lengths=[2] * n, goal_len=[10] * n, instr_len=[L] * n)
    params = init_params(build_model(cfg.model, args.agent_vocab, train=True), batch, 0)
    policy = ModelPolicy(cfg, _Vocab(args.agent_vocab), params, enc, rows=n)
    # language straight from the random batch (no tokenizer needed for timing)
    lang = {k: batch[k] for k in ("goal", "goal_len", "instr", "instr_len", "goal_instr", "goal_instr_len")}
    policy.enc = policy._encode(policy.variables, lang)
    policy.carry = policy.enc["carry"]
    policy.n = n
    rng = np.random.default_rng(0)
    S = args.agent_frame
    frames = rng.integers(0, 256, (n, S, S, 3), dtype=np.uint8)
    prev = np.full(n, 4, np.int32)
    active = np.ones(n, bool)
    feats = enc.encode(frames)

    def masks(k):
        out = []
        for j in range(10):
            m = np.zeros((S, S), bool)
            r, c = rng.integers(0, S - 40, 2)
            m[r:r + 40, c:c + 40] = True
            out.append(_Det(5 if j < 3 else 6 + j, m, float(rng.random())))
        return out

    dets = masks(0)
    rows = []

    def encoder_only():
        enc.encode(frames)

    def decoder_only():
        carry, out = policy._step(policy.variables, policy.enc, policy.carry, feats, prev, active)
        jax.block_until_ready(out)

    state = [IAState(prev_class=5, prev_center=np.array([100.0, 100.0]))]

    def ocl_only():
        for _ in range(n):
            select_instance(dets, 5, state[0])

    # the whole tick as the rollout runs it: every row predicts an interaction (worst case)
    agent = ModelAgent(policy, lambda obs: dets, EvalConfig(), ocl=cfg.model.ocl)
    obs = [_Obs(frames[i]) for i in range(n)]
    agent.policy.begin = lambda eps: None  # keep the language encoded above
    agent.begin([Episode({}, 0)] * n, obs)

    def tick():
        agent.act(obs, [True] * n, [None] * n)

    for name, fn in (("encoder", encoder_only), ("decoder", decoder_only), ("ocl_ia", ocl_only),
                     ("tick", tick)):
        m = measure(fn, repeats=args.repeats, warmup=args.warmup)
        rows.append({"config": Path(path).stem, "episodes_N": n, "part": name,
                     "median_ms": m["median_s"] * 1e3, "per_episode_ms": m["median_s"] * 1e3 / n,
                     "first_ms": m["first_s"] * 1e3})
    return rows


def run(args) -> list[dict]:
    rows = []
    for path in args.config or DEFAULT_CONFIGS:
        for n in args.batch or DEFAULT_BATCHES:
            rows += _bench(path, n, args)
    return rows
