"""The learned instance segmenters: RGB frame -> instances (class_id, mask, score), as MOCA's
Mask R-CNN gives them to OCL and IA.

MOCA localises objects with a 119-class Mask R-CNN whose weights and training recipe were never
released. Here a segmenter is trained on the simulator's frames and instance ids (training split
only) and reported on `valid_unseen` frames. Two kinds (`perception.segmenter_kind`):

- 'regions' (the default; classifier.py, regions.py): the frame is cut into regions along its
  colour edges, a small MLP classifies each region from its size, shape, look, surroundings
  and neighbours, and adjacent regions of one class form an instance, at the frame's own
  resolution. Each instance is also reported under any second class it is likely to be, at
  that lower score, as a Mask R-CNN scores every class; the region probabilities also make the
  policy's features in `perception.mode=predicted` (`moca_jax.perception.predicted`). Trained
  on frames half of which are degraded (sensor noise, JPEG), and reported on clean, noisy and
  JPEG-compressed frames, so that it does not lean on the renderer's exact flat colours.
- 'unet' (model.py, training.py): a small U-Net with batch norm giving per pixel an objectness
  logit, logits over the 118 object classes and an instance-boundary logit; instances are the
  connected components of each predicted class with boundary pixels removed. Kept for the runs
  evaluated with it (configs/sweep.py); at CPU sizes it underfits (unseen mean IoU 0.02).

Quality is reported as class-wise mean IoU (semantic) and AP at IoU 0.5 (instances ranked by
score, per class, averaged over the classes present), also over the small pickupables alone
(`SMALL_PICKUPABLES`), on `valid_unseen` frames (`evaluate_detections`, `evaluate_robustness`),
and as how often the masks find the experts' interaction targets (`evaluate_interactions`).

The package:
  regions.py     region proposals along colour edges, and their descriptors
  classifier.py  the region MLP: training data, training, weights files, inference and instances
  model.py       the U-Net (SegNet), its weights files, and inference: frames -> instances
  training.py    the U-Net's training targets, augmentation, loss and loop; its objectness offset
  metrics.py     quality: class-wise IoU and AP@0.5, the small pickupables, robustness to noise
                 and JPEG, and the experts' interaction targets
"""

from moca_jax.perception.segmenter.classifier import (RegionSegmenter, load_region_segmenter, read_weights_file,
                                                         save_region_segmenter)
from moca_jax.perception.segmenter.classifier import FORMAT as REGIONS_FORMAT
from moca_jax.perception.segmenter.metrics import (PERTURBATIONS, SMALL_PICKUPABLES, evaluate_detections,
                                                   evaluate_interactions, evaluate_robustness, perturb)
from moca_jax.perception.segmenter.model import (FORMAT, N_CLASSES, Segmenter, SegNet, check_size, class_maps,
                                                 init_variables, instances_from_maps, load_segmenter,
                                                 save_segmenter)
from moca_jax.perception.segmenter.training import (SegData, augment_sample, calibrate_background_bias,
                                                    class_weights, instance_boundary, seg_targets,
                                                    train_segmenter)



def open_segmenter(path, perception=None, **kw):
    """The segmenter of a weights file, whichever kind wrote it (`RegionSegmenter` or the U-Net's
    `Segmenter`); `kw` are its inference settings (min_pixels, score_threshold; secondary for
    the region segmenter). With a `PerceptionConfig` the unset ones are its settings for that
    kind: `segmenter_score_threshold`, and `region_min_pixels` with `region_secondary` or the
    U-Net's `segmenter_min_pixels`."""
    _, meta = read_weights_file(path)
    regions = meta.get("format") == REGIONS_FORMAT
    if perception is not None:
        kw = {"score_threshold": perception.segmenter_score_threshold,
              "min_pixels": perception.region_min_pixels if regions else perception.segmenter_min_pixels,
              **({"secondary": perception.region_secondary} if regions else {}), **kw}
    if regions:
        return RegionSegmenter.from_file(path, **kw)
    kw.pop("secondary", None)
    return Segmenter.from_file(path, **kw)


__all__ = ["open_segmenter", "RegionSegmenter", "load_region_segmenter", "save_region_segmenter", "REGIONS_FORMAT",
           "PERTURBATIONS", "perturb", "evaluate_robustness", "SMALL_PICKUPABLES", "SegNet", "Segmenter", "SegData",
           "seg_targets", "train_segmenter", "save_segmenter", "load_segmenter",
           "instances_from_maps", "evaluate_detections", "evaluate_interactions", "calibrate_background_bias",
           "N_CLASSES", "FORMAT", "check_size", "class_maps", "init_variables", "augment_sample", "class_weights",
           "instance_boundary"]
