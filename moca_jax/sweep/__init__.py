"""Ablation sweeps: the paper's tables, trained and evaluated by one command, over seeds.

    python -m moca_jax.sweep --preset table3 --seeds 3 --config configs/sweep.py

A preset is a list of rows (each a set of dotted config overrides, with the paper's numbers for
that row). Every (row, seed) is one *run*: train, then evaluate on the validation splits. Runs
are cached by their resolved config: the training part by the hash of every section but `eval`
and the segmenter's `perception.segmenter_*` keys (so evaluation-only ablations such as Table 4's
IA/OE, or a retrained segmenter, reuse the trained model) and the evaluation part by the hash of
the `eval` section and the segmenter's keys. A finished piece has a marker file and is never
recomputed; an interrupted training resumes through the trainer's own resume (same run folder).
Because the cache lives in one folder for all presets (`--cache`, default `<train.runs_dir>/sweep`),
the full-MOCA row that appears in every table is trained once. Each finished run's small result
files also go to a keep folder meant for version control (`--keep`, default `results/sweep`), so
that a checkout without the cache still has, and `--collect` still prints, every finished row.

The table prints Task SR and Goal-Cond with the path-length-weighted value in parentheses, for
each validation split, as mean ± the half-width of a 95 % Student-t interval over seeds (one seed:
the value alone; computed by `moca_jax.intervals`), with the paper's figure beside each.

The package, one job a module:
  presets.py    the paper's tables as presets, with the paper's numbers
  planning.py   one Unit per (row, seed), its cache keys (train_hash, eval_hash) and folders
  execution.py  training and evaluation of the units: worker processes, locks, markers
  reports.py    summaries of the cached results and the printed table
  __main__.py   the command line
"""

from moca_jax.sweep.execution import LOCK, allowed_jobs, execute, execute_group, group_units
from moca_jax.sweep.planning import (EVAL_DONE, EVAL_EPISODES, EVAL_RESULTS, KEPT_EVAL_FILES, KEPT_RUN_FILES,
                                     TRAIN_DONE, SweepError, Unit, eval_hash, plan, seeds_for, train_hash)
from moca_jax.sweep.presets import IA_OE, INPUTS, METRICS, PRESETS, STREAMS, TABLE3, Preset, Row
from moca_jax.sweep.reports import format_cell, markdown, summarise, table_rows

__all__ = ["LOCK", "allowed_jobs", "execute", "execute_group", "group_units", "EVAL_DONE", "EVAL_EPISODES",
           "EVAL_RESULTS", "KEPT_EVAL_FILES", "KEPT_RUN_FILES",
           "TRAIN_DONE", "SweepError", "Unit", "eval_hash", "plan", "seeds_for", "train_hash", "IA_OE", "INPUTS",
           "METRICS", "PRESETS", "STREAMS", "TABLE3", "Preset", "Row", "format_cell", "markdown", "summarise",
           "table_rows"]
