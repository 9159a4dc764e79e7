"""Per-trajectory feature store: `<traj_dir>/features/<variant>.npy`, channels-last.

One file per DA variant (`orig`, `colorswapK`, `autoaugK`), each `(T+1, h, w, C)` float16 or
float32: frame t is the observation before low action t, the last one the final frame. Files
are written to a temporary name and renamed, and read memory-mapped.
`features/index.json` records, per variant, the key of what made it (the encoder and its input
size), so a cache made with other weights is recognised as stale and rebuilt, never trusted.

`check_feature_files` checks a whole data set's files from their `.npy` headers alone (training
does so before its first step).

ALFRED's own `feat_conv.pt` (`(N, 512, 7, 7)`, channels-first; the ABP/MOCA-HEAD panoramic
files `(5, N, 512, 7, 7)`, of which view 2 is the egocentric one) is read where PyTorch is
importable. Its rows come in two layouts that `feat_conv_rows` tells apart by their count:
json_feat_2.1.0's T+1 (one per low action, then the stop frame) and the full release's one per
image of `traj_data['images']` (+10 copies of the last frame), of which ALFRED's loader keeps
the first image of each low action, then the last row. Any other count is refused, and so is
a per-frame shape other than the encoder's (`FEAT_CONV_SHAPE`, 512 x 7 x 7).
`python -m moca_jax.perception convert-feat --root DIR` converts every trajectory of a root
(`convert_root`: worker processes, resumable, atomic); it keeps the files that `raw-features`
made from the full release's raw images (keyed `RAW_IMAGES_KEY`), which use the same layout rule.
A file it cannot convert leaves no feature file behind and its reason in `features/errors.json`
(`FeatureStore.failure`), where training finds it.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from moca_jax.data.augment import check_variant
from moca_jax.data.schema import DataError
from moca_jax.util import atomic_path, write_json

DTYPES = ("float16", "float32")
INDEX = "index.json"
FAILURES = "errors.json"  # why convert-feat could not convert a variant: {variant: {source, size, mtime_ns, error}}


class FeatureError(DataError):
    """A feature file that is missing or of the wrong shape or dtype."""


def _save_npy(path: Path, array: np.ndarray) -> None:
    """`np.save`, atomically and flushed to the disk."""
    with atomic_path(path) as tmp, open(tmp, "xb") as f:
        np.save(f, array)
        f.flush()
        os.fsync(f.fileno())


class FeatureStore:
    """The features of one trajectory directory."""

    def __init__(self, traj_dir: str | os.PathLike):
        self.traj_dir = Path(traj_dir)
        self.dir = self.traj_dir / "features"

    def path(self, variant: str) -> Path:
        return self.dir / f"{check_variant(variant)}.npy"

    # --- index of what made each file -----------------------------------------------------------

    def _index(self) -> dict:
        try:
            return json.loads((self.dir / INDEX).read_text())
        except (FileNotFoundError, json.JSONDecodeError):
            return {}

    def key(self, variant: str) -> str | None:
        """The key recorded when `variant` was written (None: unknown, e.g. converted by hand)."""
        return self._index().get(variant)

    def has(self, variant: str, key: str | None = None) -> bool:
        """The file exists and, if `key` is given, was made with that key."""
        if not self.path(variant).is_file():
            return False
        return key is None or self.key(variant) == key

    def variants(self) -> list[str]:
        return sorted(p.stem for p in self.dir.glob("*.npy") if ".tmp" not in p.name)

    def record_failure(self, variant: str, source: Path, error: str) -> None:
        """`source` could not be converted into `variant`: no file of an earlier conversion stays
        (training would take it for the current one), and `error` is kept for `failure`."""
        index = self._index()
        if (index.get(variant) or "").startswith(FEAT_CONV_KEY):
            self.path(variant).unlink(missing_ok=True)
            index.pop(variant)
            write_json(self.dir / INDEX, index, indent=1)
        st = source.stat()
        failures = self._failures()
        failures[variant] = {"source": source.name, "size": st.st_size, "mtime_ns": st.st_mtime_ns, "error": error}
        write_json(self.dir / FAILURES, failures, indent=1)

    def clear_failure(self, variant: str) -> None:
        failures = self._failures()
        if failures.pop(variant, None) is not None:
            write_json(self.dir / FAILURES, failures, indent=1)

    def failure(self, variant: str) -> str | None:
        """Why the last conversion of `variant` failed, while its source is the file it failed on
        (None: it did not fail, or its source changed since and is not converted yet)."""
        rec = self._failures().get(variant)
        if not isinstance(rec, dict):
            return None
        try:
            st = (self.traj_dir / rec["source"]).stat()
        except (OSError, KeyError, TypeError):
            return None
        return rec.get("error") if (st.st_size, st.st_mtime_ns) == (rec.get("size"), rec.get("mtime_ns")) else None

    def _failures(self) -> dict:
        try:
            failures = json.loads((self.dir / FAILURES).read_text())
        except (FileNotFoundError, json.JSONDecodeError):
            return {}
        return failures if isinstance(failures, dict) else {}

    def clean(self) -> int:
        """Remove temporary files a crashed writer left behind; returns how many."""
        n = 0
        for p in self.dir.glob("*.tmp*"):
            p.unlink()
            n += 1
        return n

    # --- read / write --------------------------------------------------------------------------

    def write(self, variant: str, features_THWC: np.ndarray, *, dtype: str = "float16",
              key: str | None = None) -> Path:
        if dtype not in DTYPES:
            raise FeatureError(f"feature dtype {dtype!r}: expected one of {', '.join(DTYPES)}")
        arr = np.asarray(features_THWC)
        if arr.ndim != 4:
            raise FeatureError(f"features for {self.path(variant)}: got shape {arr.shape}, expected (T+1, h, w, C)")
        path = self.path(variant)
        _save_npy(path, arr.astype(dtype))
        index = self._index()
        if key is None:
            index.pop(variant, None)
        else:
            index[variant] = key
        write_json(self.dir / INDEX, index, indent=1)
        return path

    def read(self, variant: str, *, length: int | None = None, grid: tuple[int, int, int] | None = None,
             dtype: str | None = None, mmap: bool = True) -> np.ndarray:
        """The `(T+1, h, w, C)` array, memory-mapped; checked against the expected frame count
        `length` (= T+1), per-frame shape `grid` = (h, w, C) and dtype where given."""
        path = self.path(variant)
        if not path.is_file():
            raise FeatureError(f"{path}: feature file does not exist (make it with `python -m moca_jax.perception "
                               "features` on a simulator root; on ALFRED's, `convert-feat --root` or `raw-features "
                               "--root`)")
        try:
            arr = np.load(path, mmap_mode="r" if mmap else None, allow_pickle=False)
        except Exception as e:  # truncated or not an .npy
            raise FeatureError(f"{path}: not a readable .npy feature file ({type(e).__name__}: {e})") from None
        return check_features(arr, str(path), length=length, grid=grid, dtype=dtype)


def check_features(arr: np.ndarray, where: str, *, length: int | None = None,
                   grid: tuple[int, int, int] | None = None, dtype: str | None = None) -> np.ndarray:
    expected = f"({'T+1' if length is None else length}, {', '.join(map(str, grid)) if grid else 'h, w, C'})"
    if arr.ndim != 4 or (length is not None and arr.shape[0] != length) \
            or (grid is not None and tuple(arr.shape[1:]) != tuple(grid)):
        hint = ""
        if arr.ndim == 4 and grid is not None and arr.shape[1] == grid[2] and arr.shape[2:] == tuple(grid[:2]):
            hint = (" (channels-first? ALFRED's feat_conv.pt must be converted with "
                    "`python -m moca_jax.perception convert-feat`)")
        raise FeatureError(f"{where}: feature array has shape {tuple(arr.shape)}, expected {expected} "
                           f"channels-last{hint}")
    if arr.dtype.name not in DTYPES or (dtype is not None and arr.dtype.name != dtype):
        raise FeatureError(f"{where}: feature array has dtype {arr.dtype.name}, "
                           f"expected {dtype or ' or '.join(DTYPES)}")
    return arr


# ----------------------------------------------------------------------------------------------
# headers: shape and dtype without reading the data


def read_header(path: str | os.PathLike) -> tuple[tuple[int, ...], np.dtype]:
    """(shape, dtype) of an `.npy` file from its header alone (no data is read); a file shorter
    than its header says (a truncated copy) is a `FeatureError`."""
    with open(path, "rb") as f:
        version = np.lib.format.read_magic(f)
        if version == (1, 0):
            shape, _, dtype = np.lib.format.read_array_header_1_0(f)
        elif version == (2, 0):
            shape, _, dtype = np.lib.format.read_array_header_2_0(f)
        else:  # a newer header version: let np.load parse it (memory-mapped: still no data read)
            arr = np.load(path, mmap_mode="r", allow_pickle=False)
            return tuple(int(v) for v in arr.shape), arr.dtype
        offset = f.tell()
    shape, dtype = tuple(int(v) for v in shape), np.dtype(dtype)
    want = offset + int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    size = os.path.getsize(path)
    if size < want:
        raise FeatureError(f"{path}: truncated ({size} bytes, its header {shape} {dtype.name} needs {want})")
    return shape, dtype


def check_feature_files(files: Iterable[tuple[str | os.PathLike, int]], *,
                        grid: tuple[int, int, int] | None = None, grid_source: str = "") -> list[str]:
    """Every problem of the feature files `(path, length)` (length = T+1), from their headers:
    missing, unreadable, not `(length, h, w, C)`, a dtype other than float16/float32, or a
    per-frame shape other than `grid` (`grid_source` says whose it is, e.g. "as this config's
    ResNet-18 makes them"; default: the most common one among the files, since every batch, and
    the model, needs one shape). One message per bad file, naming it."""
    problems: list[str] = []
    good: dict[Path, tuple[tuple[int, ...], int]] = {}
    seen: set[tuple[Path, int]] = set()
    for path, length in files:
        path, length = Path(path), int(length)
        if (path, length) in seen:
            continue
        seen.add((path, length))
        if not path.is_file():
            problems.append(f"{path}: missing")
            continue
        try:
            shape, dtype = read_header(path)
        except Exception as e:  # noqa: BLE001  (truncated, not an .npy, pickled objects)
            problems.append(f"{path}: not a readable .npy file ({type(e).__name__}: {e})")
            continue
        if dtype.name not in DTYPES:
            problems.append(f"{path}: dtype {dtype.name}, expected {' or '.join(DTYPES)}")
        elif len(shape) != 4:
            problems.append(f"{path}: shape {shape}, expected ({length}, h, w, C) channels-last")
        elif shape[0] != length:
            problems.append(f"{path}: {shape[0]} frames, expected {length} (= len(low_actions) + 1)")
        else:
            good[path] = (shape, length)
    if grid is None and good:
        grid_source = "like the other feature files"
        counts: dict[tuple[int, ...], int] = {}
        for shape, _ in good.values():
            counts[shape[1:]] = counts.get(shape[1:], 0) + 1
        grid = max(counts, key=counts.get)
    for path, (shape, length) in good.items():
        if tuple(shape[1:]) != tuple(grid):
            hint = (" (channels-first? convert ALFRED's feat_conv.pt with `python -m moca_jax.perception "
                    "convert-feat`)") if shape[1] == grid[2] and tuple(shape[2:]) == tuple(grid[:2]) else ""
            problems.append(f"{path}: shape {shape}, expected ({length}, {', '.join(map(str, grid))})"
                            f"{' ' + grid_source if grid_source else ''}{hint}")
    return problems


# ----------------------------------------------------------------------------------------------
# ALFRED's feat_conv.pt: which rows are the T+1 frames

# ALFRED's FAQ: the full release's feat_conv.pt has one row per entry of traj_data['images'],
# then 10 copies of the last frame.
FULL_RELEASE_EXTRA_ROWS = 10

# ALFRED's features per frame, (C, h, w): torchvision's ImageNet ResNet-18 on 224 x 224 frames, what
# the project's encoder makes (perception.image_size=224, encoder_width=64) and MOCA trains on.
FEAT_CONV_SHAPE = (512, 7, 7)

LAYOUTS = {
    "json_feat": "one row per low action, then the stop frame (json_feat_2.1.0, ALFRED's Modeling Quickstart)",
    "full": "one row per image of traj_data['images'] (ALFRED's full release): the first image of each "
            "low action, then the last row for the stop frame, as ALFRED's loader picks them",
    "panoramic": "panoramic (views, N, C, h, w) file: the first T+1 rows of the view, as MOCA/ABP read them",
}


def feat_conv_rows(rows: int, n_frames: int, images: Sequence[dict] | None = None, *,
                   panoramic: bool = False, where: str = "feature file", items: str = "rows") -> tuple[np.ndarray, str]:
    """Which `n_frames` (= T+1) of a feature tensor's `rows` are the trajectory's frames, and the
    layout they come from (a key of `LAYOUTS`); a count that maps to no layout is a
    `FeatureError` naming `where` and the counts it accepts. The full release's raw images
    (`raw_images/*.jpg` in name order) are laid out as its rows (`items` names them in errors).

    - `rows == T+1`: json_feat_2.1.0 (one row per low action, then the stop frame), as it is.
    - `rows == len(images)` or `len(images) + 10`: ALFRED's full release (one row per image,
      several per low action: smooth navigation, interaction delays; then 10 copies of the last
      frame). As ALFRED's loader: row of the first image of each `low_idx`, then the last row.
    - panoramic files (`(5, N, ...)`, ABP's and MOCA HEAD's): the first T+1 rows, as MOCA and
      ABP read them (`rows >= T+1`).
    """
    T = n_frames - 1
    if T < 0:
        raise FeatureError(f"{where}: a trajectory needs at least the stop frame (n_frames={n_frames})")
    if rows == n_frames:
        return np.arange(n_frames), "json_feat"
    if panoramic and rows > n_frames:
        return np.arange(n_frames), "panoramic"
    full = None if images is None else (len(images), len(images) + FULL_RELEASE_EXTRA_ROWS)
    if full is not None and rows in full and not panoramic:
        first: dict[int, int] = {}
        for i, image in enumerate(images):
            first.setdefault(int(image["low_idx"]), i)
        uncovered = [k for k in range(T) if k not in first]
        if uncovered:
            raise FeatureError(f"{where}: traj_data['images'] has no image for low action(s) "
                               f"{uncovered[:5]} of {T}; the rows cannot be matched to the actions")
        return np.array([first[k] for k in range(T)] + [rows - 1]), "full"
    accepted = f"{n_frames} (json_feat_2.1.0: one row per low action, then the stop frame)"
    if panoramic:
        accepted = f"at least {n_frames} (a panoramic file: its first T+1 rows)"
    elif full is not None:
        accepted += (f", or {full[0]} / {full[1]} (ALFRED's full release: one row per entry of "
                     f"traj_data['images'], plus {FULL_RELEASE_EXTRA_ROWS} copies of the last frame)")
    else:
        accepted += (", or one row per image of traj_data['images'] (ALFRED's full release; "
                     "give the trajectory's traj_data.json so the rows can be matched)")
    raise FeatureError(f"{where}: {rows} {items} for a trajectory of {T} low actions; accepted: {accepted}")


def read_feat_conv_raw(path: str | os.PathLike, *, view: int = 2) -> tuple[np.ndarray, bool]:
    """ALFRED/MOCA `feat_conv*.pt` (or an `.npy` in the same layout) -> (`(N, C, h, w)` array as
    stored, panoramic?). `(N, 512, 7, 7)` files are ALFRED's; `(5, N, 512, 7, 7)` panoramic files
    (ABP, MOCA HEAD) give only `view` (2 = the egocentric front view, as MOCA's featurize)."""
    path = Path(path)
    if not path.is_file():
        raise FeatureError(f"{path}: feature file does not exist")
    if path.suffix == ".npy":  # an already-exported array in ALFRED's layout
        try:
            arr = np.load(path, mmap_mode="r", allow_pickle=False)
        except Exception as e:  # noqa: BLE001
            raise FeatureError(f"{path}: not a readable .npy file ({type(e).__name__}: {e})") from None
    else:
        try:
            import torch  # optional: only ALFRED's .pt files need it
        except ImportError:
            raise FeatureError(f"{path}: reading ALFRED's .pt feature files needs PyTorch: `pip install torch` "
                               "(the CPU build is enough), then rerun") from None
        try:
            obj = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as e:  # noqa: BLE001  (truncated, not a torch file)
            raise FeatureError(f"{path}: not a readable PyTorch file ({type(e).__name__}: {e})") from None
        if isinstance(obj, (list, tuple)):
            obj = torch.stack(list(obj))
        if not hasattr(obj, "numpy"):
            raise FeatureError(f"{path}: expected a tensor, got {type(obj).__name__}")
        arr = obj.float().numpy()
    panoramic = arr.ndim == 5
    if panoramic:
        if not 0 <= view < arr.shape[0]:
            raise FeatureError(f"{path}: panoramic features have {arr.shape[0]} views, view {view} requested")
        arr = arr[view]
    if arr.ndim != 4:
        raise FeatureError(f"{path}: feature tensor has shape {tuple(arr.shape)}, expected (N, C, h, w) "
                           "or (views, N, C, h, w)")
    return arr, panoramic


def read_feat_conv(path: str | os.PathLike, *, view: int = 2) -> np.ndarray:
    """Every row of a `feat_conv*.pt` -> `(N, h, w, C)` float32 channels-last (no row selection)."""
    arr, _ = read_feat_conv_raw(path, view=view)
    return np.ascontiguousarray(np.transpose(arr, (0, 2, 3, 1)), dtype=np.float32)


def select_feat_conv(arr_NCHW: np.ndarray, n_frames: int, images: Sequence[dict] | None = None, *,
                     panoramic: bool = False, where: str = "feature file",
                     frame_shape: tuple[int, int, int] | None = FEAT_CONV_SHAPE) -> tuple[np.ndarray, str]:
    """The trajectory's `(T+1, h, w, C)` float32 frames of a stored `(N, C, h, w)` tensor, and its
    layout (`feat_conv_rows`); a frame of other than `frame_shape` (C, h, w) is a FeatureError."""
    got = tuple(int(v) for v in np.shape(arr_NCHW)[1:])
    if frame_shape is not None and got != tuple(frame_shape):
        c, h, w = frame_shape
        raise FeatureError(f"{where}: {' x '.join(map(str, got))} (C x h x w) per frame, expected {c} x {h} x {w}"
                           + (" (ALFRED's ResNet-18 features of 224 x 224 frames, what the encoder makes and "
                              "training expects)" if tuple(frame_shape) == FEAT_CONV_SHAPE else ""))
    idx, layout = feat_conv_rows(len(arr_NCHW), n_frames, images, panoramic=panoramic, where=where)
    out = np.asarray(arr_NCHW)[idx]
    return np.ascontiguousarray(np.transpose(out, (0, 2, 3, 1)), dtype=np.float32), layout


def _trajectory_frames(traj: dict, where: str) -> tuple[int, list[dict] | None]:
    """(T+1, images) of a traj_data.json dict."""
    try:
        n = len(traj["plan"]["low_actions"]) + 1
    except (KeyError, TypeError):
        raise FeatureError(f"{where}: no plan.low_actions (a test split?); the frames cannot be counted") from None
    images = traj.get("images")
    return n, images if isinstance(images, list) else None


def convert_feat_conv(src: str | os.PathLike, out: str | os.PathLike, *, length: int | None = None,
                      traj: str | os.PathLike | dict | None = None, dtype: str = "float16",
                      view: int = 2, frame_shape: tuple[int, int, int] | None = FEAT_CONV_SHAPE) -> Path:
    """Convert one `feat_conv.pt` into the project's `(T+1, h, w, C)` `.npy`, picking the rows
    of its layout (`feat_conv_rows`). The frame count comes from the trajectory (`traj`: its
    traj_data.json or the dict; default: the traj_data.json beside `src`), else from `length`
    (= T+1), which then only accepts a file of exactly that many rows (or a panoramic one).
    Each frame must be `frame_shape` (C, h, w; None: any)."""
    src, out = Path(src), Path(out)
    if dtype not in DTYPES:
        raise FeatureError(f"feature dtype {dtype!r}: expected one of {', '.join(DTYPES)}")
    if traj is None and (src.parent / "traj_data.json").is_file():
        traj = src.parent / "traj_data.json"
    images = None
    if traj is not None:
        where = str(traj) if not isinstance(traj, dict) else f"trajectory {traj.get('task_id')!r}"
        if not isinstance(traj, dict):
            try:
                traj = json.loads(Path(traj).read_text())
            except (OSError, json.JSONDecodeError) as e:
                raise FeatureError(f"{where}: not a readable traj_data.json ({type(e).__name__}: {e})") from None
        n, images = _trajectory_frames(traj, where)
        if length is not None and length != n:
            raise FeatureError(f"{src}: --length {length} but its trajectory {where} has {n - 1} low actions "
                               f"(T+1 = {n})")
    elif length is not None:
        n = length
    else:
        raise FeatureError(f"{src}: the frame count is unknown: put it beside its traj_data.json, pass the "
                           "trajectory (--traj), or give --length T+1 (= len(low_actions) + 1)")
    arr, panoramic = read_feat_conv_raw(src, view=view)
    frames, _ = select_feat_conv(arr, n, images, panoramic=panoramic, where=str(src), frame_shape=frame_shape)
    _save_npy(out, frames.astype(dtype))
    return out


# ----------------------------------------------------------------------------------------------
# a whole ALFRED root: every trajectory's feat_conv*.pt -> features/<variant>.npy

# feat_conv.pt (orig), MOCA's feat_conv_colorSwapK.pt, ABP's / MOCA HEAD's *_panoramic.pt and
# feat_conv_onlyAutoAugK_panoramic.pt; `.npy` exports of the same arrays are read too.
_SOURCE = re.compile(r"^feat_conv(?:_colorSwap(?P<swap>[1-9][0-9]*)|_onlyAutoAug(?P<aug>[1-9][0-9]*))?"
                     r"(?P<pano>_panoramic)?\.(?P<ext>pt|npy)$")


def feat_conv_sources(traj_dir: str | os.PathLike) -> dict[str, Path]:
    """{variant: source file} of a trajectory folder; where several files give one variant, the
    plain file wins over the panoramic one and `.pt` over `.npy`."""
    found: dict[str, tuple[tuple[bool, bool], Path]] = {}
    try:
        names = os.listdir(traj_dir)
    except OSError:
        return {}
    for name in names:
        m = _SOURCE.match(name)
        if not m:
            continue
        variant = (f"colorswap{m['swap']}" if m["swap"] else f"autoaug{m['aug']}" if m["aug"] else "orig")
        rank = (bool(m["pano"]), m["ext"] == "npy")
        if variant not in found or rank < found[variant][0]:
            found[variant] = (rank, Path(traj_dir) / name)
    return {v: p for v, (_, p) in sorted(found.items())}


# The index key prefix of files made from ALFRED's raw images (perception's raw-features), which
# convert-feat keeps (--force replaces them): every variant of a trajectory stays from one encoder.
RAW_IMAGES_KEY = "raw_images:"
FEAT_CONV_KEY = "feat_conv:"  # the index key prefix of what convert-feat made


def _source_key(src: Path, dtype: str, view: int) -> str:
    st = src.stat()
    text = json.dumps({"src": src.name, "size": st.st_size, "mtime_ns": st.st_mtime_ns, "dtype": dtype,
                       "view": view, "rows": "feat_conv_rows.v1"}, sort_keys=True)
    return FEAT_CONV_KEY + hashlib.sha256(text.encode()).hexdigest()[:12]


def _looks_converted(path: Path, n_frames: int, dtype: str, frame_shape: tuple[int, int, int] | None) -> bool:
    """The file is whole and of the shape and dtype conversion writes: (T+1, h, w, C) of
    `frame_shape` (None: (T+1, h, h, C), C >= h, channels last), so a file changed since (cut,
    cast, transposed) or made before its shape was checked is converted again."""
    try:
        shape, got = read_header(path)
    except Exception:  # noqa: BLE001
        return False
    if frame_shape is not None:
        c, h, w = frame_shape
        return shape == (n_frames, h, w, c) and got.name == dtype
    return (len(shape) == 4 and shape[0] == n_frames and shape[1] == shape[2] and shape[3] >= shape[1]
            and got.name == dtype)


def convert_trajectory(traj_dir: str | os.PathLike, *, dtype: str = "float16", view: int = 2,
                       force: bool = False, frame_shape: tuple[int, int, int] | None = FEAT_CONV_SHAPE) -> dict:
    """Convert the `feat_conv*` files of one ALFRED trajectory folder into its `FeatureStore`
    (`features/<variant>.npy`, keyed by the source file in `features/index.json`, so a rerun
    skips what is done and redoes what changed). Errors are returned, not raised: a source that
    fails leaves no feature file and its reason (`FeatureStore.failure`); `unreadable` says the
    trajectory's own traj_data.json could not be read (nothing of it was converted)."""
    traj_dir = Path(traj_dir)
    res: dict = {"traj": str(traj_dir), "written": [], "cached": [], "layouts": {}, "errors": [], "no_plan": False,
                 "unreadable": False}
    traj_path = traj_dir / "traj_data.json"
    try:
        traj = json.loads(traj_path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        res["errors"].append(f"{traj_path}: not a readable traj_data.json ({type(e).__name__}: {e})")
        res["unreadable"] = True
        return res
    if not isinstance(traj, dict) or not isinstance(traj.get("plan"), dict):
        res["no_plan"] = True  # a test split: no expert actions to align, nothing trains on it
        return res
    try:
        n, images = _trajectory_frames(traj, str(traj_path))
    except FeatureError as e:
        res["errors"].append(str(e))
        res["unreadable"] = True
        return res
    store = FeatureStore(traj_dir)
    if store.dir.is_dir():
        store.clean()
    for variant, src in feat_conv_sources(traj_dir).items():
        try:
            key = _source_key(src, dtype, view)
            if not force and store.has(variant, key) and _looks_converted(store.path(variant), n, dtype, frame_shape):
                res["cached"].append(variant)
                continue
            if not force and store.path(variant).is_file() and (store.key(variant) or "").startswith(RAW_IMAGES_KEY):
                res["cached"].append(variant)  # made from the raw images: kept, not mixed with feat_conv's
                continue
            arr, panoramic = read_feat_conv_raw(src, view=view)
            frames, layout = select_feat_conv(arr, n, images, panoramic=panoramic, where=str(src),
                                              frame_shape=frame_shape)
            store.write(variant, frames, dtype=dtype, key=key)
            store.clear_failure(variant)
            res["written"].append(variant)
            res["layouts"][layout] = res["layouts"].get(layout, 0) + 1
        except Exception as e:  # noqa: BLE001  (one bad file must not stop a whole root)
            error = str(e) if isinstance(e, FeatureError) else f"{src}: {type(e).__name__}: {e}"
            res["errors"].append(error)
            try:
                store.record_failure(variant, src, error)
            except OSError:
                pass  # a read-only root: the summary still names the file
    return res


def _init_convert_worker(need_torch: bool) -> None:
    """Each worker process ends with its parent (`exit_with_parent`: a convert-feat killed with
    SIGKILL leaves no worker waiting) and imports PyTorch once, at its start."""
    from moca_jax.util import exit_with_parent

    exit_with_parent()
    if need_torch:
        import torch  # noqa: F401

        torch.set_num_threads(1)


def _convert_job(args: tuple) -> dict:
    traj_dir, dtype, view, force, frame_shape = args
    return convert_trajectory(traj_dir, dtype=dtype, view=view, force=force, frame_shape=frame_shape)


def convert_root(root: str | os.PathLike, *, workers: int = 1, dtype: str = "float16", view: int = 2,
                 force: bool = False, progress: bool = True,
                 frame_shape: tuple[int, int, int] | None = FEAT_CONV_SHAPE) -> dict:
    """`convert_trajectory` for every `<root>/<split>/<task>/<trial>/` with a traj_data.json,
    in `workers` processes (each imports PyTorch once, and ends with its parent); resumable
    (done files are skipped), atomic (a file gets its name only when complete). Returns a
    summary; `errors` lists every problem (the others are converted all the same): those of
    `failed_files` feature files that could not be converted and of `failed_trajectories`
    trajectories whose traj_data.json could not be read."""
    import time

    from moca_jax.util import progress_bar

    root = Path(root)
    if dtype not in DTYPES:
        raise FeatureError(f"feature dtype {dtype!r}: expected one of {', '.join(DTYPES)}")
    if workers < 1:
        raise FeatureError(f"--workers {workers}: expected at least 1")
    if not root.is_dir():
        raise FeatureError(f"{root}: no such folder (expected ALFRED's json_feat_2.1.0, holding train/, "
                           "valid_seen/, ...)")
    t0 = time.perf_counter()
    trajs = sorted(p.parent for p in root.glob("*/*/*/traj_data.json"))
    if not trajs:
        raise FeatureError(f"{root}: no <split>/<task>/<trial>/traj_data.json under it; --root is the folder "
                           "holding train/, valid_seen/, ... (ALFRED's json_feat_2.1.0)")
    sources = {t: feat_conv_sources(t) for t in trajs}
    no_source = [t for t in trajs if not sources[t]]
    jobs = [t for t in trajs if sources[t]]
    need_torch = any(p.suffix == ".pt" for t in jobs for p in sources[t].values())
    if need_torch:
        import importlib.util

        if importlib.util.find_spec("torch") is None:
            raise FeatureError(f"{root}: ALFRED's feat_conv*.pt files need PyTorch to read: `pip install torch` "
                               "(the CPU build is enough), then rerun (what was converted is kept)")
    results: list[dict] = []
    bar = progress_bar(total=len(jobs), unit="traj", desc="convert-feat", disable=not progress)
    frame_shape = None if frame_shape is None else tuple(int(v) for v in frame_shape)
    args = [(str(t), dtype, view, force, frame_shape) for t in jobs]
    if workers == 1 or len(jobs) <= 1:
        _init_convert_worker(need_torch)
        for a in args:
            results.append(_convert_job(a))
            bar.update(1)
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(min(workers, len(jobs)), mp_context=mp.get_context("spawn"),
                                 initializer=_init_convert_worker, initargs=(need_torch,)) as pool:
            futures = [pool.submit(_convert_job, a) for a in args]
            for fut in as_completed(futures):
                results.append(fut.result())
                bar.update(1)
    bar.close()
    seconds = time.perf_counter() - t0
    layouts: dict[str, int] = {}
    for r in results:
        for k, v in r["layouts"].items():
            layouts[k] = layouts.get(k, 0) + v
    errors = sorted(e for r in results for e in r["errors"])
    unreadable = sum(r["unreadable"] for r in results)
    return {"root": str(root), "trajectories": len(trajs), "converted": sum(len(r["written"]) for r in results),
            "cached": sum(len(r["cached"]) for r in results), "layouts": layouts,
            "no_feat_conv": len(no_source), "no_feat_conv_examples": [str(t) for t in no_source[:3]],
            "no_plan": sum(r["no_plan"] for r in results), "errors": errors,
            "failed_files": len(errors) - unreadable, "failed_trajectories": unreadable, "workers": workers,
            "seconds": seconds, "seconds_per_trajectory": seconds / max(len(jobs), 1)}


__all__ = ["FeatureStore", "FeatureError", "check_features", "read_header", "check_feature_files",
           "LAYOUTS", "FULL_RELEASE_EXTRA_ROWS", "feat_conv_rows", "read_feat_conv_raw", "read_feat_conv",
           "select_feat_conv", "convert_feat_conv", "feat_conv_sources", "convert_trajectory",
           "convert_root", "DTYPES", "RAW_IMAGES_KEY", "FEAT_CONV_SHAPE"]
