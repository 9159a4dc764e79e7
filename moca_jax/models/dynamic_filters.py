"""Language-guided dynamic filters (MOCA's DynamicConvLayer).

n_df filters of size k x k x C are generated from the attended language (Dense, tanh,
L2-normalised over the whole filter) and convolved with that sample's own visual features, then
scaled by 1/sqrt(k*k*C) (MOCA: k = 1, 1/sqrt(512)). The result is flattened position-major:
index = (row * w + col) * n_df + filter, as MOCA's `(B, 49, 3) -> 147` reshape does.
"""

from __future__ import annotations

import math

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from moca_jax.models.layers import Linear


def per_sample_conv(frames_BhwC: jax.Array, filters_BkkCN: jax.Array) -> jax.Array:
    """Convolve each sample with its own filters ('SAME' padding): (B, h, w, N)."""

    def one(frame_hwC, kernel_kkCN):
        out = jax.lax.conv_general_dilated(
            frame_hwC[None], kernel_kkCN, window_strides=(1, 1), padding="SAME",
            dimension_numbers=("NHWC", "HWIO", "NHWC"))
        return out[0]

    return jax.vmap(one)(frames_BhwC, filters_BkkCN)


def pointwise_filters(frames_BhwC: jax.Array, filters_BCN: jax.Array) -> jax.Array:
    """The 1x1 case as a batched matmul (what MOCA's code computes): (B, h, w, N)."""
    return jnp.einsum("bhwc,bcn->bhwn", frames_BhwC, filters_BCN)


class DynamicFilters(nn.Module):
    n_df: int = 3
    kernel: int = 1
    torch_init: bool = True
    deferred: bool = False
    matmul_dtype: str = "float32"  # operands of the heads' matmul (layers.matmul)

    @nn.compact
    def __call__(self, frames_BhwC, lang_SBD):
        """frames (B, h, w, C); lang (..., B, D), e.g. both streams stacked as (S, B, D): the
        frames are shared, never copied per stream. Returns (..., B, h*w*n_df)."""
        B, h, w, C = frames_BhwC.shape
        lead = lang_SBD.shape[:-2]
        k, N = self.kernel, self.n_df
        # MOCA's n_df heads Linear(2*dhid -> C) fused into one Dense (same init, same count).
        raw = Linear(N * k * k * C, self.torch_init, deferred=self.deferred,
                     matmul_dtype=self.matmul_dtype, name="heads")(lang_SBD)
        filt = jnp.tanh(raw.reshape(lead + (B, N, k * k * C)))
        # F.normalize(p=2, eps=1e-12): x / max(||x||, eps).
        norm = jnp.sqrt(jnp.sum(filt * filt, axis=-1, keepdims=True))
        filt = filt / jnp.maximum(norm, 1e-12)
        if k == 1:
            out = jnp.einsum("bhwc,...bnc->...bhwn", frames_BhwC, filt)
        else:
            n = int(np.prod(lead)) if lead else 1
            kernel = filt.reshape((n * B, N, k, k, C)).transpose(0, 2, 3, 4, 1)
            frames = jnp.broadcast_to(frames_BhwC, (n, B, h, w, C)).reshape(n * B, h, w, C)
            out = per_sample_conv(frames, kernel).reshape(lead + (B, h, w, N))
        return (out / math.sqrt(k * k * C)).reshape(lead + (B, h * w * N))
