"""Evaluate an agent in the simulator with ALFRED's metrics and print the paper's tables.

    python evaluate.py --run runs/quick --split valid_seen --split valid_unseen [--workers N]
    python evaluate.py --agent expert --data data/sim_quick --split valid_seen     # 100 %
    python evaluate.py --agent expert_ocl --config configs/quick.py --split valid_seen  # OCL's ceiling
    python evaluate.py --agent random --data data/sim_quick --split valid_seen

Results go to <run>/eval/ (or --out): one JSON line per episode as it finishes (so an
interrupted evaluation resumes where it stopped), results.json, failures.md (how the episodes
ended, their first failed actions and error categories, per task type; `python -m
moca_jax.evaluation.failures DIR` makes it from existing logs), and optional videos/actions.
On ALFRED's trajectories replayed on rebuilt floor plans (data.source=alfred_grounded) the Task
column counts the annotations of the trajectories the replay dropped as failed episodes, as the
paper scores every annotation; "Task (kept)" beside it is the rate over the kept episodes.

Several processes (on one machine or on hosts sharing the output folder) split the episodes:
start the same command in each with --distributed and JAX_COORDINATOR_ADDRESS=host:port,
JAX_NUM_PROCESSES=N, JAX_PROCESS_ID=i. Process i appends to <split>.part<i>.jsonl (process 0 to
<split>.jsonl), process 0 prints the merged table; restart all of them to resume a killed run.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def parse_args(argv=None):
    p = argparse.ArgumentParser(
        prog="python evaluate.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", help="run folder written by train.py (needed for --agent model)")
    p.add_argument("--agent", choices=("model", "expert", "expert_ocl", "random"), default="model",
                   help="the trained model (default), the expert's plan with ground-truth masks, "
                        "the expert's plan with the masks OCL + IA pick for the gold class from "
                        "eval.mask_generator (the ceiling localisation puts on a model), "
                        "or uniformly random actions")
    p.add_argument("--data", help="ALFRED-layout data root (default: the config's data.root)")
    p.add_argument("--split", action="append", default=None,
                   help="split to evaluate (repeatable; default: the config's data.valid_splits)")
    p.add_argument("--config", help="config file for --agent expert/random (default: built-in defaults); "
                   "with --run the run's own config.json is used")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="config override, e.g. --set eval.oe=paper --set eval.ia=false (repeatable)")
    p.add_argument("--preset", choices=("valid", "leaderboard"),
                   help="step limits: 'valid' = MOCA's validation (400 steps), "
                        "'leaderboard' = ALFRED's leaderboard (1000 steps); max_fails 10 in both")
    p.add_argument("--which", default="best_seen", choices=("best_seen", "best_unseen", "latest"),
                   help="checkpoint of the run to evaluate")
    p.add_argument("--workers", type=int, help="parallel worker processes (eval.workers)")
    p.add_argument("--batch-episodes", type=int,
                   help="episodes stepped in lockstep per worker: one batched model call per step")
    p.add_argument("--max-episodes", type=int, help="at most this many episodes per split (eval.max_episodes)")
    p.add_argument("--subgoals", action="store_true", help="also run ALFRED's subgoal evaluation")
    p.add_argument("--out", help="output folder (default: <run>/eval, or <data>/eval/<agent>)")
    p.add_argument("--fresh", action="store_true", help="discard earlier results in the output folder")
    p.add_argument("--export-actions", metavar="FILE",
                   help="write ALFRED's leaderboard action dump {split: [{task_id: [api actions]}]}")
    p.add_argument("--video", type=int, default=0, metavar="K",
                   help="write the first K episodes as videos (frames, instruction, action, class, mask)")
    p.add_argument("--video-format", choices=("gif", "mp4"), default="gif",
                   help="the videos' format (default gif; mp4 is smaller for long episodes)")
    p.add_argument("--distributed", action="store_true",
                   help="one of several processes that split the episodes (jax.distributed: see above)")
    p.add_argument("--distributed-timeout", type=int, default=300, metavar="S",
                   help="with --distributed: seconds every process may take to reach the coordinator")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    from moca_jax.config import Config, ConfigError, apply_overrides, load_config, read_config_json
    from moca_jax.data.schema import DataError
    from moca_jax.evaluation import export, failures, report, runner

    primary = True
    try:
        if args.distributed:
            from moca_jax.training import sharding

            try:
                sharding.initialize_distributed(True, timeout_s=args.distributed_timeout)
            except sharding.DistributedError as e:
                raise runner.EvalError(str(e)) from None
            primary = sharding.is_primary()
        if args.agent == "model":
            if not args.run:
                raise runner.EvalError("--agent model needs --run RUN_DIR (or use --agent expert/random)")
            if args.config:
                raise runner.EvalError("--config is for --agent expert/random; a run uses its own "
                                       "config.json (change evaluation settings with --set eval.KEY=VALUE)")
            cfg_path = Path(args.run) / "config.json"
            if not cfg_path.is_file():
                raise runner.EvalError(f"{args.run!r} is not a run folder (no config.json)")
            cfg = read_config_json(cfg_path)
            if cfg.data.source == "alfred" and not args.data:
                raise runner.EvalError(
                    f"run {args.run!r} was trained on ALFRED's own data (data.source='alfred', "
                    f"{cfg.data.root}): its episodes need AI2-THOR, which cannot run here, so they cannot be "
                    f"rolled out. Its validation losses and action accuracies per epoch are in "
                    f"{Path(args.run) / 'metrics.jsonl'}; rollouts (SR, GC, PLW) need a run trained on the "
                    f"simulator's data (e.g. python train.py --config configs/quick.py)")
        else:
            cfg = load_config(args.config) if args.config else Config()
        cfg = runner.apply_preset(cfg, args.preset)
        overrides = list(args.set)
        if args.max_episodes is not None:
            overrides.append(f"eval.max_episodes={args.max_episodes}")
        cfg = apply_overrides(cfg, overrides)
        splits = args.split or list(cfg.data.valid_splits)
        results = runner.evaluate(
            cfg, run_dir=args.run, agent=args.agent, data_root=args.data, splits=splits,
            out_dir=args.out, workers=args.workers, subgoals=args.subgoals,
            batch_episodes=args.batch_episodes, which=args.which, video=args.video,
            video_format=args.video_format, fresh=args.fresh, progress=not args.no_progress,
            distributed=args.distributed)
    except (ConfigError, DataError, runner.EvalError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out_dir = Path(args.out) if args.out else runner.default_out_dir(args.run, args.data or cfg.data.root,
                                                                     args.agent)
    if not primary:  # process 0 prints the merged results
        return 0
    name = Path(args.run).name if args.run else args.agent
    print(report.format_report(results, name))
    if args.export_actions:
        export.export_actions({s: runner.load_records(out_dir, s) for s in splits}, args.export_actions)
        print(f"\nleaderboard actions: {args.export_actions}")
    print(f"\nresults: {out_dir / runner.RESULTS_FILE}")
    print(f"failures (how episodes ended, their first failed actions): {out_dir / failures.FAILURES_FILE}")
    return 0


if __name__ == "__main__":
    from moca_jax.util import reexec_with_huge_pages

    reexec_with_huge_pages()  # before anything allocates: glibc reads it at start
    raise SystemExit(main())
