"""The simulator's output is pinned to SIMULATOR_VERSION.

Generated datasets are trusted as long as their `sim.simulator` equals the current version, so a
change to what the simulator produces must come with a new version. This test holds a digest of a
small generated dataset (trajectory files and rendered frames) for the current version.
"""

import hashlib
import json

import numpy as np

from moca_jax.env import iter_trajectory_frames
from moca_jax.env.generate import generate_dataset
from moca_jax.env.trajectory import SIMULATOR_VERSION

# (SIMULATOR_VERSION, digest of its output). When the test fails because the output changed:
# bump SIMULATOR_VERSION in moca_jax/env/trajectory.py (so datasets made by the old simulator are
# regenerated), then put the new version and the digest the failure prints here.
GOLDEN = ("2026.12.18", "c0085c586035bf11")


def _output_digest(root) -> str:
    h = hashlib.sha256()
    for path in sorted(root.rglob("traj_data.json")):
        traj = json.loads(path.read_text())
        traj["sim"].pop("simulator")  # the version itself is not output
        h.update(json.dumps(traj, sort_keys=True).encode())
        for obs in iter_trajectory_frames(traj, 64):
            h.update(np.ascontiguousarray(obs.rgb).tobytes())
            h.update(np.ascontiguousarray(obs.instances).tobytes())
    return h.hexdigest()[:16]


def test_output_matches_the_pinned_version(tmp_path):
    root = generate_dataset(tmp_path / "sim", {"train": 2, "valid_unseen": 1}, seed=7, frame_size=64,
                            progress=False)
    digest = _output_digest(root)
    version, pinned = GOLDEN
    assert version == SIMULATOR_VERSION, (
        f"SIMULATOR_VERSION is {SIMULATOR_VERSION!r} but GOLDEN pins {version!r}: set GOLDEN to "
        f"({SIMULATOR_VERSION!r}, {digest!r})")
    assert digest == pinned, (
        f"the simulator's output changed (digest {digest!r}, pinned {pinned!r} for version "
        f"{version!r}): bump SIMULATOR_VERSION in moca_jax/env/trajectory.py and set GOLDEN to "
        f"(<new version>, {digest!r})")
