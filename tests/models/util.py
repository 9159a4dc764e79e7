"""Test helpers: jit with XLA's cheapest backend optimisation (compiles ~3x faster; the tiny
test models run fast either way, and the results are the same computation)."""

from __future__ import annotations

import functools

import jax

FAST_COMPILE = {"xla_backend_optimization_level": 0}
tjit = functools.partial(jax.jit, compiler_options=FAST_COMPILE)
