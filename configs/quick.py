"""CPU-sized: a small MOCA that learns on a 2-core laptop in minutes.

Departures from the paper, all for a CPU: privileged semantic perception
(`perception.mode='semantic'`: per cell of a 7x7 grid, which classes occupy it, from the
simulator's instance map, and its mean colour; moca_jax.perception.semantic) instead of
ResNet-18 features; smaller hidden sizes; 1,000 training trajectories with one colour-swap
variant (6,000 samples per epoch: 3 annotations each); 3 epochs of batch 8 at lr 1e-3 with the
step decay (x0.1) after 2 (MOCA: 1e-4, 50 epochs, decay every 10); batches of similar lengths
(`data.length_grouping`, fine length buckets: half the padded steps of uniform batches); and
oracle instance masks at evaluation with the largest instance taken among equally scored ones
(`eval.tie_break`, see below). Method, losses and MOCA's free-running decoder (no teacher
forcing) are unchanged. 34 trajectories per validation split (102 episodes each).

`--set perception.mode=resnet` trains on the features of a ResNet-18 pretrained here for a few
minutes on simulator frames (the settings below), which carry too little to learn from at this
size (docs/history/2026-12-12.md).
"""

from moca_jax.config import Config


def get_config() -> Config:
    cfg = Config(name="quick")
    cfg.data.root = "data/sim_quick"
    cfg.data.sim_trajectories = {"train": 1000, "valid_seen": 34, "valid_unseen": 34}
    cfg.data.feature_variants = ("orig", "colorswap1")
    # Pools of 16 shuffled batches are sorted by length and cut into batches, which pad to the
    # nearest of these buckets: about 56 steps per batch instead of 106 on uniform batches, at
    # the price of more batch shapes (each one compile of the train step).
    cfg.data.length_grouping = 16
    cfg.data.time_buckets = (32, 48, 64, 96, 128, 192)
    cfg.data.lang_buckets = (16, 160, 256)
    cfg.model.demb = 64
    cfg.model.dhid = 128
    cfg.model.attn_dim = 64
    cfg.model.ipm_hidden = 128
    cfg.model.mask_size = 32
    cfg.perception.mode = "semantic"
    cfg.perception.semantic_grid = 7
    # perception.mode=resnet: 112x112 encoder input (a 4x4 grid), pretrained for a few CPU
    # minutes (see the perception report).
    cfg.perception.image_size = 112
    cfg.perception.pretrain_steps = 150
    cfg.perception.pretrain_batch_size = 16
    cfg.perception.pretrain_max_frames = 1500
    cfg.perception.eval_max_frames = 300
    # Segmenter (moca_jax/perception/segmenter/): the region segmenter learns from 1,500 training
    # frames (segmenter_max_frames). The U-Net settings below apply with
    # perception.segmenter_kind=unet: 160 px input, U-Net at 80 px, 300 steps of 16 augmented frames
    # at lr 1e-2 (760 s measured on the shared 2 cores, load 3-5).
    cfg.perception.segmenter_size = 160
    cfg.perception.segmenter_steps = 300
    cfg.perception.segmenter_batch_size = 16
    cfg.perception.segmenter_lr = 1e-2
    cfg.perception.segmenter_fg_weight = 1.0
    cfg.perception.segmenter_max_frames = 1500
    cfg.train.lr = 1e-3
    cfg.train.epochs = 3
    cfg.train.batch_size = 8
    cfg.train.lr_decay_epochs = 2
    cfg.train.log_every = 25
    cfg.eval.max_steps = 150
    # The quick config localises with the simulator's ground-truth instances (OCL's class choice
    # and instance association still decide which one), as its reported figures were measured
    # (then with the U-Net segmenter, unseen-scene mean IoU 0.025, as the learned alternative);
    # `--set eval.mask_generator=learned` evaluates with the learned region segmenter instead
    # (cpu.py's, trained on 20,000 frames: docs/results.md, "Learned perception").
    cfg.eval.mask_generator = "oracle"
    # The oracle's instances all score 1.0: among several of the predicted class take the
    # largest (nearest) one instead of the instance-id order (see moca_jax.agent.ocl).
    cfg.eval.tie_break = "area"
    return cfg
