"""`evaluate.py --distributed` as two processes on this machine (jax.distributed over loopback):
they split the episodes, the merged results equal one process's, and a killed run resumes
without losing or repeating an episode."""

from __future__ import annotations

import json

from moca_jax.config import Config
from moca_jax.evaluation.runner import RESULTS_FILE, evaluate, load_records
from tests.evaluation.distributed_eval import FAKE
from tests.evaluation.fakes import make_traj, write_dataset
from tests.multiprocess import check_ok, finish, needs_gloo, start

PLAN = [("MoveAhead_25", 0), ("PickupObject", 1), ("RotateLeft_90", 2), ("PutObject", 3)]
HIGH = ["GotoLocation", "PickupObject", "GotoLocation", "PutObject"]
SPLITS = ["valid_seen", "valid_unseen"]
SETTINGS = ["env.frame_size=16", "eval.max_steps=12"]
WAIT_S = 120  # a bound on every wait, far above what it takes (about 10 s)


def _write_data(tmp_path):
    # 6 + 4 trajectories, 2 annotations each: 12 + 8 episodes, groups of 2 -> 6 + 4 groups
    return write_dataset(tmp_path / "data", {
        "valid_seen": [make_traj(f"s{i}", PLAN, high=HIGH) for i in range(5)]
        + [make_traj("boom", PLAN, high=HIGH, raise_at_step=2)],
        "valid_unseen": [make_traj(f"u{i}", PLAN, high=HIGH, task_type="pick_cool_then_place_in_recep")
                         for i in range(4)]})


def _evaluate_py(data, out, *extra: str) -> list[str]:
    sets = [a for s in SETTINGS for a in ("--set", s)]
    return ["-m", "tests.evaluation.distributed_eval", *extra, "--", "--agent", "random", "--data", str(data),
            *[a for s in SPLITS for a in ("--split", s)], "--out", str(out), "--batch-episodes", "2", "--subgoals",
            *sets, "--distributed", "--distributed-timeout", "60", "--no-progress"]


@needs_gloo
def test_two_processes_split_the_episodes_and_resume(tmp_path):
    data = _write_data(tmp_path)
    cfg = Config()
    cfg.env.frame_size, cfg.eval.max_steps = 16, 12
    single = evaluate(cfg, agent="random", data_root=data, splits=SPLITS, out_dir=tmp_path / "one", progress=False,
                      env_factory=FAKE, batch_episodes=2, subgoals=True)

    out = tmp_path / "two"
    # killed (SIGKILL) right after each process wrote its second group: no results.json. (Process 0
    # hosts the coordinator: when it dies first, JAX ends process 1 at once, SIGABRT, maybe earlier.)
    killed = finish(start(_evaluate_py(data, out, "--kill-after-groups", "2"), 2), WAIT_S)
    assert killed[0].returncode == -9 and killed[1].returncode in (-9, -6), [f.stderr[-2000:] for f in killed]
    assert not (out / RESULTS_FILE).exists()
    written = out / "valid_seen.jsonl"  # process 0's file: groups 0 and 2 of valid_seen
    lines = written.read_text().splitlines(keepends=True)
    assert len(lines) == 4
    written.write_text("".join(lines[:3]) + lines[3][:len(lines[3]) // 2])  # and a line cut mid-write

    resumed = check_ok(finish(start(_evaluate_py(data, out), 2), WAIT_S))
    assert "results:" in resumed[0].stdout and "results:" not in resumed[1].stdout  # process 0 reports
    saved = json.loads((out / RESULTS_FILE).read_text())
    assert saved["complete"] and saved["processes"] == 2
    assert saved["results"] == json.loads(json.dumps(single))
    for split in SPLITS:
        for subgoals in (False, True):
            ours = load_records(out, split, subgoals=subgoals)
            assert ours == load_records(tmp_path / "one", split, subgoals=subgoals)  # none lost or changed
            name = f"{split}{'.subgoals' if subgoals else ''}"
            files = [out / f"{name}.jsonl", out / f"{name}.part1.jsonl"]
            assert sum(len(f.read_text().splitlines()) for f in files) == len(ours)  # none repeated
            assert all(f.stat().st_size for f in files)  # both processes ran some
