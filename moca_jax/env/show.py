"""Render an expert episode to an animated GIF: frames, instruction being followed, masks.

Each frame is the observation before a low action, with the interaction mask of that action
drawn over it (tinted and outlined), and a caption panel with the goal, the step instruction of
the current subgoal (the annotation's `high_descs[high_idx]`) and the action. The last frame is
the final state. The GIF is written by a small self-contained encoder (GIF89a, LZW, one fixed
palette), so nothing beyond NumPy and OpenCV is needed.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import numpy as np

from moca_jax import alfred_spec as spec
from moca_jax.env.trajectory import rle_decode

MASK_COLOUR = (255, 40, 200)  # RGB tint of the interaction mask
PANEL_COLOUR = (20, 20, 24)


# ----------------------------------------------------------------------------------------------
# GIF encoder


def _palette() -> np.ndarray:
    """256 RGB colours: a 6x7x6 colour cube (252) and 4 greys."""
    r = np.round(np.linspace(0, 255, 6)).astype(np.uint8)
    g = np.round(np.linspace(0, 255, 7)).astype(np.uint8)
    b = np.round(np.linspace(0, 255, 6)).astype(np.uint8)
    cube = np.stack(np.meshgrid(r, g, b, indexing="ij"), -1).reshape(-1, 3)
    greys = np.array([[64] * 3, [128] * 3, [192] * 3, [224] * 3], np.uint8)
    return np.concatenate([cube, greys])


PALETTE = _palette()


def quantize(rgb: np.ndarray) -> np.ndarray:
    """Palette indices (uint8) of an RGB image, by the nearest level of the colour cube."""
    x = rgb.astype(np.int32)
    ri = np.clip((x[..., 0] * 5 + 127) // 255, 0, 5)
    gi = np.clip((x[..., 1] * 6 + 127) // 255, 0, 6)
    bi = np.clip((x[..., 2] * 5 + 127) // 255, 0, 5)
    return (ri * 42 + gi * 6 + bi).astype(np.uint8)


def _lzw(indices: np.ndarray, min_code_size: int = 8) -> bytes:
    """GIF's variable-width LZW of a flat uint8 index stream, packed into sub-blocks."""
    clear, end = 1 << min_code_size, (1 << min_code_size) + 1
    out = bytearray()
    bitbuf = nbits = 0

    def emit(code, width):
        nonlocal bitbuf, nbits
        bitbuf |= code << nbits
        nbits += width
        while nbits >= 8:
            out.append(bitbuf & 0xFF)
            bitbuf >>= 8
            nbits -= 8

    width = min_code_size + 1
    table: dict[int, int] = {}
    next_code = end + 1
    emit(clear, width)
    data = indices.tobytes()
    prefix = data[0]
    for k in data[1:]:
        key = (prefix << 8) | k
        code = table.get(key)
        if code is not None:
            prefix = code
            continue
        emit(prefix, width)
        if next_code < 4096:
            table[key] = next_code
            if next_code == (1 << width) and width < 12:
                width += 1
            next_code += 1
        else:  # table full: start over
            emit(clear, width)
            table.clear()
            width = min_code_size + 1
            next_code = end + 1
        prefix = k
    emit(prefix, width)
    emit(end, width)
    if nbits:
        out.append(bitbuf & 0xFF)
    blocks = bytearray()
    for i in range(0, len(out), 255):
        chunk = out[i:i + 255]
        blocks.append(len(chunk))
        blocks += chunk
    blocks.append(0)
    return bytes(blocks)


def write_gif(path, frames: list[np.ndarray], fps: float = 4.0) -> Path:
    """Write RGB uint8 frames (all the same size) as a looping GIF; atomically."""
    if not frames:
        raise ValueError("write_gif: no frames")
    h, w = frames[0].shape[:2]
    delay = max(2, int(round(100 / fps)))
    buf = bytearray(b"GIF89a")
    buf += w.to_bytes(2, "little") + h.to_bytes(2, "little")
    buf += bytes([0xF7, 0, 0])  # global colour table, 8 bits, 256 entries
    buf += PALETTE.tobytes()
    buf += b"\x21\xFF\x0BNETSCAPE2.0\x03\x01\x00\x00\x00"  # loop forever
    for f in frames:
        if f.shape[:2] != (h, w):
            raise ValueError(f"write_gif: frame of shape {f.shape} differs from {(h, w)}")
        buf += b"\x21\xF9\x04\x00" + delay.to_bytes(2, "little") + b"\x00\x00"
        buf += b"\x2C\x00\x00\x00\x00" + w.to_bytes(2, "little") + h.to_bytes(2, "little") + b"\x00"
        buf += bytes([8]) + _lzw(quantize(f).ravel())
    buf += b"\x3B"
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    tmp.write_bytes(bytes(buf))
    os.replace(tmp, path)
    return path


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


def episode_frames(traj: dict, frame_size: int = spec.FRAME_SIZE, annotation: int = 0) -> list[np.ndarray]:
    """The annotated frames of an episode (T+1 of them), re-rendered from the trajectory."""
    from moca_jax.env.env import iter_trajectory_frames

    anns = traj["turk_annotations"]["anns"]
    if not 0 <= annotation < len(anns):
        raise ValueError(f"annotation {annotation} out of range: the trajectory has {len(anns)}")
    ann = anns[annotation]
    low = traj["plan"]["low_actions"]
    mask_size = int(traj.get("sim", {}).get("frame_size", spec.FRAME_SIZE))
    scale = 0.4 * frame_size / 300
    rendered = []
    for t, obs in enumerate(iter_trajectory_frames(traj, frame_size)):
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
    """Write the episode of a trajectory folder (or traj_data.json) to `out` (.gif)."""
    _, traj = load_traj_path(traj_path)
    frames = episode_frames(traj, frame_size, annotation)
    if png_dir is not None:
        png_dir = Path(png_dir)
        png_dir.mkdir(parents=True, exist_ok=True)
        for t, f in enumerate(frames):
            cv2.imwrite(str(png_dir / f"{t:04d}.png"), cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    return write_gif(out, frames, fps)


__all__ = ["write_gif", "quantize", "draw_mask", "episode_frames", "write_episode", "PALETTE"]
