"""Two sweeps on one cache at once: two processes on this machine, as two machines on a shared
filesystem would run. The per-run locks (sweep.execution) give every run to one of them, each
reports the runs the other holds as busy, and a later `--collect` assembles the whole table,
equal to one sweep's. Stand-in trainer and evaluator (tests/test_sweep.py's), slowed so that
the two overlap."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

from moca_jax.sweep import execution
from moca_jax.sweep.__main__ import main as sweep_main
from tests import test_sweep

REPO = Path(__file__).resolve().parents[1]
TRAIN_S = 1.5  # each stand-in training: long enough that the other sweep finds its lock held


def _slow_train(cfg, run_dir):
    time.sleep(TRAIN_S)
    return test_sweep.fake_train(cfg, run_dir)


def _sweep_with_stand_ins(argv: list[str]) -> int:
    """One sweep process (`python -c`): the stand-ins, then a start line shared with the other
    sweep (both wait for both `ready` files, at most 60 s), then the sweep."""
    execution.run_training = _slow_train
    execution.run_evaluation = test_sweep.fake_evaluate
    execution.run_prepare = test_sweep.fake_prepare
    execution.run_segmenter = test_sweep.fake_segmenter
    ready = Path(argv.pop(0))
    ready.mkdir(parents=True, exist_ok=True)
    (ready / str(os.getpid())).write_text("")
    deadline = time.monotonic() + 60
    while len(list(ready.iterdir())) < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    return sweep_main(argv)


def _argv(tmp_path, out: str, *extra: str) -> list[str]:
    return ["--preset", "streams", "--config", test_sweep.TINY, "--cache", str(tmp_path / "cache"),
            "--keep", str(tmp_path / "keep"), "--out", str(tmp_path / out), "--no-progress", "--in-process", *extra]


def test_two_sweeps_share_one_cache(tmp_path, monkeypatch):
    code = "import sys; from tests.test_sweep_multiprocess import _sweep_with_stand_ins as s; sys.exit(s(sys.argv[1:]))"
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    procs = [subprocess.Popen([sys.executable, "-c", code, str(tmp_path / "ready"), *_argv(tmp_path, f"out{i}")],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=REPO)
             for i in range(2)]
    done = [p.communicate(timeout=120) for p in procs]
    # each sweep: its own runs computed, the other's reported busy (exit 1), or none left (exit 0)
    assert all(p.returncode in (0, 1) for p in procs), [err[-2000:] for _, err in done]

    calls = test_sweep.logged_calls(tmp_path / "cache", "train_calls.log")
    runs = [c.split()[0] for c in calls]
    assert len(runs) == 4 and len(set(runs)) == 4  # the 4 rows' runs, each trained once
    assert len({c.split()[1] for c in calls}) == 2  # by both sweeps
    assert any("busy: another sweep" in err for _, err in done)  # they met on a run one of them held

    # the whole table, from the cache alone, equals one sweep's
    for name, fake in (("run_training", test_sweep.fake_train), ("run_evaluation", test_sweep.fake_evaluate),
                       ("run_prepare", test_sweep.fake_prepare), ("run_segmenter", test_sweep.fake_segmenter)):
        monkeypatch.setattr(execution, name, fake)
    assert sweep_main(_argv(tmp_path, "all", "--collect")) == 0
    assert len(test_sweep.logged_calls(tmp_path / "cache", "train_calls.log")) == 4  # nothing recomputed
    rc, _, alone = test_sweep._run(tmp_path / "alone", "--preset", "streams")
    assert rc == 0
    both = json.loads((tmp_path / "all" / "sweep.json").read_text())["rows"]
    one = json.loads((alone / "sweep.json").read_text())["rows"]
    assert [r["summary"] for r in both] == [r["summary"] for r in one]
