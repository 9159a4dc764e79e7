"""The ALFRED Seq2Seq baseline's parts that MOCA's ablations put back.

- `VisualEncoder` (`df=false`): ResnetVisualEncoder, 1x1 convs C -> 256 -> 64 with ReLU,
  flatten, Dense to the decoder's visual size (h*w*n_df, 147 for MOCA's 7x7 grid). ALFRED's
  BatchNorm layers are left out (no batch statistics to carry in the train state).
- `MaskDecoder` (`ocl=false`): Dense -> 7x7x64, [nearest x2, deconv 4/2] twice down to 16
  channels with ReLU, a last deconv to 1 channel (224x224), bilinear resize to `mask_size`
  (ALFRED: 300). Again without its BatchNorms. For small masks (`mask_size` <= 112) the
  parameter-free nearest upsamplings are skipped, so the same layers run at 112 or 56 pixels
  instead of 224 (the decoder at 224 dominated the cost and memory of a CPU-sized step).
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from moca_jax.models.layers import Conv, Linear


class VisualEncoder(nn.Module):
    n_df: int  # output size h*w*n_df: the same decoder input size as the dynamic filters give
    torch_init: bool = True

    @nn.compact
    def __call__(self, frames_NhwC):
        h, w = frames_NhwC.shape[-3:-1]
        x = nn.relu(Conv(256, 1, self.torch_init, name="conv1")(frames_NhwC))
        x = nn.relu(Conv(64, 1, self.torch_init, name="conv2")(x))
        x = x.reshape(x.shape[:-3] + (-1,))
        return Linear(h * w * self.n_df, self.torch_init, name="fc")(x)


def _upsample2(x):
    return jnp.repeat(jnp.repeat(x, 2, axis=-3), 2, axis=-2)


class MaskDecoder(nn.Module):
    mask_size: int
    torch_init: bool = True

    @nn.compact
    def __call__(self, cont_ND):
        ti = self.torch_init
        # torch ConvTranspose2d(k=4, s=2, p=1) doubles the size; as a lax transposed conv that is
        # padding k-1-p = 2 on each side of the dilated input.
        deconv = lambda f, name: Conv(f, 4, ti, transpose=True, stride=2, padding=((2, 2), (2, 2)),
                                      name=name)
        S = self.mask_size
        n_upsample = 2 if S > 112 else 1 if S > 56 else 0  # output 224, 112 or 56 pixels
        x = nn.relu(Linear(64 * 7 * 7, ti, name="d1")(cont_ND)).reshape(-1, 7, 7, 64)
        x = nn.relu(deconv(32, "dconv3")(_upsample2(x) if n_upsample >= 1 else x))
        x = nn.relu(deconv(16, "dconv2")(_upsample2(x) if n_upsample >= 2 else x))
        x = deconv(1, "dconv1")(x)[..., 0]
        if x.shape[-1] != S:
            x = jax.image.resize(x, (x.shape[0], S, S), method="bilinear")
        return x
