"""Everything training needs before its first step, built when missing and cached on disk.

`prepare(cfg)` runs, in order, only the stages whose output is missing or stale:

1. simulator dataset  (`data.source == 'sim'` and `<data.root>/splits.json` absent)
2. preprocessing + word vocabulary (ALFRED's `pp`, cached next to the data)
3. the frozen visual encoder's weights (`perception.pretrain.ensure_encoder`)
4. features of every trajectory and augmentation variant (`perception.features`)

With `data.source == 'alfred'` nothing is generated: a missing root or feature file is one
`PipelineError` saying what to run. The result, `Prepared`, hands the loop its batches: the
training order is a pure function of (seed, epoch), which makes resumed runs exact.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import numpy as np

from moca_jax.config import Config


class PipelineError(RuntimeError):
    """Missing or unusable inputs, with what to run to make them."""


@dataclass
class Prepared:
    """The training and validation samples and how to batch them.

    `collate(samples, batch_size)` returns one padded batch in the contract's format
    (docs/contracts.md §3), completing a short list with filler rows (`sample_valid` False)."""

    root: Path
    vocab_path: Path
    vocab_size: int
    train_samples: Sequence[Any]
    valid_samples: dict[str, Sequence[Any]]
    collate: Callable[[Sequence[Any], int], dict[str, np.ndarray]]
    seed: int
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def valid_splits(self) -> tuple[str, ...]:
        return tuple(self.valid_samples)

    # -- training: shuffled each epoch (MOCA's random.shuffle), the last partial batch dropped
    # so every step has the same batch size and so divides over the devices.

    def num_train_samples(self) -> int:
        return len(self.train_samples)

    def num_train_batches(self, batch_size: int) -> int:
        return len(self.train_samples) // batch_size

    def epoch_order(self, epoch: int) -> np.ndarray:
        return np.random.default_rng([self.seed, epoch]).permutation(len(self.train_samples))

    def train_batches(self, epoch: int, batch_size: int, start: int = 0,
                      limit: int | None = None) -> Iterator[dict[str, np.ndarray]]:
        """Batches `start, start+1, ... < limit` of the epoch's order."""
        order = self.epoch_order(epoch)
        stop = self.num_train_batches(batch_size)
        if limit is not None:
            stop = min(stop, limit)
        for b in range(start, stop):
            idx = order[b * batch_size:(b + 1) * batch_size]
            yield self.collate([self.train_samples[i] for i in idx], batch_size)

    # -- validation: in order, every sample once, the last batch completed with filler rows.

    def num_valid_batches(self, split: str, batch_size: int) -> int:
        return -(-len(self.valid_samples[split]) // batch_size)

    def valid_batches(self, split: str, batch_size: int) -> Iterator[dict[str, np.ndarray]]:
        samples = self.valid_samples[split]
        for b in range(self.num_valid_batches(split, batch_size)):
            yield self.collate(samples[b * batch_size:(b + 1) * batch_size], batch_size)

    def example_batch(self, batch_size: int) -> dict[str, np.ndarray]:
        """A batch of the right structure (for initialising the model)."""
        return self.collate(self.train_samples[:batch_size], batch_size)

    def summary(self) -> str:
        lines = [f"data root: {self.root}", f"vocabulary: {self.vocab_size} words ({self.vocab_path})",
                 f"train samples: {len(self.train_samples)}"]
        lines += [f"{s} samples: {len(v)}" for s, v in self.valid_samples.items()]
        lines += [f"time {k}: {v:.1f} s" for k, v in self.timings.items()]
        return "\n".join(lines)


def prepare(cfg: Config, progress: bool = True) -> Prepared:
    raise NotImplementedError  # filled in once the data, perception and env packages land


__all__ = ["PipelineError", "Prepared", "prepare"]
