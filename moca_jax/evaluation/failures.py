"""Why episodes fail: a failure table of an evaluation's episode logs.

    python -m moca_jax.evaluation.failures runs/cpu/eval [other/eval ...] [--split S] [--json FILE]

From a split's episode records (`<split>.jsonl`, evaluation/rollout.py), per split:
- how the episodes ended (`end_reason`: stop, max_fails, max_steps, error), with the successes
  of each ending (success is read from the final state, whatever ended the episode);
- for the failed episodes, the first failed action (the first `actions` entry whose success is
  false) by action type, and the category of its env error (the record's `first_fail_error`,
  named by `error_category`);
- navigation against interaction failures: of every failed action, and of the first ones;
- success rate and endings per task type.

`evaluate.py` writes the same tables to `<out>/failures.md` beside results.json. Records written
before `first_fail_error` existed still read: their error category is "unknown".
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path
from typing import Iterable, Mapping, Sequence

from moca_jax.alfred_spec import INTERACT_ACTIONS, NAV_ACTIONS, TASK_TYPES
from moca_jax.env.grounded import failure_category
from moca_jax.evaluation import metrics
from moca_jax.evaluation.store import ResultsLogError, load_finished, log_names
from moca_jax.util import format_table, plural, write_json

FAILURES_FILE = "failures.md"
# How a rollout ends an episode (rollout.py); "subgoal" only in subgoal evaluations.
END_REASONS = ("stop", "max_fails", "max_steps", "subgoal", "error")
UNKNOWN = "unknown"  # a field the record lacks (an older log, or an episode that raised early)
NO_FAILED_ACTION = "(none)"  # a failed episode none of whose actions failed (it stopped or ran out of steps)


class FailuresError(ValueError):
    """An evaluation folder or log that cannot be read: the message names it."""


def error_category(error: str | None) -> str:
    """The category of an env error text, as the expert replay names it (env.grounded's
    `failure_category`: the one reading of the env's error strings); UNKNOWN without text."""
    return failure_category(error) if error else UNKNOWN


def action_kind(action: str) -> str:
    """'navigation' or 'interaction' (alfred_spec's lists); 'other' for anything else."""
    if action in NAV_ACTIONS:
        return "navigation"
    return "interaction" if action in INTERACT_ACTIONS else "other"


def first_failure(record: Mapping) -> tuple[str, str]:
    """(action, error category) of an episode's first failed action; (NO_FAILED_ACTION, '') when
    none failed."""
    for action, _object_id, ok in record.get("actions") or []:
        if not ok:
            return action, error_category(record.get("first_fail_error"))
    return NO_FAILED_ACTION, ""


def _endings(records: list[Mapping]) -> dict[str, dict]:
    """{end reason: {"episodes", "successes"}}, END_REASONS' order first."""
    reasons = Counter(r.get("end_reason") or UNKNOWN for r in records)
    wins = Counter(r.get("end_reason") or UNKNOWN for r in records if r.get("success"))
    order = [e for e in END_REASONS if e in reasons] + sorted(set(reasons) - set(END_REASONS))
    return {e: {"episodes": reasons[e], "successes": wins[e]} for e in order}


def failure_summary(records: Iterable[Mapping]) -> dict:
    """The failure table's numbers for one split's episode records (plain counts, JSON-ready):

    episodes, successes
    scored               False for a test split (metrics.aggregate's): its successes are unknown here
    end_reasons          {end reason: {"episodes", "successes"}}
    first_failures       {action: {error category: failed episodes}} (the most frequent action first,
                         NO_FAILED_ACTION last)
    failed_action_kinds  {"navigation" | "interaction" | "other": failed actions}, of every episode
    first_failure_kinds  the same of the failed episodes' first failed actions
    task_types           {task type: {"episodes", "successes", "end_reasons": {end reason: episodes}}}
    """
    records = list(records)
    failed = [r for r in records if not r.get("success")]
    by_action: dict[str, Counter] = {}
    for action, category in map(first_failure, failed):
        by_action.setdefault(action, Counter())[category] += 1
    order = sorted(by_action, key=lambda a: (a == NO_FAILED_ACTION, -sum(by_action[a].values()), a))
    every_kind = Counter(action_kind(a[0]) for r in records for a in r.get("actions") or [] if not a[2])
    first_kind = Counter()
    for action, categories in by_action.items():
        if action != NO_FAILED_ACTION:
            first_kind[action_kind(action)] += sum(categories.values())
    types: dict[str, list[Mapping]] = {}
    for r in records:
        types.setdefault(r.get("task_type") or UNKNOWN, []).append(r)
    type_order = [t for t in TASK_TYPES if t in types] + sorted(set(types) - set(TASK_TYPES))
    return {
        "episodes": len(records),
        "successes": len(records) - len(failed),
        "scored": bool(records) and metrics.aggregate(records)["scored"],
        "end_reasons": _endings(records),
        "first_failures": {a: dict(by_action[a].most_common()) for a in order},
        "failed_action_kinds": _kinds(every_kind),
        "first_failure_kinds": _kinds(first_kind),
        "task_types": {t: {"episodes": len(types[t]), "successes": sum(bool(r.get("success")) for r in types[t]),
                           "end_reasons": {e: v["episodes"] for e, v in _endings(types[t]).items()}}
                       for t in type_order},
    }


def _kinds(counts: Counter) -> dict[str, int]:
    return {k: counts[k] for k in ("navigation", "interaction", "other") if counts[k]}


def _share(n: int, total: int) -> str:
    return f"{100 * n / total:.1f}" if total else "-"


def _endings_table(s: Mapping) -> str:
    return format_table([{"end reason": e, "episodes": v["episodes"], "share %": _share(v["episodes"], s["episodes"]),
                          "succeeded": v["successes"]} for e, v in s["end_reasons"].items()])


def _first_failures_table(s: Mapping, failed: int) -> str:
    return format_table([{"first failed action": a, "kind": "-" if a == NO_FAILED_ACTION else action_kind(a),
                          "episodes": sum(cats.values()), "% of failed": _share(sum(cats.values()), failed),
                          "error category": ", ".join(f"{c} {n}" for c, n in cats.items() if c) or "-"}
                         for a, cats in s["first_failures"].items()])


def _kinds_table(s: Mapping) -> str:
    rows = []
    for label, key in (("every failed action (all episodes)", "failed_action_kinds"),
                       ("first failed action (failed episodes)", "first_failure_kinds")):
        kinds, total = s[key], sum(s[key].values())
        row = {"failed actions": label, "total": total}
        for k in ("navigation", "interaction", *(("other",) if kinds.get("other") else ())):
            row[k] = f"{kinds.get(k, 0):,} ({_share(kinds.get(k, 0), total)} %)"
        rows.append(row)
    return format_table(rows)


def _task_types_table(s: Mapping) -> str:
    every = {"episodes": s["episodes"], "successes": s["successes"],
             "end_reasons": {e: v["episodes"] for e, v in s["end_reasons"].items()}}
    return format_table([{"task type": t, "episodes": v["episodes"], "success %": _share(v["successes"], v["episodes"]),
                          **{e: v["end_reasons"].get(e, 0) for e in s["end_reasons"]}}
                         for t, v in [*s["task_types"].items(), ("all", every)]])


def format_failures(summaries: Mapping[str, Mapping]) -> str:
    """Markdown: per log (name -> failure_summary), how its episodes ended, the failed episodes'
    first failed actions, navigation against interaction failures, and per task type."""
    parts = []
    for name, s in summaries.items():
        n, failed = s["episodes"], s["episodes"] - s["successes"]
        if not n:
            parts += [f"## {name}: no episodes", ""]
        elif not s["scored"]:  # a test split: which episodes failed only the leaderboard knows
            parts += [f"## {name}: {plural(n, 'episode')}, not scored (a test split)", "",
                      "How the episodes ended", "", _endings_table(s), ""]
        else:
            wins = s["successes"]
            parts += [f"## {name}: {plural(n, 'episode')}, {wins} succeeded ({_share(wins, n)} %)", "",
                      "How the episodes ended", "", _endings_table(s), ""]
            if failed:
                parts += [f"First failed action of the {failed} failed episodes (error category from the env's "
                          "error text; unknown in logs that predate it)", "", _first_failures_table(s, failed), "",
                          "Navigation against interaction failures", "", _kinds_table(s), ""]
            parts += ["Per task type: success and how the episodes ended", "", _task_types_table(s), ""]
    return "\n".join(parts)


def failure_summaries(eval_dir: str | Path, splits: Sequence[str] = ()) -> dict[str, dict]:
    """{split: failure_summary} of an evaluation folder's task logs (`splits`: only those)."""
    eval_dir = Path(eval_dir)
    if not eval_dir.is_dir():
        raise FailuresError(f"{eval_dir}: no such evaluation folder (evaluate.py's --out, by default <run>/eval)")
    names = list(splits) or [n for n in log_names(eval_dir) if not n.endswith(".subgoals")]
    out = {}
    for name in names:
        try:
            records = load_finished(eval_dir, name)
        except ResultsLogError as e:
            raise FailuresError(str(e)) from None
        out[name] = failure_summary(r for _, r in sorted(records.items()))
    if not out:
        raise FailuresError(f"{eval_dir}: no episode logs (<split>.jsonl)")
    return out


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m moca_jax.evaluation.failures", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("eval_dirs", nargs="+", metavar="EVAL_DIR", help="evaluate.py output folders")
    p.add_argument("--split", action="append", default=[], help="only this split (repeatable)")
    p.add_argument("--json", metavar="FILE", help="also write the numbers as JSON: {folder: {split: ...}}")
    args = p.parse_args(argv)
    try:
        found = {d: failure_summaries(d, args.split) for d in args.eval_dirs}
    except FailuresError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    labelled = {(f"{d} {split}" if len(found) > 1 else split): s for d, ss in found.items() for split, s in ss.items()}
    print(format_failures(labelled))
    if args.json:
        write_json(args.json, found)
    return 0


if __name__ == "__main__":
    sys.exit(main())
