"""`train.py` on synthetic data, for the multi-process tests: the command line, the distributed
start and the loop run as they do for a user; only `pipeline.prepare` is replaced by
`helpers.make_synthetic_prepared` (random trajectories, compiled in seconds).

    python -m tests.training.synthetic_train DATA_DIR [--kill-at STEP] -- TRAIN_PY_ARGS...

Prints one JSON line, `{"process": i, "processes": n, "first_step": s, "rc": rc}` (`first_step`: the
first step this process ran, so a resumed run shows where it resumed). `--kill-at STEP` ends the
process with SIGKILL right after that step (no checkpoint, no clean-up: a kill -9).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def main(argv: list[str]) -> int:
    split = argv.index("--") if "--" in argv else len(argv)
    p = argparse.ArgumentParser()
    p.add_argument("data_dir")
    p.add_argument("--kill-at", type=int)
    args = p.parse_args(argv[:split])
    train_args = argv[split + 1:]

    sys.path.insert(0, str(REPO))
    # after the path insert (train.py lives at the repository root); this is a subprocess entry point
    import train
    from moca_jax import pipeline
    from moca_jax.training import loop

    from tests.training.helpers import make_synthetic_prepared

    # each process its own copy (vocab.json is written): as readers of one shared data root would
    data_dir = Path(args.data_dir) / f"p{os.environ.get('JAX_PROCESS_ID', '0')}"
    data_dir.mkdir(parents=True, exist_ok=True)
    pipeline.prepare = lambda cfg, progress=True: make_synthetic_prepared(data_dir)
    steps: list[int] = []

    def on_step(step: int) -> None:
        steps.append(step)
        if step == args.kill_at:
            os.kill(os.getpid(), signal.SIGKILL)

    run_loop = loop.train
    loop.train = lambda *a, **kw: run_loop(*a, on_step=on_step, **kw)
    rc = train.main(train_args)
    import jax  # left after train.main: this entry point lets train.py set JAX up first

    print(json.dumps({"process": jax.process_index(), "processes": jax.process_count(),
                      "first_step": steps[0] if steps else None, "rc": rc}), flush=True)
    return rc


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
