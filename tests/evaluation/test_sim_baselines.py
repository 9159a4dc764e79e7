"""The baselines on the real simulator: the expert scores 100 %, the random agent runs; the CLI."""

import json
from pathlib import Path

import pytest

from moca_jax.config import Config
from moca_jax.env.generate import generate_dataset
from moca_jax.evaluation.failures import UNKNOWN, first_failure
from moca_jax.evaluation.runner import EvalError, evaluate, load_records

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def sim_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("sim")
    generate_dataset(root, {"valid_seen": 3, "valid_unseen": 2}, seed=0, frame_size=64, progress=False)
    return root


def _make_cfg(max_steps=400):
    c = Config()
    c.env.frame_size = 64
    c.eval.max_steps = max_steps
    return c


def test_expert_scores_100_percent(sim_root, tmp_path):
    res = evaluate(_make_cfg(), agent="expert", data_root=sim_root, splits=["valid_seen", "valid_unseen"],
                   out_dir=tmp_path / "e", progress=False, batch_episodes=2)
    for split in ("valid_seen", "valid_unseen"):
        m = res[split]["all"]
        assert m["episodes"] > 0 and m["errors"] == 0
        assert m["success_rate"] == 1.0 and m["goal_condition_rate"] == 1.0
        assert m["plw_success_rate"] == pytest.approx(1.0, abs=1e-4)
        assert m["plw_goal_condition_rate"] == pytest.approx(1.0, abs=1e-4)
        for r in load_records(tmp_path / "e", split):
            assert r["steps"] == r["path_len_weight"] and r["end_reason"] == "stop"


def test_random_agent_runs(sim_root, tmp_path):
    res = evaluate(_make_cfg(40), agent="random", data_root=sim_root, splits=["valid_seen"],
                   out_dir=tmp_path / "r", progress=False)
    m = res["valid_seen"]["all"]
    assert m["errors"] == 0 and 0.0 <= m["goal_condition_rate"] <= 1.0
    recs = load_records(tmp_path / "r", "valid_seen")
    assert all(r["end_reason"] in ("max_fails", "max_steps") for r in recs)
    assert all(r["fails"] == 10 or r["steps"] == 40 for r in recs)
    # the env's error text of each episode's first failure is kept, and the failure table names it
    failed = [r for r in recs if r["fails"]]
    assert failed and all(r["first_fail_error"] and first_failure(r)[1] != UNKNOWN for r in failed)


def test_cli_expert_subgoals_and_export(sim_root, tmp_path, capsys, monkeypatch):
    monkeypatch.syspath_prepend(str(REPO))
    import evaluate as cli  # after the syspath_prepend: evaluate.py lives at the repository root

    out = tmp_path / "cli"
    rc = cli.main(["--agent", "expert", "--data", str(sim_root), "--split", "valid_unseen", "--subgoals",
                   "--set", "env.frame_size=64", "--out", str(out), "--no-progress", "--max-episodes", "1",
                   "--export-actions", str(tmp_path / "actions.json"), "--video", "1"])
    text = capsys.readouterr().out
    assert rc == 0
    assert "Valid Unseen Task" in text and "100.00 (100.00)" in text and "GotoLocation" in text
    dump = json.loads((tmp_path / "actions.json").read_text())
    assert set(dump) == {"valid_unseen"} and len(dump["valid_unseen"]) == len(load_records(out, "valid_unseen"))
    assert len(list((out / "videos").iterdir())) == 1
    assert f"failures (how episodes ended, their first failed actions): {out / 'failures.md'}" in text
    assert "## valid_unseen: 1 episode, 1 succeeded (100.0 %)" in (out / "failures.md").read_text()
    # a bad request is one clear message, exit code 2
    assert cli.main(["--agent", "expert", "--data", str(tmp_path / "missing"), "--no-progress"]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_alfred_scenes_are_one_clear_error(alfred_valid_root, tmp_path):
    """ALFRED's own trajectories need AI2-THOR: one error naming the file, not 820 failures."""
    with pytest.raises(EvalError, match=r"valid_seen/.*cannot set up"):
        evaluate(_make_cfg(), agent="expert", data_root=alfred_valid_root, splits=["valid_seen"],
                 out_dir=tmp_path / "a", progress=False)
