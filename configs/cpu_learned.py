"""cpu.py seeing only pixels: learned features and learned masks, end to end.

Against `configs/cpu.py`: `perception.mode='predicted'`, the same 7x7 grid of per-cell class
occupancy and mean colour, with the occupancy predicted from the RGB frame by the region
segmenter (moca_jax.perception.predicted) instead of read from the simulator's instance map;
and `eval.mask_generator='learned'`, the same segmenter's instances for OCL instead of the
oracle's. Nothing the policy or the localisation sees at training or at evaluation comes from
the simulator's answers. The segmenter (cpu.py's settings: the regions of 20,000 training
frames, an MLP of 2 x 384) is trained in this config's own data root when missing, before the
features are made from it. Its own root, because a trajectory folder holds one perception's
features: the expert data are generated again (the same trajectories as cpu.py's, from the
same seed).
"""

from pathlib import Path

from moca_jax.config import Config, load_config


def get_config() -> Config:
    cfg = load_config(Path(__file__).with_name("cpu.py"))
    cfg.name = "cpu_learned"
    cfg.data.root = "data/sim_cpu4k_learned"
    cfg.perception.mode = "predicted"
    cfg.eval.mask_generator = "learned"
    return cfg
