"""Shared fixtures: ALFRED's real trajectory files, extracted on demand into a temp folder."""

from __future__ import annotations

import os
import subprocess
import tarfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CONFIGS = REPO / "configs"

# XLA's cheapest backend optimisation for every compile of the suite, subprocesses included: the
# tests' models are tiny and compile-bound, and this compiles them about twice as fast. Set
# before JAX starts its backend (an optimisation level set by the caller is kept); `xla_flags`
# keeps the suite's flags where a test sets flags of its own.
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} --xla_backend_optimization_level=0".strip()
SUITE_XLA_FLAGS = os.environ["XLA_FLAGS"]


# The training tests' session fixtures that train a reference run or start background runs.
SHARED_TRAINING_FIXTURES = {"uninterrupted", "four_devices", "multiprocess_runs"}


def pytest_collection_modifyitems(config, items):
    """With pytest-xdist (`-n 2`; `--dist loadgroup` is in pyproject.toml): the tests that use the
    shared training fixtures go to one worker, so each fixture runs once; every other test goes to
    whichever worker is free."""
    for item in items:
        if SHARED_TRAINING_FIXTURES & set(item.fixturenames):
            item.add_marker(pytest.mark.xdist_group("shared_training_runs"))


def xla_flags(*flags: str) -> str:
    """XLA_FLAGS for a subprocess: the suite's own plus `flags`."""
    return " ".join([SUITE_XLA_FLAGS, *flags])


def _alfred_archive() -> Path | None:
    """ALFRED's json_2.1.0 archive: $MOCA_ALFRED_JSON_ARCHIVE or ../shared/alfred beside the checkout."""
    env = os.environ.get("MOCA_ALFRED_JSON_ARCHIVE")
    candidates = [Path(env)] if env else []
    candidates.append(REPO.parent / "shared" / "alfred" / "json_2.1.0.tar.xz")
    for path in candidates:
        if path.is_file():
            return path
    return None


def _layouts_archive() -> Path | None:
    """ALFRED's gen/layouts archive: $MOCA_ALFRED_LAYOUTS_ARCHIVE, beside the json archive, or
    ../shared/alfred beside the checkout."""
    env, json_archive = os.environ.get("MOCA_ALFRED_LAYOUTS_ARCHIVE"), _alfred_archive()
    candidates = [Path(env)] if env else []
    if json_archive is not None:
        candidates.append(json_archive.parent / "alfred_layouts.tar.xz")
    for path in candidates + [REPO.parent / "shared" / "alfred" / "alfred_layouts.tar.xz"]:
        if path.is_file():
            return path
    return None


def _extract_layouts(dest: Path) -> None:
    """ALFRED's layouts at dest/gen/layouts (where the grounded builder looks beside
    dest/data/json_2.1.0), when the archive is there; the `alfred_layouts` fixture skips without."""
    archive = _layouts_archive()
    if archive is not None:
        with tarfile.open(archive) as tf:
            tf.extractall(dest, filter="data")


def _extract(members: list[str], dest: Path) -> Path:
    archive = _alfred_archive()
    if archive is None:
        pytest.skip("ALFRED archive not found: set MOCA_ALFRED_JSON_ARCHIVE or place it at "
                    "../shared/alfred/json_2.1.0.tar.xz")
    dest.mkdir(parents=True, exist_ok=True)
    # GNU tar with xz is much faster than Python's tarfile for selective extraction.
    try:
        subprocess.run(["tar", "-xJf", str(archive), "-C", str(dest), *members], check=True,
                       capture_output=True)
    except (FileNotFoundError, subprocess.CalledProcessError):
        with tarfile.open(archive) as tf:
            chosen = [m for m in tf.getmembers() if any(m.name.startswith(p) for p in members)]
            tf.extractall(dest, members=chosen, filter="data")
    _extract_layouts(dest)
    return dest / "data" / "json_2.1.0"


@pytest.fixture(scope="session")
def alfred_valid_root(tmp_path_factory) -> Path:
    """An ALFRED root holding valid_seen and valid_unseen, plus data/splits/oct21.json beside it."""
    dest = tmp_path_factory.mktemp("alfred_valid")
    return _extract(["data/json_2.1.0/valid_seen", "data/json_2.1.0/valid_unseen", "data/splits"], dest)


@pytest.fixture(scope="session")
def alfred_full_root(tmp_path_factory) -> Path:
    """The whole archive (all splits, ~1.4 GB unpacked, ~20 s): only for tests that need train."""
    dest = tmp_path_factory.mktemp("alfred_full")
    return _extract(["data/json_2.1.0", "data/splits"], dest)


@pytest.fixture(scope="session")
def alfred_layouts(alfred_valid_root) -> Path:
    """ALFRED's gen/layouts folder (FloorPlan<n>-layout.npy ...), beside alfred_valid_root as in ALFRED's repository."""
    folder = alfred_valid_root.parent.parent / "gen" / "layouts"
    if not folder.is_dir():
        pytest.skip("ALFRED layouts archive not found: set MOCA_ALFRED_LAYOUTS_ARCHIVE or place it at "
                    "../shared/alfred/alfred_layouts.tar.xz")
    return folder


@pytest.fixture(scope="session")
def alfred_splits_file(alfred_valid_root) -> Path:
    return alfred_valid_root.parent / "splits" / "oct21.json"


def _link_trajectories(src: Path, split: str, task_dirs, dest: Path, as_split: str) -> None:
    for d in task_dirs:
        out = dest / as_split / d.parent.name / d.name
        out.mkdir(parents=True, exist_ok=True)
        (out / "traj_data.json").symlink_to(src / split / d.parent.name / d.name / "traj_data.json")


@pytest.fixture(scope="session")
def alfred_mini_root(alfred_valid_root, alfred_layouts, tmp_path_factory) -> Path:
    """A small ALFRED json_2.1.0 folder of real trajectories for the grounded source: train = the 5
    of FloorPlan207 (valid_seen's, all replaying on their rebuilt floor plan), valid_seen = the 9
    of FloorPlan16, valid_unseen = 3 of FloorPlan424 plus a copy of the first whose pickup target
    was taken out of its object_poses (its replay fails: 'target not in scene')."""
    import json

    base = tmp_path_factory.mktemp("alfred_mini")
    dest = base / "data" / "json_2.1.0"
    (base / "gen").symlink_to(alfred_layouts.parent)  # the layouts where ALFRED's repository keeps them

    def trials(split: str, scene_num: int):
        return sorted((alfred_valid_root / split).glob(f"*-{scene_num}/trial_*"))

    _link_trajectories(alfred_valid_root, "valid_seen", trials("valid_seen", 207), dest, "train")
    _link_trajectories(alfred_valid_root, "valid_seen", trials("valid_seen", 16), dest, "valid_seen")
    unseen = trials("valid_unseen", 424)[:3]
    _link_trajectories(alfred_valid_root, "valid_unseen", unseen, dest, "valid_unseen")
    traj = json.loads((unseen[0] / "traj_data.json").read_text())
    target = next(low["api_action"]["objectId"] for low in traj["plan"]["low_actions"]
                  if low["api_action"]["action"] == "PickupObject").split("|")[0]
    traj["scene"]["object_poses"] = [p for p in traj["scene"]["object_poses"]
                                     if p["objectName"].rsplit("_", 1)[0] != target]
    broken = dest / "valid_unseen" / unseen[0].parent.name / "trial_T00000000_000000_000000"
    broken.mkdir(parents=True)
    (broken / "traj_data.json").write_text(json.dumps(traj))
    return dest
