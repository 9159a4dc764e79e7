"""Both obstruction-evasion rules on constructed frames, features and logits."""

import numpy as np
import pytest

from moca_jax.agent.evasion import evade, evade_code, evade_paper, feature_distance
from moca_jax.alfred_spec import ACTION_TO_ID


def _make_logits(**values):
    out = np.zeros(15, np.float32)
    for name, v in values.items():
        out[ACTION_TO_ID[name.replace("__", "_")]] = v
    return out


FRAME = np.zeros((4, 4, 3), np.uint8)
OTHER = FRAME.copy()
OTHER[0, 0, 0] = 1


def test_code_rule_turns_on_identical_frame_after_moveahead():
    lg = _make_logits(MoveAhead_25=9, RotateLeft_90=2, RotateRight_90=3)
    assert evade_code("MoveAhead_25", lg, "MoveAhead_25", FRAME, FRAME.copy()) == "RotateRight_90"
    lg = _make_logits(MoveAhead_25=9, RotateLeft_90=4, RotateRight_90=3)
    assert evade_code("MoveAhead_25", lg, "MoveAhead_25", FRAME, FRAME.copy()) == "RotateLeft_90"


@pytest.mark.parametrize("action,prev,prev_frame", [
    ("MoveAhead_25", "MoveAhead_25", OTHER),        # one pixel differs: not blocked
    ("MoveAhead_25", "RotateLeft_90", FRAME),       # previous action was not MoveAhead
    ("LookDown_15", "MoveAhead_25", FRAME),         # current prediction is not MoveAhead
    ("MoveAhead_25", None, None),                   # first step
])
def test_code_rule_leaves_other_cases(action, prev, prev_frame):
    lg = _make_logits(MoveAhead_25=9, RotateLeft_90=2, RotateRight_90=3)
    assert evade_code(action, lg, prev, FRAME, prev_frame) == action


def test_paper_rule_removes_previous_action_below_epsilon():
    feat = np.ones((2, 2, 3), np.float32)
    near = feat + 0.01  # squared distance 12 * 1e-4 = 1.2e-3
    assert feature_distance(feat, near) == pytest.approx(1.2e-3, rel=1e-4)
    lg = _make_logits(MoveAhead_25=9, LookDown_15=5, RotateLeft_90=1)
    assert evade_paper("MoveAhead_25", lg, "MoveAhead_25", feat, near, epsilon=2e-3) == "LookDown_15"
    assert evade_paper("MoveAhead_25", lg, "MoveAhead_25", feat, near, epsilon=1e-3) == "MoveAhead_25"
    # it removes a_{t-1}, whatever it was, not the current argmax
    assert evade_paper("MoveAhead_25", lg, "LookDown_15", feat, near, epsilon=2e-3) == "MoveAhead_25"
    assert evade_paper("MoveAhead_25", lg, None, feat, None, epsilon=2e-3) == "MoveAhead_25"


def test_dispatch():
    lg = _make_logits(MoveAhead_25=9, RotateRight_90=3)
    f = np.zeros((1, 1, 1))
    kw = dict(prev_action="MoveAhead_25", frame=FRAME, prev_frame=FRAME, feat=f, prev_feat=f, epsilon=1e-3)
    assert evade("off", "MoveAhead_25", lg, **kw) == "MoveAhead_25"
    assert evade("code", "MoveAhead_25", lg, **kw) == "RotateRight_90"
    assert evade("paper", "MoveAhead_25", lg, **kw) == "RotateRight_90"
    with pytest.raises(ValueError, match="eval.oe"):
        evade("sideways", "MoveAhead_25", lg, **kw)
