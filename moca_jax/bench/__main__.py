"""Run benchmarks and print one table per benchmark: `python -m moca_jax.bench [NAME] [options]`."""

from __future__ import annotations

import argparse
import importlib
import sys

from moca_jax.bench import BENCHMARKS
from moca_jax.bench.table import format_table


def _load(name: str):
    try:
        return importlib.import_module(f"moca_jax.bench.{name}")
    except ModuleNotFoundError as e:
        if e.name == f"moca_jax.bench.{name}":
            return None
        raise


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    names = [a for a in argv[:1] if a in BENCHMARKS]
    parser = argparse.ArgumentParser(
        prog="python -m moca_jax.bench",
        description="Benchmarks that print tables. With no NAME, runs the whole suite.\n\n"
        + "\n".join(f"  {n:9s} {d}" for n, d in BENCHMARKS.items()),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("name", nargs="?", choices=list(BENCHMARKS), help="one benchmark (default: all)")
    parser.add_argument("--config", action="append", default=None,
                        help="config file(s) to benchmark (repeatable; each benchmark says its default)")
    parser.add_argument("--batch", type=int, action="append", default=None,
                        help="batch size(s) (repeatable; each benchmark says its default)")
    parser.add_argument("--repeats", type=int, default=10, help="timed repetitions per figure (median reported)")
    parser.add_argument("--warmup", type=int, default=2, help="untimed repetitions before timing")
    modules = {n: _load(n) for n in (names or BENCHMARKS)}
    for module in modules.values():
        if module is not None and hasattr(module, "add_arguments"):
            module.add_arguments(parser)
    args = parser.parse_args(argv)
    for name, module in modules.items():
        if module is None:
            print(f"[{name}] not available yet (no module moca_jax.bench.{name})")
            continue
        rows = module.run(args)
        print(f"\n## {name}: {BENCHMARKS[name]}\n")
        print(format_table(rows))
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
