"""The dataset generator: determinism, parallel = serial, crash-safe reruns, the split file, the
CLI, full Env replay, and the episode GIF."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import pytest

from moca_jax.env.__main__ import build_parser, main
from moca_jax.env.generate import GenerateError, generate_dataset, iter_split_trajs, replay_dataset
from moca_jax.env.show import write_episode

COUNTS = {"train": 4, "valid_seen": 2, "valid_unseen": 3}


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def serial(tmp_path_factory) -> Path:
    return generate_dataset(tmp_path_factory.mktemp("serial"), COUNTS, seed=11, progress=False)


def test_same_seed_same_files_and_parallel_equals_serial(serial, tmp_path):
    par = generate_dataset(tmp_path / "par", COUNTS, seed=11, workers=2, progress=False)
    assert _files(par) == _files(serial)
    trajs = [p for p in _files(serial) if p.endswith("traj_data.json")]
    assert len(trajs) == sum(COUNTS.values())
    other = generate_dataset(tmp_path / "other", {"train": 2}, seed=12, progress=False)
    assert set(p for p in _files(other) if p.startswith("train/")).isdisjoint(trajs)


def test_rerun_after_a_crash_finishes_the_rest(serial, tmp_path):
    root = tmp_path / "crashed"
    shutil.copytree(serial, root)
    want = _files(serial)
    trajs = sorted(root.glob("*/*/*/traj_data.json"))
    # 1) a trajectory never written, but a half-written temp file of it left behind
    lost = trajs[0]
    data = lost.read_bytes()
    lost.unlink()
    (lost.parent / "traj_data.json.tmp4242").write_bytes(data[: len(data) // 2])
    # 2) a truncated final file (e.g. a disk full during a copy): detected and rewritten
    trajs[1].write_bytes(trajs[1].read_bytes()[:100])
    # 3) a split file that was never written
    (root / "splits.json").unlink()
    # 4) a trajectory made by another version of the simulator's code
    stale = json.loads(trajs[2].read_text())
    stale["sim"]["simulator"] = "0" * 12
    trajs[2].write_text(json.dumps(stale))
    generate_dataset(root, COUNTS, seed=11, progress=False)
    assert _files(root) == want
    assert not list(root.rglob("*.tmp*"))


def test_split_file_lists_every_annotation(serial):
    splits = json.loads((serial / "splits.json").read_text())
    assert set(splits) == set(COUNTS)
    for split, n in COUNTS.items():
        trajs = dict(iter_split_trajs(serial, split))
        assert len(trajs) == n
        entries = splits[split]
        assert len(entries) == sum(len(t["turk_annotations"]["anns"]) for t in trajs.values())
        for rel, t in trajs.items():
            idx = sorted(e["repeat_idx"] for e in entries if e["task"] == rel)
            assert idx == list(range(len(t["turk_annotations"]["anns"])))
            assert (serial / split / rel / "traj_data.json").is_file()
            assert rel.split("/")[0].startswith(t["task_type"] + "-")


def test_full_env_replay_of_the_generated_trajectories(serial):
    for split in COUNTS:
        res = replay_dataset(serial, split, progress=False)
        assert res["all"]["episodes"] == COUNTS[split] and res["all"]["failed"] == []


def test_cli_generate_replay_and_errors(serial, capsys, tmp_path):
    assert main(["generate", "--out", str(serial), "--seed", "11", "--quiet"]
                + [f"--split={k}={v}" for k, v in COUNTS.items()]) == 0
    assert "9 trajectories" in capsys.readouterr().out
    assert main(["replay", str(serial), "--split", "valid_unseen", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "all" in out and "100.0%" in out
    assert main(["replay", str(serial), "--split", "tests_seen", "--quiet"]) == 2
    assert "tests_seen" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        build_parser().parse_args(["generate", "--out", str(tmp_path), "--split", "train"])
    with pytest.raises(SystemExit):
        build_parser().parse_args(["generate", "--out", str(tmp_path), "--split", "test=3"])
    helptext = build_parser()._subparsers._group_actions[0].choices["generate"].format_help()
    assert "re-rendered" in helptext and "--workers" in helptext
    with pytest.raises(GenerateError, match="unknown split"):
        generate_dataset(tmp_path, {"tests": 1}, seed=0, progress=False)


def test_show_writes_a_readable_gif_with_every_frame(serial, tmp_path):
    folder = sorted(serial.glob("valid_unseen/*/*"))[0]
    traj = json.loads((folder / "traj_data.json").read_text())
    out = write_episode(folder, tmp_path / "ep.gif", png_dir=tmp_path / "png")
    ok, frames = cv2.imreadmulti(str(out))
    assert ok and len(frames) == len(traj["plan"]["low_actions"]) + 1
    assert frames[0].shape[1] == 300 and frames[0].shape[0] > 300  # frame + caption panel
    assert (frames[0] != frames[-1]).any()
    assert len(list((tmp_path / "png").glob("*.png"))) == len(frames)
    with pytest.raises(FileNotFoundError):
        write_episode(tmp_path / "nothing", tmp_path / "x.gif")


def test_cli_naming_counts_every_interaction_and_annotation(serial, capsys, tmp_path):
    assert main(["naming", str(serial), "--split", "valid_unseen", "--quiet", "--json", str(tmp_path / "n.json")]) == 0
    out = capsys.readouterr().out
    assert "== valid_unseen: 3 trajectories" in out and "step names %" in out
    rows = json.loads((tmp_path / "n.json").read_text())["valid_unseen"]
    trajs = [t for _, t in iter_split_trajs(serial, "valid_unseen")]
    want = sum(len(t["turk_annotations"]["anns"]) * sum("objectId" in a["api_action"] for a in t["plan"]["low_actions"])
               for t in trajs)
    assert rows[-1]["action"] == "all" and rows[-1]["pairs"] == want
    assert sum(r["pairs"] for r in rows[:-1]) == want
    # The simulator's step instructions name the target of every pickup.
    pickup = next(r for r in rows if r["action"] == "PickupObject")
    assert pickup["step names %"] == 100.0
    assert main(["naming", str(serial), "--split", "tests_seen", "--quiet"]) == 2
    assert "tests_seen" in capsys.readouterr().err
