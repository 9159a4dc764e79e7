"""A sweep's results: per row the runs found in the cache, mean and interval of each figure, and
the printed table (Markdown) beside the paper's numbers."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from moca_jax.intervals import (difference_interval, mean_interval, paired_proportion_difference_interval,
                                proportion_difference_interval)
from moca_jax.sweep.planning import EVAL_DONE, EVAL_EPISODES, EVAL_RESULTS, TRAIN_DONE, Unit
from moca_jax.sweep.presets import METRICS, Preset
from moca_jax.util import format_table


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
            eval_dir = u.finished_eval_dir()
            results = _read_json(eval_dir / EVAL_RESULTS) if eval_dir else None
            train_info = _read_json(u.run_file(TRAIN_DONE)) or {}
            eval_info = (_read_json(eval_dir / EVAL_DONE) if eval_dir else None) or {}
            episodes = (_read_json(eval_dir / EVAL_EPISODES) or {}).get("splits") if eval_dir else None
            run = {"seed": u.seed, "train_key": u.train_key, "eval_key": u.eval_key,
                   "run_dir": str(u.run_dir), "train_s": train_info.get("train_s"),
                   "eval_s": eval_info.get("eval_s"), "results": results, "episodes": episodes,
                   # a training still running has validated some epochs only: its figures wait for the end
                   "offline": best_valid_record(u.run_file("metrics.jsonl")) if train_info else None}
            err = errors.get((u.train_key, u.eval_key))
            if err:
                run["error"] = err
            runs.append(run)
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


def best_valid_record(metrics_path: Path) -> dict | None:
    """The last `kind == 'valid'` record flagged `best_seen` in a run's metrics.jsonl."""
    best = None
    try:
        with open(metrics_path) as f:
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


def _successes(row: dict, split: str) -> tuple[int, int]:
    """(successful episodes, episodes) of a row's finished runs on `split`, pooled over seeds."""
    k = n = 0
    for run in row["runs"]:
        res = (run["results"] or {}).get(split, {}).get("all")
        if res and res.get("episodes"):
            k += int(res["successes"])
            n += int(res["episodes"])
    return k, n


def _paired(x: dict, y: dict, split: str) -> tuple[int, int, int] | None:
    """(episodes won by x only, by y only, pairs) over the (seed, episode) pairs both rows ran
    (the seeds both have finished: a sweep still running pairs what it has), or None unless every
    finished run of both rows has its episodes and the common seeds ran the same episodes."""
    runs = {}
    for side, row in enumerate((x, y)):
        for run in row["runs"]:
            if run.get("results") is None:
                continue
            outcomes = (run.get("episodes") or {}).get(split)
            if outcomes is None:
                return None
            runs.setdefault(run.get("seed"), [None, None])[side] = outcomes
    common = [(a, b) for a, b in runs.values() if a is not None and b is not None]
    if not common:
        return None
    only_x = only_y = n = 0
    for a, b in common:
        if set(a) != set(b):
            return None
        for key, won in a.items():
            only_x += won and not b[key]
            only_y += b[key] and not won
            n += 1
    return (only_x, only_y, n) if n else None


def _verdict(diff: float, half: float) -> str:
    return "holds" if diff - half > 0 else "reversed" if diff + half < 0 else "cannot be separated"


def claim_rows(preset: Preset, summary_rows: list[dict], splits: tuple[str, ...]) -> list[dict]:
    """Each of the paper's claims "x > y" (Task SR) per split: our difference with its 95 %
    interval and the verdict: it holds (the interval lies above 0), it is reversed (below 0), or
    the rows cannot be separated. Over seeds (Welch) where both rows have 2 or more, otherwise
    over the episodes pooled across seeds (evaluation noise only: says so in the `interval` column):
    paired episode by episode over the seeds both rows ran, whose episodes are the same in every
    row of a sweep, else as independent samples. Wherever the episodes pair, the `paired`
    column gives that interval and verdict too, and `won / lost` the episodes only x, only y
    completed: with several seeds it is narrower than the seeds' interval, since it holds the
    evaluation's noise and only part of the seeds'."""
    by_key = {r["key"]: r for r in summary_rows}
    out = []
    for better, worse in preset.claims:
        x, y = by_key.get(better), by_key.get(worse)
        for split in splits:
            line = {"claim": f"{x['label'] if x else better} > {y['label'] if y else worse}",
                    "split": split_label(split)}
            px = x and x["paper"].get(split, {}).get("success_rate")
            py = y and y["paper"].get(split, {}).get("success_rate")
            line["paper"] = f"{px[0] - py[0]:+.2f}" if px and py else "-"
            sx = x and x["summary"].get(split, {}).get("success_rate")
            sy = y and y["summary"].get(split, {}).get("success_rate")
            if not sx or not sy:
                out.append({**line, "ours": "-", "interval": "-", "verdict": "not run yet",
                            "paired": "-", "won / lost": "-"})
                continue
            pairs = _paired(x, y, split)
            paired = None
            if pairs is not None:
                d, h = paired_proportion_difference_interval(*pairs)
                paired = (100.0 * d, 100.0 * h)
            diff, half = difference_interval(sx["values"], sy["values"])
            interval = f"seeds ({sx['n']} / {sy['n']})"
            if half is None:
                if paired is not None:
                    diff, half = paired
                    interval = f"paired episodes ({pairs[2]})"
                else:
                    (k1, n1), (k2, n2) = _successes(x, split), _successes(y, split)
                    diff, half = proportion_difference_interval(k1, n1, k2, n2)
                    interval = f"episodes ({n1} / {n2})"
                    diff, half = 100.0 * diff, 100.0 * half
            out.append({**line, "ours": f"{diff:+.2f} ± {half:.2f}", "interval": interval,
                        "verdict": _verdict(diff, half),
                        "paired": (f"{paired[0]:+.2f} ± {paired[1]:.2f} over {pairs[2]}: {_verdict(*paired)}"
                                   if paired else "-"),
                        "won / lost": f"{pairs[0]} / {pairs[1]}" if pairs else "-"})
    return out


def markdown(preset: Preset, summary_rows: list[dict], splits: tuple[str, ...], meta: dict) -> str:
    lines = [f"# {preset.title}", "",
             f"- config: `{meta['config']}`" + (f", overrides `{' '.join(meta['overrides'])}`"
                                                 if meta["overrides"] else ""),
             f"- seeds: {', '.join(map(str, meta['seeds']))} (train.seed)",
             "- cells: mean ± 95 % t-interval half-width over seeds, path-length-weighted in "
             "parentheses, percent; `(paper)` = the paper's value",
             (f"- collected from the run cache with --collect: {meta['cached']} of {meta['total']} runs finished"
              if meta.get("collect") else
              f"- wall time of this invocation: {meta['wall_s']:.0f} s; computed runs: "
              f"{meta['computed']}, cached: {meta['cached']}"), "",
             format_table(table_rows(summary_rows, splits)), ""]
    if preset.claims:
        lines += ["## The paper's claims, checked (Task SR difference in points, 95 % interval)", "",
                  "Interval over `seeds`: Welch's t over the rows' seeds. Over `paired episodes`: "
                  "Agresti-Min over the episodes both rows ran (the seeds both have, the same episodes); over "
                  "`episodes`: Agresti-Caffo over each row's episodes. The episode intervals hold the "
                  "evaluation's noise only, not the training seed's. `paired`: the paired interval and "
                  "its verdict wherever the episodes pair (with several seeds it treats their episodes "
                  "as one sample); `won / lost`: the episodes only the first row, only the second "
                  "completed.", "",
                  format_table(claim_rows(preset, summary_rows, splits)), ""]
    times = []
    for r in summary_rows:
        for run in r["runs"]:
            times.append({"row": r["label"], "seed": run["seed"], "run": run["train_key"],
                          "train s": _fmt_s(run["train_s"]), "eval s": _fmt_s(run["eval_s"]),
                          "episodes": _run_episodes(run, splits),
                          "error": run.get("error", "")})
    lines += ["## Offline validation accuracy (trainer's metrics at the best_seen checkpoint, gold frames, "
              "the decoder's own previous actions, %)", "",
              format_table(offline_rows(summary_rows, splits)), ""]
    lines += ["## Runs", "", format_table(times), ""]
    return "\n".join(lines)


def _run_episodes(run: dict, splits: tuple[str, ...]) -> str:
    """'120 / 120': the episodes this run's own evaluation holds per split ('-' where it has none)."""
    results = run.get("results") or {}
    return " / ".join(str(results.get(s, {}).get("all", {}).get("episodes", "-")) for s in splits)


def _fmt_s(x) -> str:
    return "-" if x is None else f"{x:.0f}"

