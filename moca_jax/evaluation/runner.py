"""The evaluation runner: parallel, resumable, one JSON line per finished episode.

    evaluate(cfg, run_dir=..., agent="model"|"expert"|"expert_ocl"|"random", data_root=..., splits=[...],
             out_dir=..., workers=N, subgoals=False) -> {split: {"all": metrics, task_type: ...}}

Episodes are the split file's entries (one per annotation, `(task, repeat_idx)`), in file order.
They are cut into groups of `eval.batch_episodes` that step in lockstep; groups go to `workers`
spawned processes (each builds its agent and envs once). Only this process writes the results
(with `distributed=True`, several such processes share the groups, each with its own files):
`<out>/<split>.jsonl` (and `<split>.subgoals.jsonl`), appended, flushed and fsynced per group,
so a killed evaluation resumes where it stopped and no episode is lost, duplicated or dropped.
`<out>/eval_meta.json` pins what produced the lines (agent, run, eval settings): resuming with
different settings is an error instead of a mixed table. The metrics go to `<out>/results.json`,
the failure tables (how episodes ended, their first failed actions: evaluation/failures.py) to
`<out>/failures.md`.

Departure from MOCA (documented, deliberate): an episode that raises is a recorded failure.
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import os
import time
from pathlib import Path
from typing import Any, Iterable, Sequence

from moca_jax.config import Config, ConfigError, apply_overrides, from_dict, read_config_json, to_dict
from moca_jax.evaluation import failures, metrics
from moca_jax.evaluation.store import SplitLogs, task_key
from moca_jax.jit_maps import MapGuard
from moca_jax.util import exit_with_parent, progress_bar, write_json, write_text

AGENTS = ("model", "expert", "expert_ocl", "random")
RESULTS_FILE = "results.json"
META_FILE = "eval_meta.json"

# Step limits of MOCA's validation driver and of ALFRED's leaderboard script.
PRESETS: dict[str, list[str]] = {
    "valid": ["eval.max_steps=400", "eval.max_fails=10"],
    "leaderboard": ["eval.max_steps=1000", "eval.max_fails=10"],
}

# Eval settings that do not change any episode's result (so a resume may change them). Not
# batch_episodes: batched matmuls round differently, which can flip a near-tied argmax late in
# a long episode, so a resume keeps the lockstep size.
_NEUTRAL_EVAL_KEYS = ("workers", "max_episodes")


class EvalError(RuntimeError):
    """A bad evaluation request (missing run or data, a resume with other settings)."""


def apply_preset(cfg: Config, preset: str | None) -> Config:
    if not preset:
        return cfg
    if preset not in PRESETS:
        raise ConfigError(f"unknown preset {preset!r}; expected one of {', '.join(PRESETS)}")
    return apply_overrides(cfg, PRESETS[preset])


# ----------------------------------------------------------------------------------------------
# what to run


@dataclasses.dataclass(frozen=True)
class WorkItem:
    split: str
    task: str
    repeat_idx: int
    subgoal_idx: int | None = None

    @property
    def key(self) -> tuple:
        base = (self.task, self.repeat_idx)
        return base if self.subgoal_idx is None else base + (self.subgoal_idx,)


def list_episodes(data_root: Path, splits_file: str, split: str, max_episodes: int = 0) -> list[tuple[str, int]]:
    """(task, repeat_idx) of a split in split-file order (the first `max_episodes` if > 0)."""
    from moca_jax.data import schema

    path = schema.resolve_splits_file(data_root, splits_file or None)
    entries = schema.load_splits(path)
    if split not in entries:
        raise EvalError(f"split {split!r} is not in {path}; it has {', '.join(entries) or 'none'}")
    out = [(e.task, e.repeat_idx) for e in entries[split]]
    return out[:max_episodes] if max_episodes > 0 else out


def load_traj(data_root: Path, split: str, task: str) -> dict:
    from moca_jax.data import schema

    return schema.load_traj(Path(data_root) / split / task / schema.TRAJ_FILE,
                            test=True if schema.is_test_split(split) else None)


def _subgoal_work(data_root: Path, split: str, episodes: list[tuple[str, int]]) -> list[WorkItem]:
    from moca_jax.evaluation.rollout import subgoal_items

    items, cache = [], {}
    for task, r in episodes:
        if task not in cache:
            cache[task] = subgoal_items(load_traj(data_root, split, task))
        items += [WorkItem(split, task, r, sg) for sg in cache[task]]
    return items


# ----------------------------------------------------------------------------------------------
# workers: one agent and a set of envs per process


_WORKER: dict[str, Any] = {}


def _init_worker(spec: dict) -> None:
    """Build the envs once per process (spawned workers and the main process). A failure is
    kept and raised by the first group (a raising Pool initializer would respawn forever)."""
    exit_with_parent()  # a spawned worker ends with its parent, even one killed with SIGKILL
    try:
        _setup_worker(spec)
    except Exception as exc:  # noqa: BLE001
        _WORKER.clear()
        _WORKER["setup_error"] = exc


def _setup_worker(spec: dict) -> None:
    import importlib

    cfg = from_dict(spec["cfg"])
    module, _, name = spec["env_factory"].partition(":")
    make_env = getattr(importlib.import_module(module), name)
    _WORKER.clear()
    _WORKER["spec"] = spec
    _WORKER["cfg"] = cfg
    kwargs = spec.get("env_kwargs") or {}
    _WORKER["envs"] = [make_env(frame_size=cfg.env.frame_size, **kwargs) for _ in range(cfg.eval.batch_episodes)]
    _WORKER["agents"] = {}


def _agent_for(subgoals: bool):
    """The agent; the subgoal evaluation feeds back `eval.subgoal_oe_feed` (eval_subgoals.py:
    the executed action), sharing the loaded model."""
    agents = _WORKER["agents"]
    if "task" not in agents:
        spec, cfg = _WORKER["spec"], _WORKER["cfg"]
        agents["task"] = build_agent(spec["agent"], cfg, run_dir=spec["run_dir"], which=spec["which"])
    if not subgoals:
        return agents["task"]
    if "subgoal" not in agents:
        task_agent = agents["task"]
        agents["subgoal"] = (task_agent.with_feed(_WORKER["cfg"].eval.subgoal_oe_feed)
                             if hasattr(task_agent, "with_feed") else task_agent)
    return agents["subgoal"]


def build_agent(kind: str, cfg: Config, *, run_dir: str | None = None, which: str = "best_seen"):
    from moca_jax.agent.agents import ExpertAgent, RandomAgent

    if kind == "expert":
        return ExpertAgent()
    if kind == "expert_ocl":  # the expert's actions behind OCL + IA (the masks' ceiling)
        from moca_jax.agent.agents import OCLExpertAgent
        from moca_jax.agent.policy import make_mask_generator

        return OCLExpertAgent(make_mask_generator(cfg.eval, cfg), ia=cfg.eval.ia,
                              tie_break=cfg.eval.tie_break, mask_shape=cfg.eval.mask_shape,
                              tie_margin=cfg.eval.tie_margin)
    if kind == "random":
        return RandomAgent(seed=cfg.train.seed)
    if kind == "model":
        from moca_jax.agent.policy import build_model_agent

        return build_model_agent(cfg, run_dir, which=which)
    raise EvalError(f"unknown agent {kind!r}; expected one of {', '.join(AGENTS)}")


def _run_items(items: Sequence[WorkItem]) -> list[dict]:
    """Run one lockstep group (same split, same mode) in this process."""
    from moca_jax.agent.agents import Episode
    from moca_jax.evaluation.rollout import error_summary, run_group

    if "setup_error" in _WORKER:  # not an episode's failure: the whole evaluation cannot run
        raise _WORKER["setup_error"]
    spec, cfg = _WORKER["spec"], _WORKER["cfg"]
    split = items[0].split
    subgoals = items[0].subgoal_idx is not None
    episodes, ok_items, records = [], [], []
    for it in items:
        try:
            traj = load_traj(spec["data_root"], split, it.task)
            episodes.append(Episode(traj=traj, repeat_idx=it.repeat_idx, task=it.task))
            ok_items.append(it)
        except Exception as exc:  # noqa: BLE001 - an unreadable trajectory is a recorded failure
            err, tb = error_summary(exc)
            records.append(_error_record(it, err, tb))
    if episodes:
        # each language length compiles the agent's steps again: keep their code under the limit
        _WORKER.setdefault("map_guard", MapGuard()).check()
        agent = _agent_for(subgoals)  # raises (the evaluation stops) if the run cannot be loaded
        video = _video_recorder(spec, ok_items, episodes)
        records += run_group(_WORKER["envs"], agent, episodes, split=split,
                             max_steps=cfg.eval.max_steps, max_fails=cfg.eval.max_fails,
                             subgoal_idxs=[it.subgoal_idx for it in ok_items] if subgoals else None,
                             on_step=video.on_step if video else None)
        if video:
            video.finish()
    return records


def _error_record(it: WorkItem, err: str, tb: str) -> dict:
    rec = {"task": it.task, "repeat_idx": it.repeat_idx, "split": it.split, "task_id": "",
           "task_type": "", "steps": 0, "fails": 0, "no_instance": 0, "evasions": 0,
           "end_reason": "error", "error": err, "traceback": tb, "success": False}
    if it.subgoal_idx is not None:
        rec.update(subgoal_idx=it.subgoal_idx, subgoal_type="", path_len=0, expert_path_len=0)
    else:
        # the trajectory could not be read: one unmet condition and no path weight
        rec.update(goal_conditions_met=0, goal_conditions_total=1, path_len_weight=0, actions=[])
    return rec


def _video_recorder(spec: dict, items: Sequence[WorkItem], episodes):
    wanted = {tuple(k) for k in spec.get("video_keys", [])}
    rows = [i for i, it in enumerate(items) if it.subgoal_idx is None and (it.split,) + it.key in wanted]
    if not rows:
        return None
    from moca_jax.evaluation.video import EpisodeVideo

    return EpisodeVideo(Path(spec["out_dir"]) / "videos", items, episodes, rows, spec.get("video_format", "gif"))


# ----------------------------------------------------------------------------------------------
# the driver


def _fingerprint(cfg: Config, agent: str, run_dir: str | None, which: str) -> dict:
    ev = {k: v for k, v in to_dict(cfg.eval).items() if k not in _NEUTRAL_EVAL_KEYS}
    step = None
    if agent == "model":
        # the checkpoint's step: a run that trained on since the partial evaluation is another model
        from moca_jax.training.checkpoints import RunCheckpoints

        ck = RunCheckpoints(run_dir, create=False)
        try:
            step = ck.step(which)
        finally:
            ck.close()
        if step is None:
            raise EvalError(f"run {str(run_dir)!r} has no {which!r} checkpoint yet (still training, "
                            "or choose --which latest/best_seen/best_unseen)")
        _check_run_encoder(run_dir)
    return {"agent": agent, "run_dir": str(Path(run_dir).resolve()) if run_dir else None,
            "which": which if agent == "model" else None, "checkpoint_step": step, "eval": ev,
            "frame_size": cfg.env.frame_size}


def _check_run_encoder(run_dir: str) -> None:
    """The run's frame encoder exists (and is the one it trained with): evaluation loads it,
    never trains one, so a missing one is this one error, before any worker starts."""
    from moca_jax.perception.weights import WeightsMissing, feature_weights, run_encoder_config

    run_cfg = read_config_json(Path(run_dir) / "config.json")
    try:
        feature_weights(run_encoder_config(run_cfg, run_dir))
    except WeightsMissing as e:
        raise EvalError(f"run {str(run_dir)!r}: {e}") from None


def _check_meta(out_dir: Path, meta: dict, fresh: bool) -> None:
    """`out_dir` holds nothing or results of this same evaluation (or `fresh` discards them);
    writes nothing: a refused evaluation leaves no trace (`_start_meta` writes, once it runs)."""
    import json

    path = out_dir / META_FILE
    if path.exists() and not fresh:
        try:
            old = json.loads(path.read_text())
        except json.JSONDecodeError:
            old = None
        if old != meta:
            raise EvalError(
                f"{out_dir} holds results of another evaluation ({path} differs: "
                f"{_diff(old, meta)}); pass --fresh to discard them or choose another --out")


def _start_meta(out_dir: Path, meta: dict, fresh: bool) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    if fresh:
        for p in out_dir.glob("*.jsonl"):
            p.unlink()
    write_json(out_dir / META_FILE, meta, fsync=True)


def _diff(old, new) -> str:
    if not isinstance(old, dict):
        return "unreadable"
    keys = []
    for k in sorted(set(old) | set(new)):
        if isinstance(old.get(k), dict) and isinstance(new.get(k), dict):
            keys += [f"{k}.{kk}" for kk in sorted(set(old[k]) | set(new[k])) if old[k].get(kk) != new[k].get(kk)]
        elif old.get(k) != new.get(k):
            keys.append(k)
    return ", ".join(keys) or "?"


def default_out_dir(run_dir, data_root, agent: str) -> Path:
    """<run>/eval for a model, <data>/eval/<agent> for the baselines."""
    return Path(run_dir) / "eval" if run_dir else Path(data_root) / "eval" / agent


def _chunks(items: list[WorkItem], n: int) -> list[list[WorkItem]]:
    return [items[i:i + n] for i in range(0, len(items), n)]


@dataclasses.dataclass(frozen=True)
class _Processes:
    """This process's place among the processes of a multi-process evaluation (`jax.distributed`,
    joined by the caller): they share one output folder, each runs every `count`-th group."""

    index: int = 0
    count: int = 1

    @classmethod
    def joined(cls) -> "_Processes":
        import jax

        if not jax.distributed.is_initialized():
            raise EvalError("distributed=True needs jax.distributed joined first "
                            "(moca_jax.training.sharding.initialize_distributed; evaluate.py --distributed)")
        return cls(jax.process_index(), jax.process_count())

    def barrier(self, name: str, timeout_s: int) -> None:
        if self.count > 1:
            from moca_jax.training import sharding

            try:
                sharding.barrier(name, timeout_s)
            except sharding.DistributedError as e:
                raise EvalError(str(e)) from None


# How long the processes of a distributed evaluation wait for each other: a share of the episodes
# may take hours; a peer that dies meanwhile ends the others through JAX's heartbeat, much sooner.
SHARE_TIMEOUT_S = 24 * 3600
START_TIMEOUT_S = 600  # loading the logs and checking the first episode, in every process


def evaluate(cfg: Config, *, run_dir: str | os.PathLike | None = None, agent: str = "model",
             data_root: str | os.PathLike | None = None, splits: Iterable[str] = ("valid_seen", "valid_unseen"),
             out_dir: str | os.PathLike | None = None, workers: int | None = None,
             subgoals: bool = False, batch_episodes: int | None = None, which: str = "best_seen",
             video: int = 0, video_format: str = "gif", fresh: bool = False, progress: bool = True,
             env_factory: str = "moca_jax.env:Env", distributed: bool = False,
             _stop_after_groups: int | None = None) -> dict:
    """Evaluate an agent on splits; returns {split: {"all": metrics, "<task_type>": metrics,
    ["subgoals": {subgoal_type: metrics}], ["with_dropped": ...]}} (docs/contracts.md §7) and writes
    results.json. On a grounded data root (`grounded_drops`) "with_dropped" is the Task SR and PLW SR
    with the trajectories the replay dropped counted as failed episodes (the paper scores every
    annotation); "all" and the rest stay over the kept episodes.

    `env_factory` ("module:callable", called with frame_size=...) makes each worker's envs; it is
    a name, not an object, so that spawned workers can import it. `_stop_after_groups` stops
    after that many groups (tests simulate a kill with it).

    `distributed=True` (after `jax.distributed` was joined, e.g. by `evaluate.py --distributed`):
    every process calls this with the same arguments; they cut the episodes not yet done into the
    same lockstep groups as one process would, process i runs groups i, i+N, ... and appends to its
    own file (store.SplitLogs), and process 0 writes eval_meta.json and results.json. So the results
    equal a one-process run's, and a killed run resumes (with any number of processes) without
    losing or repeating an episode. Every process returns the merged results.
    """
    procs = _Processes.joined() if distributed else _Processes()
    if agent not in AGENTS:
        raise EvalError(f"unknown agent {agent!r}; expected one of {', '.join(AGENTS)}")
    if video_format not in ("gif", "mp4"):
        raise EvalError(f"video_format {video_format!r}: expected 'gif' or 'mp4'")
    if agent == "model":
        if run_dir is None:
            raise EvalError("agent 'model' needs a run folder (--run RUN_DIR)")
        if not Path(run_dir).is_dir():
            raise EvalError(f"run folder {str(run_dir)!r} does not exist (expected a folder made by train.py)")
    overrides = []
    if workers is not None:
        overrides.append(f"eval.workers={workers}")
    if batch_episodes is not None:
        overrides.append(f"eval.batch_episodes={batch_episodes}")
    cfg = apply_overrides(cfg, overrides)
    data_root = Path(data_root or cfg.data.root)
    if not data_root.is_dir():
        raise EvalError(f"data root {str(data_root)!r} does not exist (pass --data or set data.root)")
    splits = list(splits)
    if not splits:
        raise EvalError("no split to evaluate (pass --split valid_seen ...)")
    out_dir = Path(out_dir) if out_dir is not None else default_out_dir(run_dir, data_root, agent)
    meta = _fingerprint(cfg, agent, str(run_dir) if run_dir else None, which)
    _check_meta(out_dir, meta, fresh)
    drops = grounded_drops(cfg, data_root, splits)  # before any episode runs: a bad grounding.json stops here

    # work: every (split, episode[, subgoal]) not yet in its logs. Every process reads them all here,
    # while none writes (a barrier follows), so all cut the same groups.
    logs: dict[tuple[str, bool], SplitLogs] = {}
    expected: dict[tuple[str, bool], set] = {}
    pending: list[list[WorkItem]] = []
    video_keys: list = []
    for split in splits:
        episodes = list_episodes(data_root, cfg.data.splits_file, split, cfg.eval.max_episodes)
        for sub in [False, True] if subgoals else [False]:
            log = logs[(split, sub)] = SplitLogs(out_dir, f"{split}{'.subgoals' if sub else ''}")
            done = {} if fresh else log.load()
            items = (_subgoal_work(data_root, split, episodes) if sub
                     else [WorkItem(split, t, r) for t, r in episodes])
            expected[(split, sub)] = {it.key for it in items}
            if not sub and len(video_keys) < video:
                video_keys += [[split, it.task, it.repeat_idx] for it in items[:video - len(video_keys)]]
            todo = [it for it in items if it.key not in done]
            pending += _chunks(todo, cfg.eval.batch_episodes)
    spec = {"cfg": to_dict(cfg), "agent": agent, "run_dir": str(run_dir) if run_dir else None,
            "which": which, "data_root": str(data_root), "out_dir": str(out_dir),
            "video_keys": video_keys, "video_format": video_format, "env_factory": env_factory,
            "env_kwargs": env_kwargs(cfg, data_root)}

    if pending:
        _preflight(spec, pending[0][0])
        if procs.index == 0 and cfg.eval.mask_generator == "learned" and (agent == "expert_ocl" or
                                                                          (agent == "model" and cfg.model.ocl)):
            _ensure_segmenter(cfg, progress)
    if procs.index == 0:
        _start_meta(out_dir, meta, fresh)  # only now: a refusal above leaves nothing behind
    procs.barrier("eval_start", START_TIMEOUT_S)  # every log read (and --fresh's clean-up done) before any write
    mine = pending[procs.index::procs.count]
    limit = len(mine) if _stop_after_groups is None else min(_stop_after_groups, len(mine))
    n_total = sum(len(g) for g in mine[:limit])
    bar = progress_bar(total=n_total, desc=f"evaluate {agent}", unit="ep",
                       disable=not progress or n_total == 0 or procs.index > 0)
    t0 = time.time()

    def write(group: list[WorkItem], records: list[dict]) -> None:
        logs[(group[0].split, group[0].subgoal_idx is not None)].writer(procs.index).append(records)
        bar.update(len(records))

    if cfg.eval.workers <= 1 or limit <= 1:
        _init_worker(spec)
        for group in mine[:limit]:
            write(group, _run_items(group))
    else:
        ctx = mp.get_context("spawn")  # JAX is not fork-safe
        with ctx.Pool(min(cfg.eval.workers, limit), initializer=_init_worker, initargs=(spec,)) as pool:
            by_id = {id(g): g for g in mine[:limit]}
            for gid, records in pool.imap_unordered(_run_tagged, [(id(g), g) for g in mine[:limit]]):
                write(by_id[gid], records)
    bar.close()
    elapsed = time.time() - t0
    procs.barrier("eval_done", SHARE_TIMEOUT_S)  # every share written before the results are read

    results = collect(out_dir, splits, subgoals, drops=drops)
    complete = all(expected[k] <= set(log.load()) for k, log in logs.items())
    if procs.index == 0:
        write_json(out_dir / RESULTS_FILE, fsync=True, obj={
            "results": results, "meta": meta, "episodes_run_now": sum(len(g) for g in pending) if complete else None,
            "seconds_now": elapsed, "complete": complete, "processes": procs.count,
            "config": to_dict(cfg)})
        write_text(out_dir / failures.FAILURES_FILE,
                   failures.format_failures({s: failures.failure_summary(load_records(out_dir, s)) for s in splits}))
    return results


def env_kwargs(cfg: Config, data_root) -> dict:
    """What the env factory gets besides frame_size: the grounded source's rebuilt floor plans
    (`<data root>/scenes`), where ALFRED's trajectories start from their own initial state, and
    `depth=True` when the perception reads depth (`perception.semantic_depth`). Keys are given
    only when needed, so that factories which know neither still work."""
    kwargs: dict = {}
    if cfg.perception.semantic_depth:  # validate(): only with perception.mode='semantic'
        kwargs["depth"] = True
    if cfg.data.source == "alfred_grounded":
        from moca_jax.env.grounded_data import scenes_dir

        kwargs["grounded_scenes"] = str(scenes_dir(data_root))
    return kwargs


def _ensure_segmenter(cfg: Config, progress: bool) -> None:
    """`eval.mask_generator=learned`: name the segmenter used, and when it is missing train it
    here, once (in `<data.root>/perception/`, from the config's training frames), saying so and
    how long it took; the workers then load it."""
    from moca_jax.perception.pretrain import ensure_segmenter
    from moca_jax.perception.weights import WeightsMissing, cached_weights, default_segmenter_path

    p = cfg.perception
    path = default_segmenter_path(cfg)
    try:
        print(f"learned masks: segmenter {cached_weights(p.segmenter_weights, 'segmenter_weights', path, None)}",
              flush=True)
        return
    except WeightsMissing:
        if p.segmenter_weights:  # a named file that is not there is not trained in its place
            raise
    print(f"learned masks: no segmenter at {path}; training one (perception.segmenter_kind={p.segmenter_kind}) "
          f"on up to {p.segmenter_max_frames} frames of {Path(cfg.data.root) / cfg.data.train_split}", flush=True)
    t0 = time.time()
    ensure_segmenter(cfg, progress=progress)
    print(f"learned masks: segmenter trained in {time.time() - t0:.0f} s: {path} (its report: "
          f"{path.with_suffix('.json')})", flush=True)


def _preflight(spec: dict, item: WorkItem) -> None:
    """Set up the first pending episode here, so that data the simulator cannot run (e.g.
    ALFRED's own scenes without their rebuilt floor plans) is one clear error, not a table of
    failures."""
    import importlib

    module, _, name = spec["env_factory"].partition(":")
    env = getattr(importlib.import_module(module), name)(frame_size=from_dict(spec["cfg"]).env.frame_size,
                                                         **(spec.get("env_kwargs") or {}))
    path = Path(spec["data_root"]) / item.split / item.task
    traj = load_traj(spec["data_root"], item.split, item.task)
    try:
        env.reset(traj)
    except Exception as exc:  # noqa: BLE001
        raise EvalError(f"{path}: the simulator cannot set up this episode ({type(exc).__name__}: {exc}); "
                        "evaluation needs trajectories the simulator generated (python -m moca_jax.env "
                        "generate) or ALFRED's on their rebuilt floor plans (a data root prepared with "
                        "data.source=alfred_grounded, which holds them in <data root>/scenes)") from exc


def _run_tagged(arg):
    gid, group = arg
    return gid, _run_items(group)


def collect(out_dir: str | os.PathLike, splits: Iterable[str], subgoals: bool = False, *,
            drops: dict | None = None) -> dict:
    """Metrics from the JSON lines in `out_dir` (what `evaluate` returns). With `drops`
    (`grounded_drops`: a grounded data root) each split also gets its `with_dropped` block."""
    out_dir = Path(out_dir)
    results = {}
    for split in splits:
        # sorted by key: the sums (and so the floats) do not depend on the finishing order
        records = load_records(out_dir, split)
        results[split] = metrics.split_metrics(records)
        if drops is not None:
            results[split]["with_dropped"] = _with_dropped(records, drops[split])
        if subgoals:
            results[split]["subgoals"] = metrics.subgoal_metrics(load_records(out_dir, split, subgoals=True))
    return results


def grounded_drops(cfg: Config, data_root, splits: Iterable[str]) -> dict | None:
    """For a grounded data root (`cfg.data.source == 'alfred_grounded'`, the setting that also gives
    the envs its floor plans: `env_kwargs`): {split: {"trajectories", "annotations",
    "path_len_weight"} of the trajectories its replay dropped (`grounded_data.dropped_annotations`),
    plus "kept": the split file's (task, repeat_idx)}; None for the other sources. A grounded root
    without a readable grounding.json (or an older one without the dropped sources) is an EvalError."""
    if cfg.data.source != "alfred_grounded":
        return None
    from moca_jax.env.grounded_data import REPORT_FILE, GroundingError, dropped_annotations

    try:
        dropped = dropped_annotations(data_root)
    except GroundingError as e:
        raise EvalError(str(e)) from None
    out = {}
    for split in splits:
        if split not in dropped:
            raise EvalError(f"{Path(data_root) / REPORT_FILE}: no record of split {split!r} (it has "
                            f"{', '.join(dropped) or 'none'}); prepare the root with that split")
        out[split] = {**dropped[split], "kept": list_episodes(data_root, cfg.data.splits_file, split)}
    return out


def _with_dropped(records: list[dict], drop: dict) -> dict:
    """A grounded split's headline: SR and PLW SR with the dropped trajectories' episodes counted as
    failures (`metrics.with_dropped`), when the records are exactly the split's kept episodes
    (`complete`); otherwise (--max-episodes, an unfinished run) only the counts, marked
    `complete: False`: a part of the kept episodes plus every dropped one would be neither figure."""
    kept = {tuple(k) for k in drop["kept"]}
    done = {task_key(r) for r in records}
    if done != kept:
        return {"complete": False, "dropped_episodes": drop["annotations"],
                "dropped_trajectories": drop["trajectories"], "kept_episodes": len(kept),
                "evaluated_episodes": len(done & kept)}
    return {**metrics.with_dropped(records, drop["annotations"], drop["path_len_weight"]), "complete": True,
            "dropped_trajectories": drop["trajectories"], "kept_episodes": len(kept)}


def load_records(out_dir: str | os.PathLike, split: str, subgoals: bool = False) -> list[dict]:
    """The episode (or subgoal) records of a split, sorted by key."""
    logs = SplitLogs(out_dir, f"{split}{'.subgoals' if subgoals else ''}")
    return [r for _, r in sorted(logs.load().items())]


__all__ = ["evaluate", "collect", "grounded_drops", "default_out_dir", "build_agent", "apply_preset", "PRESETS",
           "EvalError", "AGENTS", "task_key", "load_records"]
