"""CPU-sized MOCA on ALFRED's own splits, rendered in ALFRED's rebuilt floor plans.

`data.source='alfred_grounded'`: ALFRED's trajectories, expert plans and human annotations (from
`data.alfred_root`, ALFRED's json_2.1.0 folder, read only) are replayed on the floor plans rebuilt
from ALFRED's files (moca_jax/env/scene/grounded.py). The trajectories whose expert reaches all
its goal conditions there are kept. Their frames are rendered in those scenes, and `evaluate.py`
rolls each kept validation annotation out from the trajectory's own initial state, with the goal
conditions of its `pddl_params`. Everything derived goes to `data.root`: the scenes, the kept
trajectories, `splits.json`, `grounding.json` (kept and dropped, by category), pp, features.

quick.py's model and perception: privileged semantic features (`perception.mode='semantic'`,
from the simulator's instance map) and oracle instance masks at evaluation. The sizes: 1,000
training trajectories (about 3,000 annotations), one colour-swap variant, 3 epochs of batch 8 at
lr 1e-3, MOCA's pp rules and a vocabulary of the training language. The validation splits are all
of ALFRED's valid_seen and valid_unseen trajectories that replay. The training loop's validation
losses use the first 102 annotations of each; rollouts stop at MOCA's 400 steps. Departures from
the paper beyond quick.py's: the rebuilt scenes (boxes on a grid, no photo-realism, layouts only
as far as the trajectories went), and the dropped trajectories.

    python train.py --config configs/alfred_cpu.py --set data.alfred_root=/path/to/json_2.1.0
    python evaluate.py --run runs/alfred_cpu --split valid_seen --split valid_unseen
"""

from pathlib import Path

from moca_jax.config import Config, load_config


def get_config() -> Config:
    cfg = load_config(Path(__file__).with_name("quick.py"))
    cfg.name = "alfred_cpu"
    cfg.data.source = "alfred_grounded"
    cfg.data.alfred_root = "data/json_2.1.0"  # ALFRED's folder: <alfred_root>/<split>/<task>/<trial>/
    cfg.data.root = "data/alfred_grounded"
    cfg.data.alfred_trajectories = {"train": 1000, "valid_seen": 0, "valid_unseen": 0}
    cfg.data.max_valid_annotations = 102
    # ALFRED's trajectories have up to 235 steps (incl. stop) and up to ~420 language tokens.
    cfg.data.time_buckets = (32, 48, 64, 96, 128, 192, 256)
    cfg.data.lang_buckets = (16, 64, 160, 256, 512)
    # MOCA's validation limit (quick.py's 150 is shorter than some of ALFRED's expert plans).
    cfg.eval.max_steps = 400
    return cfg
