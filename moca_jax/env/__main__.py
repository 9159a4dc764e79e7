"""`python -m moca_jax.env {generate,replay,show,naming,alfred-scenes,alfred-replay}`: the simulator's dataset tools."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from moca_jax import alfred_spec as spec
from moca_jax.env.generate import SPLITS, generate_dataset, iter_split_trajs, replay_dataset
from moca_jax.env.language import naming_table
from moca_jax.env.show import write_episode
from moca_jax.util import format_table, plural, progress_bar, write_json

_EPILOG = """\
Frames are not stored on disk: every trajectory is re-rendered deterministically from its
traj_data.json (scene + actions), by `moca_jax.env.iter_trajectory_frames` or by `show`.
A trajectory is a pure function of (split, index, --seed): a rerun after a crash writes only
what is missing, and never leaves a half-written traj_data.json.

examples:
  python -m moca_jax.env generate --out data/sim --split train=200 --split valid_seen=40 \
      --split valid_unseen=40 --seed 0
  python -m moca_jax.env replay data/sim --split valid_unseen
  python -m moca_jax.env show data/sim/valid_unseen/<task>/<trial> --out episode.gif
"""


def _split_arg(text: str) -> tuple[str, int]:
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"--split {text!r}: expected NAME=COUNT, e.g. train=200")
    name, count = text.split("=", 1)
    if name not in SPLITS:
        raise argparse.ArgumentTypeError(
            f"--split {text!r}: unknown split {name!r}, expected one of {', '.join(SPLITS)}")
    try:
        n = int(count)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--split {text!r}: COUNT must be an integer") from None
    if n < 0:
        raise argparse.ArgumentTypeError(f"--split {text!r}: COUNT must be >= 0")
    return name, n


def _cmd_generate(args) -> int:
    if not args.split:
        print("generate: give at least one --split NAME=COUNT", file=sys.stderr)
        return 2
    counts = dict(args.split)
    t0 = time.perf_counter()
    out = generate_dataset(args.out, counts, seed=args.seed, workers=args.workers,
                           frame_size=args.frame_size, progress=not args.quiet)
    dt = time.perf_counter() - t0
    total = sum(counts.values())
    print(f"{total} trajectories ({', '.join(f'{k}={v}' for k, v in counts.items())}) ready in {out} "
          f"after {dt:.1f} s (existing valid ones kept); split file {out / 'splits.json'}")
    return 0


def _cmd_replay(args) -> int:
    res = replay_dataset(args.root, args.split, frame_size=args.frame_size, progress=not args.quiet,
                         workers=args.workers)
    rows = [k for k in spec.TASK_TYPES if k in res] + ["all"]
    w = max(len(r) for r in rows)
    print(f"{'task type':<{w}}  episodes  success  goal-cond")
    for k in rows:
        r = res.get(k, {"episodes": 0, "success_rate": 0.0, "goal_condition_rate": 0.0})
        print(f"{k:<{w}}  {r['episodes']:>8}  {100 * r['success_rate']:6.1f}%  {100 * r['goal_condition_rate']:8.1f}%")
    failed = res.get("all", {}).get("failed", [])
    for rel in failed:
        print(f"FAILED {args.split}/{rel}")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1) + "\n")
    return 0 if not failed and res.get("all", {}).get("episodes", 0) > 0 else 1


def _cmd_alfred_scenes(args) -> int:
    from moca_jax.env.grounded import ALL_SPLITS, blocked_share, build_scenes, present_splits

    t0 = time.perf_counter()
    splits = present_splits(args.root)
    absent = [s for s in ALL_SPLITS if s not in splits]
    print(f"reading {', '.join(splits)}" + (f" (no {', '.join(absent)} folder under {args.root}: the floor plans "
                                            "come from the splits present)" if absent else ""))
    scenes = build_scenes(args.root, args.out, layouts=args.layouts, progress=not args.quiet)
    cells = sorted(int(s.navigable.sum()) for s in scenes.values())
    index = json.loads((args.out / "index.json").read_text())
    blocked, empty = blocked_share(index["floor_plans"])
    print(f"{plural(len(scenes), 'floor plan')} rebuilt in {args.out} from {', '.join(splits)} and layouts "
          f"{index['layouts']} after {time.perf_counter() - t0:.1f} s (navigable cells: median "
          f"{cells[len(cells) // 2] if cells else 0}); blocked moves into empty-looking cells: {empty} of {blocked} "
          f"({100 * empty / max(blocked, 1):.1f} %); summary {args.out / 'index.json'}")
    return 0 if scenes else 1


def _cmd_alfred_replay(args) -> int:
    from moca_jax.env.grounded import replay_split

    res = replay_split(args.root, args.split, scenes_dir=args.scenes, limit=args.limit, layouts=args.layouts,
                       progress=not args.quiet)
    print(f"{args.split}: {res['successes']}/{res['trajectories']} trajectories reach all their goal conditions "
          f"({100 * res['success_rate']:.1f} %; goal conditions {100 * res['goal_condition_rate']:.1f} %) on "
          f"{res['floor_plans']} rebuilt floor plans, {res['wall_s']['total']:.0f} s "
          f"({res['wall_s']['scenes']:.0f} s building scenes)")
    print(f"ALFRED's own masks pick the plan's target in the rebuilt frames at "
          f"{100 * res['mask_agreement']:.1f} % of {res['interactions']} interactions")
    if res["failures"]:
        w = max(len(k) for k in res["failures"])
        print(f"{'failure (first failing step)':<{w}}  trajectories")
        for k, v in res["failures"].items():
            print(f"{k:<{w}}  {v:>12}")
        if args.examples:
            for k, ex in res["examples"].items():
                for e in ex[:args.examples]:
                    print(f"  [{k}] {e}")
    if args.json:
        write_json(args.json, res)
    return 0


def _cmd_naming(args) -> int:
    result = {}
    for split in args.splits or ["valid_seen", "valid_unseen"]:
        trajs = [t for _, t in progress_bar(iter_split_trajs(args.root, split), desc=f"naming {split}",
                                            unit="traj", disable=args.quiet, leave=False)]
        rows = naming_table(t for t in trajs if "plan" in t)
        if not rows:
            raise ValueError(f"{args.root / split}: no trajectory with an expert plan's interactions "
                             f"(test splits have no plan)")
        print(f"== {split}: {len(trajs):,} trajectories")
        print(format_table(rows))
        result[split] = rows
    if args.json:
        write_json(args.json, result)
    return 0


def _cmd_show(args) -> int:
    path = write_episode(args.traj, args.out, frame_size=args.frame_size, annotation=args.ann,
                         fps=args.fps, png_dir=args.png_dir)
    print(f"wrote {path}")
    return 0


LAYOUTS_HELP = ("ALFRED's gen/layouts folder (FloorPlan<n>-layout.npy: the reachable positions the navigable "
                "cells come from; default ROOT/../../gen/layouts, as in ALFRED's repository), or 'none' for "
                "navigable cells from the expert paths (the earlier builder: evaluated paths carve the map)")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m moca_jax.env", description=(
        "The embedded household simulator's dataset tools: generate ALFRED-format expert "
        "trajectories, replay them, and render an episode."), epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)

    g = sub.add_parser("generate", help="write expert trajectories in ALFRED's layout",
                       epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Write DIR/<split>/<task>/<trial>/traj_data.json and DIR/splits.json "
                                   "(oct21 format, one entry per annotation). train and valid_seen use the "
                                   "seen scenes (valid_seen with new task instances), valid_unseen the "
                                   "held-out scenes. Idempotent: a rerun finishes what is missing.")
    g.add_argument("--out", required=True, type=Path, help="output root DIR")
    g.add_argument("--split", action="append", type=_split_arg, default=[], metavar="NAME=COUNT",
                   help="trajectories per split (repeatable): train=200, valid_seen=40, valid_unseen=40")
    g.add_argument("--seed", type=int, default=0, help="dataset seed (default 0)")
    g.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    g.add_argument("--frame-size", type=int, default=spec.FRAME_SIZE,
                   help="frame size the expert's masks are taken at (default ALFRED's 300)")
    g.add_argument("--quiet", action="store_true", help="no progress bar")
    g.set_defaults(fn=_cmd_generate)

    r = sub.add_parser("replay", help="replay the experts and print success per task type",
                       description="Replay every expert trajectory of a split in the simulator, from its "
                                   "initial state with its own masks, and print success and goal-condition "
                                   "rate per task type (100%% expected). Exit status 1 if any fails.")
    r.add_argument("root", type=Path, help="dataset root DIR (with splits.json)")
    r.add_argument("--split", default="valid_unseen", help="split to replay (default valid_unseen)")
    r.add_argument("--frame-size", type=int, default=spec.FRAME_SIZE, help="render size (default 300)")
    r.add_argument("--json", default="", help="also write the results to this JSON file")
    r.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(fn=_cmd_replay)

    n = sub.add_parser("naming", help="how often the goal and the step instruction name an interaction's target",
                       description="For every interaction of the expert plans and every annotation: does the goal "
                                   "sentence (task_desc) name the class MOCA labels the interaction with, and does "
                                   "the step's instruction (high_descs[high_idx])? A name is one of the "
                                   "simulator's annotator names for the class or its plural, as a whole word "
                                   "(moca_jax.env.language.names_class); on ALFRED's human annotations that is a "
                                   "lower bound, since people also use other words. Prints the percentages per "
                                   "interaction action.")
    n.add_argument("root", type=Path, help="dataset root DIR (<split>/<task>/<trial>/traj_data.json: the "
                                           "simulator's or ALFRED's json_2.1.0)")
    n.add_argument("--split", action="append", dest="splits", metavar="SPLIT",
                   help="split to count (repeatable; default valid_seen and valid_unseen)")
    n.add_argument("--json", type=Path, default=None, help="also write the tables to this JSON file")
    n.add_argument("--quiet", action="store_true", help="no progress bar")
    n.set_defaults(fn=_cmd_naming)

    a = sub.add_parser("alfred-scenes", help="rebuild ALFRED's floor plans from its trajectory files",
                       description="Rebuild every ALFRED floor plan as a simulator Scene: navigable cells from "
                                   "ALFRED's reachable positions (--layouts), blocks where nothing else stops the "
                                   "agent, fixtures at their objectIds sized by class priors and the "
                                   "poses that use them (moca_jax/env/scene/grounded.py). Seen floor plans come "
                                   "from train + valid_seen, valid_unseen's four from valid_unseen alone. Writes "
                                   "OUT/FloorPlan<n>.json and OUT/index.json.")
    a.add_argument("--root", required=True, type=Path, help="ALFRED's json_2.1.0 folder (train/, valid_seen/, ...)")
    a.add_argument("--out", required=True, type=Path, help="output folder for the scene files")
    a.add_argument("--layouts", default="", metavar="DIR", help=LAYOUTS_HELP)
    a.add_argument("--quiet", action="store_true", help="no progress bar")
    a.set_defaults(fn=_cmd_alfred_scenes)

    ar = sub.add_parser("alfred-replay", help="replay ALFRED's experts on the rebuilt floor plans",
                        description="Replay every ALFRED expert trajectory of a split in its rebuilt floor plan "
                                    "(its own initial object poses; interactions through the Env's mask path) "
                                    "and print the fraction reaching all their goal conditions, with each "
                                    "failure counted under the category of its first failing step.")
    ar.add_argument("--root", required=True, type=Path, help="ALFRED's json_2.1.0 folder")
    ar.add_argument("--split", default="valid_seen", choices=("train", "valid_seen", "valid_unseen"),
                    help="split to replay (default valid_seen)")
    ar.add_argument("--scenes", type=Path, default=None,
                    help="scene folder written by alfred-scenes (default: rebuild the split's floor plans now)")
    ar.add_argument("--layouts", default="", metavar="DIR", help=LAYOUTS_HELP + " (when rebuilding)")
    ar.add_argument("--limit", type=int, default=None,
                    help="replay only N trajectories, the first N of the fixed pseudo-random order that "
                         "data.alfred_trajectories takes (a larger N extends a smaller one)")
    ar.add_argument("--examples", type=int, default=0, help="print up to N example failures per category")
    ar.add_argument("--json", type=Path, default=None, help="also write the results to this JSON file")
    ar.add_argument("--quiet", action="store_true", help="no progress bar")
    ar.set_defaults(fn=_cmd_alfred_replay)

    s = sub.add_parser("show", help="render one episode to a GIF or MP4 with instructions and masks",
                       description="Re-render a trajectory's episode and write it as an animated GIF or "
                                   "an MP4 video (by the --out suffix; MP4 is smaller for long episodes), "
                                   "with the goal, the step instruction being followed, the action, and "
                                   "the interaction masks drawn on the frames.")
    s.add_argument("traj", type=Path, help="a trajectory folder DIR/<split>/<task>/<trial> (or its traj_data.json)")
    s.add_argument("--out", required=True, type=Path, help="output .gif or .mp4")
    s.add_argument("--ann", type=int, default=0, help="which annotation's language to show (default 0)")
    s.add_argument("--frame-size", type=int, default=spec.FRAME_SIZE, help="render size (default 300)")
    s.add_argument("--fps", type=float, default=4.0, help="frames per second (default 4)")
    s.add_argument("--png-dir", type=Path, default=None, help="also write every frame as PNG here")
    s.set_defaults(fn=_cmd_show)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.fn(args)
    except (ValueError, FileNotFoundError) as e:  # user errors: one clear line, no traceback
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
