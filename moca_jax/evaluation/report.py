"""Printed tables: the paper's Table 1 layout, per task type, per subgoal type."""

from __future__ import annotations

from moca_jax.alfred_spec import SUBGOAL_TYPES, TASK_TYPES
from moca_jax.util import format_table

_SHORT = {"valid_seen": "Valid Seen", "valid_unseen": "Valid Unseen",
          "tests_seen": "Test Seen", "tests_unseen": "Test Unseen"}


def _pct(metrics: dict, key: str, plw_key: str) -> str:
    """'25.85 (18.95)': the metric with its path-length-weighted value in parentheses."""
    if not metrics:
        return "-"
    if metrics.get("scored") is False:
        return "n/a"  # a test split: only the leaderboard can score it
    return f"{100 * metrics[key]:.2f} ({100 * metrics[plw_key]:.2f})"


def table1(results: dict, model_name: str) -> str:
    """One row, Task and Goal-Cond (PLW in parentheses) per split, as the paper's Table 1. A grounded
    split (with a "with_dropped" block) shows as Task the rate with the dropped trajectories' episodes
    counted as failures ("partial" when not every kept episode was evaluated), then "Task (kept)"
    and "Goal-Cond (kept)" over the kept episodes, and n as "kept + dropped"."""
    row = {"Model": model_name}
    for split, res in results.items():
        name = _SHORT.get(split, split)
        task = _pct(res["all"], "success_rate", "plw_success_rate")
        gc = _pct(res["all"], "goal_condition_rate", "plw_goal_condition_rate")
        n = res["all"].get("episodes", 0)
        wd = res.get("with_dropped")
        if wd is None:
            row.update({f"{name} Task": task, f"{name} Goal-Cond": gc, f"{name} n": n})
        else:
            row[f"{name} Task"] = _pct(wd, "success_rate", "plw_success_rate") if wd["complete"] else "partial"
            row.update({f"{name} Task (kept)": task, f"{name} Goal-Cond (kept)": gc,
                        f"{name} n": f"{n} + {wd['dropped_episodes']} dropped"})
    return format_table([row])


def dropped_note(results: dict) -> list[str]:
    """The lines that explain a grounded evaluation's headline (none for simulator data)."""
    grounded = {s: res["with_dropped"] for s, res in results.items() if "with_dropped" in res}
    if not grounded:
        return []
    lines = ["Grounded ALFRED data: Task counts the annotations of the trajectories whose expert replay was "
             "dropped as failed episodes (the paper scores every annotation); Task (kept), Goal-Cond (kept) and "
             "the tables below are over the kept episodes only (a dropped episode's goal conditions are unknown)."]
    for split, wd in grounded.items():
        if not wd["complete"]:
            lines.append(f"{split}: {wd['evaluated_episodes']} of {wd['kept_episodes']} kept episodes evaluated "
                         f"(--max-episodes or unfinished): Task with the {wd['dropped_episodes']} dropped episodes "
                         "needs all of them")
    return lines


def task_type_table(results: dict) -> str:
    rows = []
    for task_type in TASK_TYPES + ("all",):
        row = {"Task type": task_type}
        for split, res in results.items():
            name = _SHORT.get(split, split)
            m = res.get(task_type, {})
            row[f"{name} Task"] = _pct(m, "success_rate", "plw_success_rate")
            row[f"{name} Goal-Cond"] = _pct(m, "goal_condition_rate", "plw_goal_condition_rate")
            row[f"{name} n"] = m.get("episodes", 0) if m else 0
        rows.append(row)
    return format_table(rows)


def subgoal_table(results: dict) -> str:
    rows = []
    for sg in SUBGOAL_TYPES + ("all",):
        row = {"Subgoal": sg}
        for split, res in results.items():
            m = res.get("subgoals", {}).get(sg, {})
            name = _SHORT.get(split, split)
            row[f"{name} SR (PLW)"] = _pct(m, "success_rate", "plw_success_rate")
            row[f"{name} n"] = m.get("evals", 0) if m else 0
        rows.append(row)
    return format_table(rows)


def format_report(results: dict, model_name: str) -> str:
    note = dropped_note(results)
    parts = ["Task and goal-condition success rate, % (path-length weighted in parentheses)",
             table1(results, model_name), *note, "",
             "Per task type (kept episodes only)" if note else "Per task type", task_type_table(results)]
    if any("subgoals" in res for res in results.values()):
        parts += ["", "Subgoal evaluation: success rate, % (path-length weighted)", subgoal_table(results)]
    errors = {s: res["all"].get("errors", 0) for s, res in results.items() if res["all"]}
    if any(errors.values()):
        parts += ["", "Episodes that raised (counted as failures; see 'error' in the JSON lines): "
                  + ", ".join(f"{s}: {n}" for s, n in errors.items() if n)]
    return "\n".join(parts)
