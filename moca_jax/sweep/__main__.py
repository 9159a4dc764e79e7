"""`python -m moca_jax.sweep --preset NAME [--seeds N] [--config FILE] [--set KEY=VALUE ...]`."""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from moca_jax.config import ConfigError, config_hash, load_config, to_dict
from moca_jax.sweep.execution import PROGRESS_ENV, allowed_jobs, execute, group_units
from moca_jax.sweep.planning import SweepError, plan, seeds_for
from moca_jax.sweep.presets import PRESETS
from moca_jax.sweep.reports import markdown, summarise
from moca_jax.util import format_table, write_json, write_text

# The project keeps its sweeps' results here, committed (results/README.md).
KEEP_DEFAULT = "results/sweep"


def build_parser() -> argparse.ArgumentParser:
    lines = []
    for p in PRESETS.values():
        lines.append(f"  {p.name:8s} {p.title}")
        for r in p.rows:
            lines.append(f"             {r.key:11s} {r.label:20s} {' '.join(r.overrides) or '(the config as is)'}")
    parser = argparse.ArgumentParser(
        prog="python -m moca_jax.sweep",
        description="Train and evaluate every row of one of the paper's ablation tables over several "
                    "seeds, and print it beside the paper's numbers. Finished runs are cached and "
                    "never recomputed; an interrupted sweep resumes.\n\npresets and rows:\n" + "\n".join(lines),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--preset", required=True, choices=list(PRESETS), help="which table")
    parser.add_argument("--config", default="configs/sweep.py",
                        help="base config file (default: %(default)s, sized for Table 3's 24 runs in about "
                             "8.5 hours of a 2-core CPU; configs/quick.py is cheaper but completes too few "
                             "tasks to tell the rows apart)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="dotted override applied to the base config before each row's own (repeatable)")
    parser.add_argument("--seeds", type=int, default=1, help="seeds per row: train.seed, train.seed+1, ... (default 1)")
    parser.add_argument("--rows", default="", help="comma-separated row keys to run (default: all rows)")
    parser.add_argument("--jobs", type=int, default=1,
                        help="runs in parallel processes (clamped to what free memory allows; default 1)")
    parser.add_argument("--in-process", action="store_true",
                        help="run every run in this process instead of a fresh process per run "
                             "(quicker to start; for a few small runs only: compiled code "
                             "accumulates, and a long sweep exhausts the process's memory maps)")
    parser.add_argument("--job-mem-gb", type=float, default=3.0,
                        help="memory one parallel run is assumed to need, for clamping --jobs (default 3)")
    parser.add_argument("--out", default="",
                        help="sweep folder for the table (default sweeps/<preset>-<config name>[-<hash of the --set "
                             "overrides>])")
    parser.add_argument("--cache", default="",
                        help="run cache shared by all sweeps (default <train.runs_dir>/sweep)")
    parser.add_argument("--keep", default=KEEP_DEFAULT,
                        help="folder, meant for version control, that gets each finished run's small result files "
                             "(markers, results.json, metrics.jsonl; never checkpoints) as it finishes, in the "
                             "cache's layout; runs found there are not recomputed, and --collect reads them "
                             "where the cache lacks them ('' = keep none; default %(default)s)")
    parser.add_argument("--dry-run", action="store_true",
                        help="list the rows, their configs and cache state; run nothing")
    parser.add_argument("--collect", action="store_true",
                        help="compute nothing: print and write the table from the runs already cached "
                             "(e.g. while the sweep still runs in another process), and copy their "
                             "result files to the keep folder")
    parser.add_argument("--no-progress", action="store_true",
                        help="no progress bars (neither the sweep's nor its runs')")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.seeds < 1:
        print("error: --seeds must be at least 1", file=sys.stderr)
        return 2
    try:
        base = load_config(args.config, args.overrides)
        preset = PRESETS[args.preset]
        row_keys = [k.strip() for k in args.rows.split(",") if k.strip()]
        # A --set of a key that a row sets would be silently overwritten: say so.
        row_set = {o.split("=")[0] for r in preset.rows for o in r.overrides}
        clash = sorted(row_set & {o.split("=")[0].strip() for o in args.overrides})
        if clash:
            print(f"warning: --set {', '.join(clash)} is overridden by the rows of preset {preset.name}",
                  file=sys.stderr)
        seeds = seeds_for(base.train.seed, args.seeds)
        cache = Path(args.cache or os.path.join(base.train.runs_dir, "sweep"))
        # With --set the base differs from the config file's: its own folder, not the same table's.
        default_out = f"{preset.name}-{base.name}" + (f"-{config_hash(base)[:8]}" if args.overrides else "")
        out = Path(args.out or os.path.join("sweeps", default_out))
        units = plan(preset, base, seeds, cache, row_keys, Path(args.keep) if args.keep else None)
    except (ConfigError, SweepError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2

    splits = tuple(base.data.valid_splits)
    if args.dry_run:
        listing = [{"row": u.row.key, "label": u.row.label, "seed": u.seed,
                    "overrides": " ".join(u.row.overrides) or "-", "run": u.train_key, "eval": u.eval_key,
                    "state": ("done" if u.trained else "kept") if u.evaluated else
                    ("trained" if u.trained else ("partial" if u.run_dir.exists() else "todo"))}
                   for u in units]
        print(f"{preset.title}: {len(units)} runs, {len(group_units(units))} trainings, cache {cache}\n")
        print(format_table(listing))
        return 0

    t0 = time.time()
    jobs = allowed_jobs(args.jobs, args.job_mem_gb)
    if jobs < args.jobs:
        print(f"note: --jobs {args.jobs} lowered to {jobs} (free memory / --job-mem-gb)", file=sys.stderr)
    cached = sum(1 for u in units if u.evaluated)
    earlier = os.environ.get(PROGRESS_ENV)
    if args.no_progress:  # also the runs' own bars, in this and every worker process
        os.environ[PROGRESS_ENV] = "0"
    try:
        if args.collect:
            records = []
            for u in units:  # the keep folder brought up to date with what the cache holds
                if u.evaluated:
                    u.keep()
        else:
            records = execute(units, jobs=jobs, progress=not args.no_progress, isolate=not args.in_process)
    except SweepError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    finally:
        if earlier is None:
            os.environ.pop(PROGRESS_ENV, None)
        else:
            os.environ[PROGRESS_ENV] = earlier
    errors = {(r["train_key"], r["eval_key"]): r["error"] for r in records if "error" in r}
    summary_rows = summarise(preset, units, splits, errors)
    meta = {"preset": preset.name, "title": preset.title, "config": args.config,
            "overrides": args.overrides, "seeds": seeds, "cache": str(cache), "keep": args.keep,
            "wall_s": time.time() - t0, "computed": len(units) - cached, "cached": cached,
            "total": len(units), "collect": args.collect,
            "finished": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "base_config": to_dict(base)}
    write_json(out / "sweep.json", {**meta, "rows": summary_rows}, sort_keys=False)
    text = markdown(preset, summary_rows, splits, meta)
    write_text(out / "table.md", text)
    print()
    print(text)
    print(f"written: {out / 'table.md'} and {out / 'sweep.json'}")
    for (tk, ek), err in errors.items():
        print(f"error in run {tk} (eval {ek}): {err}", file=sys.stderr)
    return 1 if errors else 0


if __name__ == "__main__":
    from moca_jax.util import reexec_with_huge_pages

    reexec_with_huge_pages()  # before anything allocates: glibc reads it at start
    raise SystemExit(main())
