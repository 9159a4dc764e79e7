"""Where the perception weights are, and which encoder a trained run used: looked up, never made.

- The configured weights (`perception.encoder_weights`, `perception.segmenter_weights`), else
  the simulator-trained defaults cached at `<data.root>/perception/{encoder,segmenter}-<key>.npz`,
  keyed by the data they learn from and the settings that make them (`cached_weights`; making a
  missing default is `pretrain.py`'s job, which passes its builder in).
- A run folder names the encoder its features were made with in `encoder.json` (mode, path,
  digest; written by the trainer). Evaluation loads that encoder or stops with one clear error
  (`run_encoder_config`): loading a run never trains an encoder.

No JAX here: the evaluation's path to a run's encoder stays short.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from pathlib import Path
from typing import Callable

from moca_jax.config import to_dict
from moca_jax.util import file_digest, write_json

RUN_ENCODER_FILE = "encoder.json"  # in a run folder: the encoder its features were made with

ENCODER_FIELDS = ("image_size", "encoder_width", "pretrain_steps", "pretrain_batch_size", "pretrain_lr",
                  "pretrain_max_frames", "frame_stride")
SEGMENTER_FIELDS = ("segmenter_size", "segmenter_width", "segmenter_levels", "segmenter_stem", "segmenter_steps",
                    "segmenter_batch_size", "segmenter_crop", "segmenter_lr", "segmenter_fg_weight",
                    "segmenter_class_balance", "segmenter_boundary_weight", "segmenter_focal_gamma",
                    "segmenter_background_bias", "segmenter_augment", "segmenter_max_frames", "frame_stride",
                    "segmenter_kind", "region_threshold", "region_hidden", "region_layers", "region_steps",
                    "region_batch", "region_lr", "region_balance", "region_augment")


class WeightsMissing(FileNotFoundError):
    """Weights that a config or a run names and that are not there (nothing is trained instead)."""


def weights_key(cfg, fields: tuple[str, ...]) -> str:
    """Hash of the data the weights learn from and of the given perception fields."""
    d = to_dict(cfg)
    data = {k: d["data"][k] for k in ("root", "source", "sim_trajectories", "sim_seed", "train_split", "splits_file")}
    if d["data"]["source"] == "alfred_grounded":  # its frames: which of ALFRED's trajectories (other keys unchanged)
        data.update({k: d["data"][k] for k in ("alfred_root", "alfred_trajectories")})
    data["frame_size"] = d["env"]["frame_size"]
    sub = {"data": data, "perception": {k: d["perception"][k] for k in fields}}
    return hashlib.sha256(json.dumps(sub, sort_keys=True).encode()).hexdigest()[:12]


def perception_dir(cfg) -> Path:
    return Path(cfg.data.root) / "perception"


def default_encoder_path(cfg) -> Path:
    return perception_dir(cfg) / f"encoder-{weights_key(cfg, ENCODER_FIELDS)}.npz"


def default_segmenter_path(cfg) -> Path:
    return perception_dir(cfg) / f"segmenter-{weights_key(cfg, SEGMENTER_FIELDS)}.npz"


def cached_weights(configured: str, key: str, default: Path, build: Callable[[Path], Path] | None) -> Path:
    """The weights file a config names (`perception.<key>`: it must exist), else the cached
    default `default`, made by `build(default)` when it is missing (`build=None`: a missing
    default is `WeightsMissing`). The one rule of the encoder's and the segmenter's weights."""
    if configured:
        path = Path(configured)
        if not path.is_file():
            raise WeightsMissing(f"perception.{key}={configured!r} does not exist")
        return path
    if default.is_file():
        return default
    if build is None:
        raise WeightsMissing(f"perception.{key} is empty and the default weights {str(default)!r} do not exist "
                             f"(`python -m moca_jax.perception` pretrain/segmenter makes them)")
    return build(default)


# ----------------------------------------------------------------------------------------------
# the encoder of a trained run


# The weights file each perception mode's features come from: (config key, what it is, its
# default). 'semantic' reads the instance map and has none.
_FEATURE_WEIGHTS = {"resnet": ("encoder_weights", "encoder", default_encoder_path),
                    "predicted": ("segmenter_weights", "segmenter", default_segmenter_path)}


def feature_weights(cfg) -> Path | None:
    """The weights file `cfg`'s features come from (`perception.mode`: the ResNet's, or the
    region segmenter's for 'predicted'; None for 'semantic'): the configured file, else the
    cached default; a missing one is `WeightsMissing` (nothing is made here)."""
    entry = _FEATURE_WEIGHTS.get(cfg.perception.mode)
    if entry is None:
        return None
    key, _, default = entry
    return cached_weights(getattr(cfg.perception, key), key, default(cfg), None)


def encoder_record(cfg) -> dict | None:
    """What names the encoder of `cfg`'s features: {'mode': 'semantic'}, or {'mode': 'resnet' or
    'predicted', 'path', 'sha256'} of the encoder's or the segmenter's weights; None while they
    do not exist (e.g. features made by hand)."""
    try:
        path = feature_weights(cfg)
    except WeightsMissing:
        return None
    if path is None:
        return {"mode": cfg.perception.mode}
    return {"mode": cfg.perception.mode, "path": str(path), "sha256": file_digest(path)}


def write_encoder_record(cfg, run_dir: str | os.PathLike) -> None:
    """`<run_dir>/encoder.json`: the trainer's note of the encoder it trained with."""
    record = encoder_record(cfg)
    if record is not None:
        write_json(Path(run_dir) / RUN_ENCODER_FILE, record)


def run_encoder_config(run_cfg, run_dir: str | os.PathLike | None):
    """`run_cfg` with `perception.encoder_weights` set to the encoder the run was trained with
    (its `encoder.json`, checked by digest); a run without the note keeps its config's weights.
    A missing or changed file is `WeightsMissing`: evaluation loads, it never trains."""
    path = Path(run_dir) / RUN_ENCODER_FILE if run_dir is not None else None
    if path is None or not path.is_file():
        return run_cfg
    record = json.loads(path.read_text())
    if record.get("mode") not in _FEATURE_WEIGHTS:
        return run_cfg
    weights = Path(record["path"])
    key, what, _ = _FEATURE_WEIGHTS[record["mode"]]
    if not weights.is_file():
        raise WeightsMissing(f"{path}: the run was trained with the {what} {str(weights)!r}, which does not "
                             f"exist any more; restore it (or set perception.{key} to a copy)")
    if file_digest(weights) != record["sha256"]:
        raise WeightsMissing(f"{path}: the {what} {str(weights)!r} is not the one the run was trained with "
                             f"(digest {file_digest(weights)}, trained with {record['sha256']})")
    perception = dataclasses.replace(run_cfg.perception, **{key: str(weights)})
    return dataclasses.replace(run_cfg, perception=perception)


__all__ = ["RUN_ENCODER_FILE", "ENCODER_FIELDS", "SEGMENTER_FIELDS", "WeightsMissing", "weights_key",
           "perception_dir", "default_encoder_path", "default_segmenter_path", "cached_weights", "feature_weights",
           "encoder_record",
           "write_encoder_record", "run_encoder_config"]
