"""The jitted batched model step: lockstep rows equal single episodes; masked rows keep state."""

import numpy as np
import pytest

from moca_jax.agent.agents import Episode
from moca_jax.agent.policy import ModelPolicy, language_batch
from tests.agent.tiny_model import FEAT, make_tiny_model
from tests.evaluation.fakes import make_traj


class PixelEncoder:
    """A stand-in frozen encoder: (N, H, W, 3) uint8 -> (N, 1, 1, 64), deterministic."""

    def encode(self, frames):
        f = np.asarray(frames, np.float32) / 255.0
        n = len(f)
        return np.tile(f.reshape(n, 1, 1, -1)[..., :32], (1, 1, 1, 2)) * np.linspace(0.5, 1.5, 64, dtype=np.float32)


def _make_traj(task_id, goal, steps):
    t = make_traj(task_id, [("MoveAhead_25", 0)])
    t["turk_annotations"]["anns"] = [{"task_desc": goal, "high_descs": steps}]
    return t


# Bucketed language (tiny.py's) and padded to the group's longest: either way a row of a group
# is the episode alone, as MOCA evaluates one episode at a time.
@pytest.fixture(scope="module", params=[(), ("data.lang_buckets=()",)], ids=["buckets", "no_buckets"])
def setup(request):
    cfg, vocab, params = make_tiny_model(*request.param)
    eps = [Episode(_make_traj("a", "put the apple in the fridge", ["walk to the fridge"]), 0, "a"),
           Episode(_make_traj("b", "look at the mug", ["turn left and walk ahead to the table now"]), 0, "b")]
    return cfg, vocab, params, eps


def _make_frames(seed, n):
    return np.random.default_rng(seed).integers(0, 256, size=(n, 8, 8, 3), dtype=np.uint8)


def test_language_batch_layout():
    recs = [{"num": {"lang_goal": [5, 6, 2], "lang_instr": [[7, 8], [3]]}},
            {"num": {"lang_goal": [9, 2], "lang_instr": [[3]]}}]
    b = language_batch(recs, (4, 8))
    np.testing.assert_array_equal(b["goal"], [[5, 6, 2, 0], [9, 2, 0, 0]])
    np.testing.assert_array_equal(b["instr"], [[7, 8, 3, 0], [3, 0, 0, 0]])
    np.testing.assert_array_equal(b["goal_instr"][0], [5, 6, 2, 7, 8, 3, 0, 0])
    np.testing.assert_array_equal(b["goal_instr_len"], [6, 3])
    assert language_batch(recs)["goal"].shape == (2, 3)  # no buckets: the group's longest


def test_lockstep_rows_equal_single_episodes_and_masked_rows_keep_state(setup):
    cfg, vocab, params, eps = setup
    enc = PixelEncoder()
    group = ModelPolicy(cfg, vocab, params, enc, rows=2)
    group.begin(eps)
    prevs = [np.array([-1, -1], np.int32), np.array([4, 5], np.int32), np.array([9, 3], np.int32)]
    active = [np.array([True, True]), np.array([True, False]), np.array([True, True])]
    outs = [group.step(_make_frames(k, 2), prevs[k], active[k]) for k in range(3)]
    assert outs[0].action_logits.shape == (2, 15) and outs[0].class_logits.shape == (2, 119)
    assert outs[0].features.shape == (2, *FEAT)

    alone = ModelPolicy(cfg, vocab, params, enc, rows=1)
    for row in (0, 1):
        alone.begin([eps[row]])
        for k in range(3):
            if not active[k][row]:
                continue  # a masked-out step must not have advanced this row's state
            out = alone.step(_make_frames(k, 2)[row:row + 1], prevs[k][row:row + 1], np.array([True]))
            np.testing.assert_allclose(out.action_logits[0], outs[k].action_logits[row], rtol=1e-5, atol=1e-5)
            np.testing.assert_allclose(out.class_logits[0], outs[k].class_logits[row], rtol=1e-5, atol=1e-5)
    # a short last group (1 episode in a 2-row policy) is padded, not recompiled
    group.begin(eps[:1])
    out = group.step(_make_frames(0, 1), prevs[0][:1], np.array([True]))
    np.testing.assert_allclose(out.action_logits[0], outs[0].action_logits[0], rtol=1e-5, atol=1e-5)
