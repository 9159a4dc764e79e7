"""Per-split statistics of an ALFRED-format data root (ALFRED's own or the simulator's)."""

from __future__ import annotations

import os
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path

from moca_jax.alfred_spec import class_label_from_object_id, has_interaction, interaction_object_id
from moca_jax.data.schema import iter_split, load_splits, resolve_splits_file
from moca_jax.util import progress_bar


@dataclass
class SplitStats:
    split: str
    trajectories: int = 0
    annotations: int = 0
    task_types: dict[str, int] = field(default_factory=dict)
    low_actions_total: int = 0  # without the appended <<stop>>
    low_actions_max: int = 0
    interaction_steps: int = 0
    interaction_classes: dict[str, int] = field(default_factory=dict)
    missing_end: int = 0  # trajectories whose high_pddl lacks the final End (ALFRED issue #97)
    short_annotations: int = 0  # annotations with one high_desc too few (the merge case)
    has_plan: bool = False

    @property
    def low_actions_mean(self) -> float:
        return self.low_actions_total / self.trajectories if self.trajectories else 0.0

    def to_json(self) -> dict:
        d = asdict(self)
        d["low_actions_mean"] = self.low_actions_mean
        return d


def split_stats(root: str | os.PathLike, splits: dict, split: str, *, progress: bool = True) -> SplitStats:
    st = SplitStats(split)
    types: Counter = Counter()
    classes: Counter = Counter()
    refs = list(iter_split(root, splits, split))
    for ref in progress_bar(refs, desc=f"stats {split}", unit="traj", disable=not progress, leave=False):
        traj = ref.load()
        st.trajectories += 1
        st.annotations += len(ref.repeat_idxs)
        if "plan" not in traj:
            continue
        st.has_plan = True
        types[traj["task_type"]] += 1
        low = traj["plan"]["low_actions"]
        st.low_actions_total += len(low)
        st.low_actions_max = max(st.low_actions_max, len(low))
        for a in low:
            if has_interaction(a["discrete_action"]["action"]):
                st.interaction_steps += 1
                classes[class_label_from_object_id(interaction_object_id(a))] += 1
        high = traj["plan"]["high_pddl"]
        n_real = len(high) - (high[-1]["planner_action"]["action"] == "End")
        st.missing_end += high[-1]["planner_action"]["action"] != "End"
        anns = traj["turk_annotations"]["anns"]
        st.short_annotations += sum(len(anns[r]["high_descs"]) == n_real - 1 for r in ref.repeat_idxs)
    st.task_types = dict(types.most_common())
    st.interaction_classes = dict(classes.most_common())
    return st


def root_stats(root: str | os.PathLike, splits_file: str | os.PathLike | None = None,
               splits: list[str] | None = None, *, progress: bool = True) -> dict[str, SplitStats]:
    root = Path(root)
    split_map = load_splits(resolve_splits_file(root, splits_file))
    names = splits or list(split_map)
    return {s: split_stats(root, split_map, s, progress=progress) for s in names}


def format_stats(st: SplitStats, top: int = 10) -> str:
    lines = [f"== {st.split}: {st.trajectories:,} trajectories, {st.annotations:,} annotations"]
    if not st.has_plan:
        lines.append("   (test format: language and scene only, no expert plan)")
        return "\n".join(lines)
    lines.append(f"   low actions per trajectory: mean {st.low_actions_mean:.1f}, max {st.low_actions_max}")
    lines.append(f"   interaction steps: {st.interaction_steps:,} "
                 f"({st.interaction_steps / max(st.trajectories, 1):.1f} per trajectory)")
    lines.append(f"   high_pddl without End: {st.missing_end} trajectories; "
                 f"annotations one high_desc short: {st.short_annotations}")
    lines.append("   task types:")
    width = max(map(len, st.task_types), default=0)
    for name, n in st.task_types.items():
        lines.append(f"     {name:<{width}}  {n:>6,}")
    lines.append(f"   top {top} interaction classes (steps):")
    for name, n in list(st.interaction_classes.items())[:top]:
        lines.append(f"     {name:<16}  {n:>6,}")
    return "\n".join(lines)


__all__ = ["SplitStats", "split_stats", "root_stats", "format_stats"]
