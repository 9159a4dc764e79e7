"""The project's default: MOCA's architecture at full size, trained on the embedded simulator.

Same model as `paper.py`; the data is the simulator's (200 train trajectories) so it trains on
one machine. Use `paper.py` / `paper_code.py` for the published settings on ALFRED's data.
"""

from moca_jax.config import Config


def get_config() -> Config:
    cfg = Config(name="default")
    cfg.train.lr = 1e-3
    cfg.train.epochs = 20
    cfg.train.batch_size = 8
    cfg.data.time_buckets = (32, 48, 64, 96, 128, 192, 256, 400)
    cfg.data.lang_buckets = (16, 32, 64, 128, 256, 512)
    return cfg
