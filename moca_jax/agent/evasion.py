"""Obstruction evasion (OE): two variants behind `eval.oe` (MOCA's released code; the paper's Eq. 9-10).

- 'code'  : the released code's rule. If the frame is pixel-identical to the previous one and
            both the previous executed action and the current prediction are MoveAhead_25, take
            the better of RotateLeft_90 / RotateRight_90 by logit.
- 'paper' : the paper's rule. If ||v_t - v_{t-1}||^2 < epsilon (frozen-encoder features), the
            previous action is removed from the argmax.
- 'off'   : the argmax, always.

Both return the action to execute; which action is fed back to the model next is the caller's
choice (`eval.oe_feed`).
"""

from __future__ import annotations

import numpy as np

from moca_jax.alfred_spec import ACTION_TO_ID, ACTION_VOCAB

_MOVE = "MoveAhead_25"
_LEFT, _RIGHT = ACTION_TO_ID["RotateLeft_90"], ACTION_TO_ID["RotateRight_90"]


def evade_code(action: str, logits_A: np.ndarray, prev_action: str | None,
               frame: np.ndarray, prev_frame: np.ndarray | None) -> str:
    """MOCA's eval_task.py rule (exact pixel equality, MoveAhead only)."""
    if (prev_frame is not None and prev_action == _MOVE and action == _MOVE
            and np.array_equal(frame, prev_frame)):
        return "RotateLeft_90" if logits_A[_LEFT] > logits_A[_RIGHT] else "RotateRight_90"
    return action


def feature_distance(feat: np.ndarray, prev_feat: np.ndarray) -> float:
    """d(v_{t-1}, v_t) = ||v_{t-1} - v_t||_2^2 over the whole feature map."""
    diff = np.asarray(feat, np.float64) - np.asarray(prev_feat, np.float64)
    return float(np.sum(diff * diff))


def evade_paper(action: str, logits_A: np.ndarray, prev_action: str | None,
                feat: np.ndarray, prev_feat: np.ndarray | None, epsilon: float) -> str:
    """The paper's rule: an unchanged view removes a_{t-1} from the action space."""
    if prev_feat is None or prev_action is None or prev_action not in ACTION_TO_ID:
        return action
    if feature_distance(feat, prev_feat) >= epsilon:
        return action
    masked = np.asarray(logits_A, np.float64).copy()
    masked[ACTION_TO_ID[prev_action]] = -np.inf
    return ACTION_VOCAB[int(np.argmax(masked))]


def evade(mode: str, action: str, logits_A: np.ndarray, *, prev_action: str | None,
          frame: np.ndarray, prev_frame: np.ndarray | None, feat: np.ndarray | None,
          prev_feat: np.ndarray | None, epsilon: float) -> str:
    """Dispatch on `eval.oe` ('code', 'paper', 'off')."""
    if mode == "off":
        return action
    if mode == "code":
        return evade_code(action, logits_A, prev_action, frame, prev_frame)
    if mode == "paper":
        if feat is None:
            raise ValueError("eval.oe='paper' needs the frame features; this policy gives none")
        return evade_paper(action, logits_A, prev_action, feat, prev_feat, epsilon)
    raise ValueError(f"eval.oe is {mode!r}; expected one of code, paper, off")
