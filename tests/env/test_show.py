"""The episode writers: OpenCV's animated GIF and MP4, atomic, every frame kept."""

import cv2
import numpy as np
import pytest

from moca_jax.env.show import write_gif, write_mp4, write_video


def _make_frames(n=5, h=41, w=30):
    frames = []
    for k in range(n):
        f = np.zeros((h, w, 3), np.uint8)
        f[:, : 5 * (k + 1)] = (255, 40, 0)  # a red bar that grows: RGB in, RGB out
        frames.append(f)
    return frames


def test_gif_keeps_every_frame_its_colours_and_loops(tmp_path):
    frames = _make_frames()
    path = write_gif(tmp_path / "a.gif", frames, fps=5)
    ok, anim = cv2.imreadanimation(str(path))
    assert ok and len(anim.frames) == len(frames) and anim.loop_count == 0
    assert list(anim.durations) == [200] * len(frames)
    for got, want in zip(anim.frames, frames):  # a 256-colour palette: close, not equal
        rgb = cv2.cvtColor(got[..., :3], cv2.COLOR_BGR2RGB)
        assert rgb.shape == want.shape and np.abs(rgb.astype(int) - want).mean() < 4
        assert np.abs(np.median(rgb[:, :5], axis=(0, 1)) - (255, 40, 0)).max() <= 8
    assert [p.name for p in tmp_path.iterdir()] == ["a.gif"]


def test_mp4_keeps_every_frame_at_an_even_size(tmp_path):
    path = write_video(tmp_path / "a.mp4", _make_frames(h=41, w=30), fps=4)
    cap = cv2.VideoCapture(str(path))
    shapes = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        shapes.append(frame.shape)
    assert shapes == [(42, 30, 3)] * 5  # the odd side padded by one row, nothing cropped
    assert [p.name for p in tmp_path.iterdir()] == ["a.mp4"]


def test_bad_input_is_one_clear_error(tmp_path):
    with pytest.raises(ValueError, match="expected a .gif or .mp4"):
        write_video(tmp_path / "a.avi", _make_frames())
    with pytest.raises(ValueError, match="differs"):
        write_mp4(tmp_path / "a.mp4", _make_frames(2) + _make_frames(1, h=10))
    with pytest.raises(ValueError, match="no frames"):
        write_gif(tmp_path / "a.gif", [])
    assert list(tmp_path.iterdir()) == []
