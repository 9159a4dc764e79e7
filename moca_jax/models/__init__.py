"""moca_jax.models: MOCA in Flax Linen (docs/contracts.md §4)."""

from moca_jax.models.moca import MOCA, build_model, stream_language, stream_names, visual_size
from moca_jax.models.params import count_params, torch_equivalent_count

__all__ = ["MOCA", "build_model", "stream_names", "stream_language", "visual_size",
           "count_params", "torch_equivalent_count"]
