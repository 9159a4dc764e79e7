"""Rollouts: N episodes stepped in lockstep through an agent, as ALFRED's eval drivers do.

Per episode: STOP ends the episode before executing (it is not a step); every other
decision is executed and counts as a step `t`, failed or not; a failed step increments `fails`;
the episode ends at `fails >= max_fails` or `t >= max_steps`. The failure that reaches
`max_fails` is no step: MOCA's eval_task.py breaks there, before its `t += 1`. Success and goal
conditions are read once from the final state.

Departure from MOCA (deliberate): an episode whose code raises is *recorded* as a failure with
its error and a traceback summary, instead of being silently dropped from the metrics.

Subgoal evaluation: for every subgoal of a reported type, replay the expert's low
actions with `high_idx < eval_idx` (the model's state is advanced with them: teacher forcing),
then let the agent act for up to `max_steps` more steps; success as soon as
`env.subgoal_satisfied(eval_idx)`. `path_len` = agent steps taken, the last failure included
(eval_subgoals.py's `t - len(prefix) + 1` when it stops).
"""

from __future__ import annotations

import traceback
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from moca_jax.alfred_spec import STOP, SUBGOAL_TYPES, has_interaction
from moca_jax.agent.agents import Agent, Decision, Episode, expert_action

# ALFRED's number of goal conditions per task type: only used when an episode raised
# before the env could report its own count, so that the episode still weighs in GC.
_BASE_CONDITIONS = {
    "pick_and_place_simple": 1, "pick_two_obj_and_place": 2, "look_at_obj_in_light": 2,
    "pick_clean_then_place_in_recep": 3, "pick_heat_then_place_in_recep": 3,
    "pick_cool_then_place_in_recep": 3, "pick_and_place_with_movable_recep": 3,
}


def expected_conditions(traj: dict) -> int:
    base = _BASE_CONDITIONS.get(traj.get("task_type", ""), 1)
    if traj.get("pddl_params", {}).get("object_sliced"):
        base += 2 if traj.get("task_type") == "pick_two_obj_and_place" else 1
    return base


def error_summary(exc: BaseException) -> tuple[str, str]:
    """(one-line error, the last frames of the traceback) for the results file."""
    tb = traceback.format_exception(type(exc), exc, exc.__traceback__)
    return f"{type(exc).__name__}: {exc}", "".join(tb[-4:])[-2000:]


def subgoal_items(traj: dict) -> list[int]:
    """high_idx of every subgoal that ALFRED's subgoal evaluation reports (none for test files)."""
    if "plan" not in traj:
        return []
    return [sg["high_idx"] for sg in traj["plan"]["high_pddl"]
            if sg["discrete_action"]["action"] in SUBGOAL_TYPES]


@dataclass
class _Row:
    episode: Episode
    env: Any
    subgoal_idx: int | None = None  # None: whole-task evaluation
    prefix: int = 0  # expert low actions replayed first (subgoal evaluation)
    k: int = 0  # expert actions replayed so far
    t: int = 0  # agent steps (executed attempts, STOP excluded)
    fails: int = 0
    no_instance: int = 0
    evasions: int = 0
    done: bool = False
    end_reason: str = ""
    success: bool = False
    error: str = ""
    traceback: str = ""
    actions: list = field(default_factory=list)
    first_fail_error: str = ""  # the env's error text of the first failed action (evaluation/failures.py)
    obs: Any = None
    total_conditions: int | None = None


# (row, the observation the decision was made on, decision, StepInfo or None for STOP/the end)
StepHook = Callable[[int, Any, Decision | None, Any], None]


def run_group(envs: Sequence[Any], agent: Agent, episodes: Sequence[Episode], *, split: str,
              max_steps: int, max_fails: int, subgoal_idxs: Sequence[int | None] | None = None,
              on_step: StepHook | None = None) -> list[dict]:
    """Run up to len(envs) episodes in lockstep; one result record per episode, in order.

    `subgoal_idxs[i]` (optional) turns row i into a subgoal evaluation of that high_idx.
    """
    if len(episodes) > len(envs):
        raise ValueError(f"{len(episodes)} episodes but only {len(envs)} envs")
    subgoal_idxs = list(subgoal_idxs) if subgoal_idxs is not None else [None] * len(episodes)
    rows = [_Row(episode=e, env=env, subgoal_idx=sg) for e, env, sg in zip(episodes, envs, subgoal_idxs)]
    for row in rows:
        try:
            row.obs = row.env.reset(row.episode.traj)
            if _scored(row.episode.traj):
                row.total_conditions = int(row.env.goal_conditions()[1])
            if row.subgoal_idx is not None:
                low = row.episode.traj["plan"]["low_actions"]
                row.prefix = sum(1 for a in low if a["high_idx"] < row.subgoal_idx)
        except Exception as exc:  # noqa: BLE001 - recorded, never dropped
            _fail(row, exc)
    try:
        agent.begin(episodes, [r.obs if r.obs is not None else _placeholder(rows) for r in rows])
    except Exception as exc:  # noqa: BLE001
        for row in rows:
            if not row.done:
                _fail(row, exc)

    while not all(r.done for r in rows):
        active = [not r.done for r in rows]
        forced: list[tuple[str, np.ndarray | None] | None] = [None] * len(rows)
        for i, row in enumerate(rows):
            if active[i] and row.k < row.prefix:
                try:
                    forced[i] = expert_action(row.episode.traj, row.k, row.obs)
                except Exception as exc:  # noqa: BLE001
                    _fail(row, exc)
                    active[i] = False
        observations = [r.obs if r.obs is not None else _placeholder(rows) for r in rows]
        try:
            decisions = agent.act(observations, active, forced)
        except Exception as exc:  # noqa: BLE001 - a batched step that raises fails its whole group
            for i, row in enumerate(rows):
                if active[i]:
                    _fail(row, exc)
            continue
        for i, row in enumerate(rows):
            if not active[i]:
                continue
            try:
                _apply(row, decisions[i], forced[i] is not None, max_steps, max_fails, i, on_step)
            except Exception as exc:  # noqa: BLE001
                _fail(row, exc)
    return [_record(r, split) for r in rows]


def _scored(traj: dict) -> bool:
    """Test-split files (no task_type / plan) run for the leaderboard dump but have no score."""
    return "task_type" in traj and "plan" in traj


def _placeholder(rows: list[_Row]):
    for r in rows:
        if r.obs is not None:
            return r.obs
    return None


def _fail(row: _Row, exc: BaseException) -> None:
    row.error, row.traceback = error_summary(exc)
    row.done, row.end_reason, row.success = True, "error", False


def _apply(row: _Row, d: Decision, is_forced: bool, max_steps: int, max_fails: int, i: int,
           on_step: StepHook | None) -> None:
    before = row.obs
    if is_forced:
        row.obs, info = row.env.step(d.action, d.mask)
        row.k += 1
        if on_step is not None:
            on_step(i, before, d, info)
        if not info.success:
            row.done, row.end_reason = True, "error"
            row.error = f"expert prefix failed at low action {row.k - 1} ({d.action}): {info.error}"
        return
    if d.action == STOP:
        row.done, row.end_reason = True, "stop"
        if on_step is not None:
            on_step(i, row.obs, d, None)
        return
    row.no_instance += int(d.no_instance)
    row.evasions += int(d.evaded)
    row.obs, info = row.env.step(d.action, d.mask if has_interaction(d.action) else None)
    row.actions.append([d.action, getattr(info, "object_id", None), bool(info.success)])
    if on_step is not None:
        on_step(i, before, d, info)
    if not info.success:
        if row.fails == 0:
            row.first_fail_error = info.error or ""
        row.fails += 1
    if row.fails < max_fails or row.subgoal_idx is not None:  # see the module doc
        row.t += 1
    if row.subgoal_idx is not None and row.env.subgoal_satisfied(row.subgoal_idx):
        row.done, row.end_reason, row.success = True, "subgoal", True
    elif row.fails >= max_fails:
        row.done, row.end_reason = True, "max_fails"
    elif row.t >= max_steps:
        row.done, row.end_reason = True, "max_steps"
    if row.done and on_step is not None:
        on_step(i, row.obs, None, None)  # the final frame


def _record(row: _Row, split: str) -> dict:
    traj = row.episode.traj
    base = {"task": row.episode.task, "repeat_idx": int(row.episode.repeat_idx), "split": split,
            "task_id": traj.get("task_id", ""), "task_type": traj.get("task_type", ""),
            "steps": row.t, "fails": row.fails, "no_instance": row.no_instance,
            "evasions": row.evasions, "end_reason": row.end_reason, "error": row.error,
            "traceback": row.traceback}
    low = traj.get("plan", {}).get("low_actions", [])
    if row.subgoal_idx is not None:
        high = traj["plan"]["high_pddl"][row.subgoal_idx]
        base.update(subgoal_idx=int(row.subgoal_idx),
                    subgoal_type=high["discrete_action"]["action"],
                    success=bool(row.success), path_len=row.t,
                    expert_path_len=sum(1 for a in low if a["high_idx"] == row.subgoal_idx))
        return base
    met, total = 0, row.total_conditions
    success = False
    if not _scored(traj):
        total = 0  # contributes nothing to GC; success stays False (the leaderboard scores it)
    elif not row.error:
        met, total = (int(x) for x in row.env.goal_conditions())
        success = bool(row.env.goal_satisfied())
    if total is None:
        total = expected_conditions(traj)
    base.update(success=success, goal_conditions_met=met, goal_conditions_total=total,
                path_len_weight=len(low), actions=row.actions, first_fail_error=row.first_fail_error)
    return base
