"""Where rollouts leave the expert: each episode's first walk against the expert's.

    python -m moca_jax.evaluation.walks runs/cpu/eval [runs/other/eval ...] [--data ROOT] [--json F]

The first walk of an episode is its navigation before the first interaction: the agent's from the
episode log's `actions` (`evaluate.py --out`), the expert's from the trajectory's plan
(`<data root>/<split>/<task>/traj_data.json`, `plan.low_actions`). Whether the agent stops its
walk at the expert's step is what most failed episodes turn on (docs/results.md), so the table
counts, per split and outcome, the walks equal to the expert's, how many MoveAheads the agent's
walk has against the expert's (fewer, as many, 1-4 more, 5 or more more), and the episodes whose
first interaction failed. `--by-instruction` splits each outcome by whether the annotation's
first step counts its steps ("walk forward nine steps") or not ("walk forward a bit"), which
tells a policy that cannot count from one that cannot see where to stop. The data root defaults
to the one the evaluated run was trained on (`eval_meta.json`'s run folder, its `config.json`).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

from moca_jax.alfred_spec import has_interaction
from moca_jax.evaluation.runner import META_FILE, load_traj
from moca_jax.config import ConfigError, read_config_json
from moca_jax.env.language import NUMBER_WORDS
from moca_jax.evaluation.store import ResultsLogError, SplitLogs, log_names
from moca_jax.util import format_table, write_json

MOVE = "MoveAhead_25"
BINS = ("fewer", "as many", "1-4 more", "5+ more")
COUNTED, UNCOUNTED = "counts steps", "no count"
_STEP_COUNT = re.compile(r"\b(?:" + "|".join(NUMBER_WORDS[1:]) + r"|\d+) steps?\b", re.IGNORECASE)


class WalksError(ValueError):
    """An evaluation folder or data root that cannot be read: the message names it."""


def first_walk(actions: Sequence[str]) -> list[str]:
    """The navigation actions before the first interaction (all of them when there is none)."""
    walk = []
    for a in actions:
        if has_interaction(a):
            break
        walk.append(a)
    return walk


def counts_steps(desc: str) -> bool:
    """Whether an instruction names a number of steps ("take three steps forward")."""
    return bool(_STEP_COUNT.search(desc))


def first_step_desc(traj: dict, repeat_idx: int) -> str:
    """The first step's description in the episode's annotation ('' when it has none)."""
    anns = traj.get("turk_annotations", {}).get("anns") or []
    if not 0 <= repeat_idx < len(anns):
        return ""
    descs = anns[repeat_idx].get("high_descs") or []
    return descs[0] if descs else ""


def move_bin(agent_moves: int, expert_moves: int) -> str:
    """Which of BINS the agent's MoveAhead count falls in against the expert's."""
    extra = agent_moves - expert_moves
    if extra < 0:
        return "fewer"
    if extra == 0:
        return "as many"
    return "1-4 more" if extra <= 4 else "5+ more"


@dataclass
class Walk:
    """One episode's first walk against its expert's."""
    success: bool
    same: bool  # the same navigation actions, in order
    agent_moves: int
    expert_moves: int
    first_interaction_failed: bool  # False also when the agent never interacted
    counted: bool = False  # the annotation's first step counts its steps

    @classmethod
    def of(cls, record: dict, traj: dict) -> "Walk":
        steps = [(a[0], bool(a[2])) for a in record.get("actions") or []]
        agent = first_walk([a for a, _ in steps])
        expert = first_walk([low["discrete_action"]["action"] for low in traj["plan"]["low_actions"]])
        after = steps[len(agent)] if len(agent) < len(steps) else None
        return cls(bool(record.get("success")), agent == expert, agent.count(MOVE), expert.count(MOVE),
                   after is not None and not after[1],
                   counts_steps(first_step_desc(traj, int(record.get("repeat_idx") or 0))))

    @property
    def bin(self) -> str:
        return move_bin(self.agent_moves, self.expert_moves)


@dataclass
class WalkTable:
    """The walks of one log, split by outcome."""
    name: str  # the evaluation folder's label and split
    failed: list[Walk] = field(default_factory=list)
    succeeded: list[Walk] = field(default_factory=list)

    def rows(self, by_instruction: bool = False) -> list[dict]:
        """One row per outcome, or per outcome and instruction kind (COUNTED, UNCOUNTED)."""
        kinds = (COUNTED, UNCOUNTED) if by_instruction else (None,)
        out = []
        for outcome, all_walks in (("failed", self.failed), ("succeeded", self.succeeded)):
            for kind in kinds:
                walks = [w for w in all_walks if kind is None or w.counted == (kind == COUNTED)]
                out.append(self._row(outcome, kind, walks))
        return out

    def _row(self, outcome: str, kind: str | None, walks: list[Walk]) -> dict:
        bins = Counter(w.bin for w in walks)
        return {"log": self.name, **({"instruction": kind} if kind else {}),
                "episodes": f"{outcome} {len(walks)}",
                "walk as the expert's": sum(w.same for w in walks),
                **{f"MoveAheads: {b}": bins.get(b, 0) for b in BINS},
                "first interaction failed": sum(w.first_interaction_failed for w in walks)}


def data_root_of(eval_dir: Path) -> Path:
    """The data root of the run an evaluation folder evaluated (eval_meta.json -> config.json),
    as `evaluate.py` reads it (a relative root is relative to the working folder)."""
    try:
        run_dir = Path(json.loads((eval_dir / META_FILE).read_text())["run_dir"])
        return Path(read_config_json(run_dir / "config.json").data.root)
    except (OSError, ValueError, KeyError, TypeError, ConfigError) as e:
        raise WalksError(f"{eval_dir}: cannot tell its data root from {META_FILE} and the run's config.json "
                         f"({type(e).__name__}: {e}); give it with --data") from None


def walk_tables(eval_dir: str | Path, data_root: str | Path | None = None, splits: Sequence[str] = (),
                label: str | None = None) -> list[WalkTable]:
    """One WalkTable per split log of `eval_dir` (`splits`: only those)."""
    eval_dir = Path(eval_dir)
    if not eval_dir.is_dir():
        raise WalksError(f"{eval_dir}: no such evaluation folder")
    root = Path(data_root) if data_root else data_root_of(eval_dir)
    names = [n for n in log_names(eval_dir) if ".subgoals" not in n and (not splits or n in splits)]
    if not names:
        raise WalksError(f"{eval_dir}: no episode logs (<split>.jsonl){' for ' + ', '.join(splits) if splits else ''}")
    tables = []
    for split in names:
        try:
            records = SplitLogs(eval_dir, split).load()
        except ResultsLogError as e:
            raise WalksError(str(e)) from None
        table = WalkTable(f"{label or eval_dir.name} {split}")
        for record in records.values():
            try:
                traj = load_traj(root, split, record["task"])
            except Exception as e:  # noqa: BLE001 - any unreadable trajectory: one clear error
                raise WalksError(f"{root / split / record['task']}: the expert plan of an episode in "
                                 f"{eval_dir / (split + '.jsonl')} cannot be read ({e}); is --data the root "
                                 "the run was evaluated on?") from None
            walk = Walk.of(record, traj)
            (table.succeeded if walk.success else table.failed).append(walk)
        tables.append(table)
    return tables


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m moca_jax.evaluation.walks", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("eval_dirs", nargs="+", metavar="EVAL_DIR", help="evaluate.py output folders")
    p.add_argument("--data", help="data root holding the episodes' trajectories (default: the evaluated run's)")
    p.add_argument("--split", action="append", default=[], help="only this split (repeatable)")
    p.add_argument("--by-instruction", action="store_true",
                   help="split each outcome by whether the annotation's first step counts its steps")
    p.add_argument("--json", metavar="FILE", help="also write the table's rows as JSON")
    args = p.parse_args(argv)
    try:
        tables = [t for d in args.eval_dirs for t in walk_tables(d, args.data, args.split, label=str(d))]
    except WalksError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    rows = [r for t in tables for r in t.rows(args.by_instruction)]
    print(format_table(rows))
    if args.json:
        write_json(args.json, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
