"""moca_jax.data: ALFRED-format trajectories, vocabularies, preprocessing (pp) and batching.

- `schema`: read/write `traj_data.json` (validated, atomic), split files, data roots
- `rle`: ALFRED's run-length masks
- `tokenize`, `vocab`: the revtok-like tokenizer and the word vocabulary (JSON)
- `preprocess`: ALFRED's pp numericalisation, cached beside the data (`preprocess_root`)
- `batching`: padded batches in the contract's layout (docs/contracts.md §3)
- `stats`: per-split statistics; `python -m moca_jax.data --help` for the command line
- `features`, `augment` (perception package): feature store and image augmentation
"""

from moca_jax.data.schema import DataError, iter_split, load_splits, load_traj, save_traj

__all__ = ["DataError", "load_traj", "save_traj", "load_splits", "iter_split"]
