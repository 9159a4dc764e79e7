"""The frozen visual encoder: uint8 frames -> ResNet-18 layer4 features, channels-last.

MOCA's `Resnet.featurize`: Resize to `image_size`, ToTensor, ImageNet Normalize, torchvision
ResNet-18 in eval mode (BatchNorm running statistics), no gradient. Frames are resized with
OpenCV (area averaging when shrinking, bilinear when enlarging, close to PIL's antialiased
resize) and run through one jitted function in fixed-size chunks, the last chunk padded, so any
number of frames costs a single compile.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import jax
import jax.numpy as jnp
import numpy as np

from moca_jax.perception.convert import WeightsError, load_encoder_variables
from moca_jax.perception.resnet import ResNet18, feature_channels, init_variables, normalize, output_grid
from moca_jax.perception.semantic import SemanticEncoder
from moca_jax.perception.weights import cached_weights, default_encoder_path


def resize_frames(frames_NHW3: np.ndarray, size: int) -> np.ndarray:
    """(N, H, W, 3) uint8 -> (N, size, size, 3) uint8."""
    frames_NHW3 = np.asarray(frames_NHW3)
    if frames_NHW3.ndim != 4 or frames_NHW3.shape[-1] != 3 or frames_NHW3.dtype != np.uint8:
        raise ValueError(f"expected frames of shape (N, H, W, 3) uint8, got {frames_NHW3.dtype} {frames_NHW3.shape}")
    n, h, w, _ = frames_NHW3.shape
    if (h, w) == (size, size):
        return frames_NHW3
    interp = cv2.INTER_AREA if size < min(h, w) else cv2.INTER_LINEAR
    return np.stack([cv2.resize(f, (size, size), interpolation=interp) for f in frames_NHW3]) if n else \
        np.zeros((0, size, size, 3), np.uint8)


class FrozenEncoder:
    """`encode(frames_NHW3_uint8) -> (N, h, w, C) float32` with fixed weights."""

    def __init__(self, variables: dict, *, width: int, image_size: int, batch_size: int = 32,
                 meta: dict | None = None):
        self.variables = jax.tree_util.tree_map(jnp.asarray, variables)
        self.width = width
        self.image_size = image_size
        self.batch_size = batch_size
        self.meta = dict(meta or {})
        self.channels = feature_channels(width)
        self.grid = output_grid(image_size)
        model = ResNet18(width=width, train=False)
        self._apply = jax.jit(lambda v, x: model.apply(v, normalize(x)))

    @property
    def feature_shape(self) -> tuple[int, int, int]:
        return (self.grid, self.grid, self.channels)

    def encode(self, frames_NHW3_uint8) -> np.ndarray:
        """Frames as an (N, H, W, 3) uint8 array, or a sequence of Frames/Observations."""
        if not isinstance(frames_NHW3_uint8, np.ndarray):
            frames_NHW3_uint8 = np.stack([np.asarray(f.rgb, np.uint8) for f in frames_NHW3_uint8])
        frames = resize_frames(frames_NHW3_uint8, self.image_size)
        n = len(frames)
        out = np.empty((n, *self.feature_shape), np.float32)
        for start in range(0, n, self.batch_size):
            chunk = frames[start:start + self.batch_size]
            k = len(chunk)
            if k < self.batch_size:  # pad to one static shape
                chunk = np.concatenate([chunk, np.zeros((self.batch_size - k, *chunk.shape[1:]), np.uint8)])
            out[start:start + k] = np.asarray(self._apply(self.variables, chunk))[:k]
        return out

    __call__ = encode


def load_encoder(perception_cfg, *, path: str | os.PathLike | None = None,
                 batch_size: int | None = None) -> FrozenEncoder:
    """The frozen encoder of a `PerceptionConfig`.

    `path` (or `perception_cfg.encoder_weights`) names a weights file: the project's `.npz` or
    a torchvision state dict (see `convert.py`). With neither, use `pretrain.ensure_encoder(cfg)`
    first to get (or make) the simulator-pretrained default.
    """
    path = path or perception_cfg.encoder_weights
    if not path:
        raise ValueError("no encoder weights: set perception.encoder_weights, or call "
                         "moca_jax.perception.pretrain.ensure_encoder(cfg) to make the default")
    variables, meta = load_encoder_variables(Path(path))
    return FrozenEncoder(variables, width=int(meta["width"]), image_size=perception_cfg.image_size,
                         batch_size=batch_size or perception_cfg.feature_batch_size,
                         meta={**meta, "path": str(path)})


def config_encoder(cfg, *, batch_size: int | None = None, progress: bool = True, build: bool = True):
    """The frame encoder a config's features come from (`perception.mode`): 'resnet', the
    frozen ResNet-18 (`perception.encoder_weights`, or the simulator-pretrained default, made
    when missing; with `build=False` a missing default is `weights.WeightsMissing`);
    'semantic', the privileged `SemanticEncoder` of the instance map (and the depth, with
    `perception.semantic_depth`); 'predicted', the `PredictedEncoder` of the learned region
    segmenter (`perception.segmenter_weights`, or the default, trained when missing unless
    `build=False`)."""
    pcfg = cfg.perception
    if pcfg.mode == "semantic":
        return SemanticEncoder(pcfg.semantic_grid, pcfg.semantic_scale, cfg.env.frame_size, pcfg.semantic_depth)
    if pcfg.mode == "predicted":
        return predicted_encoder(cfg, build=build, progress=progress)
    path = pcfg.encoder_weights
    if not path and not build:
        path = cached_weights("", "encoder_weights", default_encoder_path(cfg), None)
    elif not path:
        from moca_jax.perception.pretrain import ensure_encoder  # the build path: pretraining, Optax

        path = ensure_encoder(cfg, progress=progress)
    return load_encoder(pcfg, path=path, batch_size=batch_size)


def predicted_encoder(cfg, *, build: bool = True, progress: bool = True):
    """`perception.mode='predicted'`: the semantic grid predicted by the config's region segmenter."""
    from moca_jax.perception.predicted import PredictedEncoder
    from moca_jax.perception.segmenter import RegionSegmenter, open_segmenter
    from moca_jax.perception.weights import default_segmenter_path
    from moca_jax.util import file_digest

    pcfg = cfg.perception
    if build:
        from moca_jax.perception.pretrain import ensure_segmenter

        path = ensure_segmenter(cfg, progress=progress)
    else:
        path = cached_weights(pcfg.segmenter_weights, "segmenter_weights", default_segmenter_path(cfg), None)
    seg = open_segmenter(path, pcfg)
    if not isinstance(seg, RegionSegmenter):
        raise WeightsError(f"{str(path)!r}: perception.mode='predicted' needs a region segmenter's weights "
                           f"(perception.segmenter_kind='regions'), this file is the U-Net's")
    return PredictedEncoder(seg, pcfg.semantic_grid, pcfg.semantic_scale, cfg.env.frame_size,
                            weights_digest=file_digest(path))


def random_encoder(image_size: int, width: int = 64, seed: int = 0, batch_size: int = 32) -> FrozenEncoder:
    """An encoder with torchvision-style random initial weights (tests, benchmarks)."""
    variables = init_variables(width, seed)
    return FrozenEncoder(variables, width=width, image_size=image_size, batch_size=batch_size,
                         meta={"source": f"random:{seed}", "width": width})


__all__ = ["FrozenEncoder", "config_encoder", "predicted_encoder", "load_encoder", "random_encoder", "resize_frames"]
