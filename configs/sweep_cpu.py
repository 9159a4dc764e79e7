"""The ablation sweeps on the strong base: `configs/cpu.py` as it is, evaluated as the paper does.

`configs/sweep.py` (2,000 trajectories, MOCA's dropout) is the earlier base, kept as its runs
were trained: its row (a) completes 8.61 % of valid_seen tasks, too few to separate the paper's
claims. This base is cpu.py's recipe unchanged (4,000 training trajectories, no dropout,
`train.best_by=action_acc`, batches of similar lengths, 3 epochs), whose model completes 35.33 /
33.67 % of 300 + 300 episodes with learned masks (docs/results.md, "Learned perception").
Against cpu.py:

- 80 trajectories per validation split (240 episodes each, cpu.py: 120), so that a paired
  comparison of two rows rests on more episodes. The first 40 of each are cpu.py's.
- Rows (a)-(f) are evaluated with the learned region segmenter's masks
  (`eval.mask_generator=learned`), as the paper's rows use its Mask R-CNN; rows (g) and (h)
  predict their own masks. The oracle-mask figures are a second evaluation of the same
  trainings (`--set eval.mask_generator=oracle`), which reuses every finished training.
- Its own data root: a trajectory folder holds one perception's features, and the validation
  splits are larger than cpu.py's.

    python -m moca_jax.sweep --preset table3 --seeds 3 --config configs/sweep_cpu.py
    python -m moca_jax.sweep --preset table3 --seeds 3 --config configs/sweep_cpu.py --set eval.mask_generator=oracle
"""

from pathlib import Path

from moca_jax.config import Config, load_config


def get_config() -> Config:
    cfg = load_config(Path(__file__).with_name("cpu.py"))
    cfg.name = "sweep_cpu"
    cfg.data.root = "data/sim_sweep_cpu"
    cfg.data.sim_trajectories = {"train": 4000, "valid_seen": 80, "valid_unseen": 80}
    cfg.eval.mask_generator = "learned"
    return cfg
