"""Running a sweep's units: train (unless cached), then evaluate, each (row, seed) once.

A finished piece has a marker file and is never recomputed; an interrupted training resumes
through the trainer's own resume (same run folder). Each finished piece's small result files are
copied to the keep folder (`Unit.keep`) as soon as it finishes. A lock file per run keeps two sweeps on one
cache from computing the same run; another lock makes the learned segmenter once for all workers.
Runs go to fresh spawned processes (`jobs` at a time) unless `isolate=False`.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
import socket
import time
import traceback
from pathlib import Path
from typing import Any, Callable

from moca_jax.config import Config, config_hash, save_config
from moca_jax.evaluation.runner import evaluate
from moca_jax.pipeline import prepare
from moca_jax.sweep.planning import (DATA_SECTIONS, EVAL_DONE, EVAL_RESULTS, TRAIN_DONE, SweepError, Unit,
                                     write_episode_outcomes)
from moca_jax.sweep.presets import METRICS
from moca_jax.util import progress_bar, write_json, write_text

LOCK = "sweep.lock"
SEGMENTER_LOCK = "segmenter.lock"


def _write_json(path: Path, obj: Any) -> None:
    """The sweep's JSON files: keys in their order."""
    write_json(path, obj, indent=2, sort_keys=False)


# The library calls a sweep drives; tests replace them with stand-ins.
# `--no-progress` sets this to "0"; the worker processes inherit it with the environment.
PROGRESS_ENV = "MOCA_SWEEP_PROGRESS"


def _progress() -> bool:
    """Whether the runs show their own progress bars (training, evaluation, data)."""
    return os.environ.get(PROGRESS_ENV, "1") != "0"


def run_training(cfg: Config, run_dir: Path) -> Path:
    from moca_jax.training.loop import train  # JAX, Orbax: in the process that trains
    return Path(train(cfg, run_dir=run_dir, progress=_progress()))


def run_evaluation(cfg: Config, run_dir: Path, out_dir: Path) -> dict:
    return evaluate(cfg, run_dir=run_dir, agent="model", data_root=cfg.data.root,
                    splits=list(cfg.data.valid_splits), out_dir=out_dir, progress=_progress())


def run_prepare(cfg: Config) -> None:
    """Build the dataset and features shared by all rows (before any training starts)."""
    prepare(cfg, progress=_progress())


def run_segmenter(cfg: Config) -> None:
    """Make the learned instance segmenter the evaluations share (a no-op once it exists)."""
    from moca_jax.perception.pretrain import ensure_segmenter  # JAX, Flax, Optax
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
    holds it, None once this process holds it. The file appears with its owner in it ("<host>
    <pid>", written under a temporary name, then hard-linked), so another sweep never reads it
    empty and takes it for a stale one; a lock of a dead process on this host is stale, one of
    another host (a machine sharing the filesystem) cannot be checked from here and counts as held."""
    run_dir.mkdir(parents=True, exist_ok=True)
    path = run_dir / (name or LOCK)
    tmp = path.with_name(f"{path.name}.tmp{os.getpid()}")
    tmp.write_text(f"{socket.gethostname()} {os.getpid()}")
    try:
        for _ in range(2):
            try:
                os.link(tmp, path)
                return None
            except FileExistsError:
                owner = _lock_owner(path)
                if owner:
                    return owner
                path.unlink(missing_ok=True)  # stale: its sweep was killed
        return 0
    finally:
        tmp.unlink(missing_ok=True)


def _lock_owner(path: Path) -> int:
    """The pid holding a lock file, 0 where its process is dead (or the file unreadable)."""
    try:
        host, _, pid = path.read_text().strip().rpartition(" ")
        pid = int(pid)
    except (OSError, ValueError):
        return 0
    if host and host != socket.gethostname():
        return pid
    return pid if _alive(pid) else 0


# A failed training's or evaluation's traceback, in its folder; removed once that piece succeeds.
ERROR_FILE = "sweep_error.txt"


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
            first.keep()
            # An earlier attempt's error, now out of date.
            (first.run_dir / ERROR_FILE).unlink(missing_ok=True)
    except Exception as e:  # noqa: BLE001 -- reported in the table, the sweep goes on
        err = f"training failed: {type(e).__name__}: {e}"
        write_text(first.run_dir / ERROR_FILE, traceback.format_exc())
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
            write_episode_outcomes(u.eval_dir, u.cfg.data.valid_splits)
            _write_json(u.eval_dir / EVAL_DONE, {"eval_s": time.time() - t0, "finished": time.time(),
                                                 "overrides": list(u.row.overrides)})
            u.keep()
            (u.eval_dir / ERROR_FILE).unlink(missing_ok=True)
            records.append({"train_key": u.train_key, "eval_key": u.eval_key})
        except Exception as e:  # noqa: BLE001
            write_text(u.eval_dir / ERROR_FILE, traceback.format_exc())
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


def group_units(units: list[Unit]) -> list[list[Unit]]:
    """The units by the trained model they share (one training each), repeated evaluations dropped."""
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
    # A group whose evaluations are all finished (in the cache or kept) needs nothing, even where
    # the cache lacks its checkpoints; any other group trains first unless the cache has the model.
    todo = [g for g in group_units(units) if not all(u.evaluated for u in g)]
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
    bar = progress_bar(total=len(todo), desc="sweep runs", unit="run", disable=not progress)
    if not isolate:
        for g in todo:
            bar.set_postfix_str(f"{g[0].row.key} seed {g[0].seed}")
            records += execute_group(g, run_training, run_evaluation, run_segmenter)
            bar.update(1)
    else:
        # `jobs` threads, each running one group at a time in a fresh process of its own: a worker
        # that dies (killed for memory, LLVM out of memory mappings) fails only its group, where one
        # shared process pool would break and fail every group still waiting in it.
        with cf.ThreadPoolExecutor(max_workers=jobs) as threads:
            futures = {threads.submit(_execute_in_process, g): g for g in todo}
            for fut in cf.as_completed(futures):
                try:
                    records += fut.result()
                except Exception as e:  # noqa: BLE001 -- the worker process died
                    records += [{"train_key": u.train_key, "eval_key": u.eval_key,
                                 "error": f"worker failed: {type(e).__name__}: {e}"} for u in futures[fut]]
                bar.update(1)
    bar.close()
    return records


def _execute_in_process(group: list[Unit]) -> list[dict]:
    """`execute_group` in a fresh spawned process (spawn, not fork: JAX's runtime threads do not
    survive a fork). The step functions are passed (by reference) so that the worker runs the same
    ones as this process."""
    with cf.ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("spawn")) as pool:
        return pool.submit(execute_group, group, run_training, run_evaluation, run_segmenter).result()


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

