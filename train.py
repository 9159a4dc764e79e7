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
JAX_COORDINATOR_ADDRESS=host:port, JAX_NUM_PROCESSES, JAX_PROCESS_ID; SLURM is detected); only
process 0 writes the run folder, and a killed run is resumed by starting all of them again:
  JAX_COORDINATOR_ADDRESS=127.0.0.1:5432 JAX_NUM_PROCESSES=2 JAX_PROCESS_ID=0 python train.py --distributed ... &
  JAX_COORDINATOR_ADDRESS=127.0.0.1:5432 JAX_NUM_PROCESSES=2 JAX_PROCESS_ID=1 python train.py --distributed ..."""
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
                   help="call jax.distributed.initialize() (multi-host data parallel; see the epilog)")
    p.add_argument("--distributed-timeout", type=int, default=300, metavar="S",
                   help="with several processes: seconds every process may take to reach the coordinator "
                        "(and to wait for the others at exit) before it stops with an error (default 300)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--list-keys", action="store_true",
                   help="print every config key with its default value and exit")
    return p


def finished_message(cfg, run_dir: Path) -> str | None:
    """What to say when `run_dir` already holds this config's finished training, else None
    (then the loop resumes it, or refuses another config)."""
    from moca_jax.config import ConfigError, read_config_json
    from moca_jax.training.checkpoints import RunCheckpoints
    from moca_jax.training.loop import config_differences

    if not (run_dir / "checkpoints" / "latest").is_dir():
        return None
    ckpts = RunCheckpoints(run_dir, create=False)
    try:
        meta = ckpts.meta("latest") or {}
        slots = [s for s in ("best_seen", "best_unseen", "latest") if ckpts.step(s) is not None]
    finally:
        ckpts.close()
    if meta.get("epoch", 0) < cfg.train.epochs or meta.get("index", 0):
        return None
    try:
        if config_differences(read_config_json(run_dir / "config.json"), cfg):
            return None
    except ConfigError:
        return None
    lines = [f"train.py: {run_dir} has finished training: {meta['epoch']} of {cfg.train.epochs} epochs, "
             f"step {meta.get('step')} (checkpoints: {', '.join(slots)}); nothing to do.",
             "next:"]
    if cfg.data.source == "alfred":
        lines += [f"  its validation losses and accuracies are in {run_dir / 'metrics.jsonl'}; ALFRED's own",
                  "  episodes cannot be rolled out here (they need AI2-THOR), so evaluate.py refuses them"]
    else:
        splits = " ".join(f"--split {s}" for s in cfg.data.valid_splits)
        lines.append(f"  python evaluate.py --run {run_dir} {splits}")
    lines += [f"  to train on: the same command with --set train.epochs=N (N > {cfg.train.epochs})",
              "  to start over: the same command with --fresh"]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from moca_jax.config import ConfigError, describe_keys, load_config
    from moca_jax.data.schema import DataError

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

    try:
        # before JAX's first compile (joining compiles a check): JAX decides at it whether to cache
        sharding.enable_compilation_cache(cfg.train.compilation_cache)
        sharding.initialize_distributed(True if args.distributed else None, timeout_s=args.distributed_timeout)
        primary = sharding.is_primary()  # with several processes only process 0 reports
        if args.prepare_only:
            prepared = loop.prepare_once(cfg, progress=not args.no_progress)
            if primary:
                print(prepared.summary())
            return 0
        if not args.fresh:
            done = finished_message(cfg, loop.run_dir_for(cfg, args.run_dir))
            if done:
                if primary:
                    print(done)
                return 0
        run_dir = loop.train(cfg, args.run_dir, progress=not args.no_progress, fresh=args.fresh)
    except (ConfigError, DataError, pipeline.PipelineError, loop.ResumeError, sharding.DistributedError) as e:
        # DataError: a feature file or trajectory found bad mid-run (FeatureError included)
        print(f"train.py: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    if primary:
        print(f"run folder: {run_dir}")
    return 0


if __name__ == "__main__":
    from moca_jax.util import reexec_with_huge_pages

    reexec_with_huge_pages()  # before anything allocates: glibc reads it at start
    sys.exit(main())
