"""Building blocks: PyTorch-default initialisers, Dense/Embed/conv factories, fused LSTM cells.

MOCA trains from PyTorch's default initialisation. With `torch_init=True` every layer
here draws its parameters the way the corresponding torch layer would; with `torch_init=False`
Flax's own defaults are used (a named departure).
"""

from __future__ import annotations

import math
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp


def torch_uniform(bound: float):
    """U(-bound, bound), whatever the shape."""

    def init(key, shape, dtype=jnp.float32):
        return jax.random.uniform(key, shape, dtype, -bound, bound)

    return init


def torch_summed_biases(bound: float):
    """torch's LSTM has two biases (b_ih + b_hh), each U(+-bound); one Flax bias is their sum."""

    def init(key, shape, dtype=jnp.float32):
        k1, k2 = jax.random.split(key)
        return (jax.random.uniform(k1, shape, dtype, -bound, bound)
                + jax.random.uniform(k2, shape, dtype, -bound, bound))

    return init


def matmul(x: jax.Array, kernel: jax.Array, dtype: str = "float32") -> jax.Array:
    """x @ kernel with operands in `dtype` and float32 products (model.matmul_dtype, which the
    config validates).

    'bfloat16' rounds both operands to bfloat16 (8-bit mantissa) and accumulates in float32:
    the host's bfloat16 dot units run it ~3x faster than float32 at the decoder's shapes."""
    return jnp.dot(x.astype(dtype), kernel.astype(dtype), preferred_element_type=jnp.float32)


def deferred_matmul(module: nn.Module, x: jax.Array, kernel: jax.Array, deferred: bool,
                    name: str = "kernel", dtype: str = "float32") -> jax.Array:
    """x @ kernel (`matmul`); with `deferred`, the kernel's gradient is left to the caller (see
    `moca_jax.models.deferred`): the matmul sees stop_gradient(kernel), its input is sown into
    'tap_inputs' and its output gets a zero 'taps' perturbation whose gradient is d loss/d y.

    Inside a scan over T steps this turns T rank-B weight-gradient accumulations (each reading
    and writing the whole kernel) into one (T*B)-row matmul after the scan.
    """
    if not deferred:
        return matmul(x, kernel, dtype)
    module.sow("tap_inputs", name + "_tap", x)
    # A rounded kernel is loop-invariant: XLA casts (and transposes) it once per train step.
    kernel = jax.lax.stop_gradient(kernel).astype(dtype)
    y = _matmul_transposed_vjp(x.astype(dtype), kernel)
    return module.perturb(name + "_tap", y, collection="taps")


@jax.custom_vjp
def _matmul_transposed_vjp(x: jax.Array, kernel: jax.Array) -> jax.Array:
    """x @ kernel (float32 products) whose backward reads a row-major copy of kernel.T, for the
    input gradient only (in the operands' dtype, as x).

    Autodiff's dx = dy @ kernel.T reads the kernel against its layout, ~1.4x slower on a CPU
    at the decoder's shapes. Inside a scan the copy depends only on the (broadcast) kernel, so
    JAX hoists it out of the loop as a loop-invariant residual: one transpose per train step.
    The kernel gets no gradient here (deferred_matmul computes it after the scan).
    """
    return jnp.dot(x, kernel, preferred_element_type=jnp.float32)


def _matmul_transposed_fwd(x, kernel):
    return _matmul_transposed_vjp(x, kernel), kernel.T


def _matmul_transposed_bwd(kernel_t, dy):
    dx = jnp.dot(dy.astype(kernel_t.dtype), kernel_t, preferred_element_type=jnp.float32)
    return dx.astype(kernel_t.dtype), None


_matmul_transposed_vjp.defvjp(_matmul_transposed_fwd, _matmul_transposed_bwd)


def dropout_multipliers(key: jax.Array, rate: float, shape: tuple[int, ...]) -> jax.Array:
    """Inverted-dropout multipliers, 0 or 1/(1 - rate), for a whole tensor in ONE draw.

    The distribution of `nn.Dropout` (keep iff 32 random bits < (1 - rate) * 2**32), but the bits
    come from XLA's RngBitGenerator (Threefry, seeded from `key`), which a CPU runs several times
    faster than jax.random's own: the decoder's masks for all T steps are drawn here once
    instead of four small RNG calls per step.
    """
    seed = jax.random.key_data(jax.random.split(key, 2)).reshape(-1)[:4]
    _, bits = jax.lax.rng_bit_generator(seed, shape, dtype=jnp.uint32,
                                        algorithm=jax.lax.RandomAlgorithm.RNG_THREE_FRY)
    threshold = jnp.uint32(min(round((1.0 - rate) * 2.0 ** 32), 2 ** 32 - 1))
    return jnp.where(bits < threshold, jnp.float32(1.0 / (1.0 - rate)), jnp.float32(0.0))


class Linear(nn.Module):
    """torch.nn.Linear: kaiming_uniform(a=sqrt 5) weight and its bias rule, which both reduce to
    U(+-1/sqrt(fan_in)); fan_in is read from the input. Flax's Dense defaults otherwise."""

    features: int
    torch_init: bool = True
    use_bias: bool = True
    deferred: bool = False  # see deferred_matmul
    matmul_dtype: str = "float32"  # see matmul

    @nn.compact
    def __call__(self, x, deferred: bool | None = None):
        """`deferred` overrides the module's setting for this call (e.g. the same weights used
        once outside the decoder's scan, where plain autodiff is right)."""
        fan_in = x.shape[-1]
        if self.torch_init:
            bound = 1.0 / math.sqrt(fan_in)
            k_init, b_init = torch_uniform(bound), torch_uniform(bound)
        else:
            k_init, b_init = nn.initializers.lecun_normal(), nn.initializers.zeros
        kernel = self.param("kernel", k_init, (fan_in, self.features))
        y = deferred_matmul(self, x, kernel, self.deferred if deferred is None else deferred,
                            dtype=self.matmul_dtype)
        if self.use_bias:
            y = y + self.param("bias", b_init, (self.features,))
        return y


class Conv(nn.Module):
    """Channels-last torch Conv2d / ConvTranspose2d with torch's initialisation.

    torch computes fan_in from its weight: in*k*k for Conv2d, out*k*k for ConvTranspose2d (whose
    weight is stored (in, out, k, k)). The transposed conv is torch's ConvTranspose2d(k=4, s=2,
    p=1), the one ALFRED's mask decoder uses: `kernel=4, stride=2, padding=((2, 2), (2, 2))`.
    """

    features: int
    kernel: int
    torch_init: bool = True
    transpose: bool = False
    stride: int = 1
    padding: Any = "SAME"

    @nn.compact
    def __call__(self, x):
        kwargs = dict(features=self.features, name="conv")
        if self.torch_init:
            fan_in = (self.features if self.transpose else x.shape[-1]) * self.kernel ** 2
            bound = 1.0 / math.sqrt(fan_in)
            kwargs.update(kernel_init=torch_uniform(bound), bias_init=torch_uniform(bound))
        if self.transpose:
            if (self.kernel, self.stride, self.padding) != (4, 2, ((2, 2), (2, 2))):
                raise ValueError("Conv(transpose=True) is torch's ConvTranspose2d(k=4, s=2, p=1): "
                                 "kernel=4, stride=2, padding=((2, 2), (2, 2)); got "
                                 f"kernel={self.kernel}, stride={self.stride}, padding={self.padding}")
            return UpConv2x(**kwargs)(x)
        return nn.Conv(kernel_size=(self.kernel, self.kernel), strides=(self.stride, self.stride),
                       padding=self.padding, **kwargs)(x)


# For each output phase (even, odd) along one axis, which kernel tap of the transposed conv
# meets the input at offsets -1, 0, +1 (None: none).
_PHASE_TAPS = ((0, 2, None), (None, 1, 3))


class UpConv2x(nn.Module):
    """`nn.ConvTranspose(features, (4, 4), strides=(2, 2), padding=((2, 2), (2, 2)))`, the same
    parameters and outputs, computed as one 3x3 conv to 4x the channels followed by a
    depth-to-space shuffle (a sub-pixel conv). A transposed conv convolves the zero-dilated
    input, which XLA's CPU backend runs 4-5x slower, backward pass included."""

    features: int
    kernel_init: Any = nn.linear.default_kernel_init
    bias_init: Any = nn.initializers.zeros

    @nn.compact
    def __call__(self, x):
        C, F = x.shape[-1], self.features
        w = self.param("kernel", self.kernel_init, (4, 4, C, F))
        b = self.param("bias", self.bias_init, (F,))
        # Output pixel (2i + a, 2j + c) sums input pixels (i + dy - 1, j + dx - 1), dy, dx in
        # 0..2, each times the kernel tap (_PHASE_TAPS[a][dy], _PHASE_TAPS[c][dx]).
        zero = jnp.zeros((C, F), w.dtype)

        def tap(a, dy, c, dx):
            ky, kx = _PHASE_TAPS[a][dy], _PHASE_TAPS[c][dx]
            return zero if ky is None or kx is None else w[ky, kx]

        k = jnp.stack([jnp.stack([jnp.stack([jnp.stack([tap(a, dy, c, dx) for c in range(2)], axis=1)
                                             for a in range(2)], axis=1)
                                  for dx in range(3)])
                       for dy in range(3)])  # (3, 3, C, 2, 2, F): [dy, dx, C, a, c, F]
        y = jax.lax.conv_general_dilated(x, k.reshape(3, 3, C, 4 * F), (1, 1), ((1, 1), (1, 1)),
                                         dimension_numbers=("NHWC", "HWIO", "NHWC"))
        h, wd = y.shape[-3:-1]
        y = y.reshape(y.shape[:-3] + (h, wd, 2, 2, F))
        y = jnp.swapaxes(y, -4, -3).reshape(y.shape[:-5] + (2 * h, 2 * wd, F))
        return y + b


def embed(num: int, features: int, torch_init: bool, name: str | None = None) -> nn.Embed:
    """torch.nn.Embedding draws N(0, 1); Flax's default has std 1/sqrt(features)."""
    if torch_init:
        return nn.Embed(num, features, embedding_init=nn.initializers.normal(1.0), name=name)
    return nn.Embed(num, features, name=name)


def lstm_gates(z: jax.Array, c: jax.Array) -> tuple[jax.Array, jax.Array]:
    """One LSTM update from the pre-activations z = [i, f, g, o] (torch's gate order)."""
    i, f, g, o = jnp.split(z, 4, axis=-1)
    c = jax.nn.sigmoid(f) * c + jax.nn.sigmoid(i) * jnp.tanh(g)
    h = jax.nn.sigmoid(o) * jnp.tanh(c)
    return h, c


class FusedLSTMCell(nn.Module):
    """torch.nn.LSTMCell(in, hidden) as ONE matmul: [x; h] @ W + b with W (in+hidden, 4*hidden).

    Same parameter count as torch's W_ih, W_hh, minus one of its two (redundant) biases, which
    are summed into one at initialisation. `z_extra` adds pre-activations computed elsewhere:
    the decoder's language rows of W_ih live in their own Linear (see `DecoderCell`).
    """

    hidden: int
    torch_init: bool = True
    deferred: bool = False  # see deferred_matmul
    matmul_dtype: str = "float32"  # see matmul

    @nn.compact
    def __call__(self, carry, x, z_extra=None):
        h, c = carry
        fan = x.shape[-1] + self.hidden
        if self.torch_init:
            bound = 1.0 / math.sqrt(self.hidden)
            k_init, b_init = torch_uniform(bound), torch_summed_biases(bound)
        else:
            k_init, b_init = nn.initializers.lecun_normal(), nn.initializers.zeros
        kernel = self.param("kernel", k_init, (fan, 4 * self.hidden))
        bias = self.param("bias", b_init, (4 * self.hidden,))
        z = deferred_matmul(self, jnp.concatenate([x, h], axis=-1), kernel, self.deferred,
                            dtype=self.matmul_dtype) + bias
        if z_extra is not None:
            z = z + z_extra
        return lstm_gates(z, c)


class RecurrentCell(nn.RNNCellBase):
    """The recurrent half of an LSTM for `nn.RNN`: its input is already x @ W_ih + b.

    The encoders project every token at once outside the scan (one big matmul instead of L
    small ones); only h @ W_hh stays inside.
    """

    hidden: int
    torch_init: bool = True
    deferred: bool = False  # see deferred_matmul
    matmul_dtype: str = "float32"  # see matmul

    @nn.compact
    def __call__(self, carry, z_x):
        h, c = carry
        if self.torch_init:
            k_init = torch_uniform(1.0 / math.sqrt(self.hidden))
        else:
            k_init = nn.initializers.orthogonal()
        w_hh = self.param("recurrent_kernel", k_init, (self.hidden, 4 * self.hidden))
        z_h = deferred_matmul(self, h, w_hh, self.deferred, name="recurrent_kernel",
                              dtype=self.matmul_dtype)
        h, c = lstm_gates(z_x + z_h, c)
        return (h, c), h

    @nn.nowrap
    def initialize_carry(self, rng, input_shape):
        zeros = jnp.zeros(input_shape[:-1] + (self.hidden,), jnp.float32)
        return zeros, zeros

    @property
    def num_feature_axes(self) -> int:
        return 1


class InputProjection(nn.Module):
    """x @ W_ih + (b_ih + b_hh) of a torch LSTM direction, for all positions at once."""

    hidden: int
    torch_init: bool = True

    @nn.compact
    def __call__(self, x):
        if self.torch_init:
            bound = 1.0 / math.sqrt(self.hidden)
            k_init, b_init = torch_uniform(bound), torch_summed_biases(bound)
        else:
            k_init, b_init = nn.initializers.lecun_normal(), nn.initializers.zeros
        return nn.Dense(4 * self.hidden, kernel_init=k_init, bias_init=b_init, name="input")(x)
