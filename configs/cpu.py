"""The CPU config: quick.py's model and semantic perception, trained on more data for longer.

Against `configs/quick.py`: 4,000 expert trajectories (12,000 annotations, with one colour-swap
variant each) instead of 1,000, and 3 epochs of 3,000 steps of batch 8 (9,000 steps; quick:
2,250), lr 1e-3 with the x0.1 step after 2; batches of similar lengths, as in quick.py. 40
trajectories per validation split (120 episodes). `best_seen` / `best_unseen` are the
checkpoints of the highest validation action accuracy (`train.best_by=action_acc`), not MOCA's
lowest loss: the loss rises with the class head's confidence while accuracy still climbs, and
picked the weaker checkpoint of one training in four. Measured (docs/results.md, lever rows
16-26): 22.50-27.50 % Task seen (25.42 % mean) and 25.00-31.67 % unseen over four trainings;
29 min 27 s end to end on a 2-core EPYC of family 26, 1 h 22 min on the older AVX2 one under
load.

Both configs depart from MOCA in the same named switches (README, "Faithful by default"),
chiefly `perception.mode='semantic'`: privileged per-cell class occupancy from the simulator's
instance map instead of ResNet-18 features. Evaluation uses oracle instance masks, as quick.py
does; `--set eval.mask_generator=learned` evaluates with the learned segmenter instead (it is
trained when missing).
"""

from pathlib import Path

from moca_jax.config import Config, load_config


def get_config() -> Config:
    cfg = load_config(Path(__file__).with_name("quick.py"))
    cfg.name = "cpu"
    cfg.data.root = "data/sim_cpu4k"
    # 40 validation trajectories x 3 annotations = 120 episodes per split.
    cfg.data.sim_trajectories = {"train": 4000, "valid_seen": 40, "valid_unseen": 40}
    cfg.train.epochs = 3
    cfg.train.lr_decay_epochs = 2
    cfg.train.best_by = "action_acc"
    cfg.eval.batch_episodes = 20
    return cfg
