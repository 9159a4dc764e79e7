"""Experiment configuration: typed dataclasses, Python config files, dotted overrides.

A config file `configs/x.py` defines `get_config() -> Config`. The command line changes single
values with dotted keys (`--set train.batch_size=8`), checked against the dataclasses: an
unknown key or a value of the wrong type is one clear `ConfigError`.

Each section belongs to one package; add a field to your own section, with a comment saying
what it means and where the faithful (paper) value comes from.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import importlib.util
import json
import os

import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from moca_jax.util import write_json


class ConfigError(ValueError):
    """A bad config file, key or value."""


@dataclass
class DataConfig:
    # ALFRED-layout data root: <root>/<split>/<task>/<trial>/traj_data.json (+ features, pp).
    root: str = "data/sim"
    # 'sim': the embedded simulator; missing data is generated. 'alfred': an existing ALFRED root.
    # 'alfred_grounded': ALFRED's own trajectories and language (from `alfred_root`) replayed on
    # the rebuilt floor plans; the kept ones, their scenes and features are written under `root`.
    source: str = "sim"
    # data.source='alfred_grounded': ALFRED's json_2.1.0 folder (<alfred_root>/<split>/<task>/<trial>/
    # traj_data.json), read only; and how many of each split's trajectories to replay (0 or a split
    # left out = all), chosen in a fixed pseudo-random order (moca_jax/env/grounded_data.py).
    alfred_root: str = ""
    # ALFRED's gen/layouts folder (FloorPlan<n>-layout.npy): the reachable positions the rebuilt
    # floor plans' navigable cells come from; "" = <alfred_root>/../../gen/layouts (ALFRED's
    # repository), "none" = the earlier builder's cells of the expert paths (evaluated paths carve
    # the map).
    alfred_layouts: str = ""
    alfred_trajectories: dict[str, int] = field(
        default_factory=lambda: {"train": 0, "valid_seen": 0, "valid_unseen": 0}
    )
    # Split file (ALFRED's oct21.json format); empty = <root>/splits.json.
    splits_file: str = ""
    train_split: str = "train"
    valid_splits: tuple[str, ...] = ("valid_seen", "valid_unseen")
    # Trajectories the simulator generates per split when source == 'sim'.
    sim_trajectories: dict[str, int] = field(
        default_factory=lambda: {"train": 200, "valid_seen": 40, "valid_unseen": 40}
    )
    sim_seed: int = 0
    # Feature variants per training trajectory, each a separate sample (MOCA's DA).
    # 'orig' is the unaugmented frame; 'colorswapK' a per-frame RGB permutation; 'autoaugK' the
    # AutoAugment ImageNet policy. Validation splits only ever use 'orig'.
    feature_variants: tuple[str, ...] = ("orig", "colorswap1", "colorswap2", "autoaug1", "autoaug2")
    # Data augmentation switch of the paper's ablations (False = 'orig' only).
    da: bool = True
    # Length buckets (trajectory steps incl. stop; language tokens): batches are padded up to
    # the next bucket so the number of jit compiles stays bounded. Empty = pad to batch max,
    # which is MOCA's padding; the numbers are the same either way (softmaxes and losses end
    # at the batch's longest real sequence).
    time_buckets: tuple[int, ...] = ()
    lang_buckets: tuple[int, ...] = ()
    # Training batches of similar trajectory lengths (a speed departure; MOCA: uniformly random
    # batches): 0 = off; k = sort each pool of k shuffled batches by length, then shuffle the
    # batches. With fine `time_buckets` the batches pad to fewer steps, so an epoch costs less.
    length_grouping: int = 0
    # Drop ALFRED's known-imperfect trajectories from train (MOCA's not_perfect_list).
    drop_not_perfect: bool = True
    # Use at most this many training annotations (0 = all); for quick experiments.
    max_train_annotations: int = 0
    # Validate on at most this many annotations per split (0 = all; split-file order); quick runs.
    max_valid_annotations: int = 0
    # Splits the word vocabulary is built from: 'train' (the training language only) or 'all'
    # (every split of the split file, tests included, in file order: MOCA's pp.vocab, 2,360 words).
    vocab_from: str = "train"
    # ALFRED issue #84: after merging the last two action segments of an annotation whose
    # high_descs are one short, renumber low_to_high_idx so it stays contiguous (ALFRED HEAD's
    # intent). False keeps the plan's indices, as MOCA's fork of ALFRED does.
    fix_merged_high_idx: bool = True


@dataclass
class EnvConfig:
    # Frame size rendered by the simulator (ALFRED: 300x300).
    frame_size: int = 300
    # Held-out (unseen) floor plans: ALFRED's valid_unseen scenes. Must equal
    # moca_jax.env.scene.UNSEEN_SCENES (their look is built in); Env.from_config checks it.
    unseen_scenes: tuple[int, ...] = (10, 219, 308, 424)
    # Camera field of view in degrees (THOR's default, which ALFRED keeps: 90).
    fov: float = 90.0
    # Interaction / visibility distance in metres (ALFRED's visibilityDistance: 1.5).
    reach: float = 1.5
    # Replicate ALFRED's operator-precedence quirk that empties the heated/cooled/cleaned set
    # when a hook fires on an empty receptacle. False = the sets only grow.
    alfred_state_reset: bool = False
    # GotoLocation subgoal criterion, in actions from the planned pose (MOCA's rewards.json: 5;
    # ALFRED HEAD: 3).
    min_reach_distance: int = 5


@dataclass
class ModelConfig:
    # --- MOCA's dimensions ---
    demb: int = 100  # word and action embedding
    dhid: int = 512  # BiLSTM hidden per direction; decoders get 2*dhid
    attn_dim: int = 128  # ScaledDotAttn key/query size
    n_df: int = 3  # number of dynamic filters
    df_kernel: int = 1  # spatial size of each dynamic filter (MOCA: 1x1)
    ipm_hidden: int = 512  # IPM class head hidden layer
    n_classes: int = 119
    n_actions: int = 15
    # --- dropouts (MOCA's code) ---
    vis_dropout: float = 0.3
    hstate_dropout: float = 0.3
    lang_dropout: float = 0.0
    input_dropout: float = 0.0
    actor_dropout: float = 0.0
    # --- the paper's ablation switches ---
    fpp: bool = True  # factorised perception and policy (two streams); False = one stream
    ocl: bool = True  # object-centric localisation (class head); False = ALFRED's mask decoder
    df: bool = True  # language-guided dynamic filters; False = ALFRED's conv visual encoder
    # --- input ablations and stream inputs (Table 1, Table 2) ---
    # Language fed to each stream: 'goal', 'instr', 'goal_instr' (concatenated) or 'none' (zeroed).
    ipm_lang: str = "goal"
    apm_lang: str = "instr"
    use_vision: bool = True  # False = zeroed visual features (No Vision)
    # --- faithfulness switches ---
    teacher_forcing: bool = False  # MOCA: feed the model's own argmax, not the gold action
    # Softmaxes over language tokens: False = MOCA's, over every token up to the batch's
    # longest (shorter rows' pads included; tokens past it, which only buckets add, are
    # masked); True masks each row's own pads.
    mask_padding: bool = False
    torch_init: bool = True  # PyTorch's default initialisers (faithful) instead of Flax's
    # --- speed ---
    # Operands of the recurrent matmuls (decoder step, encoders' h @ W_hh) and of their weight
    # gradients: 'float32' (faithful) or 'bfloat16' (rounded operands, float32 sums, float32
    # parameters and optimiser; a named departure, several times faster on bf16-capable CPUs).
    matmul_dtype: str = "float32"
    # Mask decoder output size when ocl=False (ALFRED: 300).
    mask_size: int = 300


@dataclass
class TrainConfig:
    seed: int = 123
    batch_size: int = 4
    epochs: int = 50
    lr: float = 1e-4
    # Step schedule: lr * decay_factor ** (epoch // decay_epochs) (MOCA: x0.1 every 10 epochs).
    lr_decay_epochs: int = 10
    lr_decay_factor: float = 0.1
    action_loss_wt: float = 1.0
    class_loss_wt: float = 1.0
    mask_loss_wt: float = 1.0
    subgoal_aux_loss_wt: float = 0.2
    pm_aux_loss_wt: float = 0.2
    # Denominator of the per-step losses (action, subgoal, progress): 'batch' = MOCA's .mean()
    # over its padded grid, real rows x the batch's longest real length (time buckets do not
    # change it); 'steps' = the number of real steps.
    loss_norm: str = "batch"
    # What best_seen / best_unseen keep: 'loss', the lowest validation loss (MOCA); 'action_acc',
    # the highest validation action accuracy (the epoch whose policy acts most like the expert's).
    best_by: str = "loss"
    # Where runs are written; the run folder is <runs_dir>/<name> (name defaults to the config's).
    runs_dir: str = "runs"
    log_every: int = 10
    # Stop an epoch after this many steps (0 = full epoch); for quick checks.
    max_steps_per_epoch: int = 0
    # Persistent XLA compilation cache folder (empty = off); reruns skip most compiles.
    compilation_cache: str = ".cache/jax"
    # Also write `latest` every this many steps inside an epoch (0 = at epoch ends only), so a
    # killed run loses at most this many steps. MOCA saves at epoch ends only.
    checkpoint_every: int = 500
    # Validation batch size (0 = batch_size); must divide over the devices like batch_size.
    eval_batch_size: int = 0
    # Also write metrics.jsonl's scalars as TensorBoard event files under <run>/tensorboard/,
    # as MOCA's code logs (needs tensorboardX: pip install 'moca-jax[tensorboard]').
    tensorboard: bool = False


@dataclass
class PerceptionConfig:
    # Where the policy's visual features come from: 'resnet', the frozen ResNet-18 (MOCA);
    # 'semantic', privileged per-cell class occupancy from the simulator's instance map plus
    # the cells' mean colour (moca_jax.perception.semantic; a named departure for CPU runs);
    # 'predicted', the same grid and channels with the occupancy predicted from the RGB frame by
    # the learned segmenter (moca_jax.perception.predicted): the policy then sees only pixels.
    mode: str = "resnet"
    # The semantic features' grid (cells per side) and scale (feature norms near ResNet's).
    semantic_grid: int = 7
    semantic_scale: float = 20.0
    # Semantic perception also sees depth: per cell, the mean depth and the nearest object's,
    # from the renderer's depth (a further departure: MOCA's policy sees RGB features only).
    semantic_depth: bool = False
    # Frozen encoder input size (ResNet-18 at 224 gives a 7x7x512 grid).
    image_size: int = 224
    # Encoder weights (.npz of Flax params, or a torchvision state dict .npz/.pt); empty = the
    # simulator-pretrained default, made by `python -m moca_jax.perception pretrain` if missing.
    encoder_weights: str = ""
    # ResNet-18 base width (torchvision: 64, giving 512 channels); smaller only in tests.
    encoder_width: int = 64
    # Feature dtype on disk: 'float16' halves the disk, 'float32' is exact.
    feature_dtype: str = "float16"
    # Frames per encoder call in feature extraction (the last chunk is padded: one compile).
    feature_batch_size: int = 32
    # Seed of the augmentation draws (one generator per trajectory, variant and frame).
    augment_seed: int = 0
    # --- encoder pretraining on simulator frames of training scenes (no ImageNet here) ---
    # Objective: per-cell class distribution of the output grid, from the instance frames.
    pretrain_steps: int = 2000
    pretrain_batch_size: int = 32
    pretrain_lr: float = 1e-3
    # Frames drawn from the training split (every `frame_stride`-th frame, at most this many),
    # and from valid_unseen for the reported accuracy.
    pretrain_max_frames: int = 4000
    frame_stride: int = 3
    eval_max_frames: int = 400
    # Save a resumable checkpoint every this many steps.
    checkpoint_every: int = 100
    # --- instance segmenter (the mask generator for OCL; MOCA: a 119-class Mask R-CNN) ---
    # Segmenter weights (.npz); empty = the simulator-trained default (made if missing).
    segmenter_weights: str = ""
    # Which segmenter learns from the frames: 'regions', image regions cut along colour edges,
    # classified by an MLP and joined into instances (segmenter/classifier.py); 'unet', the
    # per-pixel U-Net below (segmenter/model.py), kept for the runs made with it.
    segmenter_kind: str = "regions"
    # Region segmenter: the colour-edge threshold of its proposals (0-255 levels after
    # smoothing), its MLP (hidden width, hidden layers), trained for region_steps steps of
    # region_batch regions at peak lr region_lr (AdamW, warm-up, cosine decay), regions weighted
    # by (largest class count / their class's count) ** region_balance; an instance is also
    # reported under every other class whose probability reaches region_secondary (0 = never);
    # instances smaller than region_min_pixels (at frame size) are dropped. A region_augment
    # share of the training frames is degraded first (sensor noise or JPEG compression), so the
    # classifier does not learn the renderer's exact flat colours.
    region_threshold: float = 6.0
    region_hidden: int = 256
    region_layers: int = 2
    region_steps: int = 8000
    region_batch: int = 1024
    region_lr: float = 2e-3
    region_balance: float = 0.5
    region_secondary: float = 0.1
    region_min_pixels: int = 4
    region_augment: float = 0.5
    # Input and output resolution of the per-pixel class + boundary U-Net (a multiple of
    # 2 ** (levels - 1)), its base width and number of resolution levels.
    segmenter_size: int = 128
    segmenter_width: int = 16
    segmenter_levels: int = 5
    # Stride of the first convolution: the U-Net runs at segmenter_size / stem and its logits
    # are upsampled to segmenter_size (1 = full resolution throughout, 4x the cost).
    segmenter_stem: int = 2
    segmenter_steps: int = 2000
    segmenter_batch_size: int = 16
    # Training window (px at segmenter_size scale; 0 = whole frames): the network is fully
    # convolutional, so it learns from random windows (a quarter of the pixels at half the
    # side: many more distinct samples per CPU second) and runs on whole frames.
    segmenter_crop: int = 0
    # Peak learning rate (AdamW, 5 % linear warm-up, cosine decay).
    segmenter_lr: float = 2e-3
    # Training frames drawn from the training split (every `frame_stride`-th frame), for either kind.
    segmenter_max_frames: int = 4000
    # Loss weight of object pixels relative to background (walls/floor dominate the frames).
    segmenter_fg_weight: float = 3.0
    # Class balancing of the object pixels: weight * (median class frequency / frequency) ** this
    # (clipped to 1/4..4), so small interactable objects count; 0 = the plain foreground weight.
    segmenter_class_balance: float = 0.5
    # Weight of the positive pixels of the instance-boundary target (pixels where two object
    # instances touch are rare, and they are what splits touching objects of one class).
    segmenter_boundary_weight: float = 5.0
    # Focal-loss exponent on the class cross-entropy (0 = plain cross-entropy): pixels already
    # classified right, most of the background, count less.
    segmenter_focal_gamma: float = 0.0
    # Offset added to the objectness logit at inference; 'auto' = calibrated after training
    # on training-split frames (the offset with the best mean IoU there, no unseen data).
    segmenter_background_bias: str = "auto"
    # Training augmentation: zoom crops, flips, colour jitter, random background textures
    # (unseen scenes have unseen palettes and floor/wall patterns); false = the frames as rendered.
    segmenter_augment: bool = True
    # Connected components smaller than this many pixels (at frame size) are dropped.
    segmenter_min_pixels: int = 16
    # Detections below this score are dropped (MOCA's Mask R-CNN: box_score_thresh 0.05).
    segmenter_score_threshold: float = 0.05


@dataclass
class EvalConfig:
    max_steps: int = 400  # MOCA's validation default; ALFRED's leaderboard uses 1000
    max_fails: int = 10
    # Mask generator for OCL: 'learned', 'oracle' or 'precomputed'.
    mask_generator: str = "learned"
    precomputed_dir: str = ""
    # Instance association (MOCA's rule) on/off.
    ia: bool = True
    # Order among detections of equal score (moca_jax.agent.ocl): 'first' = the generator's
    # order (MOCA's argmax), 'area' = the largest mask (oracle instances all score 1.0).
    tie_break: str = "first"
    # Scores within tie_margin of the best count as tied (0 = equal scores only): a learned
    # generator's scores are estimates, and among near-equal ones tie_break decides.
    tie_margin: float = 0.0
    # The class OCL looks for (moca_jax.agent.ocl.choose_class): 'argmax' = the IPM's most probable
    # class (MOCA); 'visible' = its most probable class among those the mask generator detects.
    class_choice: str = "argmax"
    # Obstruction evasion: 'code' (pixel-identical frame after MoveAhead), 'paper'
    # (feature distance < oe_epsilon), or 'off'.
    oe: str = "code"
    oe_epsilon: float = 1e-3
    # Which action is fed back to the model after evasion: 'predicted' (MOCA's code) or 'executed'.
    oe_feed: str = "predicted"
    # The same choice in the subgoal evaluation: MOCA's eval_subgoals.py feeds the executed action.
    subgoal_oe_feed: str = "executed"
    # The mask handed to the env for the chosen detection (and whose centre instance
    # association uses): 'instance' = its pixels; 'box' = its bounding box, what MOCA hands over
    # (Mask R-CNN's soft mask is non-zero over about its whole box; va_interact takes np.nonzero).
    mask_shape: str = "instance"
    # Threshold on the predicted mask when model.ocl=False.
    mask_threshold: float = 0.5
    workers: int = 1
    # Episodes stepped in lockstep for batched inference.
    batch_episodes: int = 1
    # Use at most this many episodes per split (0 = all).
    max_episodes: int = 0


@dataclass
class Config:
    name: str = "default"
    data: DataConfig = field(default_factory=DataConfig)
    env: EnvConfig = field(default_factory=EnvConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)

    def replace(self, *overrides: str) -> "Config":
        """A copy with dotted overrides applied (`'model.fpp=false'`)."""
        return apply_overrides(self, list(overrides))


# ----------------------------------------------------------------------------------------------
# loading, overriding, serialising


def load_config(path: str | os.PathLike, overrides: list[str] | None = None) -> Config:
    """Load `get_config()` from a Python config file and apply dotted overrides."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file {str(path)!r} does not exist (expected e.g. configs/quick.py)")
    spec = importlib.util.spec_from_file_location(f"_moca_config_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except Exception as e:  # a syntax or import error inside the user's config file
        raise ConfigError(f"config file {str(path)!r} failed to load: {type(e).__name__}: {e}") from e
    if not hasattr(module, "get_config"):
        raise ConfigError(f"config file {str(path)!r} defines no get_config() function")
    cfg = module.get_config()
    if not isinstance(cfg, Config):
        raise ConfigError(f"{str(path)!r}: get_config() returned {type(cfg).__name__}, expected Config")
    return apply_overrides(cfg, overrides or [])


def _field_types(cls) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def valid_keys(cfg: Any = None, prefix: str = "") -> list[str]:
    """Every dotted key of the config tree."""
    cfg = Config() if cfg is None else cfg
    keys = []
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            keys += valid_keys(value, prefix + f.name + ".")
        else:
            keys.append(prefix + f.name)
    return keys


def _parse_bool(text: str) -> bool:
    lowered = text.strip().lower()
    if lowered in ("true", "1", "yes", "on"):
        return True
    if lowered in ("false", "0", "no", "off"):
        return False
    raise ValueError(f"expected a boolean (true/false), got {text!r}")


def _coerce(value: Any, tp: Any, key: str) -> Any:
    """Convert `value` (a string from the command line or a JSON value) to type `tp`."""
    origin = typing.get_origin(tp)
    try:
        if tp is bool:
            return value if isinstance(value, bool) else _parse_bool(str(value))
        if tp is int:
            if isinstance(value, bool):
                raise ValueError("expected an integer, got a boolean")
            if isinstance(value, int):
                return value
            if isinstance(value, float) and value.is_integer():
                return int(value)
            return int(str(value).strip())
        if tp is float:
            if isinstance(value, bool):
                raise ValueError("expected a number, got a boolean")
            return float(value)
        if tp is str:
            return str(value)
        if origin is tuple:
            (elem_tp, _ellipsis) = typing.get_args(tp)
            if isinstance(value, str):
                text = value.strip()
                if text.startswith("["):
                    value = json.loads(text)
                else:
                    value = [v for v in (s.strip() for s in text.strip("()").split(",")) if v]
            return tuple(_coerce(v, elem_tp, key) for v in value)
        if origin is dict:
            key_tp, val_tp = typing.get_args(tp)
            if isinstance(value, str):
                text = value.strip()
                if text.startswith("{"):
                    value = json.loads(text)
                else:  # train=200,valid_seen=40
                    value = dict(kv.split("=", 1) for kv in text.split(",") if kv.strip())
            return {_coerce(k, key_tp, key): _coerce(v, val_tp, key) for k, v in value.items()}
    except (ValueError, TypeError, json.JSONDecodeError) as e:
        raise ConfigError(f"config key {key!r}: cannot use {value!r} as {_type_name(tp)} ({e})") from None
    raise ConfigError(f"config key {key!r}: unsupported field type {tp!r}")


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _unknown_key_error(key: str, cfg: Config) -> ConfigError:
    keys = valid_keys(cfg)
    close = difflib.get_close_matches(key, keys, n=5, cutoff=0.5)
    section = key.split(".")[0]
    same_section = [k for k in keys if k.startswith(section + ".")]
    hint = close or same_section or keys
    return ConfigError(f"unknown config key {key!r}; valid keys nearby: {', '.join(hint)}")


def apply_overrides(cfg: Config, overrides: list[str]) -> Config:
    """Apply `key=value` overrides; returns a new Config (the input is not modified)."""
    cfg = from_dict(to_dict(cfg))
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {item!r} is not of the form key=value (e.g. train.batch_size=8)")
        key, text = item.split("=", 1)
        key = key.strip()
        set_value(cfg, key, text)
    validate(cfg)
    return cfg


def set_value(cfg: Config, key: str, value: Any) -> None:
    """Set one dotted key in place, converting the value to the field's type."""
    *path, leaf = key.split(".")
    node = cfg
    for part in path:
        if not dataclasses.is_dataclass(node) or part not in {f.name for f in dataclasses.fields(node)}:
            raise _unknown_key_error(key, cfg)
        node = getattr(node, part)
    if not dataclasses.is_dataclass(node):
        raise _unknown_key_error(key, cfg)
    types_ = _field_types(type(node))
    if leaf not in types_ or dataclasses.is_dataclass(getattr(node, leaf)):
        raise _unknown_key_error(key, cfg)
    setattr(node, leaf, _coerce(value, types_[leaf], key))


_CHOICES = {
    "data.source": ("sim", "alfred", "alfred_grounded"),
    "data.vocab_from": ("train", "all"),
    "model.ipm_lang": ("goal", "instr", "goal_instr", "none"),
    "model.apm_lang": ("goal", "instr", "goal_instr", "none"),
    "perception.feature_dtype": ("float16", "float32"),
    "perception.mode": ("resnet", "semantic", "predicted"),
    "perception.segmenter_kind": ("regions", "unet"),
    "eval.mask_generator": ("learned", "oracle", "precomputed"),
    "eval.oe": ("code", "paper", "off"),
    "eval.tie_break": ("first", "area"),
    "eval.class_choice": ("argmax", "visible"),
    "eval.oe_feed": ("predicted", "executed"),
    "eval.subgoal_oe_feed": ("predicted", "executed"),
    "model.matmul_dtype": ("float32", "bfloat16"),
    "train.loss_norm": ("batch", "steps"),
    "train.best_by": ("loss", "action_acc"),
    "eval.mask_shape": ("instance", "box"),
}

# Keys added after runs were first cached, with the value that computes what the code did
# before they existed: at that value `config_hash` leaves them out, so cache keys made earlier
# (the sweep's runs) still match. A new key that changes no earlier computation goes here.
LATER_KEYS: dict[str, Any] = {"model.matmul_dtype": "float32", "perception.mode": "resnet",
                              "perception.semantic_grid": 7, "perception.semantic_scale": 20.0,
                              "perception.semantic_depth": False, "perception.segmenter_kind": "unet",
                              "perception.region_threshold": 6.0, "perception.region_hidden": 256,
                              "perception.region_layers": 2, "perception.region_steps": 8000,
                              "perception.region_batch": 1024, "perception.region_lr": 2e-3,
                              "perception.region_balance": 0.5, "perception.region_secondary": 0.1,
                              "perception.region_min_pixels": 4, "perception.region_augment": 0.5,
                              "train.tensorboard": False, "train.loss_norm": "batch", "train.best_by": "loss",
                              "eval.mask_shape": "instance", "eval.class_choice": "argmax", "eval.tie_margin": 0.0,
                              "data.max_valid_annotations": 0,
                              "data.length_grouping": 0, "data.alfred_root": "", "data.alfred_layouts": "",
                              "data.alfred_trajectories": {"train": 0, "valid_seen": 0, "valid_unseen": 0}}


def validate(cfg: Config) -> None:
    """Check value ranges and choices that types alone cannot express."""
    for key, choices in _CHOICES.items():
        section, leaf = key.split(".")
        value = getattr(getattr(cfg, section), leaf)
        if value not in choices:
            raise ConfigError(f"config key {key!r} is {value!r}; expected one of {', '.join(choices)}")
    positive = ["model.demb", "model.dhid", "model.attn_dim", "model.n_df", "model.df_kernel",
                "train.batch_size", "train.epochs", "perception.image_size", "eval.max_steps",
                "eval.max_fails", "eval.workers", "eval.batch_episodes", "env.frame_size",
                "perception.semantic_grid", "perception.region_hidden", "perception.region_layers",
                "perception.region_steps", "perception.region_batch", "perception.region_lr"]
    for key in positive:
        section, leaf = key.split(".")
        value = getattr(getattr(cfg, section), leaf)
        if value <= 0:
            raise ConfigError(f"config key {key!r} must be positive, got {value!r}")
    if cfg.data.length_grouping < 0:
        raise ConfigError(f"config key 'data.length_grouping' must be >= 0, got {cfg.data.length_grouping}")
    if cfg.model.df_kernel % 2 != 1:
        raise ConfigError(f"config key 'model.df_kernel' must be odd, got {cfg.model.df_kernel}")
    for key in ("model.vis_dropout", "model.hstate_dropout", "model.lang_dropout",
                "model.input_dropout", "model.actor_dropout"):
        section, leaf = key.split(".")
        value = getattr(getattr(cfg, section), leaf)
        if not 0.0 <= value < 1.0:
            raise ConfigError(f"config key {key!r} must be in [0, 1), got {value!r}")
    if not 0.0 <= cfg.eval.tie_margin <= 1.0:
        raise ConfigError(f"config key 'eval.tie_margin' must be in [0, 1] (a score difference), "
                          f"got {cfg.eval.tie_margin!r}")
    if cfg.data.source == "alfred_grounded":
        if not cfg.data.alfred_root:
            raise ConfigError("config key 'data.alfred_root' is empty; data.source='alfred_grounded' needs ALFRED's "
                              "json_2.1.0 folder (<alfred_root>/<split>/<task>/<trial>/traj_data.json)")
        if cfg.data.splits_file:
            raise ConfigError(f"config key 'data.splits_file' is {cfg.data.splits_file!r}; with "
                              "data.source='alfred_grounded' it must be empty: the grounded root writes its own "
                              "<data.root>/splits.json of the trajectories its replay kept")
        bad = {k: v for k, v in cfg.data.alfred_trajectories.items()
               if k not in ("train", "valid_seen", "valid_unseen") or v < 0}
        if bad:
            raise ConfigError(f"config key 'data.alfred_trajectories' has {bad}; expected counts >= 0 (0 = all) "
                              "for train, valid_seen, valid_unseen")
    if not cfg.data.feature_variants or cfg.data.feature_variants[0] != "orig":
        raise ConfigError("config key 'data.feature_variants' must start with 'orig'")
    if not 0.0 <= cfg.perception.region_augment <= 1.0:
        raise ConfigError(f"config key 'perception.region_augment' must be in [0, 1], got "
                          f"{cfg.perception.region_augment!r}")
    if not 0.0 <= cfg.perception.region_secondary <= 1.0:
        raise ConfigError(f"config key 'perception.region_secondary' must be in [0, 1], got "
                          f"{cfg.perception.region_secondary!r}")
    if cfg.perception.mode == "predicted" and cfg.perception.segmenter_kind != "regions":
        raise ConfigError("config key 'perception.mode' is 'predicted', which needs the region segmenter's "
                          f"class probabilities (perception.segmenter_kind='regions'), not "
                          f"{cfg.perception.segmenter_kind!r}")
    if cfg.perception.semantic_depth and cfg.perception.mode != "semantic":
        raise ConfigError(f"config key 'perception.semantic_depth' is set with perception.mode="
                          f"{cfg.perception.mode!r}; the depth channels are part of the semantic features "
                          "(perception.mode='semantic')")


def to_dict(cfg: Any) -> dict[str, Any]:
    """A JSON-ready dict (tuples become lists)."""
    out = {}
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            out[f.name] = to_dict(value)
        elif isinstance(value, tuple):
            out[f.name] = list(value)
        elif isinstance(value, dict):
            out[f.name] = dict(value)
        else:
            out[f.name] = value
    return out


def from_dict(d: dict[str, Any], cls: type = Config, prefix: str = "") -> Any:
    """Inverse of `to_dict`; unknown keys are an error, missing keys take their defaults."""
    if not isinstance(d, dict):
        raise ConfigError(f"config section {prefix or '<root>'!r}: expected a mapping, got {type(d).__name__}")
    types_ = _field_types(cls)
    kwargs = {}
    for key, value in d.items():
        dotted = prefix + key
        if key not in types_:
            raise _unknown_key_error(dotted, Config())
        tp = types_[key]
        if isinstance(tp, type) and dataclasses.is_dataclass(tp):
            kwargs[key] = from_dict(value, tp, dotted + ".")
        else:
            kwargs[key] = _coerce(value, tp, dotted)
    return cls(**kwargs)


def save_config(cfg: Config, path: str | os.PathLike) -> None:
    """Write the resolved config as JSON (atomically)."""
    write_json(path, to_dict(cfg), indent=2, sort_keys=True)


def read_config_json(path: str | os.PathLike) -> Config:
    """Read a config written by `save_config` (e.g. a run folder's config.json)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{str(path)!r} does not exist (expected a run's config.json)") from None
    except json.JSONDecodeError as e:
        raise ConfigError(f"{str(path)!r} is not valid JSON: {e}") from None
    return from_dict(data)


def stable_hash(obj: Any) -> str:
    """A short hash of JSON-ready data that does not depend on key order, for caching."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()[:12]


def identity_dict(cfg: Config) -> dict[str, Any]:
    """`to_dict(cfg)` less the `LATER_KEYS` at their earlier value: what identifies a run."""
    d = to_dict(cfg)
    for key, earlier in LATER_KEYS.items():
        section, name = key.split(".")
        if d[section][name] == earlier:
            del d[section][name]
    return d


def config_hash(cfg: Config, *, sections: tuple[str, ...] | None = None) -> str:
    """A short stable hash of the resolved config (or some of its sections), for caching."""
    d = identity_dict(cfg)
    if sections is not None:
        d = {k: d[k] for k in sections}
    return stable_hash(d)


def describe_keys() -> str:
    """A help text listing every key with its default value."""
    lines = []
    for key in valid_keys():
        node: Any = Config()
        for part in key.split("."):
            node = getattr(node, part)
        lines.append(f"  {key} = {node!r}")
    return "\n".join(lines)


__all__ = [
    "Config", "ConfigError", "DataConfig", "EnvConfig", "ModelConfig", "TrainConfig",
    "PerceptionConfig", "EvalConfig", "load_config", "apply_overrides", "set_value", "validate",
    "to_dict", "identity_dict", "LATER_KEYS", "from_dict", "save_config", "read_config_json",
    "config_hash", "stable_hash", "valid_keys", "describe_keys",
]

