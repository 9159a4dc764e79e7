"""The benchmark suite runner: tables, the timing helper, failures that do not stop the suite.

No figure is asserted here: speed is only ever printed by the benchmarks.
"""

from __future__ import annotations

import json
import sys
import types
from pathlib import Path

import pytest

import moca_jax.bench.__main__ as bench_main
from moca_jax.bench import measure, peak_rss_mb

REPO = Path(__file__).resolve().parents[1]


def test_measure_warms_up_then_times():
    calls = []
    result = measure(lambda: calls.append(1), repeats=5, warmup=2)
    assert len(calls) == 7
    assert result["repeats"] == 5
    assert result["min_s"] <= result["median_s"] <= result["max_s"]
    with pytest.raises(ValueError, match="repeats"):
        measure(lambda: None, repeats=0, warmup=0)
    assert peak_rss_mb() > 1.0


def _make_fake_module(rows=None, error=None):
    mod = types.ModuleType("fake_bench")

    def add_arguments(parser):
        parser.add_argument(f"--fake-{id(mod)}", default=0)

    def run(args):
        if error:
            raise error
        return rows

    mod.add_arguments, mod.run = add_arguments, run
    return mod


@pytest.fixture
def fake_suite(monkeypatch):
    fakes = {"good": _make_fake_module(rows=[{"what": "step", "ms": 1.5}]),
             "bad": _make_fake_module(error=RuntimeError("boom")),
             "later": _make_fake_module(rows=[{"what": "after the failure", "ms": 2.0}])}
    monkeypatch.setattr(bench_main, "BENCHMARKS", {n: n for n in [*fakes, "notyet"]})
    for name, mod in fakes.items():
        monkeypatch.setitem(sys.modules, f"moca_jax.bench.{name}", mod)
    return fakes


def test_a_failing_benchmark_does_not_stop_the_suite(fake_suite, tmp_path, capsys):
    out_json = tmp_path / "bench.json"
    rc = bench_main.main(["--in-process", "--json", str(out_json)])
    assert rc == 1  # the failure is reported in the exit status ...
    out = capsys.readouterr().out
    assert "ERROR in benchmark bad: RuntimeError: boom" in out
    assert "after the failure" in out  # ... but the benchmarks after it still ran
    assert "not available yet" in out
    data = json.loads(out_json.read_text())
    assert {n: r["status"] for n, r in data.items()} == {"good": "ok", "bad": "error", "later": "ok",
                                                        "notyet": "missing"}
    assert data["good"]["rows"] == [{"what": "step", "ms": 1.5}]
    summary = out.split("## suite summary")[1]
    assert "| bad " in summary and "error" in summary


def test_an_unknown_benchmark_name_is_one_clear_error(fake_suite, capsys):
    assert bench_main.main(["nosuch"]) == 2
    assert "unknown benchmark(s) nosuch" in capsys.readouterr().err


def test_isolated_run_survives_a_killed_process(monkeypatch, tmp_path, capsys):
    crash = [sys.executable, "-c", "import os, signal; os.kill(os.getpid(), signal.SIGKILL)"]
    monkeypatch.setattr(bench_main, "_child_argv", lambda argv, name, path: crash)
    status, rows, peak = bench_main.run_isolated("train", [], str(tmp_path / "x.json"))
    assert status == "error" and rows == []
    assert "died" in capsys.readouterr().out


def test_isolated_run_reads_the_child_results(monkeypatch, tmp_path):
    path = tmp_path / "r.json"
    script = ("import json, sys; json.dump({'env': {'status': 'ok', 'rows': [{'x': 1}]}}, "
              f"open({str(path)!r}, 'w'))")
    monkeypatch.setattr(bench_main, "_child_argv", lambda argv, name, p: [sys.executable, "-c", script])
    status, rows, peak = bench_main.run_isolated("env", [], str(path))
    assert (status, rows) == ("ok", [{"x": 1}])
    assert peak > 0


def test_child_argv_forwards_options_but_not_names():
    argv = ["env", "train", "--repeats", "3", "--json", "all.json", "--config", "configs/tiny.py"]
    child = bench_main._child_argv(argv, "train", "/tmp/t.json")
    assert child[1:] == ["-m", "moca_jax.bench", "train", "--in-process", "--json", "/tmp/t.json",
                         "--repeats", "3", "--config", "configs/tiny.py"]


@pytest.mark.skipif(bench_main._load("env") is None, reason="moca_jax.bench.env not written yet")
def test_cheapest_benchmark_smoke(capsys):
    """The env benchmark on the tiny config, one repeat: it runs and prints a non-empty table."""
    rc = bench_main.main(["env", "--config", str(REPO / "configs" / "tiny.py"), "--repeats", "1",
                          "--warmup", "0", "--env-steps", "5", "--env-scenes", "2", "--env-frame-size", "64"])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "## env" in out and "|" in out.split("## env")[1]
