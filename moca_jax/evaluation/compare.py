"""Two evaluations of the same episodes, compared episode by episode.

    python -m moca_jax.evaluation.compare runs/cpu/eval runs/cpu/eval_visible
    python -m moca_jax.evaluation.compare a/valid100 b/valid100 a/sim2 b/sim2   # two sets, pooled

Each side is an output folder of `evaluate.py` (its `<split>.jsonl` logs, and `<split>.subgoals.jsonl`
for subgoal evaluations), or several: folders given in pairs (A B A2 B2 ...) are the two sides'
evaluations of more episodes, for example of another generated validation set (`evaluate.py
--data`), and each side's folders are pooled, an episode held by two of them counting once. The
episodes both sides ran are paired by (task, repeat_idx[, subgoal_idx]),
and the difference of their success rates gets the paired Agresti-Min interval
(`moca_jax.intervals.paired_proportion_difference_interval`): it counts only the episodes one side
completed and the other did not, so it is much narrower than comparing two independent rates. It
holds the evaluation's sampling noise over these episodes, not the training seed's: two trainings
of one config differ by more.

Besides Task SR it prints the goal-condition rates, how the episodes ended (STOP, max_fails,
max_steps, error), the failed actions and those that named a class with no instance in view, per
split, pooled over the splits, and per task (or subgoal) type, and the evaluation settings in which
the two sides differ (from their eval_meta.json).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Sequence

from moca_jax.evaluation.failures import END_REASONS
from moca_jax.evaluation.runner import META_FILE
from moca_jax.evaluation.store import ResultsLogError, load_finished, log_names
from moca_jax.intervals import paired_proportion_difference_interval
from moca_jax.util import format_table, write_json


class CompareError(ValueError):
    """Two evaluation folders that cannot be compared: the message names the folder or log."""


@dataclass
class Side:
    """One side's totals over the paired episodes."""
    successes: int = 0
    goal_conditions_met: int = 0
    goal_conditions_total: int = 0
    fails: int = 0
    no_instance: int = 0
    endings: dict[str, int] = field(default_factory=dict)

    @classmethod
    def of(cls, records: list[dict]) -> Side:
        return cls(successes=sum(bool(r.get("success")) for r in records),
                   goal_conditions_met=sum(int(r.get("goal_conditions_met", 0)) for r in records),
                   goal_conditions_total=sum(int(r.get("goal_conditions_total", 0)) for r in records),
                   fails=sum(int(r.get("fails", 0)) for r in records),
                   no_instance=sum(int(r.get("no_instance", 0)) for r in records),
                   endings=dict(Counter(r.get("end_reason") or "unknown" for r in records)))

    @property
    def goal_condition_rate(self) -> float | None:
        return self.goal_conditions_met / self.goal_conditions_total if self.goal_conditions_total else None


@dataclass
class Paired:
    """A's and B's records of the same episodes; `gained` succeeded in B only, `lost` in A only."""
    name: str
    pairs: list[tuple[dict, dict]] = field(default_factory=list)
    only_in_a: int = 0  # episodes one side ran and the other did not (an unfinished evaluation)
    only_in_b: int = 0

    @property
    def episodes(self) -> int:
        return len(self.pairs)

    @property
    def gained(self) -> int:
        return sum(bool(rb.get("success")) and not ra.get("success") for ra, rb in self.pairs)

    @property
    def lost(self) -> int:
        return sum(bool(ra.get("success")) and not rb.get("success") for ra, rb in self.pairs)

    @property
    def a(self) -> Side:
        return Side.of([ra for ra, _ in self.pairs])

    @property
    def b(self) -> Side:
        return Side.of([rb for _, rb in self.pairs])

    def difference(self, confidence: float = 0.95) -> tuple[float, float] | None:
        """(B's success rate minus A's, half-width of the paired interval); None without episodes."""
        if not self.episodes:
            return None
        return paired_proportion_difference_interval(self.gained, self.lost, self.episodes, confidence)


@dataclass
class Comparison:
    a_dir: str
    b_dir: str
    confidence: float
    logs: list[Paired]  # one per compared log (`<split>` or `<split>.subgoals`)
    pooled: Paired | None  # the task logs (not the subgoal ones) together, when there are several
    by_type: dict[str, list[Paired]]  # per log: per task type, or per subgoal type
    settings: dict[str, tuple]  # eval_meta.json keys whose values differ: key -> (A's, B's)


def _load(eval_dir: Path, name: str) -> dict[tuple, dict]:
    try:
        return load_finished(eval_dir, name)
    except ResultsLogError as e:
        raise CompareError(str(e)) from None


def _load_side(dirs: Sequence[Path], name: str) -> dict[tuple, dict]:
    """One side's episodes of log `name` over its folders; an episode in several counts once,
    and must have ended alike in each (else the folders are evaluations of different models)."""
    records: dict[tuple, dict] = {}
    source: dict[tuple, Path] = {}
    for d in dirs:
        for key, record in _load(d, name).items():
            if key not in records:
                records[key], source[key] = record, d
            elif _outcome(records[key]) != _outcome(record):
                raise CompareError(f"{source[key]} and {d} both hold episode {key} of {name}, ended "
                                   "differently: a side's folders must be one model's evaluations of "
                                   "more episodes, not several models or settings")
    return records


def _outcome(record: dict) -> tuple:
    return bool(record.get("success")), record.get("steps"), record.get("end_reason")


def _settings_differences(a_dirs: Sequence[Path], b_dirs: Sequence[Path]) -> dict[str, tuple]:
    """eval_meta.json keys whose values differ between the sides: key -> (A's, B's), each the
    value, or the list of values where a side's folders disagree."""
    def flat(eval_dir: Path) -> dict:
        path = eval_dir / META_FILE
        if not path.exists():
            return {}
        try:
            meta = json.loads(path.read_text())
        except json.JSONDecodeError as e:
            raise CompareError(f"{path}: not JSON ({e})") from None
        out = {k: v for k, v in meta.items() if k != "eval"}
        out.update({f"eval.{k}": v for k, v in (meta.get("eval") or {}).items()})
        return out

    def side(dirs: Sequence[Path]) -> dict[str, object]:
        metas = [flat(d) for d in dirs]
        out = {}
        for k in {k for m in metas for k in m}:
            values = []
            for m in metas:
                if m.get(k) not in values:
                    values.append(m.get(k))
            out[k] = values[0] if len(values) == 1 else values
        return out

    fa, fb = side(a_dirs), side(b_dirs)
    return {k: (fa.get(k), fb.get(k)) for k in sorted(set(fa) | set(fb)) if fa.get(k) != fb.get(k)}


def _folders(dirs: str | os.PathLike | Sequence[str | os.PathLike]) -> list[Path]:
    out = [Path(dirs)] if isinstance(dirs, (str, os.PathLike)) else [Path(d) for d in dirs]
    if not out:
        raise CompareError("each side needs at least one evaluation folder")
    for d in out:
        if not d.is_dir():
            raise CompareError(f"{d}: no such evaluation folder (evaluate.py's --out, by default <run>/eval)")
    return out


def compare(a_dir: str | os.PathLike | Sequence[str | os.PathLike],
            b_dir: str | os.PathLike | Sequence[str | os.PathLike], splits: Sequence[str] = (),
            confidence: float = 0.95) -> Comparison:
    """Pair the episodes of the logs every folder holds (or those of `splits`, each a split name
    such as `valid_seen` or a subgoal log such as `valid_seen.subgoals`). Each side is one folder
    or several, whose episodes are pooled."""
    a_dirs, b_dirs = _folders(a_dir), _folders(b_dir)
    a_name, b_name = ", ".join(map(str, a_dirs)), ", ".join(map(str, b_dirs))
    if not 0.0 < confidence < 1.0:
        raise CompareError(f"confidence must be between 0 and 1, got {confidence}")
    if splits:
        names = list(dict.fromkeys(splits))
    else:
        held = [set(log_names(d)) for d in a_dirs + b_dirs]
        names = [n for n in log_names(a_dirs[0]) if all(n in h for h in held)]
        if not names:
            raise CompareError(f"{a_name} ({', '.join(log_names(a_dirs[0])) or 'no logs'}) and {b_name} "
                               f"({', '.join(log_names(b_dirs[0])) or 'no logs'}) hold no split in common")
    logs, by_type = [], {}
    for name in names:
        ra, rb = _load_side(a_dirs, name), _load_side(b_dirs, name)
        common = sorted(set(ra) & set(rb))
        if not common:
            raise CompareError(f"{name}.jsonl of {a_name} and of {b_name} share no episode: they are "
                               "evaluations of different data or splits")
        pairs = [(ra[key], rb[key]) for key in common]
        logs.append(Paired(name, pairs, only_in_a=len(set(ra) - set(rb)), only_in_b=len(set(rb) - set(ra))))
        types: dict[str, Paired] = {}
        type_key = "subgoal_type" if name.endswith(".subgoals") else "task_type"
        for pair in pairs:
            kind = str(pair[0].get(type_key) or "?")
            types.setdefault(kind, Paired(kind)).pairs.append(pair)
        by_type[name] = [types[k] for k in sorted(types)]
    task_logs = [p for p in logs if not p.name.endswith(".subgoals")]
    pooled = None
    if len(task_logs) > 1:
        pooled = Paired("all splits", [pair for p in task_logs for pair in p.pairs],
                        sum(p.only_in_a for p in task_logs), sum(p.only_in_b for p in task_logs))
    return Comparison(a_name, b_name, confidence, logs, pooled, by_type, _settings_differences(a_dirs, b_dirs))


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.2f}"


def _row(p: Paired, confidence: float, first: str) -> dict:
    diff = p.difference(confidence)
    row = {first: p.name, "episodes": p.episodes,
           "A Task": _pct(p.a.successes / p.episodes) if p.episodes else "-",
           "B Task": _pct(p.b.successes / p.episodes) if p.episodes else "-",
           f"B - A ({100 * confidence:g} %)": "-" if diff is None else f"{100 * diff[0]:+.2f} ± {100 * diff[1]:.2f}",
           "gained": p.gained, "lost": p.lost}
    return row


def format_comparison(c: Comparison, labels: tuple[str, str] = ("A", "B")) -> str:
    la, lb = labels
    parts = [f"A = {la}: {c.a_dir}", f"B = {lb}: {c.b_dir}"]
    if c.settings:
        parts += ["", "Settings that differ (eval_meta.json)",
                  format_table([{"setting": k, "A": json.dumps(v[0]), "B": json.dumps(v[1])}
                                for k, v in c.settings.items()])]
    rows = c.logs + ([c.pooled] if c.pooled else [])
    parts += ["", "Task success rate, %, over the episodes both ran (paired Agresti-Min interval; "
                  "gained = B only, lost = A only)",
              format_table([_row(p, c.confidence, "split") for p in rows])]
    detail = []
    for p in rows:
        endings = [r for r in END_REASONS if p.a.endings.get(r) or p.b.endings.get(r)]
        detail.append({"split": p.name,
                       "A / B Goal-Cond": f"{_pct(p.a.goal_condition_rate)} / {_pct(p.b.goal_condition_rate)}",
                       "A / B failed actions": f"{p.a.fails} / {p.b.fails}",
                       "A / B no instance in view": f"{p.a.no_instance} / {p.b.no_instance}",
                       "A / B endings": "; ".join(f"{r} {p.a.endings.get(r, 0)} / {p.b.endings.get(r, 0)}"
                                                  for r in endings)})
    parts += ["", "Goal conditions, failed actions and endings (A / B)", format_table(detail)]
    for name, types in c.by_type.items():
        first = "subgoal type" if name.endswith(".subgoals") else "task type"
        parts += ["", f"{name}, per {first}", format_table([_row(p, c.confidence, first) for p in types])]
    unmatched = [f"{p.name}: {p.only_in_a} only in A, {p.only_in_b} only in B"
                 for p in c.logs if p.only_in_a or p.only_in_b]
    if unmatched:
        parts += ["", "Episodes left out (one side has not run them; an unfinished evaluation?): "
                  + "; ".join(unmatched)]
    return "\n".join(parts)


def to_json(c: Comparison) -> dict:
    def paired(p: Paired) -> dict:
        diff = p.difference(c.confidence)
        return {"name": p.name, "episodes": p.episodes, "gained": p.gained, "lost": p.lost,
                "a": asdict(p.a), "b": asdict(p.b), "only_in_a": p.only_in_a, "only_in_b": p.only_in_b,
                "difference": None if diff is None else diff[0], "half_width": None if diff is None else diff[1]}

    return {"a": c.a_dir, "b": c.b_dir, "confidence": c.confidence,
            "logs": [paired(p) for p in c.logs], "pooled": paired(c.pooled) if c.pooled else None,
            "by_type": {name: [paired(p) for p in ps] for name, ps in c.by_type.items()},
            "settings": {k: list(v) for k, v in c.settings.items()}}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m moca_jax.evaluation.compare", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="""examples:
  python -m moca_jax.evaluation.compare runs/cpu/eval runs/cpu/eval_visible --label argmax --label visible
  python -m moca_jax.evaluation.compare runs/a/eval runs/b/eval --split valid_unseen --json cmp.json
  python -m moca_jax.evaluation.compare runs/a/eval runs/b/eval runs/a/eval_sim2 runs/b/eval_sim2""")
    p.add_argument("folders", nargs="+", metavar="A B",
                   help="the baseline's evaluation folder A and the other's B (differences are B - A); "
                        "more pairs (A2 B2 ...) add more episodes to each side")
    p.add_argument("--split", action="append", default=[], metavar="NAME",
                   help="a log to compare, e.g. valid_seen or valid_seen.subgoals (repeatable; default: "
                        "every log both folders hold)")
    p.add_argument("--label", action="append", default=[], metavar="NAME",
                   help="names for A and B in the printout (give it twice)")
    p.add_argument("--confidence", type=float, default=0.95, help="interval confidence (default 0.95)")
    p.add_argument("--json", metavar="FILE", help="also write the comparison as JSON to FILE")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.label and len(args.label) != 2:
        parser.error(f"--label is given once per side (twice), got {len(args.label)}")
    if len(args.folders) % 2:
        parser.error(f"evaluation folders come in pairs (A B [A2 B2 ...]), got {len(args.folders)}")
    try:
        c = compare(args.folders[0::2], args.folders[1::2], args.split, args.confidence)
    except CompareError as e:
        print(f"moca_jax.evaluation.compare: error: {e}", file=sys.stderr)
        return 2
    print(format_comparison(c, tuple(args.label) if args.label else ("A", "B")))
    if args.json:
        write_json(args.json, to_json(c))
    return 0


if __name__ == "__main__":
    sys.exit(main())
