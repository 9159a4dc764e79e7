"""CPU-sized MOCA on ALFRED's own features (json_feat_2.1.0 after `convert-feat --root`): minutes.

ALFRED's trajectories, human language and ResNet-18 features (`feat_conv.pt`, converted to
`<traj>/features/orig.npy` by `python -m moca_jax.perception convert-feat --root DIR`), with
quick.py's small model: 400 training annotations, 40 validation annotations per split, 3 epochs
at lr 1e-3, batch 8. Nothing is generated or pretrained. Departures from the paper, all for
speed or because ALFRED does not ship them: no data augmentation (`data.da=false`: ALFRED ships
only the original frames' features; MOCA made its colour-swapped ones from ALFRED's raw images,
which `python -m moca_jax.perception raw-features --root DIR` does with given encoder weights),
the smaller hidden sizes, the subsets, coarse length buckets. ALFRED's episodes cannot be rolled
out here (they need AI2-THOR): the validation losses and accuracies in metrics.jsonl are the
measure. The whole release: `--set data.max_train_annotations=0 --set data.max_valid_annotations=0`.
"""

from moca_jax.config import Config


def get_config() -> Config:
    cfg = Config(name="alfred_feat_quick")
    cfg.data.source = "alfred"
    cfg.data.root = "data/json_feat_2.1.0"  # ALFRED's layout: <root>/<split>/<task>/<trial>/
    cfg.data.da = False  # ALFRED's features are of the original frames only
    cfg.data.max_train_annotations = 400
    cfg.data.max_valid_annotations = 40
    # ALFRED's trajectories have up to 235 steps (incl. stop), goal + instructions up to ~420 tokens:
    # a few buckets each keep the compiles few.
    cfg.data.time_buckets = (64, 128, 256)
    cfg.data.lang_buckets = (32, 128, 512)
    cfg.model.demb = 64
    cfg.model.dhid = 128
    cfg.model.attn_dim = 64
    cfg.model.ipm_hidden = 128
    # ALFRED's features: torchvision's ImageNet ResNet-18 at 224 x 224 (7 x 7 x 512).
    cfg.perception.image_size = 224
    cfg.perception.encoder_width = 64
    cfg.train.lr = 1e-3
    cfg.train.epochs = 3
    cfg.train.batch_size = 8
    cfg.train.lr_decay_epochs = 10
    cfg.train.log_every = 5
    return cfg
