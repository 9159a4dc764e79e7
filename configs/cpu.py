"""The CPU config: quick.py's model and semantic perception, trained on more data for longer.

Against `configs/quick.py`: 4,000 expert trajectories (12,000 annotations, with one colour-swap
variant each) instead of 1,000, and 3 epochs of 3,000 steps of batch 8 (9,000 steps; quick:
2,250), lr 1e-3 with the x0.1 step after 2; batches of similar lengths, as in quick.py; no
dropout (MOCA and quick.py: 0.3 on the visual features and the decoder's hidden state). 40
trajectories per validation split (120 episodes). `best_seen` / `best_unseen` are the
checkpoints of the highest validation action accuracy (`train.best_by=action_acc`), not MOCA's
lowest loss: the loss rises with the class head's confidence while accuracy still climbs, and
picked the weaker checkpoint of one training in four. Measured (docs/history/2026-12-17.md, lever rows
28-29): 33.33 and 35.00 % Task seen, 38.33 and 47.50 % unseen with seeds 125-126 (with MOCA's
dropout, rows 16-27: 24.83 % seen on average over five trainings); 29 min 27 s end to end on a
2-core EPYC of family 26, 1 h 22 min on the older AVX2 one under load.

Both configs depart from MOCA in named switches (docs/departures.md), cpu.py in
quick.py's and in its dropout, both chiefly in `perception.mode='semantic'`: privileged per-cell
class occupancy from the simulator's instance map instead of ResNet-18 features. Evaluation
uses oracle instance masks, as quick.py does: this config sees the simulator's answers.
`--set eval.mask_generator=learned` evaluates with the learned region segmenter instead (trained
when missing, once, in the data root: the regions of 20,000 training frames and an MLP, 12 min on
the 2-core EPYC; docs/results.md, "Learned perception"); `configs/cpu_learned.py` sees only pixels.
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
    # No dropout (MOCA: 0.3 on the visual features and the decoder's hidden state): at 9,000 steps
    # the model underfits (train and validation action accuracy alike, about 90 %), and without
    # dropout it fits faster and completes more tasks (docs/history/2026-12-17.md, lever rows 28-29).
    cfg.model.vis_dropout = 0.0
    cfg.model.hstate_dropout = 0.0
    cfg.eval.batch_episodes = 20
    # The region segmenter (`eval.mask_generator=learned`, perception.mode=predicted): the regions of
    # 20,000 training frames, an MLP of 2 x 384 trained for 12,000 steps of 1,024 regions.
    cfg.perception.segmenter_max_frames = 20000
    cfg.perception.region_hidden = 384
    cfg.perception.region_steps = 12000
    # Among the detections of the class looked for, those scoring within 0.3 of the best count as
    # tied, and the largest of them is taken (quick.py's `eval.tie_break=area`): a learned
    # generator's scores are estimates, and the oracle's, all 1.0, are unaffected. Chosen with the
    # expert's actions behind learned masks on a tuning split of other trajectories (seed 7;
    # docs/results.md, "Learned perception"): 0, 0.1, 0.2, 0.3, 0.5 tried.
    cfg.eval.tie_margin = 0.3
    return cfg
