"""For tests: the smallest model and dataset that still exercise every code path."""

from moca_jax.config import Config


def get_config() -> Config:
    cfg = Config(name="tiny")
    cfg.data.root = "data/sim_tiny"
    cfg.data.sim_trajectories = {"train": 8, "valid_seen": 2, "valid_unseen": 2}
    cfg.data.feature_variants = ("orig", "colorswap1")
    # One bucket each: every batch has one shape, so each model compiles its step once.
    cfg.data.time_buckets = (256,)
    cfg.data.lang_buckets = (256,)
    cfg.env.frame_size = 64
    cfg.model.demb = 16
    cfg.model.dhid = 16
    cfg.model.attn_dim = 8
    cfg.model.ipm_hidden = 16
    cfg.model.mask_size = 16
    cfg.perception.image_size = 64
    # A narrow ResNet-18 (64 output channels) keeps pretraining and extraction to seconds.
    cfg.perception.encoder_width = 8
    cfg.perception.pretrain_steps = 10
    cfg.perception.pretrain_batch_size = 8
    cfg.perception.pretrain_max_frames = 200
    cfg.perception.eval_max_frames = 50
    cfg.perception.segmenter_size = 32
    cfg.perception.segmenter_width = 8
    cfg.perception.segmenter_steps = 10
    cfg.perception.segmenter_batch_size = 4
    cfg.perception.segmenter_max_frames = 40
    cfg.perception.region_hidden = 32
    cfg.perception.region_steps = 60
    cfg.perception.region_batch = 256
    cfg.train.lr = 1e-3
    cfg.train.epochs = 2
    cfg.train.batch_size = 2
    cfg.eval.max_steps = 60
    # Ground-truth instances: the tiny segmenter learns nothing in 10 steps (tests of the learned
    # generator set it explicitly).
    cfg.eval.mask_generator = "oracle"
    return cfg
