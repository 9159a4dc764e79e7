"""Instance association and the model-mask path, on constructed detections."""

from dataclasses import dataclass

import numpy as np
import pytest

from moca_jax.agent.ocl import (IAState, choose_class, mask_center, predicted_mask, select_instance,
                                shaped_mask)
from moca_jax.alfred_spec import CLASS_TO_ID
from moca_jax.env import World

from tests.env.conftest import make_kitchen_scene, the


@dataclass
class Det:
    class_id: int
    mask: np.ndarray
    score: float


def _make_box(r0, r1, c0, c1, size=20, value=1.0):
    m = np.zeros((size, size), np.float32)
    m[r0:r1, c0:c1] = value
    return m


def test_mask_center_is_mean_of_all_nonzero_pixels_soft_masks_included():
    m = _make_box(0, 2, 0, 2)
    m[10, 10] = 0.01  # a faint soft pixel still counts (MOCA: nonzero of the soft mask)
    np.testing.assert_allclose(mask_center(m), [(0 + 0 + 1 + 1 + 10) / 5, (0 + 1 + 0 + 1 + 10) / 5])


def test_new_class_takes_highest_score_same_class_takes_nearest_centre():
    a = Det(5, _make_box(0, 4, 0, 4), 0.6)      # top-left, centre (1.5, 1.5)
    b = Det(5, _make_box(14, 18, 14, 18), 0.9)  # bottom-right, more confident
    c = Det(7, _make_box(8, 10, 8, 10), 0.3)
    state = IAState()
    assert state.prev_class == 0 and np.all(state.prev_center == 0)

    chosen, state = select_instance([a, b, c], 5, state)
    assert chosen is b  # a class different from the last one: the most confident
    assert state.prev_class == 5
    np.testing.assert_allclose(state.prev_center, [15.5, 15.5])

    # same class again, now `a` is the most confident one but `b'` is nearest the last centre
    a2 = Det(5, _make_box(0, 4, 0, 4), 0.99)
    b2 = Det(5, _make_box(13, 17, 13, 17), 0.1)
    chosen, state = select_instance([a2, b2], 5, state)
    assert chosen is b2
    np.testing.assert_allclose(state.prev_center, [14.5, 14.5])

    # another class: highest score again, even though a nearer instance exists
    near = Det(7, _make_box(14, 18, 14, 18), 0.2)
    far = Det(7, _make_box(0, 3, 0, 3), 0.8)
    chosen, state = select_instance([near, far], 7, state)
    assert chosen is far and state.prev_class == 7


def test_ia_off_always_takes_highest_score():
    state = IAState(prev_class=5, prev_center=np.array([1.5, 1.5]))
    near = Det(5, _make_box(0, 4, 0, 4), 0.1)
    best = Det(5, _make_box(14, 18, 14, 18), 0.5)
    chosen, new = select_instance([near, best], 5, state, ia=False)
    assert chosen is best
    chosen, _ = select_instance([near, best], 5, state, ia=True)
    assert chosen is near


def test_no_instance_of_class_leaves_state_unchanged():
    state = IAState(prev_class=5, prev_center=np.array([3.0, 4.0]))
    chosen, new = select_instance([Det(9, _make_box(0, 2, 0, 2), 0.9)], 5, state)
    assert chosen is None
    assert new.prev_class == 5 and np.all(new.prev_center == [3.0, 4.0])


def test_class_choice_visible_takes_the_most_probable_detected_class():
    logits = np.full(12, -5.0)
    logits[9], logits[7], logits[5] = 3.0, 1.0, 2.0  # the argmax, 9, is not in view
    dets = [Det(7, _make_box(0, 4, 0, 4), 0.9), Det(5, _make_box(8, 12, 8, 12), 0.2)]
    assert choose_class(logits, dets) == choose_class(logits, dets, "argmax") == 9
    assert choose_class(logits, dets, "visible") == 5  # by the IPM's logits, not detection scores
    assert choose_class(logits, dets + [Det(9, _make_box(0, 2, 0, 2), 0.1)], "visible") == 9
    assert choose_class(logits, [], "visible") == 9  # nothing in view: the argmax
    with pytest.raises(ValueError, match="eval.class_choice"):
        choose_class(logits, dets, "nearest")


def test_predicted_mask_thresholds_sigmoid_at_frame_size():
    logits = np.array([[5.0, -5.0], [-5.0, 5.0]], np.float32)
    m = predicted_mask(logits, (8, 8), threshold=0.5)
    assert m.shape == (8, 8) and m.dtype == bool
    assert m[0, 0] and m[7, 7] and not m[0, 7] and not m[7, 0]
    assert not predicted_mask(logits, (2, 2), threshold=0.999).any()
    assert predicted_mask(logits, (2, 2), threshold=0.5).sum() == 2


def test_tie_break_area_takes_the_largest_of_equal_scores_first_keeps_generator_order():
    small = Det(5, _make_box(0, 2, 0, 2), 1.0)   # the oracle's instances all score 1.0
    large = Det(5, _make_box(8, 18, 8, 18), 1.0)
    other = Det(7, _make_box(0, 20, 0, 20), 1.0)  # another class never counts
    chosen, state = select_instance([small, large, other], 5, IAState(), tie_break="area")
    assert chosen is large
    np.testing.assert_allclose(state.prev_center, [12.5, 12.5])
    chosen, _ = select_instance([small, large, other], 5, IAState(), tie_break="first")
    assert chosen is small
    # a higher score still wins over a larger mask
    best = Det(5, _make_box(0, 1, 0, 1), 1.5)
    assert select_instance([large, best], 5, IAState(), tie_break="area")[0] is best
    # the same class again: IA's nearest centre, whatever the areas
    near = Det(5, _make_box(11, 13, 11, 13), 1.0)
    assert select_instance([small, near], 5, state, tie_break="area")[0] is near
    with pytest.raises(ValueError, match="eval.tie_break"):
        select_instance([small], 5, IAState(), tie_break="biggest")


def test_tie_margin_counts_near_equal_scores_as_tied():
    small = Det(5, _make_box(0, 2, 0, 2), 0.81)  # a learned generator's scores: estimates
    large = Det(5, _make_box(8, 18, 8, 18), 0.78)
    far = Det(5, _make_box(0, 20, 0, 20), 0.40)  # largest of all, but well below the best
    dets = [small, large, far]
    # no margin: only equal scores tie, so the best score wins whatever the areas
    assert select_instance(dets, 5, IAState(), tie_break="area")[0] is small
    assert select_instance(dets, 5, IAState(), tie_break="area", tie_margin=0.05)[0] is large
    assert select_instance(dets, 5, IAState(), tie_break="area", tie_margin=0.5)[0] is far
    # with 'first' the generator's order decides among the tied, so the margin changes nothing here
    assert select_instance(dets, 5, IAState(), tie_break="first", tie_margin=0.5)[0] is small
    # the same class again: IA's nearest centre, whatever the margin
    near = Det(5, _make_box(1, 3, 1, 3), 0.1)
    assert select_instance([large, near], 5, IAState(5, np.array([1.5, 1.5])), tie_break="area",
                           tie_margin=0.05)[0] is near


def test_the_config_refuses_a_tie_margin_outside_0_1():
    from moca_jax.config import Config, ConfigError

    with pytest.raises(ConfigError, match="eval.tie_margin"):
        Config().replace("eval.tie_margin=1.5")
    assert Config().replace("eval.tie_margin=0.3").eval.tie_margin == 0.3


def test_mask_shape_box_hands_over_the_box_and_picks_other_objects():
    """MOCA hands the env a Mask R-CNN soft mask, non-zero over about the detection's box
    (`eval.mask_shape=box`). On a hand-built frame a diagonal knife on a countertop: its
    instance mask selects the knife, its box mostly covers the countertop, which ALFRED's IoU
    rule then selects. And instance association keeps the box's centre, not the pixels'."""
    w = World(make_kitchen_scene())
    knife, counter = the(w, "Knife"), the(w, "CounterTop")
    inst = np.zeros((12, 12), np.int32)
    inst[4:] = w.instance_of[counter]
    for r in range(2, 10):  # a 2-px-wide diagonal: 16 px, its box 8 x 9 px
        inst[r, r:r + 2] = w.instance_of[knife]
    dets = [Det(CLASS_TO_ID["Knife"], inst == w.instance_of[knife], 0.9),
            Det(CLASS_TO_ID["CounterTop"], inst == w.instance_of[counter], 0.8)]
    picked = {}
    for shape in ("instance", "box"):
        chosen, state = select_instance(dets, CLASS_TO_ID["Knife"], IAState(), mask_shape=shape)
        mask = shaped_mask(chosen.mask, shape)
        picked[shape] = w.target_from_mask(mask, inst)[0]
        if shape == "box":
            assert mask.sum() == 8 * 9 and mask[2:10, 2:11].all()
            np.testing.assert_allclose(state.prev_center, [5.5, 6.0])  # the box's centre
    assert picked == {"instance": knife, "box": counter}

    # The same class again: an L-shaped instance (pixel centre (2.4, 2.4), box centre (4.5, 4.5))
    # and a small square at (5, 5); the last centre (4, 4) is nearer the square's than the L's
    # pixels, but nearer the L's box than the square.
    ell = np.zeros((12, 12), bool)
    ell[0, :10] = ell[:10, 0] = True
    square = _make_box(4, 7, 4, 7, size=12)
    cands = [Det(5, ell, 0.5), Det(5, square, 0.5)]
    last = IAState(prev_class=5, prev_center=np.array([4.0, 4.0]))
    assert select_instance(cands, 5, last, mask_shape="instance")[0] is cands[1]
    assert select_instance(cands, 5, last, mask_shape="box")[0] is cands[0]
    with pytest.raises(ValueError, match="eval.mask_shape"):
        select_instance(cands, 5, last, mask_shape="soft")
