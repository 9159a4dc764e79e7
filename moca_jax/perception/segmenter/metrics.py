"""The segmenter's quality: class-wise IoU and AP at IoU 0.5 on frames, and how often its masks
find the experts' interaction targets."""

from __future__ import annotations

import cv2
import numpy as np

from moca_jax.alfred_spec import CLASSES, class_id
from moca_jax.perception.frames import Frame, class_map
from moca_jax.perception.segmenter.model import N_CLASSES

# The small pickupable classes, reported as their own group: the pickupable classes of the
# simulator's catalogue whose longest side is at most 30 cm and the other two at most 12 cm
# (an apple, an egg, a knife, a credit card; tests/perception check the list against it).
SMALL_PICKUPABLES = ('Apple', 'Tomato', 'Potato', 'Egg', 'AppleSliced', 'TomatoSliced', 'PotatoSliced',
                     'LettuceSliced', 'BreadSliced', 'EggCracked', 'Mug', 'Cup', 'Knife', 'ButterKnife', 'Fork',
                     'Spoon', 'Ladle', 'DishSponge', 'SaltShaker', 'PepperShaker', 'Glassbottle', 'PaperTowelRoll',
                     'RemoteControl', 'KeyChain', 'CreditCard', 'Watch', 'CellPhone', 'Pen', 'Pencil', 'CD',
                     'AlarmClock', 'Statue', 'TissueBox', 'SoapBar', 'SoapBottle', 'ToiletPaper', 'SprayBottle',
                     'ScrubBrush', 'Candle')


# ----------------------------------------------------------------------------------------------
# evaluation: class-wise IoU and AP at IoU 0.5


def _ap(tp: np.ndarray, scores: np.ndarray, n_gt: int) -> float:
    """Area under the interpolated precision-recall curve (VOC/COCO style, all points)."""
    if n_gt == 0:
        return float("nan")
    if len(scores) == 0:
        return 0.0
    order = np.argsort(-scores, kind="stable")
    tp = tp[order].astype(np.float64)
    ctp, cfp = np.cumsum(tp), np.cumsum(1 - tp)
    recall, precision = ctp / n_gt, ctp / np.maximum(ctp + cfp, 1e-12)
    mrec = np.concatenate([[0.0], recall, [1.0]])
    mpre = np.concatenate([[1.0], precision, [0.0]])
    mpre = np.maximum.accumulate(mpre[::-1])[::-1]
    idx = np.flatnonzero(mrec[1:] != mrec[:-1])
    return float(np.sum((mrec[idx + 1] - mrec[idx]) * mpre[idx + 1]))


def evaluate_detections(frames: list[Frame], detections: list[list], iou_threshold: float = 0.5,
                        focus: set[int] | None = None) -> dict:
    """Mean class IoU (semantic, over classes present in the ground truth) and mean AP@IoU.

    IoU per class accumulates intersection and union over all frames (the semantic map is the
    detections painted lowest score first). AP: per class, detections ranked by score over all
    frames, each matched to the unmatched ground-truth instance of its class with the highest
    IoU (a true positive at >= `iou_threshold`), area under the interpolated precision-recall
    curve; averaged over the classes with ground truth. `per_class` has both per class name;
    `small_mean_iou` / `small_ap50` average over the SMALL_PICKUPABLES present; with `focus`
    (class ids, e.g. the interaction targets) `focus_mean_iou` / `focus_ap50` average over those
    classes only."""
    inter = np.zeros(N_CLASSES)
    union = np.zeros(N_CLASSES)
    present = np.zeros(N_CLASSES, bool)
    per_class: dict[int, list] = {}  # class -> [(score, tp)]
    n_gt = np.zeros(N_CLASSES, np.int64)
    for f, dets in zip(frames, detections):
        gt_cls = class_map(f.instances, f.objects)
        pred_cls = np.zeros_like(gt_cls)
        for c, m, _ in sorted(dets, key=lambda d: d[2]):  # higher scores painted last
            pred_cls[m] = c
        for c in np.union1d(np.unique(gt_cls), np.unique(pred_cls)):
            if c == 0:
                continue
            g, p = gt_cls == c, pred_cls == c
            inter[c] += (g & p).sum()
            union[c] += (g | p).sum()
            present[c] |= g.any()
        gts = [(class_id(cls), f.instances == iid) for iid, (_, cls) in f.objects.items()]
        gts = [g for g in gts if g[1].any()]
        for c, _ in gts:
            n_gt[c] += 1
        used = set()
        for c, m, score in sorted(dets, key=lambda d: -d[2]):
            best, best_j = 0.0, -1
            for j, (gc, gm) in enumerate(gts):
                if gc != c or j in used:
                    continue
                iou = (m & gm).sum() / max((m | gm).sum(), 1)
                if iou > best:
                    best, best_j = iou, j
            tp = best >= iou_threshold
            if tp:
                used.add(best_j)
            per_class.setdefault(c, []).append((score, tp))
    iou_c = {int(c): float(inter[c] / max(union[c], 1)) for c in np.flatnonzero(present)}
    ap_c = {}
    for c in np.flatnonzero(n_gt):
        rows = per_class.get(int(c), [])
        ap_c[int(c)] = _ap(np.array([t for _, t in rows], bool), np.array([s for s, _ in rows]), int(n_gt[c]))
    out = {"frames": len(frames), "classes": int(present.sum()),
           "mean_iou": float(np.mean(list(iou_c.values()))) if iou_c else 0.0,
           "ap50": float(np.mean(list(ap_c.values()))) if ap_c else 0.0, "gt_instances": int(n_gt.sum()),
           "detections": int(sum(len(d) for d in detections)),
           "per_class": {CLASSES[c]: {"iou": round(iou_c[c], 4), "ap50": round(ap_c[c], 4),
                                      "gt_instances": int(n_gt[c])}
                         for c in sorted(iou_c)}}
    small = sorted(c for c in (class_id(n) for n in SMALL_PICKUPABLES) if c in iou_c)
    out["small_classes"] = len(small)
    out["small_mean_iou"] = float(np.mean([iou_c[c] for c in small])) if small else 0.0
    out["small_ap50"] = float(np.mean([ap_c[c] for c in small])) if small else 0.0
    out["detections_per_instance"] = out["detections"] / max(out["gt_instances"], 1)
    if focus is not None:
        fc = sorted(c for c in focus if c in iou_c)
        out["focus_classes"] = len(fc)
        out["focus_mean_iou"] = float(np.mean([iou_c[c] for c in fc])) if fc else 0.0
        out["focus_ap50"] = float(np.mean([ap_c[c] for c in fc])) if fc else 0.0
    return out


def evaluate_interactions(interactions: list, detections: list[list], iou_threshold: float = 0.5) -> dict:
    """How often a generator's masks would let the agent act on the expert's target.

    Per interaction frame, with the target's class given (a perfect IPM): `target_recall50`,
    a detection of that class overlaps the target with IoU >= `iou_threshold`; `target_hit`,
    the most confident detection of that class (MOCA's instance association on a new class)
    selects the target under ALFRED's mask -> object rule (the instance with the highest IoU
    with the mask; here without ALFRED's held-object exclusion); `class_found`, any detection
    of that class exists (else the interaction fails with a bad mask). By action and overall."""
    rows = []
    for it, dets in zip(interactions, detections):
        inst = it.frame.instances
        target = inst == it.target
        same = [(m, s) for c, m, s in dets if c == it.class_id]
        recall = any((m & target).sum() / max((m | target).sum(), 1) >= iou_threshold for m, _ in same)
        hit = False
        if same:
            m = max(same, key=lambda d: d[1])[0]
            inter = np.bincount(inst[m].ravel(), minlength=int(inst.max()) + 1).astype(np.float64)
            inter[0] = 0
            if inter.any():
                total = np.bincount(inst.ravel(), minlength=len(inter))[:len(inter)]
                iou = inter / (total + m.sum() - inter)
                hit = int(np.argmax(iou)) == it.target
        rows.append((it.action, bool(same), recall, hit))

    def summary(rs):
        n = max(len(rs), 1)
        return {"n": len(rs), "class_found": sum(r[1] for r in rs) / n, "target_recall50": sum(r[2] for r in rs) / n,
                "target_hit": sum(r[3] for r in rs) / n}

    out = summary(rows)
    out["by_action"] = {a: summary([r for r in rows if r[0] == a]) for a in sorted({r[0] for r in rows})}
    return out



# ----------------------------------------------------------------------------------------------
# robustness: the same frames with sensor noise and with JPEG compression

PERTURBATIONS = ("clean", "noise4", "jpeg90")


def add_noise(rgb: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """(H, W, 3) uint8 with Gaussian noise of `sigma` levels per channel."""
    return np.clip(rgb.astype(np.float32) + rng.normal(0.0, sigma, rgb.shape), 0, 255).astype(np.uint8)


def jpeg(rgb: np.ndarray, quality: int) -> np.ndarray:
    """(H, W, 3) uint8 RGB through OpenCV's JPEG at `quality` (chroma subsampled, as cameras save)."""
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def perturb(rgb: np.ndarray, kind: str, rng: np.random.Generator) -> np.ndarray:
    """(H, W, 3) uint8 RGB: 'clean' as it is, 'noise4' with Gaussian noise of sigma 4 / 255 per
    channel, 'jpeg90' through JPEG at quality 90."""
    if kind == "clean":
        return rgb
    if kind == "noise4":
        return add_noise(rgb, 4.0, rng)
    if kind == "jpeg90":
        return jpeg(rgb, 90)
    raise ValueError(f"unknown perturbation {kind!r}; expected one of {', '.join(PERTURBATIONS)}")


def evaluate_robustness(detect, frames: list[Frame], seed: int = 0, clean_report: dict | None = None) -> dict:
    """`evaluate_detections` of `detect(rgb_NHW3) -> detections per frame` on the clean, the
    noisy and the JPEG-compressed frames: {kind: {mean_iou, ap50, small_mean_iou}} and each
    kind's mean IoU relative to the clean frames'. `clean_report`: the clean frames'
    `evaluate_detections` where the caller has it already (they are not detected again)."""
    out = {}
    for kind in PERTURBATIONS:
        if kind == "clean" and clean_report is not None:
            r = clean_report
        else:
            rng = np.random.default_rng(seed)
            r = evaluate_detections(frames, detect(np.stack([perturb(f.rgb, kind, rng) for f in frames])))
        out[kind] = {k: r[k] for k in ("mean_iou", "ap50", "small_mean_iou")}
    clean = out["clean"]["mean_iou"]
    for kind in PERTURBATIONS[1:]:
        out[kind]["mean_iou_vs_clean"] = out[kind]["mean_iou"] / clean if clean > 0 else 0.0
    return out
