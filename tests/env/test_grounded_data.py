"""The alfred_grounded source's generation stage (moca_jax/env/grounded_data.py) and the Env's reset
on ALFRED's own trajectories, on real ALFRED files (../shared/alfred; skipped without the archive)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from moca_jax.alfred_spec import has_interaction
from moca_jax.data import schema
from moca_jax.env import Env, EnvError, iter_trajectory_frames
from moca_jax.env.grounded_data import GroundingError, dropped_annotations, prepare_grounded_root, scenes_dir
from moca_jax.env.scene import grounded as gs
from moca_jax.env.show import write_episode
from moca_jax.env.trajectory import rle_decode


@pytest.fixture(scope="module")
def grounded(alfred_mini_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("grounded")
    report = prepare_grounded_root(alfred_mini_root, out, {"train": 0, "valid_seen": 2, "valid_unseen": 0},
                                   progress=False)
    return out, report


def test_kept_and_dropped_trajectories_are_counted_by_category(grounded, alfred_mini_root):
    out, report = grounded
    s = report["splits"]
    assert (s["train"]["chosen"], s["train"]["kept"], s["train"]["annotations"]) == (5, 5, 15)
    assert (s["valid_seen"]["chosen"], s["valid_seen"]["kept"]) == (2, 2)  # 2 of the 9 asked for
    assert (s["valid_unseen"]["chosen"], s["valid_unseen"]["kept"]) == (4, 3)
    assert s["valid_unseen"]["dropped_by_category"] == {"target not in scene": 1}
    splits = json.loads((out / "splits.json").read_text())
    assert {k: len(v) for k, v in splits.items()} == {k: v["annotations"] for k, v in s.items()}
    assert not any(e["task"].endswith("trial_T00000000_000000_000000") for e in splits["valid_unseen"])
    assert sorted(p.name for p in scenes_dir(out).glob("FloorPlan*.json")) == [
        "FloorPlan16.json", "FloorPlan207.json", "FloorPlan424.json"]
    # a rerun replays nothing; a larger count replays only the new ones
    again = prepare_grounded_root(alfred_mini_root, out, {"train": 0, "valid_seen": 2, "valid_unseen": 0},
                                  progress=False)
    assert again["replayed_now"] == 0 and again["splits"] == s


def test_grounded_trajectories_reset_and_replay_on_their_floor_plans(grounded):
    out, _ = grounded
    entry = json.loads((out / "splits.json").read_text())["valid_seen"][0]
    traj = schema.load_traj(out / "valid_seen" / entry["task"] / "traj_data.json")
    assert traj["sim"]["grounded"]["floor_plan"] == 16 and traj["sim"]["frame_size"] == 300
    with pytest.raises(EnvError, match="grounded_scenes=DIR.*data.source=alfred_grounded"):
        Env(300).reset(traj)  # no floor plans given: one clear error
    env = Env(300, grounded_scenes=scenes_dir(out))
    frames = list(iter_trajectory_frames(traj, 300, env=env))  # every step succeeds with the stored masks
    assert len(frames) == len(traj["plan"]["low_actions"]) + 1 and env.goal_satisfied()
    # the stored masks are the target's pixels in the rebuilt frames
    obs = env.reset(traj)
    low = traj["plan"]["low_actions"]
    k = next(i for i, a in enumerate(low) if has_interaction(a["discrete_action"]["action"]))
    for a in low[:k]:
        obs, _ = env.step(a["discrete_action"]["action"])
    assert np.array_equal(rle_decode(low[k]["discrete_action"]["args"]["mask"], 300),
                          obs.mask_of(gs.interaction_target(low[k])))
    missing = Env(300, grounded_scenes=out / "nowhere")
    with pytest.raises(EnvError, match="FloorPlan16.*no grounded scene"):
        missing.reset(traj)


def test_bad_requests_are_one_clear_error(alfred_mini_root, tmp_path):
    with pytest.raises(GroundingError, match="data.alfred_root"):
        prepare_grounded_root(tmp_path / "absent", tmp_path / "out", {"train": 1}, progress=False)
    with pytest.raises(GroundingError, match="test splits"):
        prepare_grounded_root(alfred_mini_root, tmp_path / "out", {"tests_seen": 1}, progress=False)
    with pytest.raises(GroundingError, match="count >= 0"):
        prepare_grounded_root(alfred_mini_root, tmp_path / "out", {"train": -1}, progress=False)
    with pytest.raises(GroundingError, match=r"nowhere: no such folder; expected ALFRED's gen/layouts .*"
                                             r"config key 'data.alfred_layouts'"):
        prepare_grounded_root(alfred_mini_root, tmp_path / "out", {"train": 1}, layouts=tmp_path / "nowhere",
                              progress=False)
    assert not (tmp_path / "out").exists()


def test_show_renders_a_grounded_episode(grounded, tmp_path):
    out, _ = grounded
    entry = json.loads((out / "splits.json").read_text())["train"][0]
    gif = write_episode(out / "train" / entry["task"], tmp_path / "episode.gif")  # at the masks' own 300 px
    assert gif.stat().st_size > 0

BROKEN = "pick_and_place_simple-Plunger-None-Cabinet-424/trial_T00000000_000000_000000"  # alfred_mini_root's


def test_dropped_annotations_count_the_dropped_trajectories_episodes(grounded, tmp_path):
    out, report = grounded
    got = dropped_annotations(out)
    # valid_unseen drops the broken copy of trial_T20190908_021510_064551: 3 annotations, 26 low actions
    assert got["valid_unseen"] == {"trajectories": 1, "annotations": 3, "path_len_weight": 3 * 26}
    assert got["train"] == {"trajectories": 0, "annotations": 0, "path_len_weight": 0}
    assert got["valid_seen"]["trajectories"] == report["splits"]["valid_seen"]["dropped"]  # the builder's business
    rec = report["trajectories"]["valid_unseen"][BROKEN]
    assert (rec["kept"], rec["annotations"], rec["path_len_weight"]) == (False, 3, 26)
    # a record written before records had the counts: read from its source under the report's alfred_root
    old = json.loads((out / "grounding.json").read_text())
    del old["trajectories"]["valid_unseen"][BROKEN]["annotations"]
    (tmp_path / "grounding.json").write_text(json.dumps(old))
    assert dropped_annotations(tmp_path) == got
    old["alfred_root"] = str(tmp_path / "moved")  # the records with counts need no source
    (tmp_path / "grounding.json").write_text(json.dumps(old))
    with pytest.raises(GroundingError, match=f"moved/valid_unseen/{BROKEN}/traj_data.json: the source of dropped "
                                             f"trajectory valid_unseen/{BROKEN} in {tmp_path / 'grounding.json'}"):
        dropped_annotations(tmp_path)


def test_expert_evaluation_counts_the_dropped_episodes_as_failures(grounded, alfred_mini_root, tmp_path):
    from moca_jax.config import Config
    from moca_jax.evaluation.runner import evaluate

    out, _ = grounded
    cfg = Config()
    cfg.data.source, cfg.data.root, cfg.data.alfred_root = "alfred_grounded", str(out), str(alfred_mini_root)
    cfg.env.frame_size = 300
    res = evaluate(cfg, agent="expert", data_root=out, splits=["valid_unseen"], out_dir=tmp_path / "e",
                   batch_episodes=3, progress=False)["valid_unseen"]
    # the 3 kept trials (18, 26 and 20 low actions, 3 annotations each) succeed; the broken one's 3 fail
    assert (res["all"]["episodes"], res["all"]["success_rate"]) == (9, 1.0)
    wd = res["with_dropped"]
    assert (wd["complete"], wd["episodes"], wd["dropped_episodes"], wd["success_rate"]) == (True, 12, 3, 0.75)
    assert wd["plw_success_rate"] == pytest.approx(3 * 64 / (3 * 64 + 3 * 26), rel=1e-5)


def test_a_segmenter_report_reads_the_grounded_roots_interactions(grounded):
    # the report's masks at the experts' interactions: those frames are rendered on the rebuilt
    # floor plans too (they were asked of the simulator's own scenes, which refused ALFRED's)
    from moca_jax.config import load_config
    from moca_jax.perception.pretrain import _unseen

    out, _ = grounded
    cfg = load_config("configs/alfred_cpu.py")
    cfg.data.root, cfg.perception.eval_max_frames = str(out), 4
    report: dict = {}
    frames, interactions = _unseen(cfg, None, False, None, None, report)
    assert "unseen_error" not in report, report
    assert len(frames) == 4 and 1 <= len(interactions) <= 4
    assert all((i.frame.instances == i.target).any() for i in interactions)
