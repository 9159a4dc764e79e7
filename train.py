"""Train MOCA: builds whatever is missing (simulator data, preprocessing, encoder, features),
then trains into a run folder, resuming it if it holds a checkpoint."""

from __future__ import annotations

import argparse
import ast
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent
CONFIGS = REPO / "configs"


def _config_summaries() -> str:
    lines = []
    for path in sorted(CONFIGS.glob("*.py")):
        try:
            doc = ast.get_docstring(ast.parse(path.read_text())) or ""
        except SyntaxError:
            doc = "(does not parse)"
        first = doc.strip().splitlines()[0] if doc.strip() else ""
        lines.append(f"  configs/{path.name:<16} {first}")
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    epilog = f"""configs:
{_config_summaries()}

examples:
  python train.py --config configs/quick.py
  python train.py --config configs/quick.py --set model.fpp=false --run-dir runs/quick_no_fpp
  python train.py --config configs/tiny.py --set train.epochs=1 --fresh
  XLA_FLAGS=--xla_force_host_platform_device_count=4 python train.py --config configs/quick.py

The run folder (default <train.runs_dir>/<name>, i.e. runs/<config name>) gets config.json,
vocab.json, metrics.jsonl and checkpoints/{{latest,best_seen,best_unseen}}. Running the same
command again resumes from checkpoints/latest and gives the same result as an uninterrupted run;
a different config is refused (use --fresh or another --run-dir). `--list-keys` prints every
config key with its default. Multi-host: start one process per host with --distributed (or set
JAX_COORDINATOR_ADDRESS=host:port, JAX_NUM_PROCESSES, JAX_PROCESS_ID; SLURM is detected)."""
    p = argparse.ArgumentParser(
        prog="train.py", description=__doc__, epilog=epilog,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", default=str(CONFIGS / "quick.py"),
                   help="config file defining get_config() (default: configs/quick.py)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config value, dotted (e.g. train.batch_size=8, "
                        "model.fpp=false); repeatable")
    p.add_argument("--run-dir", default=None,
                   help="run folder (default: <train.runs_dir>/<name>)")
    p.add_argument("--fresh", action="store_true",
                   help="discard the run folder's checkpoints and metrics and start over")
    p.add_argument("--prepare-only", action="store_true",
                   help="build the data, encoder and features, then stop")
    p.add_argument("--distributed", action="store_true",
                   help="call jax.distributed.initialize() (multi-host data parallel)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--list-keys", action="store_true",
                   help="print every config key with its default value and exit")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from moca_jax.config import ConfigError, describe_keys, load_config

    if args.list_keys:
        print(describe_keys())
        return 0
    try:
        cfg = load_config(args.config, args.overrides)
    except ConfigError as e:
        print(f"train.py: error: {e}", file=sys.stderr)
        return 2

    from moca_jax import pipeline
    from moca_jax.training import loop, sharding

    sharding.initialize_distributed(True if args.distributed else None)
    try:
        if args.prepare_only:
            prepared = pipeline.prepare(cfg, progress=not args.no_progress)
            print(prepared.summary())
            return 0
        run_dir = loop.train(cfg, args.run_dir, progress=not args.no_progress, fresh=args.fresh)
    except (ConfigError, pipeline.PipelineError, loop.ResumeError) as e:
        print(f"train.py: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    print(f"run folder: {run_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
