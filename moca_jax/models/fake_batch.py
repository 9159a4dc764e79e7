"""Random batches in the layout of docs/contracts.md §3, for tests and benchmarks."""

from __future__ import annotations

import numpy as np

from moca_jax.alfred_spec import ACTION_VOCAB, INTERACT_ACTIONS
from moca_jax.data.batching import mask_targets


def random_batch(rng: np.random.Generator | int, *, B: int, T: int, Lg: int, Li: int,
                 vocab_size: int, hw: int = 7, C: int = 512, n_classes: int = 119,
                 mask_size: int | None = None, lengths=None, goal_len=None, instr_len=None,
                 n_actions: int = len(ACTION_VOCAB)) -> dict[str, np.ndarray]:
    """A padded batch: real lengths are drawn (or given), everything past them is padding."""
    rng = np.random.default_rng(rng)
    lengths = np.asarray(lengths if lengths is not None else rng.integers(max(2, T // 2), T + 1, B))
    goal_len = np.asarray(goal_len if goal_len is not None else rng.integers(max(1, Lg // 2), Lg + 1, B))
    instr_len = np.asarray(instr_len if instr_len is not None else rng.integers(max(1, Li // 2), Li + 1, B))

    def tokens(L, lens):
        t = rng.integers(3, vocab_size, (B, L)).astype(np.int32)
        t[np.arange(L)[None, :] >= lens[:, None]] = 0
        return t

    goal, instr = tokens(Lg, goal_len), tokens(Li, instr_len)
    gi_len = goal_len + instr_len
    goal_instr = np.zeros((B, Lg + Li), np.int32)
    for b in range(B):
        goal_instr[b, :gi_len[b]] = np.concatenate([goal[b, :goal_len[b]], instr[b, :instr_len[b]]])
    steps = np.arange(T)[None, :] < lengths[:, None]
    interact_ids = [ACTION_VOCAB.index(a) for a in INTERACT_ACTIONS]
    actions = rng.integers(3, n_actions, (B, T)).astype(np.int32)
    actions[np.arange(T)[None, :] == (lengths - 1)[:, None]] = ACTION_VOCAB.index("<<stop>>")
    actions[~steps] = 0
    interact = np.isin(actions, interact_ids) & steps
    classes = np.where(interact, rng.integers(1, n_classes, (B, T)), 0).astype(np.int32)
    frames = rng.standard_normal((B, T, hw, hw, C)).astype(np.float32)
    frames = np.abs(frames) * steps[:, :, None, None, None]  # post-ReLU features, zero at pads
    idx = np.arange(T)[None, :]
    progress = np.where(steps, (idx + 1) / lengths[:, None], 0).astype(np.float32)
    subgoal = np.where(steps, np.minimum(idx // 4, 24) / 25.0, 0).astype(np.float32)
    batch = dict(goal=goal, goal_len=goal_len.astype(np.int32), instr=instr,
                 instr_len=instr_len.astype(np.int32), goal_instr=goal_instr,
                 goal_instr_len=gi_len.astype(np.int32), frames=frames, actions=actions,
                 length=lengths.astype(np.int32), interact=interact, classes=classes,
                 subgoal=subgoal, progress=progress, sample_valid=np.ones(B, bool))
    if mask_size:
        batch.update(mask_targets(interact, (rng.random((B, T, mask_size, mask_size)) < 0.2)
                                  & interact[:, :, None, None]))
    return batch
