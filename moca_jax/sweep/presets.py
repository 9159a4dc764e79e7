"""The paper's ablation tables as sweep presets: each row a set of dotted config overrides, with
the paper's numbers for that row (percent, path-length-weighted value second)."""

from __future__ import annotations

from dataclasses import dataclass, field

# The four figures of every cell, in results keys (contracts §7), and their column titles.
METRICS = (("success_rate", "plw_success_rate", "Task"),
           ("goal_condition_rate", "plw_goal_condition_rate", "Goal-Cond"))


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
    # The paper's claims that this table supports, as (better row, worse row) keys: each is
    # checked against the sweep's own intervals (reports.claim_rows).
    claims: tuple[tuple[str, str], ...] = ()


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
), claims=(("a", "b"), ("c", "d"), ("a", "c"), ("c", "e"), ("c", "g")))

# Table 4: evaluation-only ablations of the full model (one training serves all three rows).
IA_OE = Preset("ia_oe", "Table 4: instance association and obstruction evasion", (
    Row("full", "MOCA", (), _FULL),
    Row("no_ia", "-- w/o I.A.", ("eval.ia=false",),
        _paper((23.66, 17.47), (32.48, 25.18), (5.12, 3.04), (15.85, 10.32))),
    Row("no_oe", "-- w/o O.E.", ("eval.oe=off",),
        _paper((20.00, 15.08), (28.26, 22.67), (3.53, 2.38), (14.25, 10.53))),
), claims=(("full", "no_ia"), ("full", "no_oe")))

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
), claims=(("full", "no_lang"), ("full", "no_vision"), ("full", "goal_only"), ("full", "instr_only")))


def _stream_row(key, ipm, apm, paper) -> Row:
    name = {"goal": "G", "instr": "I", "goal_instr": "G,I"}
    return Row(key, f"{name[ipm]} / {name[apm]}", (f"model.ipm_lang={ipm}", f"model.apm_lang={apm}"),
               paper, {"IPM": name[ipm], "APM": name[apm]})


# Table 2: which language each stream reads.
STREAMS = Preset("streams", "Table 2: stream inputs of IPM and APM", (
    _stream_row("g_i", "goal", "instr", _FULL),
    _stream_row("gi_i", "goal_instr", "instr", _paper((29.76, 22.33), (39.40, 30.58), (5.97, 3.52), (18.25, 11.78))),
    _stream_row("g_gi", "goal", "goal_instr", _paper((28.05, 20.96), (35.89, 28.24), (5.36, 3.21), (17.26, 10.56))),
    _stream_row("gi_gi", "goal_instr", "goal_instr",
                _paper((26.34, 18.20), (34.28, 25.68), (5.36, 2.72), (16.23, 9.28))),
))

PRESETS: dict[str, Preset] = {p.name: p for p in (TABLE3, IA_OE, INPUTS, STREAMS)}
