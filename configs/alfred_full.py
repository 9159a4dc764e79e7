"""configs/cpu.py's recipe on all of ALFRED's own splits, in ALFRED's floor plans rebuilt by the simulator.

`data.source='alfred_grounded'` as in `configs/alfred_cpu.py`: ALFRED's trajectories, expert plans,
human annotations and goal conditions (from `data.alfred_root`, ALFRED's json_2.1.0 folder, read
only) replayed on the floor plans rebuilt from ALFRED's files, whose navigable cells come from
ALFRED's reachable positions (`data.alfred_layouts`, ALFRED's gen/layouts; by default beside the
json folder as in ALFRED's repository). Against alfred_cpu.py (quick.py's recipe on 1,000
trajectories): every training trajectory that replays (about 6,300, 20,000 annotations), so the
vocabulary is the whole training split's; cpu.py's recipe: no dropout, `train.best_by=action_acc`,
3 epochs with the x0.1 step after 2, batches of similar lengths. Every valid_seen and
valid_unseen trajectory that replays is evaluated; the dropped ones count as failures in the
headline (`evaluate.py` reports both).

Perception is privileged, as in cpu.py: semantic features from the simulator's instance map and
oracle instance masks at evaluation. Departures beyond cpu.py's: the rebuilt scenes (boxes on a
grid, blocks where ALFRED's floor plan has no reachable cell and no rebuilt fixture), and the
dropped trajectories.

    python train.py --config configs/alfred_full.py --set data.alfred_root=/path/to/json_2.1.0
    python evaluate.py --run runs/alfred_full --split valid_seen --split valid_unseen

Measured (2026-12-25, 2-core AMD EPYC; docs/results.md, "The full run"): 27.20 / 13.15 % Task SR
on valid_seen / valid_unseen, every annotation counted (MOCA's paper: 25.85 / 5.36 with learned
perception in AI2-THOR); data and features 24 min, training about 2 h 12 min.
"""

from pathlib import Path

from moca_jax.config import Config, load_config


def get_config() -> Config:
    cfg = load_config(Path(__file__).with_name("alfred_cpu.py"))
    cfg.name = "alfred_full"
    cfg.data.root = "data/alfred_full"
    cfg.data.alfred_trajectories = {"train": 0, "valid_seen": 0, "valid_unseen": 0}
    cfg.train.epochs = 3
    cfg.train.lr_decay_epochs = 2
    cfg.train.best_by = "action_acc"
    cfg.model.vis_dropout = 0.0
    cfg.model.hstate_dropout = 0.0
    cfg.eval.batch_episodes = 20
    return cfg
