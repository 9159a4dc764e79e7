"""Frames with ground-truth instances for perception: from the simulator, or synthetic for tests.

A frame here is what the simulator's `Observation` holds: `rgb` (H, W, 3) uint8, `instances`
(H, W) int32 (0 = no interactable object), `objects` {instance_id: (object_id, class_name)}
and, where depth was rendered, `depth` (H, W) float32 metres.
The encoder pretraining and the segmenter learn from frames of the TRAINING split only (its
scenes are the seen ones); their reported quality is measured on `valid_unseen` frames.
ALFRED's own frames (the full release's `raw_images/*.jpg`, RGB only) come from
`raw_image_frames`, for feature extraction.
"""

from __future__ import annotations

import os
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import cv2
import numpy as np

from moca_jax.alfred_spec import class_id, class_label_from_object_id, has_interaction, interaction_object_id
from moca_jax.data import schema
from moca_jax.data.features import FeatureError, feat_conv_rows


@dataclass
class Frame:
    rgb: np.ndarray  # (H, W, 3) uint8
    instances: np.ndarray  # (H, W) int32
    objects: dict  # {instance_id: (object_id, class_name)}
    depth: np.ndarray | None = None  # (H, W) float32 metres, where rendered


def as_frame(obs) -> Frame:
    """An env Observation (or a Frame) as a Frame."""
    depth = getattr(obs, "depth", None)
    return Frame(np.asarray(obs.rgb, np.uint8), np.asarray(obs.instances, np.int32), dict(obs.objects),
                 None if depth is None else np.asarray(depth, np.float32))


def class_lut(objects: dict, size: int) -> np.ndarray:
    """(size,) int32 MOCA class id of each instance id below `size` (0: background, or an id
    that `objects` does not name)."""
    lut = np.zeros(size, np.int32)
    for iid, (_, cls) in objects.items():
        if 0 < int(iid) < size:
            lut[int(iid)] = class_id(cls)
    return lut


def class_map(instances: np.ndarray, objects: dict) -> np.ndarray:
    """(H, W) int32 MOCA class ids (0 = background) of an instance frame."""
    return class_lut(objects, int(instances.max(initial=0)) + 1)[instances]


def resize_labels(labels: np.ndarray, size: int) -> np.ndarray:
    """Nearest-neighbour resize of an integer label map to (size, size), pixel centres aligned
    as in the RGB resizes (OpenCV's plain INTER_NEAREST is shifted by half a pixel)."""
    if labels.shape == (size, size):
        return labels
    return cv2.resize(labels.astype(np.int32), (size, size), interpolation=cv2.INTER_NEAREST_EXACT)


# ----------------------------------------------------------------------------------------------
# the simulator's frames


def replay(traj: dict, frame_size: int, depth: bool = False) -> list[Frame]:
    """The T+1 frames of a generated trajectory (the simulator re-renders them; with `depth`,
    their depth too)."""
    try:
        from moca_jax.env import Env, iter_trajectory_frames
    except ImportError as e:
        raise RuntimeError(f"the simulator (moca_jax.env.iter_trajectory_frames) is not available: {e}") from None
    return [as_frame(o) for o in iter_trajectory_frames(traj, frame_size, env=Env(frame_size, depth=depth))]


def grounded_replay(scenes_dir: str | os.PathLike) -> Callable[..., list[Frame]]:
    """`replay` for ALFRED's trajectories on their rebuilt floor plans (`data.source=alfred_grounded`):
    the floor plans of `scenes_dir` are read once, each call renders one trajectory's T+1 frames."""
    try:
        from moca_jax.env import Env, iter_trajectory_frames
        from moca_jax.env.scene.grounded import FloorPlans
    except ImportError as e:
        raise RuntimeError(f"the simulator (moca_jax.env) is not available: {e}") from None
    floors = FloorPlans(scenes_dir)

    def source(traj: dict, frame_size: int, depth: bool = False) -> list[Frame]:
        env = Env(frame_size, grounded_scenes=floors, depth=depth)  # one per call: threads share none
        return [as_frame(o) for o in iter_trajectory_frames(traj, frame_size, env=env)]

    return source


def config_frame_source(cfg, root: str | os.PathLike | None = None) -> Callable[..., list[Frame]] | None:
    """The frames of the config's data source when they are not the simulator's own: the grounded
    source's rebuilt floor plans (None: `replay`, or no frames for ALFRED's features)."""
    if cfg.data.source == "alfred_grounded":
        from moca_jax.env.grounded_data import scenes_dir

        return grounded_replay(scenes_dir(root or cfg.data.root))
    return None


# ----------------------------------------------------------------------------------------------
# ALFRED's raw images (the full release: <traj>/raw_images/000000000.jpg, ...)

RAW_IMAGES_DIR = "raw_images"


def raw_image_frames(traj_dir: str | os.PathLike, traj: dict) -> np.ndarray:
    """The T+1 frames of an ALFRED trajectory, `(T+1, H, W, 3)` uint8 RGB, from its raw images.

    The JPEGs in name order are laid out as the full release's feat_conv rows (one per entry of
    `traj['images']`, then 10 copies of the last frame), so they are picked by the same rule as
    convert-feat's (`feat_conv_rows`: the first image of each low action, then the last one for
    the stop; T+1 JPEGs are taken as they are). Only the picked JPEGs are decoded. A missing
    folder, a count that maps to no layout, a JPEG named otherwise than its `images` entry and
    an unreadable JPEG are each a `FeatureError` naming the folder or the file."""
    folder = Path(traj_dir) / RAW_IMAGES_DIR
    if not folder.is_dir():
        raise FeatureError(f"{folder}: no such folder; ALFRED's full release has the frames of every "
                           f"trajectory there (raw_images/000000000.jpg, ...)")
    jpegs = sorted(p for p in folder.iterdir() if p.suffix.lower() == ".jpg")
    images = traj.get("images") if isinstance(traj.get("images"), list) else None
    n = len(traj["plan"]["low_actions"]) + 1
    idx, layout = feat_conv_rows(len(jpegs), n, images, where=str(folder), items="JPEGs")
    if layout == "full":  # JPEG i is traj['images'][i] (named .png there: ALFRED saved them as .jpg)
        for i in idx[:-1]:
            name = images[i].get("image_name")
            if name and jpegs[i].stem != Path(name).stem:
                raise FeatureError(f"{jpegs[i]}: JPEG {i} in name order, but traj_data['images'][{i}] is {name!r} "
                                   f"(expected {Path(name).stem}.jpg); is a JPEG missing or renamed?")
    frames: list[np.ndarray] = []
    for i in idx:
        bgr = cv2.imread(str(jpegs[i]), cv2.IMREAD_COLOR)
        if bgr is None:
            raise FeatureError(f"{jpegs[i]}: not a readable JPEG (OpenCV could not decode it)")
        if frames and bgr.shape != frames[0].shape:
            raise FeatureError(f"{jpegs[i]}: {bgr.shape[1]}x{bgr.shape[0]} pixels, but {jpegs[idx[0]].name} is "
                               f"{frames[0].shape[1]}x{frames[0].shape[0]}; expected one size per trajectory")
        frames.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    return np.stack(frames)


def trajectory_rng(seed: int, name: str) -> np.random.Generator:
    return np.random.default_rng([seed & 0xFFFFFFFF, zlib.crc32(name.encode())])


def sample_frames(root: str | os.PathLike, split: str, *, max_frames: int, stride: int, frame_size: int,
                  splits_file: str = "", seed: int = 0,
                  frame_source: Callable[[dict, int], list] | None = None) -> Iterator[Frame]:
    """Every `stride`-th frame of the split's trajectories (shuffled order, at most `max_frames`)."""
    source = frame_source or replay
    refs = list(schema.iter_split(root, schema.resolve_splits_file(root, splits_file or None), split))
    if not refs:
        raise ValueError(f"{root}: split {split!r} has no trajectories to learn perception from")
    order = np.random.default_rng(seed).permutation(len(refs))
    n = 0
    for i in order:
        ref = refs[int(i)]
        frames = source(ref.load(), frame_size)
        offset = int(trajectory_rng(seed, ref.task).integers(stride))
        for f in frames[offset::stride]:
            yield as_frame(f)
            n += 1
            if n >= max_frames:
                return


@dataclass
class Interaction:
    """The frame before an expert interaction and the instance it acts on."""

    frame: Frame
    target: int  # instance id of the target object in `frame.instances`
    class_id: int  # MOCA's class of the target (what the IPM predicts)
    action: str


def interaction_frames(root: str | os.PathLike, split: str, *, max_frames: int, frame_size: int,
                       splits_file: str = "", seed: int = 0,
                       frame_source: Callable[[dict, int], list] | None = None) -> list[Interaction]:
    """The frames in which the split's experts interact (Pickup, Put, Open, Toggle, Slice, ...),
    with the target object's instance: what a mask generator must get right for the agent."""
    source = frame_source or replay
    refs = list(schema.iter_split(root, schema.resolve_splits_file(root, splits_file or None), split))
    seen, out = set(), []
    for i in np.random.default_rng(seed).permutation(len(refs)):
        ref = refs[int(i)]
        if ref.task in seen:  # the split file lists a trajectory once per annotation
            continue
        seen.add(ref.task)
        traj = ref.load()
        frames = None
        for k, low in enumerate(traj["plan"]["low_actions"]):
            action = low["discrete_action"]["action"]
            if not has_interaction(action):
                continue
            frames = frames if frames is not None else source(traj, frame_size)
            f = as_frame(frames[k])
            oid = interaction_object_id(low)
            iids = [iid for iid, (o, _) in f.objects.items() if o == oid and (f.instances == iid).any()]
            if not iids:  # not visible in the frame (cannot happen for the simulator's experts)
                continue
            out.append(Interaction(f, int(iids[0]), class_id(class_label_from_object_id(oid)), action))
            if len(out) >= max_frames:
                return out
    return out


# ----------------------------------------------------------------------------------------------
# synthetic frames (tests; development without the simulator)

# Classes that synthetic frames draw (an arbitrary but fixed handful, each with its own colour).
SYNTH_CLASSES = ("Apple", "Mug", "Fridge", "Cabinet", "Microwave", "Knife", "Bowl", "SinkBasin")


def _class_colour(name: str) -> np.ndarray:
    """A saturated colour per class (backgrounds are grey), so small nets can learn the task."""
    hue = zlib.crc32(name.encode()) % 180
    hsv = np.array([[[hue, 220, 200]]], np.uint8)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0].astype(np.int64)


def synthetic_frame(rng: np.random.Generator, size: int = 64, n_objects: int = 4,
                    classes: tuple[str, ...] = SYNTH_CLASSES) -> Frame:
    """A floor/wall background and `n_objects` rectangles/ellipses with class-specific colours."""
    h = w = size
    rgb = np.empty((h, w, 3), np.uint8)
    horizon = int(rng.integers(h // 3, 2 * h // 3))
    rgb[:horizon] = rng.integers(150, 200)  # grey wall
    rgb[horizon:] = rng.integers(60, 110)  # grey floor
    instances = np.zeros((h, w), np.int32)
    objects = {}
    for k in range(1, n_objects + 1):
        name = classes[int(rng.integers(len(classes)))]
        ch, cw = (int(v) for v in rng.integers(size // 8, size // 3, 2))
        y, x = int(rng.integers(0, h - ch)), int(rng.integers(0, w - cw))
        region = np.zeros((h, w), np.uint8)
        if rng.random() < 0.5:
            region[y:y + ch, x:x + cw] = 1
        else:
            cv2.ellipse(region, (x + cw // 2, y + ch // 2), (cw // 2, ch // 2), 0, 0, 360, 1, -1)
        m = region.astype(bool)
        if m.sum() < 4:
            continue
        rgb[m] = np.clip(_class_colour(name) + rng.integers(-10, 11, 3), 0, 255)
        instances[m] = k
        objects[k] = (f"{name}|{k}|0|0", name)
    objects = {k: v for k, v in objects.items() if (instances == k).any()}  # fully occluded ones go
    noise = rng.integers(-6, 7, rgb.shape)
    rgb = np.clip(rgb.astype(np.int32) + noise, 0, 255).astype(np.uint8)
    return Frame(rgb, instances, objects)


def synthetic_frames(n: int, size: int = 64, seed: int = 0, **kw) -> list[Frame]:
    rng = np.random.default_rng(seed)
    return [synthetic_frame(rng, size, **kw) for _ in range(n)]


__all__ = ["Frame", "Interaction", "interaction_frames", "as_frame", "class_lut", "class_map", "resize_labels",
           "replay",
           "RAW_IMAGES_DIR", "raw_image_frames",
           "sample_frames", "synthetic_frame", "synthetic_frames", "SYNTH_CLASSES"]
