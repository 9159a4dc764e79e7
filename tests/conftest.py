"""Shared fixtures: ALFRED's real trajectory files, extracted on demand into a temp folder."""

from __future__ import annotations

import os
import subprocess
import tarfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CONFIGS = REPO / "configs"


def _alfred_archive() -> Path | None:
    """ALFRED's json_2.1.0 archive: $MOCA_ALFRED_JSON_ARCHIVE or ../shared/alfred beside the checkout."""
    env = os.environ.get("MOCA_ALFRED_JSON_ARCHIVE")
    candidates = [Path(env)] if env else []
    candidates.append(REPO.parent / "shared" / "alfred" / "json_2.1.0.tar.xz")
    for path in candidates:
        if path.is_file():
            return path
    return None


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
def alfred_splits_file(alfred_valid_root) -> Path:
    return alfred_valid_root.parent / "splits" / "oct21.json"
