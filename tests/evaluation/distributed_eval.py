"""`evaluate.py` over the fake environment, for the multi-process tests: the command line, the
distributed start and the runner run as they do for a user; only the runner's `env_factory` is
the fake one (tests/evaluation/fakes.py: no rendering).

    python -m tests.evaluation.distributed_eval [--kill-after-groups K] -- EVALUATE_PY_ARGS...

`--kill-after-groups K` ends the process with SIGKILL right after its K-th group was written (a
kill -9: no results.json, no clean-up).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
FAKE = "tests.evaluation.fakes:FakeEnv"


def main(argv: list[str]) -> int:
    split = argv.index("--") if "--" in argv else len(argv)
    p = argparse.ArgumentParser()
    p.add_argument("--kill-after-groups", type=int)
    args = p.parse_args(argv[:split])

    sys.path.insert(0, str(REPO))
    # after the path insert (evaluate.py lives at the repository root); this is a subprocess entry point
    import evaluate
    from moca_jax.evaluation import runner, store

    if args.kill_after_groups:
        append, written = store.ResultsLog.append, []

        def append_then_kill(self, records):
            append(self, records)
            written.append(1)
            if len(written) == args.kill_after_groups:
                os.kill(os.getpid(), signal.SIGKILL)

        store.ResultsLog.append = append_then_kill
    run = runner.evaluate
    runner.evaluate = lambda cfg, **kw: run(cfg, **kw, env_factory=FAKE)
    return evaluate.main(argv[split + 1:])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
