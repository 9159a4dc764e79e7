"""train.py: --help, --list-keys, one-line config errors (exit 2)."""

from __future__ import annotations

import subprocess
import sys

from .helpers import REPO


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(REPO / "train.py"), *args], capture_output=True,
                          text=True, cwd=REPO, timeout=120)


def test_help_lists_options_and_configs():
    proc = _run("--help")
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    for option in ("--config", "--set", "--run-dir", "--fresh", "--list-keys", "--distributed"):
        assert option in out
    for name in ("quick.py", "tiny.py", "paper.py"):
        assert f"configs/{name}" in out
    assert "CPU-sized" in out  # quick.py's first docstring line


def test_list_keys_prints_every_key():
    proc = _run("--list-keys")
    assert proc.returncode == 0, proc.stderr
    assert "train.checkpoint_every = 500" in proc.stdout and "model.fpp = True" in proc.stdout


def test_config_errors_are_one_line_exit_2():
    for args, needle in ((["--set", "train.bogus=1"], "train.bogus"),
                         (["--set", "train.batch_size=many"], "train.batch_size"),
                         (["--config", "configs/nope.py"], "nope.py")):
        proc = _run("--config", "configs/tiny.py", *args) if args[0] == "--set" else _run(*args)
        assert proc.returncode == 2, (args, proc.stderr)
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and needle in lines[0], proc.stderr
