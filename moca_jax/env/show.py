"""Render an expert episode to an animated GIF: frames, instruction being followed, masks.

Each frame is the observation before a low action, with the interaction mask of that action
drawn over it (tinted and outlined), and a caption panel with the goal, the step instruction of
the current subgoal (the annotation's `high_descs[high_idx]`) and the action. The last frame is
the final state. OpenCV writes the file: an animated GIF, or an MP4 video (smaller for long
episodes), by the output's suffix.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from moca_jax import alfred_spec as spec
from moca_jax.env.env import Env, is_grounded, iter_trajectory_frames
from moca_jax.env.grounded_data import scenes_dir
from moca_jax.env.trajectory import rle_decode
from moca_jax.util import atomic_path

MASK_COLOUR = (255, 40, 200)  # RGB tint of the interaction mask
PANEL_COLOUR = (20, 20, 24)


# ----------------------------------------------------------------------------------------------
# writing: OpenCV's animated-GIF writer and its video writer

VIDEO_SUFFIXES = (".gif", ".mp4")
MP4_FOURCC = "mp4v"  # MPEG-4 part 2: in every OpenCV build with FFmpeg (H.264 encoders often are not)


def _check_frames(frames: list[np.ndarray], what: str) -> tuple[int, int]:
    if not frames:
        raise ValueError(f"{what}: no frames")
    h, w = frames[0].shape[:2]
    for f in frames:
        if f.shape[:2] != (h, w):
            raise ValueError(f"{what}: frame of shape {f.shape} differs from {(h, w)}")
    return h, w


def write_gif(path, frames: list[np.ndarray], fps: float = 4.0) -> Path:
    """Write RGB uint8 frames (all the same size) as a looping GIF (`cv2.imwriteanimation`),
    atomically."""
    _check_frames(frames, "write_gif")
    if not hasattr(cv2, "imwriteanimation"):
        raise RuntimeError(f"OpenCV {cv2.__version__} cannot write animated GIFs (cv2.imwriteanimation "
                           "needs OpenCV >= 5.1, as pyproject.toml pins)")
    animation = cv2.Animation()
    animation.loop_count = 0  # loop forever
    animation.frames = [cv2.cvtColor(np.ascontiguousarray(f), cv2.COLOR_RGB2BGR) for f in frames]
    animation.durations = [max(20, int(round(1000 / fps)))] * len(frames)  # ms; GIF counts in 10 ms
    path = Path(path)
    with atomic_path(path, suffix=".gif") as tmp:
        if not cv2.imwriteanimation(str(tmp), animation):
            raise RuntimeError(f"OpenCV could not write the GIF {str(path)!r}")
    return path


def write_mp4(path, frames: list[np.ndarray], fps: float = 4.0) -> Path:
    """Write RGB uint8 frames (all the same size) as an MP4 video (`cv2.VideoWriter`), atomically:
    much smaller than a GIF for long episodes. Odd sides are padded by one pixel (the codec
    works on even sizes)."""
    h, w = _check_frames(frames, "write_mp4")
    pad = ((0, h % 2), (0, w % 2), (0, 0))
    path = Path(path)
    with atomic_path(path, suffix=".mp4") as tmp:
        writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*MP4_FOURCC), float(fps), (w + w % 2, h + h % 2))
        if not writer.isOpened():
            raise RuntimeError(
                f"OpenCV {cv2.__version__} cannot write MP4 ({MP4_FOURCC}) video: is it built with FFmpeg?")
        try:
            for f in frames:
                writer.write(cv2.cvtColor(np.pad(f, pad, mode="edge"), cv2.COLOR_RGB2BGR))
        finally:
            writer.release()
    return path


def write_video(path, frames: list[np.ndarray], fps: float = 4.0) -> Path:
    """Frames as `.gif` or `.mp4`, by the suffix of `path`."""
    suffix = Path(path).suffix.lower()
    if suffix == ".gif":
        return write_gif(path, frames, fps)
    if suffix == ".mp4":
        return write_mp4(path, frames, fps)
    raise ValueError(f"{str(path)!r}: expected a {' or '.join(VIDEO_SUFFIXES)} file")


# ----------------------------------------------------------------------------------------------
# drawing


def draw_mask(rgb: np.ndarray, mask: np.ndarray, colour=MASK_COLOUR) -> np.ndarray:
    """Tint the mask's pixels and outline them."""
    out = rgb.copy()
    m = mask.astype(bool)
    out[m] = (0.45 * out[m] + 0.55 * np.array(colour)).astype(np.uint8)
    contours, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(out, contours, -1, colour, 1)
    return out


def _wrap(text: str, width: int, scale: float) -> list[str]:
    """Greedy word wrap by the rendered text width."""
    rows, cur = [], ""
    for word in text.split():
        trial = f"{cur} {word}".strip()
        if cur and cv2.getTextSize(trial, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)[0][0] > width - 8:
            rows.append(cur)
            cur = word
        else:
            cur = trial
    return rows + [cur] if cur or not rows else rows


def _caption(width: int, lines: list[tuple[str, tuple[int, int, int]]], scale: float) -> np.ndarray:
    rows = [(part, colour) for text, colour in lines for part in _wrap(text, width, scale)]
    line_h = int(16 * scale / 0.4)
    panel = np.zeros((line_h * len(rows) + 8, width, 3), np.uint8)
    panel[:] = PANEL_COLOUR
    for k, (text, colour) in enumerate(rows):
        cv2.putText(panel, text, (4, line_h * (k + 1)), cv2.FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv2.LINE_AA)
    return panel


def episode_frames(traj: dict, frame_size: int = spec.FRAME_SIZE, annotation: int = 0, *,
                   env: Env | None = None) -> list[np.ndarray]:
    """The annotated frames of an episode (T+1 of them), re-rendered from the trajectory (by `env`:
    one with `grounded_scenes` for ALFRED's trajectories)."""
    anns = traj["turk_annotations"]["anns"]
    if not 0 <= annotation < len(anns):
        raise ValueError(f"annotation {annotation} out of range: the trajectory has {len(anns)}")
    ann = anns[annotation]
    low = traj["plan"]["low_actions"]
    mask_size = int(traj.get("sim", {}).get("frame_size", spec.FRAME_SIZE))
    scale = 0.4 * frame_size / 300
    rendered = []
    for t, obs in enumerate(iter_trajectory_frames(traj, frame_size, env=env)):
        rgb = obs.rgb
        if t < len(low):
            la = low[t]
            action = la["discrete_action"]["action"]
            hi = la["high_idx"]
            step = ann["high_descs"][hi] if hi < len(ann["high_descs"]) else ""
            if spec.has_interaction(action):
                m = rle_decode(la["discrete_action"]["args"]["mask"], mask_size)
                if mask_size != frame_size:
                    m = cv2.resize(m.astype(np.uint8), (frame_size, frame_size),
                                   interpolation=cv2.INTER_NEAREST).astype(bool)
                rgb = draw_mask(rgb, m)
                target = la["api_action"].get("receptacleObjectId") or la["api_action"]["objectId"]
                action = f"{action} -> {spec.class_label_from_object_id(target)}"
            status = f"t={t}/{len(low)}  subgoal {hi}: {action}"
        else:
            step, status = "(done)", f"t={t}/{len(low)}  end"
        panel = _caption(frame_size, [("Goal: " + ann["task_desc"], (255, 220, 120)),
                                      ("Step: " + step, (235, 235, 235)),
                                      (status, (140, 220, 255))], scale)
        rendered.append((rgb, panel))
    panel_h = max(p.shape[0] for _, p in rendered)
    frames = []
    for rgb, panel in rendered:
        pad = np.zeros((panel_h - panel.shape[0], frame_size, 3), np.uint8)
        pad[:] = PANEL_COLOUR
        frames.append(np.concatenate([rgb, panel, pad], 0))
    return frames


def load_traj_path(path) -> tuple[Path, dict]:
    p = Path(path)
    f = p / "traj_data.json" if p.is_dir() else p
    if not f.is_file():
        raise FileNotFoundError(f"{f}: no traj_data.json (expected DIR/<split>/<task>/<trial>)")
    try:
        return f, json.loads(f.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{f}: not valid JSON ({e})") from None


def write_episode(traj_path, out, *, frame_size: int = spec.FRAME_SIZE, annotation: int = 0,
                  fps: float = 4.0, png_dir=None) -> Path:
    """Write the episode of a trajectory folder (or traj_data.json) to `out` (.gif or .mp4)."""
    if Path(out).suffix.lower() not in VIDEO_SUFFIXES:
        raise ValueError(f"{str(out)!r}: expected a {' or '.join(VIDEO_SUFFIXES)} file")
    path, traj = load_traj_path(traj_path)
    env = None
    if is_grounded(traj):  # ALFRED's, in a grounded data root: <root>/<split>/<task>/<trial>/traj_data.json
        env = Env(frame_size, grounded_scenes=scenes_dir(path.resolve().parents[3]))
    frames = episode_frames(traj, frame_size, annotation, env=env)
    if png_dir is not None:
        png_dir = Path(png_dir)
        png_dir.mkdir(parents=True, exist_ok=True)
        for t, f in enumerate(frames):
            cv2.imwrite(str(png_dir / f"{t:04d}.png"), cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    return write_video(out, frames, fps)


__all__ = ["write_gif", "write_mp4", "write_video", "draw_mask", "episode_frames", "write_episode"]
