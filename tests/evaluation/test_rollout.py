"""The lockstep rollout on a fake env: step counting, STOP, failures, errors, agents, subgoals."""

from dataclasses import dataclass

import numpy as np
import pytest

from moca_jax.agent.agents import (Decision, Episode, ExpertAgent, ModelAgent, PerEpisodeAgent,
                                   PolicyOutput, RandomAgent)
from moca_jax.alfred_spec import ACTION_TO_ID, CLASS_TO_ID
from moca_jax.config import EvalConfig
from moca_jax.evaluation.metrics import aggregate, subgoal_metrics
from moca_jax.evaluation.rollout import run_group, subgoal_items

from tests.evaluation.fakes import FakeEnv, make_traj

PLAN = [("MoveAhead_25", 0), ("RotateLeft_90", 0), ("PickupObject", 1), ("MoveAhead_25", 2),
        ("PutObject", 3)]
HIGH = ["GotoLocation", "PickupObject", "GotoLocation", "PutObject"]


def _make_episodes(n=3, **kw):
    return [Episode(make_traj(f"t{i}", PLAN, high=HIGH, **kw), repeat_idx=0, task=f"task{i}")
            for i in range(n)]


def test_expert_scores_100_percent_in_lockstep():
    eps = _make_episodes(3)
    recs = run_group([FakeEnv() for _ in range(3)], ExpertAgent(), eps, split="s", max_steps=50, max_fails=10)
    m = aggregate(recs)
    assert m["success_rate"] == m["goal_condition_rate"] == 1.0
    assert m["plw_success_rate"] == pytest.approx(1.0, abs=1e-4)
    assert all(r["steps"] == len(PLAN) and r["end_reason"] == "stop" for r in recs)
    assert [a[0] for a in recs[0]["actions"]] == [a for a, _ in PLAN]


def test_raising_episode_is_a_recorded_failure_and_the_group_goes_on():
    eps = _make_episodes(2)
    eps[1] = Episode(make_traj("boom", PLAN, high=HIGH, raise_at_step=3), 0, "task_boom")
    recs = run_group([FakeEnv(), FakeEnv()], ExpertAgent(), eps, split="s", max_steps=50, max_fails=10)
    assert recs[0]["success"] and not recs[0]["error"]
    bad = recs[1]
    assert not bad["success"] and bad["end_reason"] == "error"
    assert "fake env exploded" in bad["error"] and "RuntimeError" in bad["traceback"]
    assert bad["goal_conditions_total"] == 2  # still weighs in GC
    assert aggregate(recs)["success_rate"] == 0.5


def test_random_agent_is_seeded_and_ends_by_limits():
    eps = _make_episodes(2)
    a = run_group([FakeEnv(), FakeEnv()], RandomAgent(seed=1), eps, split="s", max_steps=30, max_fails=4)
    b = run_group([FakeEnv(), FakeEnv()], RandomAgent(seed=1), eps, split="s", max_steps=30, max_fails=4)
    assert a == b
    for r in a:
        assert r["end_reason"] in ("max_fails", "max_steps")
        assert r["fails"] == 4 or r["steps"] == 30


class NumberedErrors(FakeEnv):
    """FakeEnv whose failed steps say which failure they are: 'failure 1', 'failure 2', ..."""

    def reset(self, traj):
        self.failures = 0
        return super().reset(traj)

    def step(self, action, mask):
        obs, info = super().step(action, mask)
        if not info.success:
            self.failures += 1
            info.error = f"failure {self.failures}"
        return obs, info


def test_the_first_failed_actions_error_text_is_recorded():
    eps = _make_episodes(2)
    random, expert = (run_group([NumberedErrors()], agent, eps[:1], split="s", max_steps=30, max_fails=4)[0]
                      for agent in (RandomAgent(seed=1), ExpertAgent()))
    assert random["fails"] == 4 and random["first_fail_error"] == "failure 1"
    assert expert["fails"] == 0 and expert["first_fail_error"] == ""


class ScriptedPolicy:
    """Action logits follow a per-task script; records the fed-back previous actions."""

    def __init__(self, scripts, class_name="Apple"):
        self.scripts, self.cls = scripts, CLASS_TO_ID[class_name]
        self.fed = {}

    def begin(self, eps):
        self.eps, self.k = eps, [0] * len(eps)

    def step(self, frames, prev, active):
        n = len(self.eps)
        logits = np.zeros((n, 15), np.float32)
        for i in range(n):
            if active[i]:
                script = self.scripts[self.eps[i].task]
                name = script[min(self.k[i], len(script) - 1)]
                logits[i, ACTION_TO_ID[name]] = 10.0
                logits[i, ACTION_TO_ID["RotateRight_90"]] += 1.0  # the runner-up for evasion
                self.fed.setdefault(self.eps[i].task, []).append(int(prev[i]))
                self.k[i] += 1
        classes = np.zeros((n, 119), np.float32)
        classes[:, self.cls] = 5.0
        return PolicyOutput(action_logits=logits, class_logits=classes,
                            features=np.stack([np.asarray(o.rgb, np.float32) for o in frames]))


@dataclass
class Det:
    class_id: int
    mask: np.ndarray
    score: float


def _oracle(obs):
    return [Det(CLASS_TO_ID[c], np.asarray(obs.instances) == i, 1.0) for i, (_, c) in obs.objects.items()]


def _run_model(scripts, cfg=None, mask_generator=_oracle, max_steps=20, max_fails=10, plan=PLAN,
               class_name="Apple"):
    eps = [Episode(make_traj(t, plan, high=HIGH), 0, t) for t in scripts]
    policy = ScriptedPolicy(scripts, class_name)
    agent = ModelAgent(policy, mask_generator, cfg or EvalConfig())
    recs = run_group([FakeEnv() for _ in eps], agent, eps, split="s", max_steps=max_steps, max_fails=max_fails)
    return {r["task"]: r for r in recs}, policy


def test_model_agent_stop_pad_and_step_counting():
    good = [a for a, _ in PLAN] + ["<<stop>>"]
    recs, _ = _run_model({"good": good, "pad": ["MoveAhead_25", "<<pad>>", "<<stop>>"]})
    assert recs["good"]["success"] and recs["good"]["steps"] == len(PLAN)  # STOP is not a step
    assert recs["pad"]["steps"] == 2 and recs["pad"]["fails"] == 1  # a predicted <<pad>> fails
    assert not recs["pad"]["success"]


def test_model_agent_no_instance_is_a_failed_interaction_and_max_fails_ends():
    recs, _ = _run_model({"x": ["MoveAhead_25", "RotateLeft_90"] + ["PickupObject"] * 30},
                         mask_generator=lambda obs: [], max_fails=10, max_steps=100)
    r = recs["x"]
    assert r["no_instance"] == 10 and r["fails"] == 10 and r["end_reason"] == "max_fails"
    # MOCA's eval_task.py breaks on the 10th failure before `t += 1`: 2 moves + 9 failures
    assert r["steps"] == 11 and len(r["actions"]) == 12


def test_class_choice_visible_interacts_with_the_most_probable_class_in_view():
    """The policy names a Tomato, which is not in view (the fake env shows an Apple and a Mug):
    MOCA's argmax fails every interaction; 'visible' takes the most probable class in view."""
    good = [a for a, _ in PLAN] + ["<<stop>>"]
    recs, _ = _run_model({"t": good}, class_name="Tomato")
    assert not recs["t"]["success"] and recs["t"]["no_instance"] == 2
    recs, _ = _run_model({"t": good}, EvalConfig(class_choice="visible"), class_name="Tomato")
    assert recs["t"]["no_instance"] == 0 and recs["t"]["fails"] == 0


def test_the_failure_that_reaches_max_fails_is_no_step():
    """MOCA's eval_task.py breaks on the failure that reaches max_fails before `t += 1`; its
    path-length weight sees one step fewer. eval_subgoals.py's path length counts it."""
    class Scripted(PerEpisodeAgent):  # one good step, then LookUp (not the plan's) fails
        def begin(self, episodes, observations):
            self.k = 0

        def decide(self, i, obs, forced):
            self.k += 1
            return Decision("MoveAhead_25" if self.k == 1 else "LookUp_15")

    eps = _make_episodes(1)
    r = run_group([FakeEnv()], Scripted(), eps, split="s", max_steps=50, max_fails=4)[0]
    assert (r["end_reason"], r["fails"], r["steps"], len(r["actions"])) == ("max_fails", 4, 4, 5)
    sub = run_group([FakeEnv()], Scripted(), eps, split="s", max_steps=50, max_fails=4,
                    subgoal_idxs=[0])[0]
    assert (sub["end_reason"], sub["path_len"]) == ("max_fails", 5)


def test_oe_code_swaps_and_feedback_choice():
    # after the plan's 2nd step the fake env refuses MoveAhead: identical frames -> evasion
    script = ["MoveAhead_25", "RotateLeft_90", "MoveAhead_25", "MoveAhead_25", "<<stop>>"]
    recs, pol = _run_model({"e": script}, EvalConfig(oe="code", oe_feed="predicted"))
    assert [a[0] for a in recs["e"]["actions"]] == ["MoveAhead_25", "RotateLeft_90", "MoveAhead_25",
                                                   "RotateRight_90"]
    assert recs["e"]["evasions"] == 1
    mv = ACTION_TO_ID["MoveAhead_25"]
    assert pol.fed["e"][4] == mv  # MOCA's code feeds its own argmax
    recs, pol = _run_model({"e": script}, EvalConfig(oe="code", oe_feed="executed"))
    assert pol.fed["e"][4] == ACTION_TO_ID["RotateRight_90"]
    assert pol.fed["e"][0] == -1  # the first step gets the `go` vector
    recs, pol = _run_model({"e": script}, EvalConfig(oe="off"))
    assert recs["e"]["evasions"] == 0 and recs["e"]["actions"][3][0] == "MoveAhead_25"


def test_lockstep_equals_one_at_a_time():
    scripts = {"a": [a for a, _ in PLAN] + ["<<stop>>"],
               "b": ["MoveAhead_25", "PickupObject", "MoveAhead_25", "MoveAhead_25", "<<stop>>"],
               "c": ["LookDown_15"] * 7}
    together, _ = _run_model(scripts)
    for t, s in scripts.items():
        alone, _ = _run_model({t: s})
        assert alone[t] == together[t]


def test_subgoal_evaluation_with_the_expert():
    ep = _make_episodes(1)[0]
    idxs = subgoal_items(ep.traj)
    assert idxs == [0, 1, 2, 3]
    recs = run_group([FakeEnv() for _ in idxs], ExpertAgent(), [ep] * len(idxs), split="s",
                     max_steps=10, max_fails=10, subgoal_idxs=idxs)
    assert all(r["success"] for r in recs)
    assert [r["path_len"] for r in recs] == [r["expert_path_len"] for r in recs] == [2, 1, 1, 1]
    m = subgoal_metrics(recs)
    assert m["all"]["success_rate"] == 1.0 and m["all"]["plw_success_rate"] == pytest.approx(1.0)
    assert m["PickupObject"]["evals"] == 1


def test_subgoal_model_is_teacher_forced_through_the_prefix():
    ep = Episode(make_traj("p", PLAN, high=HIGH), 0, "p")
    # the policy is stepped on the two prefix frames too: script[2] is its first own decision
    policy = ScriptedPolicy({"p": ["LookDown_15"] * 2 + ["PickupObject", "<<stop>>"]})
    agent = ModelAgent(policy, _oracle, EvalConfig(), oe_feed="executed")
    recs = run_group([FakeEnv()], agent, [ep], split="s", max_steps=10, max_fails=10, subgoal_idxs=[1])
    assert recs[0]["success"] and recs[0]["path_len"] == 1
    # the model saw go, then the expert's two actions, then decided Pickup itself
    assert policy.fed["p"] == [-1, ACTION_TO_ID["MoveAhead_25"], ACTION_TO_ID["RotateLeft_90"]]
