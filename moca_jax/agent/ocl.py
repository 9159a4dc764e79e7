"""Object-centric localisation (OCL) and instance association (IA), NumPy side.

At an interaction step the IPM's predicted class selects the mask generator's instances of that
class; instance association picks one:

- a class different from the last interaction's -> the highest-scoring instance;
- the same class -> the instance whose mask centre (mean (row, col) of its non-zero pixels) is
  nearest to the last interaction's centre.

The state starts at prev_class = 0, prev_center = (0, 0) and is updated only on interaction
steps that had a detection of the class. With `ia=False` the highest-scoring instance is always
taken.

Ties in score (`eval.tie_break`): MOCA's argmax takes the detector's first. A Mask R-CNN's
float scores practically never tie, but the oracle's ground-truth instances all score 1.0, so
there the 'first' is the instance-id order, an arbitrary pick: two countertops in view, and the
far one (out of reach) is as likely as the near one. `'first'` (the default) is MOCA's argmax
order; `'area'` takes the largest mask among the tied ones, a detector-like preference for the
nearest, most visible instance. Measured on the quick data with oracle instances: the expert's
own actions with OCL (gold class) + IA complete 74 % of the training tasks with 'first' and
85 % with 'area'.

`eval.tie_margin` widens a tie to every score within that margin of the best (0 = equal scores
only, MOCA's argmax). The oracle's scores are all 1.0 whatever the margin; a learned generator's
are estimates, two cabinets at 0.81 and 0.78 are about equally likely to be cabinets, and
without a margin 'area' would never act on its masks.

The mask handed to the env (`eval.mask_shape`): 'instance' = the detection's pixels; 'box' =
the bounding box of its pixels, what MOCA hands over: torchvision's Mask R-CNN pastes soft masks
that are non-zero over about their whole box, ALFRED's va_interact takes np.nonzero of them,
and instance association takes the centre of those same pixels. So with 'box' the centres are
the boxes' centres too, and a box can select a receptacle or a neighbour behind a thin object.

The class looked for (`eval.class_choice`): 'argmax', MOCA's, is the IPM's most probable class;
'visible' is its most probable class among the detections' classes (the argmax when nothing is
detected). A class that nothing in view has cannot be interacted with, and a policy that names
one fails the interaction, stays, and names it again until the episode's failure limit.

A class with no instance gives no mask: the caller counts a failed interaction and sends
an empty mask, which the env fails ("Bad interact mask"), as MOCA's zeros(300, 300) does.

This is the project's one place that turns detections into the mask sent to the env; the other
case (`model.ocl=False`: the model's own mask decoder) is `predicted_mask` below.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, Sequence

import cv2
import numpy as np


class DetectionLike(Protocol):
    """moca_jax.perception.masks.Detection: class_id, (H, W) mask, score."""

    class_id: int
    mask: np.ndarray
    score: float


@dataclass
class IAState:
    """Instance-association memory of one episode."""

    prev_class: int = 0
    prev_center: np.ndarray = field(default_factory=lambda: np.zeros(2, np.float64))


def mask_center(mask: np.ndarray) -> np.ndarray:
    """Mean (row, col) over every non-zero pixel (MOCA: mean(nonzero(m)), soft masks included)."""
    rows, cols = np.nonzero(mask)
    if rows.size == 0:  # an empty detection mask: no centre; put it infinitely far away
        return np.full(2, np.inf)
    return np.array([rows.mean(), cols.mean()], np.float64)


TIE_BREAKS = ("area", "first")
MASK_SHAPES = ("instance", "box")
CLASS_CHOICES = ("argmax", "visible")


def choose_class(class_logits: np.ndarray, detections: Sequence[DetectionLike],
                 class_choice: str = "argmax") -> int:
    """The class OCL looks for among `detections` (module docstring: `eval.class_choice`)."""
    if class_choice not in CLASS_CHOICES:
        raise ValueError(f"eval.class_choice is {class_choice!r}; expected one of {', '.join(CLASS_CHOICES)}")
    logits = np.asarray(class_logits, np.float64)
    visible = sorted({int(d.class_id) for d in detections})
    if class_choice == "argmax" or not visible:
        return int(np.argmax(logits))
    return visible[int(np.argmax(logits[visible]))]


def shaped_mask(mask: np.ndarray, mask_shape: str = "instance") -> np.ndarray:
    """The (H, W) bool mask handed to the env for a detection's mask (see the module doc)."""
    m = np.asarray(mask) > 0
    if mask_shape == "instance" or not m.any():
        return m
    rows, cols = np.flatnonzero(m.any(1)), np.flatnonzero(m.any(0))
    box = np.zeros_like(m)
    box[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1] = True
    return box


def select_instance(detections: Sequence[DetectionLike], pred_class: int, state: IAState,
                    ia: bool = True, tie_break: str = "first", mask_shape: str = "instance",
                    tie_margin: float = 0.0) -> tuple[DetectionLike | None, IAState]:
    """The detection to interact with for `pred_class`, and the updated IA state; the env gets
    `shaped_mask(chosen.mask, mask_shape)`, whose centre IA keeps and whose area 'area' ranks.

    Returns (None, state unchanged) when no detection has that class. `tie_break` orders
    candidates whose scores are within `tie_margin` of the best: 'area' (largest mask first) or
    'first' (the generator's order).
    """
    if tie_break not in TIE_BREAKS:
        raise ValueError(f"eval.tie_break is {tie_break!r}; expected one of {', '.join(TIE_BREAKS)}")
    if mask_shape not in MASK_SHAPES:
        raise ValueError(f"eval.mask_shape is {mask_shape!r}; expected one of {', '.join(MASK_SHAPES)}")
    candidates = [d for d in detections if int(d.class_id) == int(pred_class)]
    if not candidates:
        return None, state
    masks = [shaped_mask(d.mask, mask_shape) for d in candidates]
    if not ia or state.prev_class != pred_class:
        # the tied (within the margin of the best score), then the tie-break, then the score;
        # min() keeps the generator's order among full ties
        scores = [float(d.score) for d in candidates]
        top = max(scores)
        area = ([int(np.count_nonzero(m)) for m in masks] if tie_break == "area" else [0] * len(masks))
        key = lambda i: (scores[i] < top - tie_margin, -area[i], -scores[i])
        best = min(range(len(candidates)), key=key)
        center = mask_center(masks[best])
    else:
        centers = [mask_center(m) for m in masks]
        dists = [float(np.sum((c - state.prev_center) ** 2)) for c in centers]
        best = int(np.argsort(np.asarray(dists), kind="stable")[0])
        center = centers[best]
    return candidates[best], IAState(prev_class=int(pred_class), prev_center=center)


def empty_mask(frame_size: tuple[int, int]) -> np.ndarray:
    """The all-false mask sent for a class with no instance (the env fails it)."""
    return np.zeros(frame_size, bool)


def predicted_mask(mask_logits_SS: np.ndarray, frame_size: tuple[int, int],
                   threshold: float = 0.5) -> np.ndarray:
    """`model.ocl=False`: the model's own mask, sigmoid > threshold at the frame's resolution.

    The probabilities are resized (bilinear) before thresholding, so a 32x32 decoder output
    gives a smooth 300x300 mask rather than blocks.
    """
    probs = 1.0 / (1.0 + np.exp(-np.asarray(mask_logits_SS, np.float32)))
    h, w = frame_size
    if probs.shape != (h, w):
        probs = cv2.resize(probs, (w, h), interpolation=cv2.INTER_LINEAR)
    return probs > threshold
