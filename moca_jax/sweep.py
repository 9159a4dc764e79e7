"""Ablation sweeps: the paper's tables, trained and evaluated by one command, over seeds.

    python -m moca_jax.sweep --preset table3 --seeds 3 --config configs/quick.py

A preset is a list of rows (each a set of dotted config overrides, with the paper's numbers for
that row). Every (row, seed) is one *run*: train, then evaluate on the validation splits. Runs
are cached by their resolved config: the training part by the hash of every section but `eval`
and the segmenter's `perception.segmenter_*` keys (so evaluation-only ablations such as Table 4's
IA/OE, or a retrained segmenter, reuse the trained model) and the evaluation part by the hash of
the `eval` section and the segmenter's keys. A finished piece has a marker file and is never
recomputed; an interrupted training resumes through the trainer's own resume (same run folder).
Because the cache lives in one folder for all presets (`--cache`, default `<train.runs_dir>/sweep`),
the full-MOCA row that appears in every table is trained once.

The table prints Task SR and Goal-Cond with the path-length-weighted value in parentheses, for
each validation split, as mean ± the half-width of a 95 % Student-t interval over seeds (one seed:
the value alone), with the paper's figure beside each.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from moca_jax.config import (Config, ConfigError, config_hash, identity_dict, load_config,
                             save_config, stable_hash, to_dict)

# Sections that determine a trained model (everything but evaluation).
TRAIN_SECTIONS = ("data", "env", "model", "train", "perception")
# Sections that determine the dataset and features (shared by all rows; prepared once up front).
DATA_SECTIONS = ("data", "env", "perception")
# The four figures of every cell, in results keys (contracts §7), and their column titles.
METRICS = (("success_rate", "plw_success_rate", "Task"),
           ("goal_condition_rate", "plw_goal_condition_rate", "Goal-Cond"))

TRAIN_DONE = "sweep_train_done.json"
EVAL_DONE = "sweep_eval_done.json"
EVAL_RESULTS = "sweep_results.json"
LOCK = "sweep.lock"
SEGMENTER_LOCK = "segmenter.lock"


class SweepError(RuntimeError):
    """A bad sweep request (unknown preset or row, unusable folder, ...)."""


# ----------------------------------------------------------------------------------------------
# presets: the paper's tables


@dataclass(frozen=True)
class Row:
    key: str  # short id used by --rows ('a', 'no_ia', ...)
    label: str  # as in the paper's table
    overrides: tuple[str, ...]  # dotted config overrides that make this row
    # paper[split][metric] = (value, plw) in percent; None where the paper reports nothing
    paper: dict[str, dict[str, tuple[float, float] | None]]
    columns: dict[str, str] = field(default_factory=dict)  # extra label columns (FPP ✓, IPM G, ...)


@dataclass(frozen=True)
class Preset:
    name: str
    title: str  # which table of the paper
    rows: tuple[Row, ...]


def _paper(seen_sr, seen_gc, unseen_sr, unseen_gc) -> dict:
    return {"valid_seen": {"success_rate": seen_sr, "goal_condition_rate": seen_gc},
            "valid_unseen": {"success_rate": unseen_sr, "goal_condition_rate": unseen_gc}}


# MOCA's main validation numbers (Table 1, first row of every ablation table).
_FULL = _paper((25.85, 18.95), (34.92, 26.44), (5.36, 3.19), (16.18, 10.44))
_CHECK = "✓"


def _table3_row(key, fpp, ocl, df, da, paper) -> Row:
    flags = {"FPP": fpp, "OCL": ocl, "DF": df, "DA": da}
    overrides = (f"model.fpp={str(fpp).lower()}", f"model.ocl={str(ocl).lower()}",
                 f"model.df={str(df).lower()}", f"data.da={str(da).lower()}")
    return Row(key, f"({key})", overrides, paper, {k: _CHECK if v else "" for k, v in flags.items()})


# Table 3 in its full supplementary version (Task and Goal-Cond, paper line ~1040).
TABLE3 = Preset("table3", "Table 3: ablation of FPP / OCL / DF / DA", (
    _table3_row("a", True, True, True, True, _FULL),
    _table3_row("b", False, True, True, True, _paper((22.32, 16.17), (30.82, 23.84), (4.51, 2.59), (16.65, 10.75))),
    _table3_row("c", True, True, True, False, _paper((15.85, 10.02), (23.19, 15.78), (2.92, 1.35), (12.78, 6.84))),
    _table3_row("d", False, True, True, False, _paper((12.56, 7.05), (21.29, 13.33), (2.68, 1.32), (13.49, 7.63))),
    _table3_row("e", True, True, False, False, _paper((14.63, 9.80), (25.56, 18.32), (2.19, 1.23), (10.76, 7.36))),
    _table3_row("f", False, True, False, False, _paper((11.71, 5.42), (20.06, 11.21), (1.83, 0.82), (11.04, 6.23))),
    _table3_row("g", True, False, True, False, _paper((3.90, 2.40), (11.00, 7.20), (0.50, 0.30), (7.80, 4.40))),
    _table3_row("h", False, False, True, False, _paper((3.30, 1.70), (10.20, 6.10), (0.40, 0.20), (8.00, 4.00))),
))

# Table 4: evaluation-only ablations of the full model (one training serves all three rows).
IA_OE = Preset("ia_oe", "Table 4: instance association and obstruction evasion", (
    Row("full", "MOCA", (), _FULL),
    Row("no_ia", "-- w/o I.A.", ("eval.ia=false",),
        _paper((23.66, 17.47), (32.48, 25.18), (5.12, 3.04), (15.85, 10.32))),
    Row("no_oe", "-- w/o O.E.", ("eval.oe=off",),
        _paper((20.00, 15.08), (28.26, 22.67), (3.53, 2.38), (14.25, 10.53))),
))

# Table 1's input ablations (validation columns).
INPUTS = Preset("inputs", "Table 1: input ablations", (
    Row("full", "MOCA", (), _FULL),
    Row("no_lang", "No Language", ("model.ipm_lang=none", "model.apm_lang=none"),
        _paper((2.00, 1.59), (10.85, 5.69), (0.00, 0.00), (4.11, 1.60))),
    Row("no_vision", "No Vision", ("model.use_vision=false",),
        _paper((0.12, 0.05), (6.16, 5.11), (0.00, 0.00), (7.26, 6.41))),
    Row("goal_only", "Goal-Only", ("model.apm_lang=goal",),
        _paper((3.90, 2.59), (11.43, 8.65), (0.49, 0.12), (8.40, 4.66))),
    Row("instr_only", "Instructions-Only", ("model.ipm_lang=instr",),
        _paper((5.98, 4.52), (14.56, 11.16), (0.49, 0.27), (7.97, 5.09))),
))


def _stream_row(key, ipm, apm, paper) -> Row:
    name = {"goal": "G", "instr": "I", "goal_instr": "G,I"}
    return Row(key, f"{name[ipm]} / {name[apm]}", (f"model.ipm_lang={ipm}", f"model.apm_lang={apm}"),
               paper, {"IPM": name[ipm], "APM": name[apm]})


# Table 2: which language each stream reads.
STREAMS = Preset("streams", "Table 2: stream inputs of IPM and APM", (
    _stream_row("g_i", "goal", "instr", _FULL),
    _stream_row("gi_i", "goal_instr", "instr", _paper((29.76, 22.33), (39.40, 30.58), (5.97, 3.52), (18.25, 11.78))),
    _stream_row("g_gi", "goal", "goal_instr", _paper((28.05, 20.96), (35.89, 28.24), (5.36, 3.21), (17.26, 10.56))),
    _stream_row("gi_gi", "goal_instr", "goal_instr", _paper((26.34, 18.20), (34.28, 25.68), (5.36, 2.72), (16.23, 9.28))),
))

PRESETS: dict[str, Preset] = {p.name: p for p in (TABLE3, IA_OE, INPUTS, STREAMS)}


# ----------------------------------------------------------------------------------------------
# statistics


def _betacf(a: float, b: float, x: float) -> float:
    """Continued fraction of the regularised incomplete beta function (modified Lentz)."""
    tiny, eps = 1e-300, 3e-16
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 400):
        m2 = 2 * m
        aa = m * (b - m) * x / ((qam + m2) * (a + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        h *= d * c
        aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < eps:
            break
    return h


def _betainc(a: float, b: float, x: float) -> float:
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    log_front = (math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b)
                 + a * math.log(x) + b * math.log1p(-x))
    if x < (a + 1.0) / (a + b + 2.0):
        return math.exp(log_front) * _betacf(a, b, x) / a
    return 1.0 - math.exp(log_front) * _betacf(b, a, 1.0 - x) / b


def student_t_cdf(t: float, df: int) -> float:
    """P(T <= t) for Student's t with `df` degrees of freedom."""
    tail = 0.5 * _betainc(df / 2.0, 0.5, df / (df + t * t))
    return 1.0 - tail if t >= 0 else tail


def student_t_ppf(p: float, df: int) -> float:
    """The p-quantile of Student's t (bisection on the CDF; p in (0, 1))."""
    if not 0.0 < p < 1.0 or df < 1:
        raise ValueError(f"student_t_ppf needs 0 < p < 1 and df >= 1, got p={p}, df={df}")
    if p < 0.5:
        return -student_t_ppf(1.0 - p, df)
    lo, hi = 0.0, 1.0
    while student_t_cdf(hi, df) < p:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if student_t_cdf(mid, df) < p:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-12 * max(1.0, hi):
            break
    return 0.5 * (lo + hi)


def mean_interval(values: list[float], confidence: float = 0.95) -> tuple[float, float | None]:
    """(mean, half-width of the two-sided t-interval); half-width None for fewer than 2 values."""
    if not values:
        raise ValueError("mean_interval of no values")
    n = len(values)
    mean = sum(values) / n
    if n < 2:
        return mean, None
    sd = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))
    return mean, student_t_ppf(0.5 + confidence / 2.0, n - 1) * sd / math.sqrt(n)


# ----------------------------------------------------------------------------------------------
# runs: what to compute, where it is cached


@dataclass
class Unit:
    """One (row, seed): a trained model (maybe shared with other rows) and one evaluation."""
    row: Row
    seed: int
    cfg: Config
    train_key: str
    eval_key: str
    run_dir: Path
    eval_dir: Path

    @property
    def trained(self) -> bool:
        return (self.run_dir / TRAIN_DONE).is_file()

    @property
    def evaluated(self) -> bool:
        return (self.eval_dir / EVAL_DONE).is_file() and (self.eval_dir / EVAL_RESULTS).is_file()


# The instance segmenter is trained apart from the policy (lazily, for evaluations with learned
# masks): its settings key the evaluation, not the trained model.
SEGMENTER_PREFIX = "segmenter_"


def train_hash(cfg: Config) -> str:
    """What determines a trained model: every section but `eval`, less the segmenter's keys."""
    d = {k: v for k, v in identity_dict(cfg).items() if k in TRAIN_SECTIONS}
    d["perception"] = {k: v for k, v in d["perception"].items() if not k.startswith(SEGMENTER_PREFIX)}
    return stable_hash(d)


def eval_hash(cfg: Config) -> str:
    """What determines an evaluation of a trained model: `eval` and the segmenter's keys."""
    d = identity_dict(cfg)
    per = d["perception"]
    return stable_hash({"eval": d["eval"],
                        "segmenter": {k: v for k, v in per.items() if k.startswith(SEGMENTER_PREFIX)}})


def seeds_for(base_seed: int, n: int) -> list[int]:
    """Seed k of a sweep is the config's train.seed + k (seed 0 of a sweep = the config's own run)."""
    return [base_seed + k for k in range(n)]


def plan(preset: Preset, base: Config, seeds: list[int], cache: Path,
         rows: list[str] | None = None) -> list[Unit]:
    chosen = list(preset.rows)
    if rows:
        known = {r.key: r for r in preset.rows}
        unknown = [k for k in rows if k not in known]
        if unknown:
            raise SweepError(f"--rows: unknown row(s) {', '.join(unknown)} for preset {preset.name!r}; "
                             f"expected some of {', '.join(known)}")
        chosen = [known[k] for k in rows]
    units = []
    for row in chosen:
        for seed in seeds:
            try:
                cfg = base.replace(*row.overrides, f"train.seed={seed}")
            except ConfigError as e:
                raise SweepError(f"row {row.key!r} of preset {preset.name!r} does not apply to this config: {e}") from e
            train_key = f"{train_hash(cfg)}-s{seed}"
            eval_key = eval_hash(cfg)
            run_dir = cache / train_key
            units.append(Unit(row, seed, cfg, train_key, eval_key, run_dir, run_dir / "sweep_eval" / eval_key))
    return units


def _write_json(path: Path, obj: Any) -> None:
    """Atomic JSON write: a reader never sees half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=False) + "\n")
    os.replace(tmp, path)


def _write_text(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


# The two library calls a sweep drives; tests replace them with stand-ins.
# `--no-progress` sets this to "0"; the worker processes inherit it with the environment.
PROGRESS_ENV = "MOCA_SWEEP_PROGRESS"


def _progress() -> bool:
    """Whether the runs show their own progress bars (training, evaluation, data)."""
    return os.environ.get(PROGRESS_ENV, "1") != "0"


def run_training(cfg: Config, run_dir: Path) -> Path:
    from moca_jax.training.loop import train
    return Path(train(cfg, run_dir=run_dir, progress=_progress()))


def run_evaluation(cfg: Config, run_dir: Path, out_dir: Path) -> dict:
    from moca_jax.evaluation.runner import evaluate
    return evaluate(cfg, run_dir=run_dir, agent="model", data_root=cfg.data.root,
                    splits=list(cfg.data.valid_splits), out_dir=out_dir, progress=_progress())


def run_prepare(cfg: Config) -> None:
    """Build the dataset and features shared by all rows (before any training starts)."""
    from moca_jax.pipeline import prepare
    prepare(cfg, progress=_progress())


def run_segmenter(cfg: Config) -> None:
    """Make the learned instance segmenter the evaluations share (a no-op once it exists)."""
    from moca_jax.perception.pretrain import ensure_segmenter
    ensure_segmenter(cfg, progress=_progress())


def _segmenter_once(cfg: Config, lock_dir: Path, fn: Callable) -> None:
    """Run `fn(cfg)` under a lock shared by all workers of all sweeps on this cache, so that the
    segmenter is trained once, while other runs keep training, not once per parallel worker."""
    while True:
        owner = _lock(lock_dir, name=SEGMENTER_LOCK)
        if owner is None:
            break
        time.sleep(5.0)
    try:
        fn(cfg)
    finally:
        (lock_dir / SEGMENTER_LOCK).unlink(missing_ok=True)


def _needs_segmenter(u: Unit) -> bool:
    return (not u.evaluated and u.cfg.model.ocl and u.cfg.eval.mask_generator == "learned")


def execute_group(units: list[Unit], train_fn: Callable | None = None,
                  eval_fn: Callable | None = None, seg_fn: Callable | None = None) -> list[dict]:
    """Train (unless cached) the model these units share, then evaluate each missing evaluation.

    Returns one record per unit: {"train_key", "eval_key", "error"?}. Exceptions are caught and
    reported so that one failing row does not stop the sweep.
    """
    train_fn = train_fn or run_training
    eval_fn = eval_fn or run_evaluation
    first = units[0]
    owner = _lock(first.run_dir)
    if owner is not None:
        return [{"train_key": u.train_key, "eval_key": u.eval_key,
                 "error": f"busy: another sweep (pid {owner}) is computing this run; rerun afterwards"}
                for u in units]
    try:
        return _execute_locked(units, train_fn, eval_fn, seg_fn or run_segmenter)
    finally:
        (first.run_dir / LOCK).unlink(missing_ok=True)


def _lock(run_dir: Path, name: str = "") -> int | None:
    """Take a lock file (the run's by default); returns the owner's pid if another live process
    holds it, None once this process holds it."""
    run_dir.mkdir(parents=True, exist_ok=True)
    path = run_dir / (name or LOCK)
    for _ in range(2):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            try:
                pid = int(path.read_text().strip() or 0)
            except (OSError, ValueError):
                pid = 0
            if pid and _alive(pid):
                return pid
            path.unlink(missing_ok=True)  # stale: its sweep was killed
            continue
        with os.fdopen(fd, "w") as f:
            f.write(str(os.getpid()))
        return None
    return 0


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _execute_locked(units: list[Unit], train_fn: Callable, eval_fn: Callable,
                    seg_fn: Callable) -> list[dict]:
    first = units[0]
    records = []
    try:
        if not first.trained:
            t0 = time.time()
            first.run_dir.mkdir(parents=True, exist_ok=True)
            # The run's resolved training config, for a human looking into the cache.
            save_config(first.cfg, first.run_dir / "sweep_config.json")
            train_fn(first.cfg, first.run_dir)
            _write_json(first.run_dir / TRAIN_DONE, {"train_s": time.time() - t0, "finished": time.time(),
                                                     "seed": first.seed})
    except Exception as e:  # noqa: BLE001 -- reported in the table, the sweep goes on
        err = f"training failed: {type(e).__name__}: {e}"
        _write_text(first.run_dir / "sweep_error.txt", traceback.format_exc())
        return [{"train_key": u.train_key, "eval_key": u.eval_key, "error": err} for u in units]
    for u in units:
        if u.evaluated:
            records.append({"train_key": u.train_key, "eval_key": u.eval_key})
            continue
        try:
            if _needs_segmenter(u):
                _segmenter_once(u.cfg, u.run_dir.parent, seg_fn)
            t0 = time.time()
            u.eval_dir.mkdir(parents=True, exist_ok=True)
            results = eval_fn(u.cfg, u.run_dir, u.eval_dir)
            _check_results(results, u.cfg)
            # Episodes that raised (e.g. a trajectory file vanishing under a concurrent rewrite of
            # the data root) would count as failures: never cache such a table row as finished.
            errored = {s: int(results[s]["all"].get("errors") or 0) for s in u.cfg.data.valid_splits}
            if any(errored.values()):
                raise SweepError(f"episodes raised errors ({', '.join(f'{s}: {n}' for s, n in errored.items() if n)}); "
                                 f"see the error field in {u.eval_dir}/<split>.jsonl, delete that folder to redo")
            _write_json(u.eval_dir / EVAL_RESULTS, results)
            _write_json(u.eval_dir / EVAL_DONE, {"eval_s": time.time() - t0, "finished": time.time(),
                                                 "overrides": list(u.row.overrides)})
            records.append({"train_key": u.train_key, "eval_key": u.eval_key})
        except Exception as e:  # noqa: BLE001
            _write_text(u.eval_dir / "sweep_error.txt", traceback.format_exc())
            records.append({"train_key": u.train_key, "eval_key": u.eval_key,
                            "error": f"evaluation failed: {type(e).__name__}: {e}"})
    return records


def _check_results(results: Any, cfg: Config) -> None:
    """The evaluation must return contracts §7's format for every validation split."""
    if not isinstance(results, dict):
        raise SweepError(f"evaluate() returned {type(results).__name__}, expected a dict of splits")
    for split in cfg.data.valid_splits:
        metrics = results.get(split, {}).get("all") if isinstance(results.get(split), dict) else None
        if not isinstance(metrics, dict):
            raise SweepError(f"evaluate() results have no [{split!r}]['all'] metrics")
        for name, plw, _ in METRICS:
            for k in (name, plw):
                if not isinstance(metrics.get(k), (int, float)):
                    raise SweepError(f"evaluate() results [{split!r}]['all'] lack a number for {k!r}")


def _group(units: list[Unit]) -> list[list[Unit]]:
    groups: dict[str, list[Unit]] = {}
    for u in units:
        groups.setdefault(u.train_key, [])
        if all(v.eval_key != u.eval_key for v in groups[u.train_key]):
            groups[u.train_key].append(u)
    return list(groups.values())


def execute(units: list[Unit], jobs: int = 1, progress: bool = True,
            isolate: bool = True) -> list[dict]:
    """Run every group of units that is not finished, each in a fresh spawned process
    (`jobs` at a time), or all in this process with `isolate=False` (only with one job).

    A fresh process per run is what keeps a long sweep alive: XLA's compiled code of every
    run stays mapped in the process that compiled it, and after a few quick-config runs one
    process exceeds the kernel's limit on memory mappings (vm.max_map_count, 65,530 by
    default) and dies in the middle of a compile."""
    if not isolate and jobs > 1:
        raise SweepError("isolate=False (--in-process) runs one job at a time; drop --jobs")
    from tqdm import tqdm

    todo = [g for g in _group(units) if not all(u.trained and u.evaluated for u in g)]
    if not todo:
        return []
    # The dataset and features are shared by all rows: build them once, before any worker
    # starts, so that parallel workers never race on generating them.
    shared: dict[str, Config] = {}
    for g in todo:
        if not g[0].trained:
            shared.setdefault(config_hash(g[0].cfg, sections=DATA_SECTIONS), g[0].cfg)
    for cfg in shared.values():
        try:
            run_prepare(cfg)
        except Exception as e:  # noqa: BLE001 -- no row of this dataset can run: say why once
            traceback.print_exc()
            err = f"data preparation failed: {type(e).__name__}: {e}"
            return [{"train_key": u.train_key, "eval_key": u.eval_key, "error": err}
                    for grp in todo for u in grp]
    records: list[dict] = []
    bar = tqdm(total=len(todo), desc="sweep runs", unit="run", disable=not progress)
    if not isolate:
        for g in todo:
            bar.set_postfix_str(f"{g[0].row.key} seed {g[0].seed}")
            records += execute_group(g, run_training, run_evaluation, run_segmenter)
            bar.update(1)
    else:
        import concurrent.futures as cf
        import multiprocessing as mp

        # spawn, not fork: JAX's runtime threads do not survive a fork. The two functions are
        # passed (by reference) so that a worker runs the same ones as this process.
        with cf.ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn"),
                                    max_tasks_per_child=1) as pool:
            futures = {pool.submit(execute_group, g, run_training, run_evaluation, run_segmenter): g for g in todo}
            for fut in cf.as_completed(futures):
                try:
                    records += fut.result()
                except Exception as e:  # noqa: BLE001 -- e.g. a worker killed for memory
                    records += [{"train_key": u.train_key, "eval_key": u.eval_key,
                                 "error": f"worker failed: {type(e).__name__}: {e}"} for u in futures[fut]]
                bar.update(1)
    bar.close()
    return records


def allowed_jobs(requested: int, job_mem_gb: float) -> int:
    """Clamp --jobs to what the available memory allows (at least 1)."""
    if requested <= 1:
        return 1
    try:
        with open("/proc/meminfo") as f:
            info = {line.split(":")[0]: int(line.split()[1]) for line in f if ":" in line}
        avail_gb = info["MemAvailable"] / 2**20
    except (OSError, KeyError, ValueError):
        return requested
    return max(1, min(requested, int(avail_gb // job_mem_gb)))


# ----------------------------------------------------------------------------------------------
# collecting and printing


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def split_label(split: str) -> str:
    return {"valid_seen": "Seen", "valid_unseen": "Unseen"}.get(split, split)


def summarise(preset: Preset, units: list[Unit], splits: tuple[str, ...],
              errors: dict[tuple[str, str], str] | None = None) -> list[dict]:
    """Per row: the runs found on disk and mean/interval of each figure, in percent."""
    errors = errors or {}
    rows = []
    by_row: dict[str, list[Unit]] = {}
    for u in units:
        by_row.setdefault(u.row.key, []).append(u)
    for row in preset.rows:
        if row.key not in by_row:
            continue
        runs = []
        for u in by_row[row.key]:
            results = _read_json(u.eval_dir / EVAL_RESULTS) if u.evaluated else None
            train_info = _read_json(u.run_dir / TRAIN_DONE) or {}
            eval_info = _read_json(u.eval_dir / EVAL_DONE) or {}
            run = {"seed": u.seed, "train_key": u.train_key, "eval_key": u.eval_key,
                   "run_dir": str(u.run_dir), "train_s": train_info.get("train_s"),
                   "eval_s": eval_info.get("eval_s"), "results": results}
            err = errors.get((u.train_key, u.eval_key))
            if err:
                run["error"] = err
            runs.append(run)
        for run, u in zip(runs, by_row[row.key]):
            run["offline"] = best_valid_record(u.run_dir)
        summary: dict[str, dict] = {}
        done = [r for r in runs if r["results"] is not None]
        for split in splits:
            summary[split] = {}
            for name, plw, _ in METRICS:
                for k in (name, plw):
                    values = [100.0 * float(r["results"][split]["all"][k]) for r in done]
                    if values:
                        mean, ci = mean_interval(values)
                        summary[split][k] = {"mean": mean, "ci95": ci, "n": len(values), "values": values}
            for k in OFFLINE:
                values = [100.0 * float(r["offline"][split][k]) for r in runs
                          if r["offline"] and isinstance(r["offline"].get(split, {}).get(k), (int, float))]
                if values:
                    mean, ci = mean_interval(values)
                    summary[split]["offline_" + k] = {"mean": mean, "ci95": ci, "n": len(values), "values": values}
            episodes = [r["results"][split]["all"].get("episodes") for r in done]
            if episodes:
                summary[split]["episodes"] = episodes[0]
        rows.append({"key": row.key, "label": row.label, "columns": row.columns,
                     "overrides": list(row.overrides), "paper": row.paper, "runs": runs,
                     "summary": summary})
    return rows


# Offline validation figures the trainer logs (metrics.jsonl; gold frames, the decoder feeding
# back its own argmax as in training), read at the best_seen checkpoint: a finer signal than
# success when every row's success is at the floor.
OFFLINE = ("action_acc", "class_acc")


def best_valid_record(run_dir: Path) -> dict | None:
    """The last `kind == 'valid'` record flagged `best_seen` in the run's metrics.jsonl."""
    best = None
    try:
        with open(run_dir / "metrics.jsonl") as f:
            for line in f:
                try:
                    rec = json.loads(line)
                except json.JSONDecodeError:
                    continue
                if rec.get("kind") == "valid" and rec.get("best_seen"):
                    best = rec
    except OSError:
        return None
    return best


def offline_rows(summary_rows: list[dict], splits: tuple[str, ...]) -> list[dict]:
    out = []
    for r in summary_rows:
        line: dict[str, str] = {"#": r["label"]}
        line.update(r["columns"])
        for split in splits:
            for k, title in zip(OFFLINE, ("action acc", "class acc")):
                line[f"{split_label(split)} {title}"] = _fmt_stat(r["summary"].get(split, {}).get("offline_" + k))
        out.append(line)
    return out


def _fmt_stat(stat: dict | None) -> str:
    if not stat:
        return "-"
    if stat["ci95"] is None:
        return f"{stat['mean']:.2f}"
    return f"{stat['mean']:.2f} ± {stat['ci95']:.2f}"


def format_cell(summary: dict, name: str, plw: str) -> str:
    """'25.85 ± 3.10 (18.95 ± 2.00)', or '-' while no seed has finished."""
    if name not in summary:
        return "-"
    return f"{_fmt_stat(summary.get(name))} ({_fmt_stat(summary.get(plw))})"


def format_paper(paper: dict, split: str, name: str) -> str:
    value = paper.get(split, {}).get(name)
    return "-" if value is None else f"{value[0]:.2f} ({value[1]:.2f})"


def table_rows(summary_rows: list[dict], splits: tuple[str, ...]) -> list[dict]:
    """The printed table as dict rows: label columns, then per split and figure ours | paper."""
    out = []
    for r in summary_rows:
        line: dict[str, str] = {"#": r["label"]}
        line.update(r["columns"])
        for split in splits:
            for name, plw, title in METRICS:
                col = f"{split_label(split)} {title}"
                line[col] = format_cell(r["summary"].get(split, {}), name, plw)
                line[f"{col} (paper)"] = format_paper(r["paper"], split, name)
        n_done = sum(1 for run in r["runs"] if run["results"] is not None)
        line["seeds"] = f"{n_done}/{len(r['runs'])}"
        if any("error" in run for run in r["runs"]):
            line["seeds"] += " (error)"
        out.append(line)
    return out


def markdown(preset: Preset, summary_rows: list[dict], splits: tuple[str, ...], meta: dict) -> str:
    from moca_jax.bench.table import format_table

    lines = [f"# {preset.title}", "",
             f"- config: `{meta['config']}`" + (f", overrides `{' '.join(meta['overrides'])}`"
                                                 if meta["overrides"] else ""),
             f"- seeds: {', '.join(map(str, meta['seeds']))} (train.seed)",
             f"- cells: mean ± 95 % t-interval half-width over seeds, path-length-weighted in "
             f"parentheses, percent; `(paper)` = the paper's value",
             (f"- collected from the run cache with --collect: {meta['cached']} of {meta['total']} runs finished"
              if meta.get("collect") else
              f"- wall time of this invocation: {meta['wall_s']:.0f} s; computed runs: "
              f"{meta['computed']}, cached: {meta['cached']}"), "",
             format_table(table_rows(summary_rows, splits)), ""]
    times = []
    for r in summary_rows:
        for run in r["runs"]:
            times.append({"row": r["label"], "seed": run["seed"], "run": run["train_key"],
                          "train s": _fmt_s(run["train_s"]), "eval s": _fmt_s(run["eval_s"]),
                          "episodes": " / ".join(str(r["summary"].get(s, {}).get("episodes", "-"))
                                                 for s in splits),
                          "error": run.get("error", "")})
    lines += ["## Offline validation accuracy (trainer's metrics at the best_seen checkpoint, gold frames, the decoder's own previous actions, %)", "",
              format_table(offline_rows(summary_rows, splits)), ""]
    lines += ["## Runs", "", format_table(times), ""]
    return "\n".join(lines)


def _fmt_s(x) -> str:
    return "-" if x is None else f"{x:.0f}"


# ----------------------------------------------------------------------------------------------
# command line


def build_parser() -> argparse.ArgumentParser:
    lines = []
    for p in PRESETS.values():
        lines.append(f"  {p.name:8s} {p.title}")
        for r in p.rows:
            lines.append(f"             {r.key:11s} {r.label:20s} {' '.join(r.overrides) or '(the config as is)'}")
    parser = argparse.ArgumentParser(
        prog="python -m moca_jax.sweep",
        description="Train and evaluate every row of one of the paper's ablation tables over several "
                    "seeds, and print it beside the paper's numbers. Finished runs are cached and "
                    "never recomputed; an interrupted sweep resumes.\n\npresets and rows:\n" + "\n".join(lines),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--preset", required=True, choices=list(PRESETS), help="which table")
    parser.add_argument("--config", default="configs/quick.py", help="base config file (default: %(default)s)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="dotted override applied to the base config before each row's own (repeatable)")
    parser.add_argument("--seeds", type=int, default=1, help="seeds per row: train.seed, train.seed+1, ... (default 1)")
    parser.add_argument("--rows", default="", help="comma-separated row keys to run (default: all rows)")
    parser.add_argument("--jobs", type=int, default=1,
                        help="runs in parallel processes (clamped to what free memory allows; default 1)")
    parser.add_argument("--in-process", action="store_true",
                        help="run every run in this process instead of a fresh process per run "
                             "(quicker to start; for a few small runs only: compiled code "
                             "accumulates, and a long sweep exhausts the process's memory maps)")
    parser.add_argument("--job-mem-gb", type=float, default=3.0,
                        help="memory one parallel run is assumed to need, for clamping --jobs (default 3)")
    parser.add_argument("--out", default="", help="sweep folder for the table (default sweeps/<preset>-<config name>[-<hash of the --set "
                             "overrides>])")
    parser.add_argument("--cache", default="",
                        help="run cache shared by all sweeps (default <train.runs_dir>/sweep)")
    parser.add_argument("--dry-run", action="store_true", help="list the rows, their configs and cache state; run nothing")
    parser.add_argument("--collect", action="store_true",
                        help="compute nothing: print and write the table from the runs already cached "
                             "(e.g. while the sweep still runs in another process)")
    parser.add_argument("--no-progress", action="store_true",
                        help="no progress bars (neither the sweep's nor its runs')")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.seeds < 1:
        print("error: --seeds must be at least 1", file=sys.stderr)
        return 2
    try:
        base = load_config(args.config, args.overrides)
        preset = PRESETS[args.preset]
        row_keys = [k.strip() for k in args.rows.split(",") if k.strip()]
        # A --set of a key that a row sets would be silently overwritten: say so.
        row_set = {o.split("=")[0] for r in preset.rows for o in r.overrides}
        clash = sorted(row_set & {o.split("=")[0].strip() for o in args.overrides})
        if clash:
            print(f"warning: --set {', '.join(clash)} is overridden by the rows of preset {preset.name}",
                  file=sys.stderr)
        seeds = seeds_for(base.train.seed, args.seeds)
        cache = Path(args.cache or os.path.join(base.train.runs_dir, "sweep"))
        # With --set the base differs from the config file's: its own folder, not the same table's.
        default_out = f"{preset.name}-{base.name}" + (f"-{config_hash(base)[:8]}" if args.overrides else "")
        out = Path(args.out or os.path.join("sweeps", default_out))
        units = plan(preset, base, seeds, cache, row_keys)
    except (ConfigError, SweepError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2

    splits = tuple(base.data.valid_splits)
    if args.dry_run:
        from moca_jax.bench.table import format_table
        listing = [{"row": u.row.key, "label": u.row.label, "seed": u.seed,
                    "overrides": " ".join(u.row.overrides) or "-", "run": u.train_key, "eval": u.eval_key,
                    "state": "done" if u.trained and u.evaluated else
                    ("trained" if u.trained else ("partial" if u.run_dir.exists() else "todo"))}
                   for u in units]
        print(f"{preset.title}: {len(units)} runs, {len(_group(units))} trainings, cache {cache}\n")
        print(format_table(listing))
        return 0

    t0 = time.time()
    jobs = allowed_jobs(args.jobs, args.job_mem_gb)
    if jobs < args.jobs:
        print(f"note: --jobs {args.jobs} lowered to {jobs} (free memory / --job-mem-gb)", file=sys.stderr)
    cached = sum(1 for u in units if u.trained and u.evaluated)
    earlier = os.environ.get(PROGRESS_ENV)
    if args.no_progress:  # also the runs' own bars, in this and every worker process
        os.environ[PROGRESS_ENV] = "0"
    try:
        records = [] if args.collect else execute(units, jobs=jobs, progress=not args.no_progress,
                                                  isolate=not args.in_process)
    except SweepError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    finally:
        if earlier is None:
            os.environ.pop(PROGRESS_ENV, None)
        else:
            os.environ[PROGRESS_ENV] = earlier
    errors = {(r["train_key"], r["eval_key"]): r["error"] for r in records if "error" in r}
    summary_rows = summarise(preset, units, splits, errors)
    meta = {"preset": preset.name, "title": preset.title, "config": args.config,
            "overrides": args.overrides, "seeds": seeds, "cache": str(cache),
            "wall_s": time.time() - t0, "computed": len(units) - cached, "cached": cached,
            "total": len(units), "collect": args.collect,
            "finished": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "base_config": to_dict(base)}
    _write_json(out / "sweep.json", {**meta, "rows": summary_rows})
    text = markdown(preset, summary_rows, splits, meta)
    _write_text(out / "table.md", text)
    print()
    print(text)
    print(f"written: {out / 'table.md'} and {out / 'sweep.json'}")
    for (tk, ek), err in errors.items():
        print(f"error in run {tk} (eval {ek}): {err}", file=sys.stderr)
    return 1 if errors else 0


if __name__ == "__main__":
    raise SystemExit(main())
