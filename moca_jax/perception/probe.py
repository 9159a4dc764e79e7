"""Linear probes of the frozen features: what ONE frame's features tell about what the policy needs.

The policy sees the world only through the stored features (`<traj>/features/orig.npy`, frame t
before low action t, the last frame after the final action). Two linear probes measure how much
of what it needs can be read from a single frame's features, with no language and no memory:

1. `next_action`: the expert's next low action (ALFRED's 12 low actions, and `<<stop>>` for the
   final frame), by a softmax regression on the frame's flattened features.
2. `target_visible`: whether the class of the object of the trajectory's NEXT interaction (the
   first interactive low action at or after frame t; its objectId, the receptacle for
   PutObject, as MOCA labels it) has at least one pixel in the frame, from the frame's features
   and that class as a one-hot. Visibility is a question about the whole frame, so the features
   are max-pooled over the grid cells (z: one value per channel), and the probe is a logistic
   regression on z, the one-hot and their product,
   `logit = z . (u + V[class]) + a + c[class]`: the class picks its own weights, so the probe
   has to read that class's presence from the features (a linear model on the features and
   the one-hot side by side could only add a class prior). Frames after the last interaction
   have no next target and are left out. The truth comes from the instance map of the frame
   the simulator re-renders (`frames.replay`), at `env.frame_size`.

Inputs are standardised with the training frames' statistics. Each probe is fitted on the
training split by minibatch Adam (cosine-decayed learning rate, fixed seed), in NumPy, for each
L2 strength of a small grid at once; the strength with the lowest loss on a held-out fifth of
the training trajectories is kept and refitted on all training frames. Scores on the training
frames and on each validation split come with baselines: the split's own majority class (the
best constant answer for that split) and balanced accuracy (mean recall over the classes
present; a constant answer gets 1 / classes), and for `target_visible` the class prior (per
target class, the training frames' more frequent answer: what the one-hot alone gives).

Frames are taken trajectory by trajectory, in a seeded random order, until a split's frame
budget is spent (whole trajectories, the last one cut short): the visibility needs the replay
of every trajectory used (a few ms per frame), and that, not the fitting, is most of the time.

CLI: `python -m moca_jax.perception probe --config C [--max-train N] [--out results.json]`.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from moca_jax.alfred_spec import (CLASSES, LOW_ACTIONS, STOP, class_id, class_label_from_object_id, has_interaction,
                                  interaction_object_id)
from moca_jax.data import schema
from moca_jax.data.features import FeatureError, FeatureStore
from moca_jax.perception.frames import class_map, replay, trajectory_rng
from moca_jax.perception.semantic import semantic_channels
from moca_jax.util import format_table, progress_bar, write_json

ACTION_LABELS: tuple[str, ...] = LOW_ACTIONS + (STOP,)
ACTION_INDEX = {a: i for i, a in enumerate(ACTION_LABELS)}
N_CLASSES = len(CLASSES)
VARIANT = "orig"


class ProbeError(ValueError):
    """Missing or inconsistent inputs of the probe (features, trajectories)."""


@dataclass(frozen=True)
class ProbeSettings:
    max_train: int = 20000  # frames of the training split
    max_valid: int = 5000  # frames of each validation split
    steps: int = 300  # Adam steps per fit
    batch_size: int = 512  # frames per step (full batch when fewer)
    lr: float = 1e-2  # peak learning rate (cosine decay to 0)
    # L2 strengths tried (loss = mean cross-entropy + l2 / 2 * |weights|^2): each probe takes
    # the one with the lowest loss on `holdout` of the training trajectories, then is refitted
    # on all training frames. One value: no choice.
    l2: tuple[float, ...] = (1e-3, 3e-3, 1e-2, 3e-2, 0.1, 0.3, 1.0, 3.0, 10.0)
    holdout: float = 0.2
    seed: int = 0


@dataclass
class SplitFrames:
    """The probe's inputs for the frames of one split (rows: frames)."""

    split: str
    features: np.ndarray  # (N, h*w*C) float32, flattened (standardised in place by the probe)
    action: np.ndarray  # (N,) int32 index into ACTION_LABELS
    target_class: np.ndarray  # (N,) int32 MOCA class of the next interaction's object; -1: none
    visible: np.ndarray  # (N,) bool: target_class has pixels in the frame (False where none)
    traj: np.ndarray  # (N,) int32: which of the split's used trajectories the frame is from
    feature_shape: tuple[int, int, int]  # (h, w, C) of one frame

    @property
    def trajectories(self) -> int:
        return int(self.traj.max()) + 1 if len(self.traj) else 0


# ----------------------------------------------------------------------------------------------
# targets


def frame_actions(traj: dict) -> np.ndarray:
    """(T+1,) int32: index in ACTION_LABELS of low action t; `<<stop>>` for the final frame."""
    out = []
    for k, low in enumerate(traj["plan"]["low_actions"]):
        action = low["discrete_action"]["action"]
        if action not in ACTION_INDEX:
            raise ProbeError(f"trajectory {traj.get('task_id')!r}: plan.low_actions[{k}] is {action!r}, "
                             f"expected one of {', '.join(LOW_ACTIONS)}")
        out.append(ACTION_INDEX[action])
    return np.array(out + [ACTION_INDEX[STOP]], np.int32)


def next_interaction_classes(traj: dict) -> np.ndarray:
    """(T+1,) int32: per frame t, the MOCA class of the object of the first interaction at or
    after low action t (its objectId; the receptacle for PutObject); -1 after the last one."""
    lows = traj["plan"]["low_actions"]
    out = np.full(len(lows) + 1, -1, np.int32)
    nxt = -1
    for k in range(len(lows) - 1, -1, -1):
        if has_interaction(lows[k]["discrete_action"]["action"]):
            oid = interaction_object_id(lows[k])
            try:
                nxt = class_id(class_label_from_object_id(oid))
            except KeyError as e:
                raise ProbeError(f"trajectory {traj.get('task_id')!r}: plan.low_actions[{k}] acts on {oid!r}: "
                                 f"{e.args[0]}") from None
        out[k] = nxt
    return out


def class_visible(frame, cls: int) -> bool:
    """Whether MOCA class `cls` has at least one pixel in the frame's instance map."""
    return cls >= 0 and bool((class_map(np.asarray(frame.instances), frame.objects) == cls).any())


# ----------------------------------------------------------------------------------------------
# loading


def expected_grid(cfg) -> tuple[int, int, int] | None:
    """The per-frame feature shape the config's `perception.mode` makes (None: not checked)."""
    if cfg.data.source == "alfred":
        return None
    p = cfg.perception
    if p.mode in ("semantic", "predicted"):
        return (p.semantic_grid, p.semantic_grid, semantic_channels(p.semantic_depth))
    from moca_jax.perception.resnet import feature_channels, output_grid

    g = output_grid(p.image_size)
    return (g, g, feature_channels(p.encoder_width))


def load_split(root: str | os.PathLike, split_file: Path, split: str, *, max_frames: int, frame_size: int,
               seed: int = 0, grid: tuple[int, int, int] | None = None, grid_source: str = "",
               visibility: bool = True, hint: str = "", progress: bool = False,
               frame_source: Callable[[dict, int], list] | None = None) -> SplitFrames:
    """At most `max_frames` frames of `split` (whole trajectories in a seeded random order) with
    their 'orig' features and targets. `grid` is the per-frame shape the features must have
    (`grid_source` says whose it is); `hint` is the command that makes the features."""
    source = frame_source or replay
    refs = list(schema.iter_split(root, split_file, split))
    order = trajectory_rng(seed, split).permutation(len(refs))
    feats, actions, classes, visible, which = [], [], [], [], []
    n = used = 0
    shape = grid
    bar = progress_bar(total=max_frames, unit="frame", desc=f"probe {split}", disable=not progress)
    for i in order:
        if n >= max_frames:
            break
        ref = refs[int(i)]
        traj = ref.load()
        length = len(traj["plan"]["low_actions"]) + 1
        try:
            arr = FeatureStore(ref.dir).read(VARIANT, length=length, grid=shape)
        except FeatureError as e:
            whose = f" ({grid_source})" if grid_source and FeatureStore(ref.dir).has(VARIANT) else ""
            raise ProbeError(f"{e}{whose}{'; make the features with `' + hint + '`' if hint else ''}") from None
        shape = tuple(arr.shape[1:])
        take = min(length, max_frames - n)
        act = frame_actions(traj)
        cls = next_interaction_classes(traj)
        vis = np.zeros(length, bool)
        if visibility:
            frames = source(traj, frame_size)
            if len(frames) != length:
                raise ProbeError(f"{ref.path}: the replay gave {len(frames)} frames, expected {length} "
                                 "(len(low_actions) + 1)")
            vis = np.array([class_visible(f, int(c)) for f, c in zip(frames, cls)], bool)
        feats.append(np.asarray(arr[:take], np.float32).reshape(take, -1))
        actions.append(act[:take])
        classes.append(cls[:take])
        visible.append(vis[:take])
        which.append(np.full(take, used, np.int32))
        n += take
        used += 1
        bar.update(take)
    bar.close()
    if not n:
        raise ProbeError(f"{root}: split {split!r} has no frames to probe")
    return SplitFrames(split, np.concatenate(feats), np.concatenate(actions), np.concatenate(classes),
                       np.concatenate(visible), np.concatenate(which), shape)


# ----------------------------------------------------------------------------------------------
# fitting (NumPy: OpenBLAS runs these tall, narrow matmuls several times faster than XLA's CPU
# backend). Every L2 strength of the grid is fitted at once, on the same minibatches: the
# parameters gain a leading (L,) axis, and since a step's cost is reading the batch, the grid
# costs little more than one fit.


def _batches(n: int, steps: int, batch_size: int, seed: int) -> np.ndarray:
    """(steps, B) row indices: consecutive slices of per-epoch permutations (B = min(batch, n))."""
    b = min(batch_size, n)
    rng = np.random.default_rng(seed)
    per_epoch = n // b
    epochs = -(-steps // per_epoch)
    idx = np.concatenate([rng.permutation(n)[:per_epoch * b] for _ in range(epochs)])
    return idx[:steps * b].reshape(steps, b)


class _Adam:
    """Adam (optax's defaults) with a cosine-decayed learning rate, on a dict of arrays."""

    def __init__(self, params: dict, lr: float, steps: int, b1: float = 0.9, b2: float = 0.999, eps: float = 1e-8):
        self.lr, self.steps, self.b1, self.b2, self.eps = lr, steps, b1, b2, eps
        self.m = {k: np.zeros_like(v) for k, v in params.items()}
        self.v = {k: np.zeros_like(v) for k, v in params.items()}
        self.t = 0

    def update(self, params: dict, grads: dict) -> None:
        lr = self.lr * 0.5 * (1 + np.cos(np.pi * min(self.t, self.steps) / self.steps))
        self.t += 1
        c1, c2 = 1 - self.b1 ** self.t, 1 - self.b2 ** self.t
        for k, g in grads.items():
            m, v = self.m[k], self.v[k]
            m *= self.b1
            m += (1 - self.b1) * g
            v *= self.b2
            v += (1 - self.b2) * np.square(g)
            params[k] -= ((lr / c1) * m / (np.sqrt(v / c2) + self.eps)).astype(params[k].dtype)


def softmax_xent(z: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-row cross-entropy of logits (..., K) against labels (...), and its gradient."""
    z = z - z.max(-1, keepdims=True)
    p = np.exp(z)
    p /= p.sum(-1, keepdims=True)
    picked = np.take_along_axis(p, y[..., None], -1)[..., 0]
    loss = -np.log(np.maximum(picked, 1e-30))
    np.put_along_axis(p, y[..., None], picked[..., None] - 1, -1)
    return loss, p


def sigmoid_xent(z: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-element binary cross-entropy of logits against 0/1 targets, and its gradient."""
    return np.logaddexp(0, z) - t * z, 0.5 * (1 + np.tanh(0.5 * z)) - t


def fit_action_probes(X: np.ndarray, y: np.ndarray, l2s: Sequence[float], settings: ProbeSettings) -> dict:
    """Softmax regressions `logits = X @ W[l] + b[l]` over ACTION_LABELS, one per L2 strength:
    W (L, D, K), b (L, K)."""
    s, L, k, d = settings, len(l2s), len(ACTION_LABELS), X.shape[1]
    lam = np.asarray(l2s, np.float32)[None, :, None]
    p = {"W": np.zeros((d, L, k), np.float32), "b": np.zeros((L, k), np.float32)}
    opt = _Adam(p, s.lr, s.steps)
    for idx in _batches(len(X), s.steps, s.batch_size, s.seed):
        xb = X[idx]
        z = (xb @ p["W"].reshape(d, L * k)).reshape(len(idx), L, k) + p["b"]
        _, g = softmax_xent(z, np.repeat(y[idx][:, None], L, 1))
        g /= len(idx)
        opt.update(p, {"W": (xb.T @ g.reshape(len(idx), L * k)).reshape(d, L, k) + lam * p["W"], "b": g.sum(0)})
    return {"W": np.ascontiguousarray(p["W"].transpose(1, 0, 2)), "b": p["b"]}


def action_logits(params: dict, X: np.ndarray) -> np.ndarray:
    """(N, K) logits of one probe ({W: (D, K), b: (K,)}), or (L, N, K) of a grid."""
    W, b = params["W"], params["b"]
    return X @ W + b if W.ndim == 2 else np.stack([X @ w + c for w, c in zip(W, b)])


def pool_cells(features: np.ndarray, shape: tuple[int, int, int]) -> np.ndarray:
    """(N, h*w*C) flattened features -> (N, C): the maximum over the grid cells."""
    return features.reshape(len(features), shape[0] * shape[1], shape[2]).max(1)


def fit_visible_probes(Z: np.ndarray, cls: np.ndarray, y: np.ndarray, l2s: Sequence[float],
                       settings: ProbeSettings) -> dict:
    """Logistic regressions on pooled features z, the class one-hot and their product:
    `logit = z . (u[l] + V[l, cls]) + a[l] + c[l, cls]`, one per L2 strength (on u, V and c;
    a class never seen in training gets the shared u and a): u (L, C), V (L, N_CLASSES, C),
    a (L,), c (L, N_CLASSES)."""
    s, L, d = settings, len(l2s), Z.shape[1]
    lam = np.asarray(l2s, np.float32)
    p = {"u": np.zeros((L, d), np.float32), "V": np.zeros((L, N_CLASSES, d), np.float32),
         "a": np.zeros(L, np.float32), "c": np.zeros((L, N_CLASSES), np.float32)}
    opt = _Adam(p, s.lr, s.steps)
    for idx in _batches(len(Z), s.steps, s.batch_size, s.seed):
        idx = idx[np.argsort(cls[idx], kind="stable")]  # the batch in runs of one class
        zb, kb, tb = Z[idx], cls[idx], y[idx].astype(np.float32)
        present, starts = np.unique(kb, return_index=True)
        segments = list(zip(present, starts, np.append(starts[1:], len(kb))))
        logit = np.empty((len(kb), L), np.float32)
        for k, a, e in segments:
            logit[a:e] = zb[a:e] @ (p["u"] + p["V"][:, k]).T + p["a"] + p["c"][:, k]
        _, g = sigmoid_xent(logit, tb[:, None])
        g /= len(kb)
        gw = np.stack([g[a:e].T @ zb[a:e] for _, a, e in segments], 1)  # (L, classes here, C)
        gV = lam[:, None, None] * p["V"]
        gV[:, present] += gw
        gc = lam[:, None] * p["c"]
        gc[:, present] += np.stack([g[a:e].sum(0) for _, a, e in segments], 1)
        opt.update(p, {"u": gw.sum(1) + lam[:, None] * p["u"], "V": gV, "a": g.sum(0), "c": gc})
    return p


def visible_logits(params: dict, Z: np.ndarray, cls: np.ndarray) -> np.ndarray:
    """(L, N) logits of a grid of visibility probes (params with the leading L axis)."""
    u, V, c = params["u"], params["V"], params["c"]
    out = Z @ u.T + params["a"] + c[:, cls].T  # (N, L)
    for k in np.unique(cls):
        rows = cls == k
        out[rows] += Z[rows] @ V[:, k].T
    return out.T


def _select(params: dict, index: int) -> dict:
    return {k: v[index:index + 1] for k, v in params.items()}


# ----------------------------------------------------------------------------------------------
# scores


def balanced_accuracy(truth: np.ndarray, pred: np.ndarray) -> float:
    """Mean over the classes present in `truth` of the fraction of them predicted right."""
    return float(np.mean([(pred[truth == c] == c).mean() for c in np.unique(truth)]))


def scores(truth: np.ndarray, pred: np.ndarray, labels: Sequence[str]) -> dict:
    """Accuracy, balanced accuracy and the split's own majority-class baseline."""
    counts = np.bincount(truth, minlength=len(labels))
    major = int(counts.argmax())
    return {"frames": int(len(truth)), "accuracy": float((pred == truth).mean()),
            "balanced_accuracy": balanced_accuracy(truth, pred),
            "majority_accuracy": float(counts[major] / len(truth)), "majority_label": labels[major]}


def holdout(traj: np.ndarray, fraction: float, seed: int) -> np.ndarray:
    """(N,) bool: the frames of a seeded `fraction` of the trajectories (at least one, and at
    least one left out of it)."""
    n = int(traj.max()) + 1
    if n < 2:
        raise ProbeError("choosing the L2 strength needs at least 2 training trajectories (one held out); "
                         "give a single value with --l2")
    k = min(max(1, round(fraction * n)), n - 1)
    held = np.random.default_rng([seed, 1]).permutation(n)[:k]
    return np.isin(traj, held)


def _choose(l2s: Sequence[float], losses: Sequence[float], accs: Sequence[float]) -> tuple[int, list]:
    """The L2 strength with the lowest held-out loss (ties: the stronger), and the grid's record."""
    best = min(range(len(l2s)), key=lambda i: (round(losses[i], 6), -l2s[i]))
    return best, [{"l2": float(a), "holdout_loss": float(b), "holdout_accuracy": float(c)}
                  for a, b, c in zip(l2s, losses, accs)]


def standardise(train: np.ndarray, *others: np.ndarray) -> None:
    """In place: subtract the training rows' mean, divide by their deviation per dimension,
    floored at the mean deviation over dimensions (a dimension that is rarely non-zero, e.g.
    a rare class, is not blown up into a few huge values)."""
    mean = train.mean(0, dtype=np.float64).astype(np.float32)
    std = train.std(0, dtype=np.float64).astype(np.float32)
    std = np.maximum(std, max(float(std.mean()), 1e-6))
    for a in (train, *others):
        a -= mean
        a /= std


# ----------------------------------------------------------------------------------------------
# the probe


def run_probe(cfg, settings: ProbeSettings = ProbeSettings(), *, root: str | os.PathLike | None = None,
              hint: str = "", progress: bool = True,
              frame_source: Callable[[dict, int], list] | None = None) -> dict:
    """Fit both probes on the training split's 'orig' features and score them on it and on
    `cfg.data.valid_splits`; returns the report (see `format_report`)."""
    t0 = time.perf_counter()
    s = settings
    root = Path(root or cfg.data.root)
    hint = hint or f"python train.py --config <config> --set data.root={root} --prepare-only"
    try:
        split_file = schema.resolve_splits_file(root, cfg.data.splits_file or None)
    except schema.DataError as e:
        raise ProbeError(f"{e}; make the data with `{hint}`") from None
    visibility = cfg.data.source != "alfred"  # ALFRED's roots have no frames to re-render
    grid = expected_grid(cfg)
    l2s = tuple(float(v) for v in s.l2)
    data = {}
    for split in [cfg.data.train_split, *cfg.data.valid_splits]:
        budget = s.max_train if split == cfg.data.train_split else s.max_valid
        data[split] = load_split(root, split_file, split, max_frames=budget, frame_size=cfg.env.frame_size,
                                 seed=s.seed, grid=grid, grid_source=f"what perception.mode="
                                 f"{cfg.perception.mode!r} of this config makes", visibility=visibility, hint=hint,
                                 progress=progress, frame_source=frame_source)
    train = data[cfg.data.train_split]
    shape = train.feature_shape
    held = holdout(train.traj, s.holdout, s.seed) if len(l2s) > 1 else None
    t_load = time.perf_counter() - t0

    # 1. next action, from the flattened features
    t = time.perf_counter()
    pooled = {k: pool_cells(d.features, shape) for k, d in data.items()} if visibility else {}
    standardise(train.features, *(d.features for k, d in data.items() if k != cfg.data.train_split))
    X, y = train.features, train.action
    if held is None:
        best, grid_record = 0, []
    else:
        cand = fit_action_probes(X[~held], y[~held], l2s, s)
        logits = action_logits(cand, X[held])
        losses = [float(softmax_xent(z, y[held])[0].mean()) for z in logits]
        accs = [float((z.argmax(-1) == y[held]).mean()) for z in logits]
        best, grid_record = _choose(l2s, losses, accs)
    params = fit_action_probes(X, y, [l2s[best]], s)
    action = {"labels": list(ACTION_LABELS), "l2": l2s[best], "l2_grid": grid_record, "splits": {}}
    for split, d in data.items():
        action["splits"][split] = scores(d.action, action_logits(params, d.features)[0].argmax(-1), ACTION_LABELS)
    action["seconds"] = time.perf_counter() - t

    # 2. the next interaction's target class visible, from the pooled features and the class
    visible = {"splits": {}}
    if not visibility:
        visible["skipped"] = "data.source='alfred': no simulator frames to tell visibility from"
    else:
        t = time.perf_counter()
        rows = {k: d.target_class >= 0 for k, d in data.items()}
        Z = {k: pooled[k][rows[k]] for k in data}
        standardise(Z[cfg.data.train_split], *(z for k, z in Z.items() if k != cfg.data.train_split))
        r = rows[cfg.data.train_split]
        if not r.any():
            raise ProbeError(f"{root}: no training frame precedes an interaction")
        zt, kt, vt = Z[cfg.data.train_split], train.target_class[r], train.visible[r]
        if held is None:
            vbest, vgrid = 0, []
        else:
            h = held[r]
            if h.all() or not h.any():
                raise ProbeError("the held-out training trajectories leave no frame before an interaction on one "
                                 "side; give a single value with --l2")
            cand = fit_visible_probes(zt[~h], kt[~h], vt[~h], l2s, s)
            logits = visible_logits(cand, zt[h], kt[h])
            losses = [float(sigmoid_xent(q, vt[h])[0].mean()) for q in logits]
            accs = [float(((q > 0) == vt[h]).mean()) for q in logits]
            vbest, vgrid = _choose(l2s, losses, accs)
        vparams = fit_visible_probes(zt, kt, vt, [l2s[vbest]], s)
        # the class prior: per target class, the training frames' more frequent answer
        pos = np.bincount(kt, weights=vt, minlength=N_CLASSES)
        tot = np.bincount(kt, minlength=N_CLASSES)
        prior = np.where(tot > 0, pos * 2 >= tot, vt.mean() >= 0.5)
        visible.update(l2=l2s[vbest], l2_grid=vgrid)
        for split, d in data.items():
            rr = rows[split]
            if not rr.any():
                visible["splits"][split] = {"frames": 0}
                continue
            cls, truth = d.target_class[rr], d.visible[rr].astype(np.int64)
            pred = (visible_logits(vparams, Z[split], cls)[0] > 0).astype(np.int64)
            sc = scores(truth, pred, ("not visible", "visible"))
            sc.update(positive_rate=float(truth.mean()),
                      class_prior_accuracy=float((prior[cls] == truth).mean()),
                      target_classes=int(len(np.unique(cls))),
                      frames_of_classes_not_in_train=int((tot[cls] == 0).sum()))
            visible["splits"][split] = sc
        visible["seconds"] = time.perf_counter() - t

    return {
        "root": str(root), "config": cfg.name, "perception_mode": cfg.perception.mode, "variant": VARIANT,
        "feature_shape": [int(v) for v in shape], "dims": int(np.prod(shape)),
        "settings": {"max_train": s.max_train, "max_valid": s.max_valid, "steps": s.steps,
                     "batch_size": s.batch_size, "lr": s.lr, "l2_grid": list(l2s), "holdout": s.holdout,
                     "seed": s.seed},
        "frames": {k: int(len(d.action)) for k, d in data.items()},
        "trajectories": {k: d.trajectories for k, d in data.items()},
        "probes": {"next_action": action, "target_visible": visible},
        "seconds": {"load": t_load, "total": time.perf_counter() - t0},
    }


def _pct(v):
    return None if v is None else round(100.0 * v, 1)


def format_report(report: dict) -> str:
    """The report as a table: one row per probe and split, accuracies in %."""
    rows = []
    for name, probe in (("next action", report["probes"]["next_action"]),
                        ("target visible", report["probes"]["target_visible"])):
        for split, sc in probe["splits"].items():
            rows.append({"probe": name, "split": split, "frames": sc.get("frames", 0),
                         "acc %": _pct(sc.get("accuracy")), "majority %": _pct(sc.get("majority_accuracy")),
                         "balanced acc %": _pct(sc.get("balanced_accuracy")),
                         "class prior %": _pct(sc.get("class_prior_accuracy")),
                         "majority": sc.get("majority_label"), "l2": probe.get("l2")})
    st = report["settings"]
    head = (f"{report['root']}: '{report['variant']}' features, perception.mode={report['perception_mode']}, "
            f"{'x'.join(map(str, report['feature_shape']))} per frame; linear probes fitted on "
            f"{report['frames'].get('train', 0):,} training frames ({st['steps']} Adam steps of {st['batch_size']}, "
            f"L2 chosen on held-out training trajectories)")
    skipped = report["probes"]["target_visible"].get("skipped")
    return head + "\n" + format_table(rows) + (f"\ntarget visible: skipped ({skipped})" if skipped else "")


def write_report(path: str | os.PathLike, report: dict) -> Path:
    """Write the report as JSON, atomically (temp file, then rename)."""
    return write_json(path, report, indent=1, sort_keys=False)


__all__ = ["ProbeSettings", "ProbeError", "SplitFrames", "ACTION_LABELS", "run_probe", "format_report",
           "write_report", "load_split", "frame_actions", "next_interaction_classes", "class_visible",
           "fit_action_probes", "fit_visible_probes", "action_logits", "visible_logits", "pool_cells",
           "standardise", "holdout", "scores", "balanced_accuracy"]
