"""`train.py --distributed` as two processes on this machine, joined over loopback (gloo CPU
collectives): the same run as one process with 2 forced devices; killed, both resume at the
same step; a coordinator out of reach or a wrong JAX_NUM_PROCESSES is one error, soon."""

from __future__ import annotations

import json
import subprocess
import threading
import time

import numpy as np

from moca_jax.training.checkpoints import read_metrics
from tests.conftest import xla_flags
from tests.multiprocess import check_ok, finish, needs_gloo, start, start_one

from .helpers import assert_same_losses, latest_checkpoint, make_tiny_overrides

# 16 synthetic samples / batch 4: one epoch of 4 steps; `latest` saved at steps 2 and 4. The kill
# comes before the epoch's validation, so the killed run compiles no eval step (CI time).
KILL_AT = 3  # after step 3: the last checkpoint is step 2, inside the log window of steps 1-3
WAIT_S = 300  # a bound on every wait, far above what it takes (about 40 s alone on 2 cores)


def _train(tmp_path, name: str, *extra: str) -> list[str]:
    """`python -m tests.training.synthetic_train` (train.py on synthetic data) into run `name`."""
    sets = [a for o in make_tiny_overrides(tmp_path, "train.epochs=1", "train.log_every=3",
                                           "train.checkpoint_every=2") for a in ("--set", o)]
    return ["-m", "tests.training.synthetic_train", str(tmp_path / f"data_{name}"), *extra, "--",
            "--config", "configs/tiny.py", *sets, "--run-dir", str(tmp_path / name), "--no-progress"]


DISTRIBUTED = ["--distributed", "--distributed-timeout", "120"]


class BackgroundRuns:
    """The reference (1 process, 2 forced devices), then the first 2-process run, killed after
    step KILL_AT. conftest starts them with the reference run of the shared training fixtures,
    so that they compile beside the other tests (CI time). The 2-process run starts once the
    reference has finished: its process 0 then finds the compiled steps in the shared cache
    (process 1 compiles anyway)."""

    def __init__(self, tmp_path):
        self.tmp_path, self.killed, self._stopped = tmp_path, [], False
        self.ref = start_one(_train(tmp_path, "ref"),
                             env={"XLA_FLAGS": xla_flags("--xla_force_host_platform_device_count=2")})
        self._thread = threading.Thread(target=self._start_killed_run, daemon=True)
        self._thread.start()

    def _start_killed_run(self) -> None:
        try:
            self.ref.popen.wait(timeout=WAIT_S)
        except subprocess.TimeoutExpired:
            return  # the test reports the reference as late
        if not self._stopped:
            self.killed = start(_train(self.tmp_path, "two", "--kill-at", str(KILL_AT)) + DISTRIBUTED, 2)

    def wait_killed_run(self):
        deadline = time.monotonic() + 2 * WAIT_S
        self._thread.join(timeout=WAIT_S)
        assert self.killed, "the reference run did not finish in time:\n" + self.ref.wait(0).stderr[-3000:]
        return finish(self.killed, deadline - time.monotonic())

    def stop(self) -> None:
        self._stopped = True
        self.ref.kill()
        self._thread.join(timeout=10)
        for proc in self.killed:
            proc.kill()


@needs_gloo
def test_two_processes_equal_two_devices_and_resume_together(multiprocess_runs):
    tmp_path = multiprocess_runs.tmp_path
    killed = multiprocess_runs.wait_killed_run()
    assert [f.returncode for f in killed] == [-9, -9], [f.stderr[-2000:] for f in killed]
    assert latest_checkpoint(tmp_path / "two")[1]["step"] == KILL_AT - 1

    resumed = check_ok(finish(start(_train(tmp_path, "two") + DISTRIBUTED, 2), WAIT_S))
    reports = [json.loads(f.stdout.strip().splitlines()[-1]) for f in resumed]
    # both joined one run of 2 processes and went on from the checkpoint of step 2
    assert [(r["process"], r["processes"], r["first_step"]) for r in reports] == [(0, 2, KILL_AT), (1, 2, KILL_AT)]
    assert "run folder:" in resumed[0].stdout and "run folder:" not in resumed[1].stdout
    check_ok(finish([multiprocess_runs.ref], WAIT_S))

    one, two = tmp_path / "ref", tmp_path / "two"
    # one writer: the same files as the 1-process run, one checkpoint per slot, no duplicated line
    assert sorted(p.name for p in two.iterdir()) == sorted(p.name for p in one.iterdir())
    for slot in ("latest", "best_seen", "best_unseen"):
        assert [p.name for p in (two / "checkpoints" / slot).iterdir()] == \
            [p.name for p in (one / "checkpoints" / slot).iterdir()], slot
    m1, m2 = read_metrics(one), read_metrics(two)
    assert [(r["kind"], r["step"]) for r in m2] == [(r["kind"], r["step"]) for r in m1]
    assert_same_losses(m2, m1, rtol=1e-5)
    p1, p2 = latest_checkpoint(one)[0], latest_checkpoint(two)[0]
    assert p1.keys() == p2.keys()
    for k in p1:  # the same all-reduce over 2 devices either way; tolerance as in test_sharding
        np.testing.assert_allclose(p2[k], p1[k], rtol=1e-3, atol=2e-4, err_msg=k)


@needs_gloo
def test_unreachable_coordinator_and_wrong_process_count_are_one_error(tmp_path):
    args = ["train.py", "--distributed", "--distributed-timeout", "3", "--config", "configs/tiny.py",
            "--set", f"data.root={tmp_path / 'nothing'}", "--no-progress"]
    t0 = time.monotonic()
    alone = start(args, 1, num_processes=[2], ids=[1])  # process 1 of 2: nobody listens at the port
    mismatched = start(args, 2, num_processes=[2, 3])  # process 1 was told there are 3
    done = finish(alone + mismatched, 60)
    assert time.monotonic() - t0 < 45  # the 3 s timeout, plus start-up on a busy machine

    for f, needle in zip(done, ["could not join the multi-process run", "disagree on JAX_NUM_PROCESSES",
                                "disagree on JAX_NUM_PROCESSES"]):
        errors = [line for line in f.stderr.splitlines() if line.startswith("train.py: error:")]
        assert f.returncode == 2 and len(errors) == 1 and needle in errors[0], f.stderr[-3000:]
        assert "Traceback" not in f.stderr
    assert "127.0.0.1:" in done[0].stderr and "JAX_COORDINATOR_ADDRESS" in done[0].stderr
    assert "process 0: 2, process 1: 3" in done[1].stderr
