"""Sweeps: the claims' intervals, the run cache, resuming after a failure, the table layout.

Most tests drive `moca_jax.sweep` with stand-in train / evaluate functions in place of those of
`sweep.execution` (module-level, so that spawned `--jobs` workers can import them too); one runs
the real tiny pipeline end to end.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from moca_jax import sweep
from moca_jax.intervals import mean_interval
from moca_jax.sweep import eval_hash, execution, train_hash
from moca_jax.sweep.__main__ import main as sweep_main
from moca_jax.sweep.reports import claim_rows
from moca_jax.config import load_config
from moca_jax.evaluation.store import ResultsLog

REPO = Path(__file__).resolve().parents[1]
TINY = str(REPO / "configs" / "tiny.py")


def _claim_row(key, seen_rates, episodes=100):
    runs = [{"results": {"valid_seen": {"all": {"success_rate": r, "episodes": episodes,
                                                "successes": round(r * episodes)}}}} for r in seen_rates]
    values = [100.0 * r for r in seen_rates]
    return {"key": key, "label": f"({key})", "runs": runs,
            "paper": {"valid_seen": {"success_rate": (20.0, 10.0) if key == "a" else (10.0, 5.0)}},
            "summary": {"valid_seen": {"success_rate": {"values": values, "n": len(values)}}}}


def test_claims_are_checked_over_seeds_or_else_episodes():
    preset = sweep.Preset("t", "t", (), claims=(("a", "b"), ("a", "c"), ("a", "d"), ("a", "z")))
    rows = [_claim_row("a", [0.30, 0.32, 0.31]), _claim_row("b", [0.10, 0.12, 0.11]),
            _claim_row("c", [0.25, 0.40, 0.31]), _claim_row("d", [0.60])]
    by_claim = {r["claim"]: r for r in claim_rows(preset, rows, ("valid_seen",))}
    assert by_claim["(a) > (b)"]["verdict"] == "holds" and by_claim["(a) > (b)"]["paper"] == "+10.00"
    assert by_claim["(a) > (b)"]["interval"] == "seeds (3 / 3)"
    assert by_claim["(a) > (c)"]["verdict"] == "cannot be separated"
    # one seed on one side: the episodes pooled over seeds (93/300 against 60/100)
    assert by_claim["(a) > (d)"]["verdict"] == "reversed"
    assert by_claim["(a) > (d)"]["interval"] == "episodes (300 / 100)"
    assert by_claim["(a) > z"]["verdict"] == "not run yet"


def _paired_rows(seeds):
    # The same 100 episodes in every seed: a wins 12 that b loses, b wins 2 that a loses
    # (a 30/100, b 20/100).
    keys = [f"task{i}#0" for i in range(100)]
    a_won = set(range(18)) | set(range(20, 32))
    b_won = set(range(18)) | {18, 19}
    rows = []
    for key, won in (("a", a_won), ("b", b_won)):
        row = _claim_row(key, [len(won) / 100] * len(seeds))
        for run, seed in zip(row["runs"], seeds):
            run["seed"] = seed
            run["episodes"] = {"valid_seen": {k: int(i in won) for i, k in enumerate(keys)}}
        rows.append(row)
    return rows


def test_claims_pair_the_episodes_both_rows_ran():
    preset = sweep.Preset("t", "t", (), claims=(("a", "b"),))
    # one seed: paired, +10 +- 7.19 holds; unpaired (+10 +- 11.88) it would not
    rows = _paired_rows([123])
    (line,) = claim_rows(preset, rows, ("valid_seen",))
    assert line["interval"] == "paired episodes (100)" and line["verdict"] == "holds"
    assert line["ours"] == "+10.00 ± 7.19"
    assert line["paired"] == "+10.00 ± 7.19 over 100: holds" and line["won / lost"] == "12 / 2"
    # episodes that differ between the rows (or a run without them): unpaired
    rows[1]["runs"][0]["episodes"]["valid_seen"] = {f"other{i}#0": 0 for i in range(100)}
    (line,) = claim_rows(preset, rows, ("valid_seen",))
    assert line["interval"] == "episodes (100 / 100)" and line["verdict"] == "cannot be separated"
    assert line["paired"] == "-" and line["won / lost"] == "-"
    # two seeds a side: the verdict is over seeds, and the pairs are counted over both seeds
    (line,) = claim_rows(preset, _paired_rows([123, 124]), ("valid_seen",))
    assert line["interval"] == "seeds (2 / 2)" and line["ours"] == "+10.00 ± 0.00"
    assert line["paired"].startswith("+10.00 ± ") and line["paired"].endswith(" over 200: holds")
    assert line["won / lost"] == "24 / 4"
    # a sweep still running: b has one of a's two seeds, so the pairs are those of the seed both ran
    rows = _paired_rows([123, 124])
    del rows[1]["runs"][1]
    rows[1]["summary"]["valid_seen"]["success_rate"] = {"values": [20.0], "n": 1}
    (line,) = claim_rows(preset, rows, ("valid_seen",))
    assert line["interval"] == "paired episodes (100)" and line["ours"] == "+10.00 ± 7.19"


# ----------------------------------------------------------------------------------------------
# stand-ins for the trainer and the evaluator


def _log(path: Path, text: str) -> None:
    with open(path, "a") as f:
        f.write(text + "\n")


def fake_train(cfg, run_dir):
    """Records the call in <cache>/train_calls.log; fails for FAIL_ROW when the flag file exists."""
    run_dir = Path(run_dir)
    _log(run_dir.parent / "train_calls.log", f"{run_dir.name} {os.getpid()}")
    if (run_dir.parent / "fail_fpp_false").exists() and not cfg.model.fpp:
        raise RuntimeError("simulated crash")
    if (run_dir.parent / "die_fpp_true").exists() and cfg.model.fpp:
        os._exit(3)  # the worker process dies, as one killed for memory does
    (run_dir / "trained.txt").write_text("ok")
    # Two validation records as the trainer logs them; the sweep reads the last best_seen one.
    valid = {s: {"action_acc": 0.5, "class_acc": 0.25 + 0.25 * cfg.model.ocl} for s in cfg.data.valid_splits}
    with open(run_dir / "metrics.jsonl", "w") as f:
        f.write(json.dumps({"kind": "valid", "best_seen": True, **valid}) + "\n")
        f.write(json.dumps({"kind": "train", "loss": 1.0}) + "\n")
        f.write(json.dumps({"kind": "valid", "best_seen": False,
                            **{s: {"action_acc": 0.9, "class_acc": 0.9} for s in cfg.data.valid_splits}}) + "\n")
    return run_dir


def fake_metrics(cfg):
    """Deterministic, config-dependent figures: fpp/ocl/df/da add points, the seed a little noise."""
    base = 0.05 + 0.2 * cfg.model.fpp + 0.3 * cfg.model.ocl + 0.1 * cfg.model.df + 0.1 * cfg.data.da
    base -= 0.05 * (not cfg.eval.ia) + 0.1 * (cfg.eval.oe == "off")
    noise = 0.01 * (cfg.train.seed % 3)
    return {"success_rate": base + noise, "goal_condition_rate": base + 0.1 + noise,
            "plw_success_rate": (base + noise) / 2, "plw_goal_condition_rate": (base + 0.1 + noise) / 2,
            "episodes": 4, "successes": round(4 * (base + noise))}


def fake_evaluate(cfg, run_dir, out_dir):
    """fake_metrics, with one episode record per episode as the evaluator logs them."""
    assert (Path(run_dir) / "trained.txt").is_file(), "evaluated before training finished"
    _log(Path(run_dir).parent / "eval_calls.log", f"{Path(run_dir).name} {Path(out_dir).name}")
    m = fake_metrics(cfg)
    for split in cfg.data.valid_splits:
        ResultsLog(Path(out_dir) / f"{split}.jsonl").append(
            {"task": f"task{i}", "repeat_idx": 0, "success": i < m["successes"]} for i in range(m["episodes"]))
    return {split: {"all": m} for split in cfg.data.valid_splits}


def fake_prepare(cfg):
    pass


def fake_segmenter(cfg):
    pass


@pytest.fixture
def fakes(monkeypatch):
    monkeypatch.setattr(execution, "run_training", fake_train)
    monkeypatch.setattr(execution, "run_evaluation", fake_evaluate)
    monkeypatch.setattr(execution, "run_prepare", fake_prepare)
    monkeypatch.setattr(execution, "run_segmenter", fake_segmenter)


def test_no_progress_reaches_the_runs_and_is_undone(tmp_path, fakes, monkeypatch):
    seen = []

    def train(cfg, run_dir):
        seen.append(execution._progress())
        return fake_train(cfg, run_dir)

    monkeypatch.setattr(execution, "run_training", train)
    monkeypatch.delenv(execution.PROGRESS_ENV, raising=False)
    rc, _, _ = _run(tmp_path, "--preset", "ia_oe", "--seeds", "1")  # _run passes --no-progress
    assert rc == 0 and seen == [False]
    assert execution.PROGRESS_ENV not in os.environ and execution._progress()


def logged_calls(cache: Path, name: str) -> list[str]:
    path = cache / name
    return path.read_text().split("\n")[:-1] if path.exists() else []


def _run(tmp_path, *extra):
    cache, out = tmp_path / "cache", tmp_path / "out"
    # In this process (monkeypatched fakes, quick); the --jobs test covers the spawned workers.
    mode = [] if "--jobs" in extra else ["--in-process"]
    argv = ["--config", TINY, "--cache", str(cache), "--keep", str(tmp_path / "keep"), "--out", str(out),
            "--no-progress", *mode,
            *extra]
    return sweep_main(argv), cache, out


# ----------------------------------------------------------------------------------------------
# caching and resuming


def test_second_invocation_recomputes_nothing(tmp_path, fakes, capsys):
    rc, cache, out = _run(tmp_path, "--preset", "table3", "--seeds", "2")
    assert rc == 0
    assert len(logged_calls(cache, "train_calls.log")) == 16
    assert len(logged_calls(cache, "eval_calls.log")) == 16
    first = json.loads((out / "sweep.json").read_text())
    rc, _, _ = _run(tmp_path, "--preset", "table3", "--seeds", "2")
    assert rc == 0
    assert len(logged_calls(cache, "train_calls.log")) == 16, "a finished run was retrained"
    assert len(logged_calls(cache, "eval_calls.log")) == 16, "a finished evaluation was recomputed"
    second = json.loads((out / "sweep.json").read_text())
    assert second["cached"] == 16
    assert [r["summary"] for r in second["rows"]] == [r["summary"] for r in first["rows"]]
    # A third seed trains only the new runs.
    rc, _, _ = _run(tmp_path, "--preset", "table3", "--seeds", "3")
    assert len(logged_calls(cache, "train_calls.log")) == 24


def test_eval_only_ablations_reuse_the_trained_model(tmp_path, fakes):
    rc, cache, out = _run(tmp_path, "--preset", "ia_oe", "--seeds", "2")
    assert rc == 0
    assert len(logged_calls(cache, "train_calls.log")) == 2  # one training per seed serves all 3 rows
    assert len(logged_calls(cache, "eval_calls.log")) == 6
    # The full model of Table 3 row (a) is the same run: table3 trains only the other 7 rows.
    rc, _, _ = _run(tmp_path, "--preset", "table3", "--seeds", "2")
    assert len(logged_calls(cache, "train_calls.log")) == 2 + 14


def test_failed_row_is_reported_and_resumed(tmp_path, fakes, capsys):
    cache = tmp_path / "cache"
    cache.mkdir()
    (cache / "fail_fpp_false").write_text("")
    rc, _, out = _run(tmp_path, "--preset", "table3", "--rows", "a,b")
    assert rc == 1  # the sweep finishes the other rows, then reports the failure
    err = capsys.readouterr().err
    assert "simulated crash" in err
    table = (out / "table.md").read_text()
    assert "(error)" in table
    assert len(list(cache.glob("*/" + execution.ERROR_FILE))) == 1
    (cache / "fail_fpp_false").unlink()
    rc, _, out = _run(tmp_path, "--preset", "table3", "--rows", "a,b")
    assert rc == 0
    names = logged_calls(cache, "train_calls.log")
    assert len(names) == 3 and names[1].split()[0] == names[2].split()[0]  # only the failed run (b) ran again
    assert "(error)" not in (out / "table.md").read_text()
    assert not list(cache.glob("*/" + execution.ERROR_FILE))  # the stale traceback is gone


def test_a_dead_worker_fails_only_its_own_run(tmp_path, fakes, capsys):
    cache = tmp_path / "cache"
    cache.mkdir()
    (cache / "die_fpp_true").write_text("")  # row (a) kills its worker; (b) runs after it
    rc, _, out = _run(tmp_path, "--preset", "table3", "--rows", "a,b", "--jobs", "1")
    assert rc == 1
    runs = {r["key"]: r["runs"][0] for r in json.loads((out / "sweep.json").read_text())["rows"]}
    assert "worker failed" in runs["a"]["error"] and runs["a"]["results"] is None
    assert "error" not in runs["b"] and runs["b"]["results"] is not None


def test_unknown_row_and_bad_override_are_one_clear_error(tmp_path, fakes, capsys):
    rc, _, _ = _run(tmp_path, "--preset", "table3", "--rows", "a,z")
    assert rc == 2
    assert "unknown row(s) z" in capsys.readouterr().err
    rc, _, _ = _run(tmp_path, "--preset", "table3", "--set", "model.fppp=false")
    assert rc == 2
    assert "model.fppp" in capsys.readouterr().err


def test_dry_run_runs_nothing(tmp_path, fakes, capsys):
    rc, cache, out = _run(tmp_path, "--preset", "inputs", "--seeds", "2", "--dry-run")
    assert rc == 0
    text = capsys.readouterr().out
    assert "model.use_vision=false" in text and text.count("todo") == 10
    assert not cache.exists() and not out.exists()


def test_parallel_jobs_match_serial(tmp_path, fakes):
    serial_rc, _, serial_out = _run(tmp_path / "s", "--preset", "streams", "--seeds", "1")
    rc, cache, out = _run(tmp_path / "p", "--preset", "streams", "--seeds", "1", "--jobs", "2",
                          "--job-mem-gb", "0.01")
    assert rc == serial_rc == 0
    calls = logged_calls(cache, "train_calls.log")
    assert len(calls) == 4
    pids = [c.split()[1] for c in calls]
    assert str(os.getpid()) not in pids, "runs did not go to worker processes"
    # One fresh process per run: compiled code never accumulates in a long-lived worker.
    assert len(set(pids)) == len(pids), f"a worker process ran several runs: {pids}"
    serial = json.loads((serial_out / "sweep.json").read_text())["rows"]
    parallel = json.loads((out / "sweep.json").read_text())["rows"]
    assert [r["summary"] for r in parallel] == [r["summary"] for r in serial]


def test_results_in_the_wrong_format_are_an_error(tmp_path, monkeypatch):
    monkeypatch.setattr(execution, "run_training", fake_train)
    monkeypatch.setattr(execution, "run_prepare", fake_prepare)
    monkeypatch.setattr(execution, "run_segmenter", fake_segmenter)
    monkeypatch.setattr(execution, "run_evaluation", lambda cfg, run_dir, out_dir: {"valid_seen": {}})
    rc, cache, _ = _run(tmp_path, "--preset", "ia_oe", "--rows", "full")
    assert rc == 1
    assert not list(cache.glob("*/sweep_eval/*/" + sweep.EVAL_DONE))  # nothing marked finished


# ----------------------------------------------------------------------------------------------
# the table


def test_table_layout_and_values(tmp_path, fakes):
    rc, cache, out = _run(tmp_path, "--preset", "table3", "--seeds", "3")
    assert rc == 0
    data = json.loads((out / "sweep.json").read_text())
    assert [r["key"] for r in data["rows"]] == list("abcdefgh")
    # Row (a): all components on; seeds 123, 124, 125 add 0, 1, 2 points (noise = seed % 3).
    a = data["rows"][0]["summary"]["valid_seen"]["success_rate"]
    expected = [100 * (0.75 + 0.01 * (s % 3)) for s in (123, 124, 125)]
    assert a["values"] == pytest.approx(expected)
    mean, ci = mean_interval(expected)
    assert a["mean"] == pytest.approx(mean) and a["ci95"] == pytest.approx(ci)

    text = (out / "table.md").read_text()
    lines = text.split("\n## ")[0].splitlines()  # the main table, before the claims and the rest
    header = next(line for line in lines if line.startswith("| #"))
    cols = [c.strip() for c in header.strip("|").split("|")]
    assert cols[:5] == ["#", "FPP", "OCL", "DF", "DA"]
    assert cols[5:9] == ["Seen Task", "Seen Task (paper)", "Seen Goal-Cond", "Seen Goal-Cond (paper)"]
    assert cols[9:13] == ["Unseen Task", "Unseen Task (paper)", "Unseen Goal-Cond",
                          "Unseen Goal-Cond (paper)"]
    body = [line for line in lines if re.match(r"\| \([a-h]\)", line)]
    assert len(body) == 8
    first = [c.strip() for c in body[0].strip("|").split("|")]
    assert first[1:5] == ["✓"] * 4
    assert first[5] == f"{mean:.2f} ± {ci:.2f} ({mean / 2:.2f} ± {ci / 2:.2f})"
    assert first[6] == "25.85 (18.95)"  # the paper's row (a), val seen
    offline = data["rows"][0]["summary"]["valid_unseen"]
    assert offline["offline_action_acc"]["values"] == [50.0] * 3  # the best_seen record, not the last
    assert data["rows"][7]["summary"]["valid_seen"]["offline_class_acc"]["mean"] == 25.0
    last = [c.strip() for c in body[7].strip("|").split("|")]
    assert last[1:5] == ["", "", "✓", ""] and last[10] == "0.40 (0.20)"
    claims = text.split("## The paper's claims")[1].split("\n## ")[0]
    verdicts = [line for line in claims.splitlines() if re.match(r"\| \([a-h]\) > \([a-h]\)", line)]
    assert len(verdicts) == 2 * len(sweep.TABLE3.claims)  # each claim on both splits
    assert all(re.search(r"holds|reversed|cannot be separated", line) for line in verdicts)


def test_one_seed_prints_the_value_alone():
    summary = {"success_rate": {"mean": 12.5, "ci95": None, "n": 1},
               "plw_success_rate": {"mean": 6.25, "ci95": None, "n": 1}}
    assert sweep.format_cell(summary, "success_rate", "plw_success_rate") == "12.50 (6.25)"
    assert sweep.format_cell({}, "success_rate", "plw_success_rate") == "-"


def test_every_preset_resolves_on_the_shipped_configs(tmp_path):
    for name in ("tiny.py", "quick.py", "paper.py"):
        base = load_config(REPO / "configs" / name)
        for preset in sweep.PRESETS.values():
            units = sweep.plan(preset, base, [1], tmp_path)
            assert len(units) == len(preset.rows)
            # No two rows of a table may be the same experiment.
            assert len({(u.train_key, u.eval_key) for u in units}) == len(units)


# ----------------------------------------------------------------------------------------------
# end to end on the real pipeline


def _pipeline_available() -> bool:
    try:  # in here, not at the top: this module must stay light (spawned workers import it)
        import moca_jax.evaluation.runner  # noqa: F401
        import moca_jax.pipeline  # noqa: F401
        import moca_jax.training.loop  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.mark.slow
def test_table3_on_the_tiny_config_for_real(tmp_path):
    """`--preset table3 --seeds 1 --config configs/tiny.py`, for real, in a subprocess.

    Rows (a) (data augmentation) and (g) (no OCL: the mask decoder), trained for 2 steps and
    evaluated on 1 episode per split, in a data folder of their own, two runs at a time. Every
    row's model builds and trains in tests/models/test_params_and_ablations.py."""
    # Checked here, not in a skipif: spawned --jobs workers import this module and must stay light.
    if not _pipeline_available():
        pytest.skip("training / evaluation packages not in place yet")
    cache, out = tmp_path / "cache", tmp_path / "out"
    cmd = [sys.executable, "-m", "moca_jax.sweep", "--preset", "table3", "--seeds", "1",
           "--config", TINY, "--cache", str(cache), "--keep", str(tmp_path / "keep"), "--out", str(out),
           "--no-progress", "--set", "train.epochs=1", "--set", "train.max_steps_per_epoch=2",
           "--set", "eval.max_episodes=1", "--set", "eval.max_steps=10",
           "--set", f"data.root={tmp_path / 'data'}", "--jobs", "2", "--rows", "a,g"]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=1800)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    data = json.loads((out / "sweep.json").read_text())
    ran = ["a", "g"]
    assert [r["key"] for r in data["rows"]] == ran
    for row in data["rows"]:
        for split in ("valid_seen", "valid_unseen"):
            stat = row["summary"][split]["success_rate"]
            assert stat["n"] == 1 and 0.0 <= stat["mean"] <= 100.0
    table = proc.stdout.split("\n## ")[0]
    assert sum(1 for line in table.splitlines() if re.match(r"\| \([a-h]\)", line)) == len(ran)
    # Each run's kept results: the small files only, never a checkpoint.
    kept = {p.name for p in (tmp_path / "keep").rglob("*") if p.is_file()}
    assert kept == set(sweep.KEPT_RUN_FILES) | set(sweep.KEPT_EVAL_FILES)
    assert len(list((tmp_path / "keep").glob("*/sweep_eval/*/" + sweep.EVAL_RESULTS))) == len(ran)


def test_a_run_locked_by_a_live_sweep_is_skipped_and_a_stale_lock_taken_over(tmp_path, fakes):
    base = load_config(TINY)
    [unit] = sweep.plan(sweep.IA_OE, base, [5], tmp_path / "cache", ["full"])
    unit.run_dir.mkdir(parents=True)
    (unit.run_dir / sweep.LOCK).write_text(str(os.getpid()))  # a live process holds it
    [record] = sweep.execute_group([unit])
    assert "busy" in record["error"] and not unit.trained
    (unit.run_dir / sweep.LOCK).write_text("999999999")  # no such process: stale
    [record] = sweep.execute_group([unit])
    assert "error" not in record and unit.trained and unit.evaluated
    assert not (unit.run_dir / sweep.LOCK).exists()


def test_collect_computes_nothing(tmp_path, fakes):
    rc, cache, out = _run(tmp_path, "--preset", "ia_oe", "--rows", "full")
    rc, _, _ = _run(tmp_path, "--preset", "ia_oe", "--collect")
    assert rc == 0
    assert len(logged_calls(cache, "train_calls.log")) == 1 and len(logged_calls(cache, "eval_calls.log")) == 1
    rows = json.loads((out / "sweep.json").read_text())["rows"]
    assert ["success_rate" in r["summary"]["valid_seen"] for r in rows] == [True, False, False]
    # the runs table gives each run its own episodes: none for a seed not yet run beside a finished one
    rc, _, _ = _run(tmp_path, "--preset", "ia_oe", "--rows", "full", "--seeds", "2", "--collect")
    runs = (out / "table.md").read_text().split("## Runs")[1]
    assert rc == 0 and runs.count("| 4 / 4 ") == 1 and runs.count("| - / - ") == 1
    # a training still running (its log has validated an epoch, it has no TRAIN_DONE) gives no
    # offline figures: they come from finished trainings only, as the Task columns do
    finished = next(cache.glob("*/" + sweep.TRAIN_DONE)).parent
    running = Path(json.loads((out / "sweep.json").read_text())["rows"][0]["runs"][1]["run_dir"])
    assert running != finished and not (running / sweep.TRAIN_DONE).exists()
    running.mkdir(parents=True, exist_ok=True)
    log = (finished / "metrics.jsonl").read_text()
    (running / "metrics.jsonl").write_text(log.replace('"action_acc": 0.5', '"action_acc": 0.1'))
    rc, _, _ = _run(tmp_path, "--preset", "ia_oe", "--rows", "full", "--seeds", "2", "--collect")
    full = json.loads((out / "sweep.json").read_text())["rows"][0]["summary"]["valid_seen"]
    assert rc == 0 and full["offline_action_acc"]["values"] == [50.0]


def test_one_seed_claims_pair_the_episodes_and_collect_writes_missing_outcomes(tmp_path, fakes):
    rc, cache, out = _run(tmp_path, "--preset", "ia_oe", "--seeds", "1")
    assert rc == 0
    kept = sorted((tmp_path / "keep").glob("*/sweep_eval/*/" + sweep.EVAL_EPISODES))
    assert len(kept) == 3
    # full: 3 of 4 seen episodes (task0-2); w/o IA: 2 (task0-1), the same episodes
    doc = json.loads(next(p for p in kept if json.loads(p.read_text())["splits"]["valid_seen"]["task2#0"]).read_text())
    assert doc["splits"]["valid_seen"] == {"task0#0": 1, "task1#0": 1, "task2#0": 1, "task3#0": 0}
    claims = (out / "table.md").read_text().split("## The paper's claims")[1].split("\n## ")[0]
    assert claims.count("paired episodes (4)") == 4  # 2 claims x 2 splits
    # evaluations finished before the sweep wrote outcomes: --collect writes them from the logs
    for p in list(cache.rglob(sweep.EVAL_EPISODES)) + kept:
        p.unlink()
    rc, _, _ = _run(tmp_path, "--preset", "ia_oe", "--seeds", "1", "--collect")
    assert rc == 0 and sorted((tmp_path / "keep").glob("*/sweep_eval/*/" + sweep.EVAL_EPISODES)) == kept
    assert (out / "table.md").read_text().count("paired episodes (4)") == 4


def test_kept_results_survive_the_cache(tmp_path, fakes):
    """A checkout with the kept results but no cache (a fresh clone of a repository they were
    committed to) prints the same table with --collect, and a rerun recomputes nothing."""
    rc, cache, out = _run(tmp_path, "--preset", "ia_oe", "--seeds", "2")
    assert rc == 0
    first = json.loads((out / "sweep.json").read_text())["rows"]
    keep = tmp_path / "keep"
    assert not list(keep.rglob("trained.txt")), "a file that is not a result was kept"
    assert len(list(keep.glob("*/" + sweep.TRAIN_DONE))) == 2
    assert len(list(keep.glob("*/sweep_eval/*/" + sweep.EVAL_RESULTS))) == 6
    shutil.rmtree(cache)
    rc, _, _ = _run(tmp_path, "--preset", "ia_oe", "--seeds", "2", "--collect")
    collected = json.loads((out / "sweep.json").read_text())
    assert rc == 0 and collected["cached"] == 6
    assert [r["summary"] for r in collected["rows"]] == [r["summary"] for r in first]
    rc, _, _ = _run(tmp_path, "--preset", "ia_oe", "--seeds", "2")
    assert rc == 0 and logged_calls(cache, "train_calls.log") == [] and logged_calls(cache, "eval_calls.log") == []
    # A row whose evaluation is not kept trains its model again: the cache lost the checkpoints.
    shutil.rmtree(next(keep.glob("*/sweep_eval")).parent)
    rc, _, _ = _run(tmp_path, "--preset", "ia_oe", "--seeds", "2")
    assert rc == 0 and len(logged_calls(cache, "train_calls.log")) == 1 \
        and len(logged_calls(cache, "eval_calls.log")) == 3


def test_an_evaluation_with_errored_episodes_is_not_cached(tmp_path, monkeypatch):
    def evaluate_with_errors(cfg, run_dir, out_dir):
        m = {**fake_metrics(cfg), "errors": 2}
        return {split: {"all": m} for split in cfg.data.valid_splits}

    monkeypatch.setattr(execution, "run_training", fake_train)
    monkeypatch.setattr(execution, "run_prepare", fake_prepare)
    monkeypatch.setattr(execution, "run_segmenter", fake_segmenter)
    monkeypatch.setattr(execution, "run_evaluation", evaluate_with_errors)
    rc, cache, out = _run(tmp_path, "--preset", "ia_oe", "--rows", "full")
    assert rc == 1
    assert "episodes raised errors" in (out / "table.md").read_text()
    assert not list(cache.glob("*/sweep_eval/*/" + sweep.EVAL_DONE))


def test_segmenter_settings_key_the_evaluation_not_the_trained_model():
    base = load_config(TINY)
    seg = base.replace("perception.segmenter_steps=7")
    assert train_hash(seg) == train_hash(base) and eval_hash(seg) != eval_hash(base)
    enc = base.replace("perception.pretrain_steps=7")  # the encoder makes the features: training
    assert train_hash(enc) != train_hash(base) and eval_hash(enc) == eval_hash(base)
    ev = base.replace("eval.ia=false")
    assert train_hash(ev) == train_hash(base) and eval_hash(ev) != eval_hash(base)
    region = base.replace("perception.region_hidden=7")
    assert train_hash(region) == train_hash(base) and eval_hash(region) != eval_hash(base)
    # perception.mode=predicted: the segmenter makes the features, so it keys the trained model
    predicted = base.replace("perception.mode=predicted")
    assert train_hash(predicted.replace("perception.region_hidden=7")) != train_hash(predicted)


def test_the_kept_runs_are_found_under_the_sweep_config():
    """configs/sweep.py pins what its kept runs were made with: every row of Table 3 at the
    kept seeds is found in results/sweep (a changed default of cpu.py must not hide them)."""
    from moca_jax.sweep.presets import PRESETS
    from moca_jax.sweep.planning import plan

    kept = REPO / "results" / "sweep"
    base = load_config(REPO / "configs" / "sweep.py")
    units = plan(PRESETS["table3"], base, [123, 124, 125], kept)
    missing = [u.train_key for u in units if not (kept / u.train_key).is_dir()]
    assert not missing, missing
