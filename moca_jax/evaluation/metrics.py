"""ALFRED's evaluation metrics, exactly as `models/eval/eval_task.py` computes them.

This is the project's one metrics module. Per episode, an `EpisodeResult` record (a plain dict,
one JSON line in the results file) holds:

    success                 final state satisfies the goal (checked once, at the end; STOP is
                            not required)
    goal_conditions_met     s  of env.goal_conditions() on the final state
    goal_conditions_total   ts
    path_len_weight         L* = len(plan.low_actions): the expert's length, STOP excluded
    steps                   t  = executed action attempts, failures included, STOP excluded
                            (and the failure that reaches max_fails: MOCA breaks before t += 1)
    task_type               one of alfred_spec.TASK_TYPES

Aggregation is ALFRED's `get_metrics`:

    SR     = #success / #episodes
    GC     = sum(s) / sum(ts)                  (micro-average over conditions, not a mean of ratios)
    PLW_SR = sum(success * min(1, L*/(t + 1e-4)) * L*) / sum(L*)
    PLW_GC = sum(s/ts    * min(1, L*/(t + 1e-4)) * L*) / sum(L*)

MOCA adds 1e-4 to t (a STOP at t = 0 would divide by zero in ALFRED HEAD). Subgoal evaluation
(eval_subgoals.py) uses `pl = agent steps + 1`-style counting done by the rollout and
`sys.float_info.epsilon` instead.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Mapping

from moca_jax.alfred_spec import SUBGOAL_TYPES, TASK_TYPES

PLW_EPS = 1e-4  # MOCA's eval_task.py: min(1, L*/(t + 1e-4))
SUBGOAL_PLW_EPS = sys.float_info.epsilon  # eval_subgoals.py

METRIC_KEYS = ("success_rate", "goal_condition_rate", "plw_success_rate", "plw_goal_condition_rate",
               "episodes")


def path_weight(expert_len: float, steps: float, eps: float = PLW_EPS) -> float:
    """ALFRED's path-length weight min(1, L*/(t + eps))."""
    return min(1.0, expert_len / (steps + eps))


def episode_scores(r: Mapping) -> dict[str, float]:
    """The per-episode numbers ALFRED stores: gc, s_spl, pc_spl, plw_s_spl, plw_pc_spl."""
    s, ts = float(r["goal_conditions_met"]), float(r["goal_conditions_total"])
    gc = s / ts if ts > 0 else 0.0
    success = 1.0 if r["success"] else 0.0
    w = path_weight(float(r["path_len_weight"]), float(r["steps"]))
    L = float(r["path_len_weight"])
    return {"gc": gc, "s_spl": success * w, "pc_spl": gc * w,
            "plw_s_spl": success * w * L, "plw_pc_spl": gc * w * L}


def aggregate(records: Iterable[Mapping]) -> dict[str, float]:
    """ALFRED's `get_metrics` over a list of episode records; {} when there are none."""
    records = list(records)
    if not records:
        return {}
    n = len(records)
    n_success = sum(1 for r in records if r["success"])
    s_total = sum(float(r["goal_conditions_met"]) for r in records)
    ts_total = sum(float(r["goal_conditions_total"]) for r in records)
    L_total = sum(float(r["path_len_weight"]) for r in records)
    scores = [episode_scores(r) for r in records]
    plw_s = sum(x["plw_s_spl"] for x in scores)
    plw_pc = sum(x["plw_pc_spl"] for x in scores)
    return {
        "success_rate": n_success / n,
        "goal_condition_rate": s_total / ts_total if ts_total > 0 else 0.0,
        "plw_success_rate": plw_s / L_total if L_total > 0 else 0.0,
        "plw_goal_condition_rate": plw_pc / L_total if L_total > 0 else 0.0,
        "episodes": n,
        "successes": n_success,
        "errors": sum(1 for r in records if r.get("error")),
        # False for test splits (no goal conditions, no expert plan): the numbers are not scores
        "scored": ts_total > 0 or L_total > 0,
    }


def with_dropped(records: Iterable[Mapping], dropped_episodes: int, dropped_path_len_weight: float) -> dict:
    """SR and PLW SR over `records` plus `dropped_episodes` episodes that count as failures
    (success 0, path-length-weighted score 0), whose L* sum to `dropped_path_len_weight`: ALFRED's
    `get_metrics` as if those episodes had been run and failed. For a grounded data root, whose
    replay dropped some of ALFRED's trajectories (env/grounded_data.dropped_annotations), this is
    the figure comparable to the paper's, which scores every annotation. Goal-condition rates are
    not given: a dropped episode's condition total is unknown, so they stay over the kept episodes."""
    records = list(records)
    n = len(records) + dropped_episodes
    n_success = sum(1 for r in records if r["success"])
    L_total = sum(float(r["path_len_weight"]) for r in records) + float(dropped_path_len_weight)
    plw_s = sum(episode_scores(r)["plw_s_spl"] for r in records)
    return {"episodes": n, "dropped_episodes": dropped_episodes, "successes": n_success,
            "success_rate": n_success / n if n else 0.0,
            "plw_success_rate": plw_s / L_total if L_total > 0 else 0.0}


def split_metrics(records: Iterable[Mapping]) -> dict[str, dict]:
    """{"all": metrics, "<task_type>": metrics (or {} when the split has none of that type)}."""
    records = list(records)
    out = {"all": aggregate(records)}
    for task_type in TASK_TYPES:
        out[task_type] = aggregate(r for r in records if r["task_type"] == task_type)
    return out


def subgoal_metrics(records: Iterable[Mapping]) -> dict[str, dict]:
    """Per subgoal type (and "all"): SR = successes / evals; PLW = sum(spl * L*) / sum(L*).

    A subgoal record holds `subgoal_type`, `success`, `path_len` (pl = agent steps + 1, as
    eval_subgoals.py counts) and `expert_path_len` (low actions of that subgoal in the plan).
    """
    records = list(records)

    def agg(rs: list[Mapping]) -> dict:
        if not rs:
            return {}
        n_success = sum(1 for r in rs if r["success"])
        L_total = sum(float(r["expert_path_len"]) for r in rs)
        plw = sum((1.0 if r["success"] else 0.0)
                  * path_weight(float(r["expert_path_len"]), float(r["path_len"]), SUBGOAL_PLW_EPS)
                  * float(r["expert_path_len"]) for r in rs)
        return {"success_rate": n_success / len(rs),
                "plw_success_rate": plw / L_total if L_total > 0 else 0.0,
                "evals": len(rs), "successes": n_success,
                "errors": sum(1 for r in rs if r.get("error"))}

    out = {"all": agg(records)}
    for sg in SUBGOAL_TYPES:
        out[sg] = agg([r for r in records if r["subgoal_type"] == sg])
    return out
