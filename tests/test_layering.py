"""Imports run downwards only: no module imports a package above its own (DESIGN.md, "Who imports
whom"). The ground floor (ALFRED's lists, the config, the shared helpers and the interval
statistics) imports nothing above it; the sweeps may use evaluation, never the other way."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "moca_jax"

# Each unit of the package (a subpackage or a top-level module) and its floor: a unit may import
# units of its own floor or below. Units of one floor do not import each other except where listed.
FLOORS = {
    "__init__": 0, "alfred_spec": 0, "util": 0, "intervals": 0, "config": 0, "jit_maps": 0,
    "env": 1,
    "data": 2,
    "models": 3,
    "perception": 4,
    "pipeline": 5,
    "training": 6,
    "agent": 7,
    "evaluation": 8,
    "sweep": 9, "plot": 9,
    "bench": 10,
}
# Imports between units of the ground floor: the config uses the shared helpers.
SAME_FLOOR = {("config", "util")}


def _unit(path: Path) -> str:
    parts = path.relative_to(PACKAGE).parts
    return parts[0] if len(parts) > 1 else parts[0].removesuffix(".py")


def _imported_units(tree: ast.AST) -> set[str]:
    units = set()
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            if node.module == "moca_jax":
                names = [f"moca_jax.{alias.name}" for alias in node.names]
            else:
                names = [node.module]
        units.update(name.split(".")[1] for name in names if name.startswith("moca_jax."))
    return units


def test_every_unit_has_a_floor():
    units = {_unit(path) for path in PACKAGE.rglob("*.py")}
    assert units <= set(FLOORS), f"give these a floor in FLOORS: {sorted(units - set(FLOORS))}"


def test_no_import_runs_upwards():
    upward = []
    for path in sorted(PACKAGE.rglob("*.py")):
        unit = _unit(path)
        for other in _imported_units(ast.parse(path.read_text(), filename=str(path))):
            if other == unit or other not in FLOORS:
                continue
            if FLOORS[other] > FLOORS[unit] or (FLOORS[other] == FLOORS[unit] and (unit, other) not in SAME_FLOOR):
                upward.append(f"{path.relative_to(PACKAGE.parent)} imports moca_jax.{other}")
    assert not upward, "imports that run upwards or sideways:\n" + "\n".join(upward)
