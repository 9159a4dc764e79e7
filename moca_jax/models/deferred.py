"""Exact gradients with the decoder's weight gradients computed AFTER the time scan.

Differentiating a scan accumulates each closed-over weight's gradient step by step: at batch 4,
every one of the T steps does a rank-4 update of every decoder kernel (2 x 2295 x 4096 for
MOCA's LSTM cells alone), reading and writing ~75 MB per step: most of the backward pass on a CPU.
Instead, with `MOCA(deferred_grads=True)` the in-scan matmuls y = x @ W see stop_gradient(W),
sow their inputs x and carry a zero perturbation on y (`layers.deferred_matmul`). The gradient
w.r.t. the perturbations is dL/dy at every step, and dL/dW = sum_t x_t^T dL/dy_t is then ONE
matmul over all T*B rows. The result is the exact gradient (a test holds it equal to plain
autodiff); only the order of the float additions changes.
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp
from flax.core import unfreeze
from flax.traverse_util import flatten_dict, unflatten_dict

TAP_SUFFIX = "_tap"


def value_and_grad(model, loss_of_outputs: Callable[[dict], tuple[jax.Array, Any]]):
    """fn(params, batch, rngs) -> ((loss, aux), grads) for a MOCA built with deferred_grads=True.

    `loss_of_outputs(outputs) -> (loss, aux)` turns the model's outputs into the loss.
    """
    if not getattr(model, "deferred_grads", False):
        raise ValueError("deferred.value_and_grad needs a model with deferred_grads=True "
                         "(model.clone(deferred_grads=True))")

    def fn(params, batch, rngs):
        # The perturbations are zeros shaped like each tapped matmul's output, stacked over time.
        shapes = jax.eval_shape(lambda: model.init({"params": jax.random.key(0),
                                                    "dropout": jax.random.key(0)}, batch))
        taps = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype),
                                      unfreeze(shapes.get("taps", {})))

        def loss_fn(params, taps):
            out, state = model.apply({"params": params, "taps": taps}, batch, rngs=rngs,
                                     mutable=["tap_inputs"])
            loss, aux = loss_of_outputs(out)
            return loss, (aux, state.get("tap_inputs", {}))

        (loss, (aux, inputs)), (grads, tap_grads) = jax.value_and_grad(
            loss_fn, argnums=(0, 1), has_aux=True)(params, taps)
        return (loss, aux), add_deferred(grads, tap_grads, inputs,
                                         getattr(model, "recurrent_matmul_dtype", "float32"))

    return fn


def add_deferred(grads, tap_grads, tap_inputs, matmul_dtype: str = "float32"):
    """grads[path/kernel] += x^T dy for every tapped matmul `path/kernel_tap` (operands in
    `matmul_dtype`, sums in float32, as `layers.matmul`)."""
    flat = flatten_dict(unfreeze(grads))
    flat_dy = flatten_dict(unfreeze(tap_grads))
    flat_x = flatten_dict(unfreeze(tap_inputs))
    for path, dy in flat_dy.items():
        x = flat_x[path]
        x = x[0] if isinstance(x, tuple) else x  # sow keeps a tuple of values
        kernel_path = path[:-1] + (path[-1][: -len(TAP_SUFFIX)],)
        dw = jnp.einsum("ni,nj->ij", x.reshape(-1, x.shape[-1]).astype(matmul_dtype),
                        dy.reshape(-1, dy.shape[-1]).astype(matmul_dtype),
                        preferred_element_type=jnp.float32)
        flat[kernel_path] = flat[kernel_path] + dw.astype(flat[kernel_path].dtype)
    return unflatten_dict(flat)
