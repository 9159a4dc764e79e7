"""The ablation sweeps' base config: `configs/cpu.py` on 2,000 training trajectories.

Sized for the paper's Table 3 (8 rows x 3 seeds) in about 8.5 hours of a 2-core CPU (rows
(a)-(f) of one seed: 103 minutes, measured on a shared machine; rows (g), (h) about 32 minutes
each; docs/results.md):
2,000 training trajectories (cpu.py has 4,000 now), 120 episodes per validation split, cpu.py's model
with MOCA's dropout (cpu.py trains without),
privileged semantic perception, oracle instance masks and batches of similar lengths, with
3 epochs (4,500 steps of batch 8 with DA; 2,250 without) at lr 1e-3 and the x0.1 step after
2. Table 4 and the input ablations share its "full" training with Table 3's row (a).

    python -m moca_jax.sweep --preset table3 --seeds 3 --config configs/sweep.py
"""

from pathlib import Path

from moca_jax.config import Config, load_config


def get_config() -> Config:
    cfg = load_config(Path(__file__).with_name("cpu.py"))
    cfg.name = "sweep"
    # the data of cpu.py's earlier version (lever row 14), on which the kept runs were trained
    cfg.data.root = "data/sim_cpu"
    cfg.data.sim_trajectories = {"train": 2000, "valid_seen": 40, "valid_unseen": 40}
    cfg.train.epochs = 3
    cfg.train.lr_decay_epochs = 2
    # MOCA's checkpoint choice, as every kept sweep run was trained with (cpu.py selects by accuracy)
    cfg.train.best_by = "loss"
    # MOCA's dropout, as every kept sweep run was trained with (cpu.py trains without)
    cfg.model.vis_dropout = 0.3
    cfg.model.hstate_dropout = 0.3
    # The U-Net segmenter, which rows (g) and (h) were evaluated with, on quick.py's 1,500 frames
    # (cpu.py: the region segmenter on 20,000 frames, of the default shape here)
    cfg.perception.segmenter_kind = "unet"
    cfg.perception.segmenter_max_frames = 1500
    cfg.perception.region_hidden = 256
    cfg.perception.region_steps = 8000
    # Among the detections of the class looked for, only equal scores tie, as the kept runs were
    # evaluated (cpu.py: scores within 0.3 of the best)
    cfg.eval.tie_margin = 0.0
    return cfg
