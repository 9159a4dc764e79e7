"""Parameter counting, and the count MOCA's PyTorch code would report for the same model."""

from __future__ import annotations

import jax
import numpy as np


def count_params(params) -> int:
    return int(sum(np.prod(x.shape) for x in jax.tree_util.tree_leaves(params)))


def _lstm_biases(tree, path=()):
    """Yield (path, size) of each LSTM bias: decoder cells' `bias`, encoders' input-projection bias."""
    for k, v in tree.items():
        if isinstance(v, dict):
            yield from _lstm_biases(v, path + (k,))
        elif k == "bias" and (any(p.startswith("lstm_") for p in path)
                              or any(p.endswith("_in") for p in path)):
            yield path, int(np.prod(v.shape))


def torch_equivalent_count(params) -> int:
    """`count_params` plus the second bias torch keeps in every LSTM (b_ih and b_hh; here one
    summed bias): the number `sum(p.numel() for p in model.parameters())` gives in PyTorch."""
    return count_params(params) + sum(n for _, n in _lstm_biases(dict(params)))
