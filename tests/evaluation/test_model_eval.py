"""The model agent through the whole runner: a run folder (config, vocab, orbax checkpoint,
encoder weights) with random weights, evaluated on the fake env with oracle masks."""

import json
import shutil

import jax
import pytest

from moca_jax.config import read_config_json, save_config
from moca_jax.evaluation.runner import EvalError, evaluate, load_records
from moca_jax.perception.convert import save_variables
from moca_jax.perception.encoder import random_encoder
from moca_jax.training.checkpoints import RunCheckpoints

from tests.agent.tiny_model import FEAT, make_tiny_model
from tests.evaluation.fakes import make_traj, write_dataset
PLAN = [("MoveAhead_25", 0), ("PickupObject", 1), ("RotateLeft_90", 2), ("PutObject", 3)]
HIGH = ["GotoLocation", "PickupObject", "GotoLocation", "PutObject"]


@pytest.fixture(scope="module")
def run_and_data(tmp_path_factory):
    """A run folder as train.py writes it, with the shared tiny random model."""
    tmp = tmp_path_factory.mktemp("model_eval")
    trajs = [make_traj(f"s{i}", PLAN, high=HIGH) for i in range(3)]
    for i, t in enumerate(trajs):  # different language lengths per episode
        t["turk_annotations"]["anns"] = [{"task_desc": "put the apple away " + "now " * i,
                                          "high_descs": ["walk"] * 4}] * 2
    data = write_dataset(tmp / "data", {"valid_seen": trajs})

    tiny_cfg, vocab, params = make_tiny_model()
    enc = random_encoder(32, width=8, batch_size=1)
    assert enc.feature_shape == FEAT
    weights = save_variables(tmp / "encoder.npz", jax.device_get(enc.variables), {"width": 8})
    cfg = tiny_cfg.replace(f"perception.encoder_weights={weights}", "perception.image_size=32",
                           "env.frame_size=16", "eval.mask_generator=oracle", "eval.max_steps=6")
    run = tmp / "run"
    run.mkdir()
    save_config(cfg, run / "config.json")
    vocab.save(run / "vocab.json")
    ck = RunCheckpoints(run)
    ck.save("best_seen", 0, params, {"epoch": 0})
    ck.close()
    return run, data


def test_model_agent_through_the_runner(run_and_data, tmp_path):
    """Loads the run, steps 2 episodes in lockstep, runs tasks and subgoals with one compile.
    (Lockstep = single episodes is tested on the policy itself in tests/agent/test_policy.py.)"""
    run, data = run_and_data
    cfg = read_config_json(run / "config.json")
    res = evaluate(cfg, run_dir=run, agent="model", data_root=data, splits=["valid_seen"],
                   progress=False, env_factory="tests.evaluation.fakes:FakeEnv",
                   out_dir=tmp_path / "out", batch_episodes=2, subgoals=True)
    recs = load_records(tmp_path / "out", "valid_seen")
    assert len(recs) == 6 and res["valid_seen"]["all"]["episodes"] == 6
    assert all(not r["error"] for r in recs), recs[0]["error"]
    assert all(r["end_reason"] in ("stop", "max_steps", "max_fails") for r in recs)
    assert all(0 <= r["steps"] <= 6 for r in recs)
    assert res["valid_seen"]["subgoals"]["all"]["evals"] == 6 * 4
    sub = load_records(tmp_path / "out", "valid_seen", subgoals=True)
    assert all(not r["error"] for r in sub), sub[0]["error"]


def test_a_run_whose_encoder_is_gone_is_one_error_before_any_episode(run_and_data, tmp_path):
    """Evaluation loads the encoder the run names (encoder.json), or stops: it never trains one."""
    run, data = run_and_data
    moved = tmp_path / "run"
    shutil.copytree(run, moved)
    (moved / "encoder.json").write_text(json.dumps({"mode": "resnet", "path": str(tmp_path / "gone.npz"),
                                                    "sha256": "0" * 16}))
    cfg = read_config_json(moved / "config.json")
    with pytest.raises(EvalError, match="does not exist any more"):
        evaluate(cfg, run_dir=moved, agent="model", data_root=data, splits=["valid_seen"], progress=False,
                 env_factory="tests.evaluation.fakes:FakeEnv", out_dir=tmp_path / "out")
    assert not list((tmp_path / "out").glob("*.jsonl"))
