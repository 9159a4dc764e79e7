"""Encoder weight files: the project's `.npz` format and torchvision ResNet-18 state dicts.

Two kinds of file are accepted wherever encoder weights are read:

- the project's own `.npz`: Flax variables flattened to `params/<module>/.../<leaf>` and
  `batch_stats/...` keys, plus `__meta__` (a JSON string: format, width, how it was made);
- a torchvision ResNet-18 state dict with torchvision's key names (`conv1.weight`,
  `layer1.0.bn1.running_mean`, ...), saved as `.npz` of name -> array (e.g.
  `np.savez(p, **{k: v.numpy() for k, v in model.state_dict().items()})`), or a `.pt`/`.pth`
  file read with PyTorch where it is importable. `fc.*` and `num_batches_tracked` are ignored;
  a `module.` prefix (DataParallel) is stripped.

`convert-weights` on the command line turns the second kind into the first.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from moca_jax.perception.resnet import BLOCKS_PER_STAGE, STAGES
from moca_jax.util import atomic_path

FORMAT = "moca_jax.resnet18.v1"


class WeightsError(ValueError):
    """A weights file that is missing, unreadable or of the wrong layout."""


# ----------------------------------------------------------------------------------------------
# nested dict <-> flat "a/b/c" keys


def flatten(tree: dict, prefix: str = "") -> dict:
    """Nested dicts -> {'a/b/leaf': leaf} (leaves kept as they are)."""
    out = {}
    for k, v in tree.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) or hasattr(v, "items"):
            out.update(flatten(dict(v), key + "/"))
        else:
            out[key] = v
    return out


def unflatten(flat: dict[str, np.ndarray]) -> dict:
    tree: dict = {}
    for key, value in flat.items():
        node = tree
        *path, leaf = key.split("/")
        for p in path:
            node = node.setdefault(p, {})
        node[leaf] = value
    return tree


# ----------------------------------------------------------------------------------------------
# the project's format


def save_variables(path: str | os.PathLike, variables: dict, meta: dict[str, Any]) -> Path:
    """Write Flax variables (`{'params':..., 'batch_stats':...}`) + metadata atomically."""
    path = Path(path)
    flat = {k: np.asarray(v) for k, v in flatten({k: variables[k] for k in variables}).items()}
    meta = {"format": FORMAT, **meta}
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez(tmp, __meta__=np.array(json.dumps(meta, sort_keys=True)), **flat)
    return path


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except Exception as e:  # truncated file, not a zip, pickled objects
        raise WeightsError(f"weights file {str(path)!r} could not be read as .npz: {type(e).__name__}: {e}") from None


def _read_torch(path: Path) -> dict[str, np.ndarray]:
    try:
        import torch  # optional dependency
    except ImportError:
        raise WeightsError(
            f"{str(path)!r} is a PyTorch file and PyTorch is not installed: `pip install torch` "
            "(CPU build is enough), or save the state dict as .npz of name -> array elsewhere "
            "(np.savez(out, **{k: v.numpy() for k, v in sd.items()}))") from None
    obj = torch.load(path, map_location="cpu", weights_only=True)
    if hasattr(obj, "state_dict"):
        obj = obj.state_dict()
    if isinstance(obj, dict) and "state_dict" in obj and isinstance(obj["state_dict"], dict):
        obj = obj["state_dict"]
    if not isinstance(obj, dict):
        raise WeightsError(f"{str(path)!r}: expected a state dict (name -> tensor), got {type(obj).__name__}")
    return {k: v.detach().cpu().numpy() for k, v in obj.items() if hasattr(v, "detach")}


def read_weights_file(path: str | os.PathLike, what: str = "weights file",
                      missing_hint: str = "") -> tuple[dict[str, np.ndarray], dict]:
    """Raw arrays and metadata of a weights file of either kind; a missing one is a
    `WeightsError` naming `what` it is and, with `missing_hint`, how to make it."""
    path = Path(path)
    if not path.is_file():
        raise WeightsError(f"{what} {str(path)!r} does not exist{f' ({missing_hint})' if missing_hint else ''}")
    if path.suffix in (".pt", ".pth"):
        arrays = _read_torch(path)
    else:
        arrays = _read_npz(path)
    meta = {}
    if "__meta__" in arrays:
        meta = json.loads(str(arrays.pop("__meta__")))
    return arrays, meta


# ----------------------------------------------------------------------------------------------
# torchvision -> Flax


def _torch_modules(width_hint: int | None = None) -> list[tuple[str, str, str]]:
    """(torch prefix, flax path, kind) for every conv and bn of ResNet-18."""
    mods = [("conv1", "conv1", "conv"), ("bn1", "bn1", "bn")]
    for i, (stage, _stride) in enumerate(STAGES):
        for b in range(BLOCKS_PER_STAGE):
            t, f = f"{stage}.{b}", f"{stage}_{b}"
            mods += [(f"{t}.conv1", f"{f}/conv1", "conv"), (f"{t}.bn1", f"{f}/bn1", "bn"),
                     (f"{t}.conv2", f"{f}/conv2", "conv"), (f"{t}.bn2", f"{f}/bn2", "bn")]
            if b == 0 and i > 0:  # stride-2 stages change shape: a downsample branch
                mods += [(f"{t}.downsample.0", f"{f}/downsample_0", "conv"),
                         (f"{t}.downsample.1", f"{f}/downsample_1", "bn")]
    return mods


def is_torchvision_state_dict(arrays: dict) -> bool:
    return any(re.sub(r"^module\.", "", k) == "conv1.weight" for k in arrays)


def torchvision_to_flax(state_dict: dict[str, np.ndarray], *, source: str = "state dict") -> tuple[dict, int]:
    """A torchvision ResNet-18 state dict -> (Flax variables, width)."""
    sd = {re.sub(r"^module\.", "", k): np.asarray(v) for k, v in state_dict.items()}
    if "conv1.weight" not in sd:
        raise WeightsError(f"{source}: no 'conv1.weight' key; expected a torchvision ResNet-18 state dict")
    width = int(sd["conv1.weight"].shape[0])
    params: dict = {}
    stats: dict = {}
    expected = set()
    for tname, fpath, kind in _torch_modules():
        if kind == "conv":
            keys = {"weight": ("kernel", lambda w: np.transpose(w, (2, 3, 1, 0)))}  # OIHW -> HWIO
        else:
            keys = {"weight": ("scale", None), "bias": ("bias", None),
                    "running_mean": ("mean", None), "running_var": ("var", None)}
        for tleaf, (fleaf, fn) in keys.items():
            k = f"{tname}.{tleaf}"
            expected.add(k)
            if k not in sd:
                raise WeightsError(f"{source}: missing key {k!r} of a torchvision ResNet-18 state dict")
            value = sd[k].astype(np.float32)
            value = fn(value) if fn else value
            tree = stats if fleaf in ("mean", "var") else params
            node = tree
            for p in fpath.split("/"):
                node = node.setdefault(p, {})
            node[fleaf] = value
    unknown = [k for k in sd if k not in expected and not k.startswith("fc.") and not k.endswith("num_batches_tracked")]
    if unknown:
        raise WeightsError(f"{source}: unexpected keys for ResNet-18 (is it a ResNet-34/50?): {unknown[:5]}")
    variables = {"params": params, "batch_stats": stats}
    check_shapes(variables, width, source=source)
    return variables, width


def check_shapes(variables: dict, width: int, *, source: str) -> None:
    """Every array has the shape ResNet18(width) needs; one error naming the first mismatch."""
    import jax

    from moca_jax.perception.resnet import ResNet18

    dummy = np.zeros((1, 32, 32, 3), np.float32)
    want = jax.eval_shape(lambda: ResNet18(width=width).init(jax.random.PRNGKey(0), dummy))
    want_flat = {k: tuple(v.shape) for k, v in flatten(want).items()}
    got_flat = {k: tuple(np.shape(v)) for k, v in flatten(variables).items()}
    for k, shape in want_flat.items():
        if k not in got_flat:
            raise WeightsError(f"{source}: missing array {k!r} (expected shape {shape})")
        if got_flat[k] != shape:
            raise WeightsError(f"{source}: array {k!r} has shape {got_flat[k]}, "
                               f"expected {shape} for ResNet-18 width {width}")
    extra = sorted(set(got_flat) - set(want_flat))
    if extra:
        raise WeightsError(f"{source}: unexpected arrays {extra[:5]} for ResNet-18")


def load_encoder_variables(path: str | os.PathLike) -> tuple[dict, dict]:
    """(Flax variables, metadata) from a weights file of either kind."""
    arrays, meta = read_weights_file(path)
    if is_torchvision_state_dict(arrays):
        variables, width = torchvision_to_flax(arrays, source=f"weights file {str(path)!r}")
        return variables, {"format": FORMAT, "width": width, "source": f"torchvision:{path}"}
    if meta.get("format") != FORMAT:
        raise WeightsError(f"weights file {str(path)!r} is neither a torchvision ResNet-18 state dict nor a "
                           f"moca_jax encoder file (format {meta.get('format')!r}, expected {FORMAT!r})")
    tree = unflatten(arrays)
    variables = {"params": tree.get("params", {}), "batch_stats": tree.get("batch_stats", {})}
    check_shapes(variables, int(meta["width"]), source=f"weights file {str(path)!r}")
    return variables, meta


def convert_file(src: str | os.PathLike, out: str | os.PathLike) -> Path:
    """torchvision state dict (.npz / .pt) -> the project's encoder .npz."""
    arrays, _ = read_weights_file(src)
    variables, width = torchvision_to_flax(arrays, source=f"weights file {str(src)!r}")
    return save_variables(out, variables, {"width": width, "source": f"torchvision:{Path(src).name}"})


__all__ = ["FORMAT", "WeightsError", "flatten", "unflatten", "save_variables", "read_weights_file",
           "is_torchvision_state_dict", "torchvision_to_flax", "check_shapes", "load_encoder_variables",
           "convert_file"]
