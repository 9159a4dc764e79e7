"""One tiny random MOCA shared by the agent and evaluation tests (initialised once per session)."""

from __future__ import annotations

import functools
from pathlib import Path

import jax
import numpy as np

from moca_jax.agent.policy import language_batch
from moca_jax.config import load_config
from moca_jax.data.vocab import WordVocab
from moca_jax.models import build_model

REPO = Path(__file__).resolve().parents[2]
# what a width-8 ResNet-18 gives at 32x32 (perception.random_encoder(32, width=8))
FEAT = (1, 1, 64)
WORDS = "put the apple in fridge walk to look at mug turn left and ahead table now away".split()


@functools.lru_cache(maxsize=None)
def make_tiny_model(*overrides: str):
    """(cfg, vocab, params) of configs/tiny.py with random weights."""
    cfg = load_config(REPO / "configs" / "tiny.py", list(overrides))
    vocab = WordVocab.build([WORDS])
    model = build_model(cfg.model, len(vocab), train=False)
    batch = language_batch([{"num": {"lang_goal": [4, 5, 2], "lang_instr": [[6], [3]]}}], cfg.data.lang_buckets)
    feats, prev = np.zeros((1, *FEAT), np.float32), np.full(1, -1, np.int32)

    def init(m, batch, feats, prev):  # the agent's two methods create every parameter: no scan
        enc = m.encode(batch)
        return m.decode_step(enc, enc["carry"], feats, prev)

    # Shapes by tracing only (compiling the real initialiser costs ~10x more); the tests check
    # mechanics, not learning, so seeded scaled-normal weights do.
    rngs = {"params": jax.random.PRNGKey(0), "dropout": jax.random.PRNGKey(1)}
    shapes = jax.eval_shape(lambda r: model.init(r, batch, feats, prev, method=init), rngs)["params"]
    rng = np.random.default_rng(0)

    def fill(s):
        fan_in = s.shape[0] if len(s.shape) > 1 else 1
        return (rng.standard_normal(s.shape) / np.sqrt(fan_in)).astype(s.dtype)

    return cfg, vocab, jax.tree_util.tree_map(fill, shapes)
