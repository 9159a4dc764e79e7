import json

import pytest

from moca_jax.config import (LATER_KEYS, Config, ConfigError, apply_overrides, config_hash,
                             from_dict, load_config, read_config_json, save_config, stable_hash,
                             to_dict)
from tests.conftest import CONFIGS


@pytest.mark.parametrize("name", sorted(p.stem for p in CONFIGS.glob("*.py")))
def test_every_config_file_loads(name):
    cfg = load_config(CONFIGS / f"{name}.py")
    assert isinstance(cfg, Config) and cfg.name == name


def test_what_each_cpu_config_sees():
    """cpu.py: the simulator's answers (features and masks); cpu_learned.py: pixels only."""
    cpu, learned = load_config(CONFIGS / "cpu.py"), load_config(CONFIGS / "cpu_learned.py")
    assert (cpu.perception.mode, cpu.eval.mask_generator) == ("semantic", "oracle")
    assert (learned.perception.mode, learned.eval.mask_generator) == ("predicted", "learned")
    assert learned.perception.segmenter_kind == "regions" and learned.data.root != cpu.data.root
    # the sweeps' base keeps the U-Net its kept runs (g) and (h) were evaluated with
    assert load_config(CONFIGS / "sweep.py").perception.segmenter_kind == "unet"


def test_paper_configs_hold_the_published_settings():
    paper = load_config(CONFIGS / "paper.py")
    assert (paper.train.lr, paper.train.epochs, paper.train.batch_size) == (1e-3, 30, 16)
    assert paper.model.vis_dropout == paper.model.hstate_dropout == 0.2
    code = load_config(CONFIGS / "paper_code.py")
    assert (code.train.lr, code.train.epochs, code.train.batch_size, code.train.seed) == (1e-4, 50, 4, 123)
    assert code.model.hstate_dropout == 0.3 and len(code.data.feature_variants) == 7
    for cfg in (paper, code):
        m = cfg.model
        assert (m.demb, m.dhid, m.attn_dim, m.n_df, m.n_classes, m.n_actions) == (100, 512, 128, 3, 119, 15)
        assert m.fpp and m.ocl and m.df and cfg.data.da and not m.teacher_forcing and not m.mask_padding


def test_overrides_are_typed():
    cfg = apply_overrides(Config(), ["train.batch_size=8", "model.fpp=false", "train.lr=3e-4",
                                     "data.feature_variants=orig,colorswap1",
                                     "data.sim_trajectories=train=5,valid_seen=2"])
    assert cfg.train.batch_size == 8 and cfg.model.fpp is False and cfg.train.lr == 3e-4
    assert cfg.data.feature_variants == ("orig", "colorswap1")
    assert cfg.data.sim_trajectories == {"train": 5, "valid_seen": 2}
    assert Config().train.batch_size == 4  # the input is not modified


@pytest.mark.parametrize("override, message", [
    ("train.batchsize=8", "train.batch_size"),
    ("nope.x=1", "unknown config key"),
    ("train.batch_size=eight", "'train.batch_size'"),
    ("model.fpp=perhaps", "boolean"),
    ("eval.oe=sometimes", "expected one of"),
    ("train.batch_size=0", "positive"),
    ("train", "key=value"),
])
def test_bad_overrides_give_one_clear_error(override, message):
    with pytest.raises(ConfigError, match=message):
        apply_overrides(Config(), [override])


def test_json_round_trip_and_hash(tmp_path):
    cfg = apply_overrides(Config(), ["model.dhid=64"])
    save_config(cfg, tmp_path / "config.json")
    back = read_config_json(tmp_path / "config.json")
    assert back == cfg and config_hash(back) == config_hash(cfg)
    assert config_hash(cfg) != config_hash(Config())
    assert from_dict(json.loads(json.dumps(to_dict(cfg)))) == cfg


def test_keys_added_later_keep_earlier_hashes():
    """A key added after runs were cached leaves the hash as it was at its earlier value, and
    changes it at any other: runs cached before the key existed are still found. (The default
    segmenter changed with its key: the earlier value is the U-Net.)"""
    cfg = Config().replace("perception.segmenter_kind=unet")
    assert config_hash(Config()) != config_hash(cfg)
    earlier = to_dict(cfg)
    for key in LATER_KEYS:
        section, name = key.split(".")
        del earlier[section][name]
    assert config_hash(cfg) == stable_hash(earlier)
    assert config_hash(apply_overrides(cfg, ["model.matmul_dtype=bfloat16"])) != config_hash(cfg)
    with pytest.raises(ConfigError, match="expected one of float32, bfloat16"):
        apply_overrides(cfg, ["model.matmul_dtype=float16"])


def test_bad_config_files(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "missing.py")
    (tmp_path / "nofn.py").write_text("x = 1\n")
    with pytest.raises(ConfigError, match="get_config"):
        load_config(tmp_path / "nofn.py")
    (tmp_path / "broken.json").write_text("{")
    with pytest.raises(ConfigError, match="not valid JSON"):
        read_config_json(tmp_path / "broken.json")
