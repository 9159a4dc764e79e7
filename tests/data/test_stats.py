"""`python -m moca_jax.data stats|preprocess|shapes` on ALFRED's valid files and a synthetic root."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from moca_jax.data import preprocess as pp
from moca_jax.data.__main__ import main
from moca_jax.data.schema import DataError
from moca_jax.data.stats import root_stats

from tests.data.synth import make_random_segments, make_traj, write_root

# ALFRED's published counts.
PUBLISHED = {
    "valid_seen": (251, 820, {"pick_and_place_simple": 46, "pick_two_obj_and_place": 33, "look_at_obj_in_light": 29,
                              "pick_clean_then_place_in_recep": 37, "pick_heat_then_place_in_recep": 34,
                              "pick_cool_then_place_in_recep": 38, "pick_and_place_with_movable_recep": 34}),
    "valid_unseen": (255, 821, {"pick_and_place_simple": 30, "pick_two_obj_and_place": 24, "look_at_obj_in_light": 54,
                                "pick_clean_then_place_in_recep": 36, "pick_heat_then_place_in_recep": 42,
                                "pick_cool_then_place_in_recep": 36, "pick_and_place_with_movable_recep": 33}),
}


def test_stats_equal_the_published_counts(alfred_valid_root, alfred_splits_file, tmp_path, capsys):
    out_json = tmp_path / "stats.json"
    rc = main(["stats", "--root", str(alfred_valid_root), "--split", "valid_seen", "--split", "valid_unseen",
               "--no-progress", "--json", str(out_json)])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "== valid_seen: 251 trajectories, 820 annotations" in printed
    assert "== valid_unseen: 255 trajectories, 821 annotations" in printed
    assert printed.count("top 10 interaction classes") == 2
    stats = json.loads(out_json.read_text())
    for split, (trajs, anns, types) in PUBLISHED.items():
        st = stats[split]
        assert (st["trajectories"], st["annotations"], st["task_types"]) == (trajs, anns, types)
    # Facts §2.2/§4.3/§4.4: lengths, missing End, the merge case.
    assert (stats["valid_seen"]["low_actions_max"], stats["valid_unseen"]["low_actions_max"]) == (165, 137)
    assert round(stats["valid_seen"]["low_actions_mean"], 1) == 50.1
    assert (stats["valid_seen"]["missing_end"], stats["valid_unseen"]["missing_end"]) == (42, 29)
    assert (stats["valid_seen"]["short_annotations"], stats["valid_unseen"]["short_annotations"]) == (0, 6)
    assert list(stats["valid_unseen"]["interaction_classes"])[:3] == ["Microwave", "Fridge", "Cabinet"]


def test_preprocess_cli_on_valid_seen(valid_copy, valid_pp, tmp_path, capsys):
    vocab_path = tmp_path / "vocab.json"
    valid_pp.vocab.save(vocab_path)
    rc = main(["preprocess", "--root", str(valid_copy), "--split", "valid_seen", "--vocab", str(vocab_path),
               "--no-progress"])
    out = capsys.readouterr().out
    assert rc == 0 and "valid_seen: 820 annotations numericalised" in out
    assert "0 records written" in out  # the fixture's records are fresh caches for this vocabulary


def test_simulator_style_root_and_shapes(tmp_path, capsys):
    rng = np.random.default_rng(3)
    root = write_root(tmp_path / "sim", {"train": [make_traj(make_random_segments(rng), n_anns=2, seed=i)
                                                   for i in range(4)],
                                         "valid_seen": [make_traj(make_random_segments(rng), seed=9)]})
    stats = root_stats(root, progress=False)  # finds <root>/splits.json
    assert (stats["train"].trajectories, stats["train"].annotations) == (4, 8)
    assert stats["train"].interaction_classes == {"Apple": 4, "CounterTop": 4}
    assert main(["preprocess", "--root", str(root), "--no-progress"]) == 0
    assert "train: 8 annotations" in capsys.readouterr().out
    assert main(["shapes", "--root", str(root), "--batch", "3", "--variants", "2", "--time-buckets", "64"]) == 0
    out = capsys.readouterr().out
    assert "distinct batch shapes over 6 batches" in out


def test_errors_and_help(tmp_path, capsys):
    assert main(["stats", "--root", str(tmp_path / "missing")]) == 2
    assert "error: " in capsys.readouterr().err
    for command in ([], ["stats"], ["preprocess"], ["shapes"]):
        with pytest.raises(SystemExit) as e:
            main([*command, "--help"])
        assert e.value.code == 0
    assert "split file" in capsys.readouterr().out


def test_preprocess_cli_without_train_files_builds_the_vocab_from_the_split(tmp_path, capsys):
    rng = np.random.default_rng(4)
    root = write_root(tmp_path / "part", {"train": [make_traj(make_random_segments(rng))],
                                          "valid_seen": [make_traj(make_random_segments(rng), seed=1)]})
    shutil.rmtree(root / "train")  # as when only valid_seen was extracted
    assert main(["preprocess", "--root", str(root), "--split", "valid_seen", "--no-progress"]) == 0
    captured = capsys.readouterr()
    assert "building the vocabulary from valid_seen instead of train" in captured.err
    assert "valid_seen: 1 annotations numericalised" in captured.out
    # The library entry point stays strict: a vocabulary from 'train' needs the train files.
    with pytest.raises(DataError, match=r"train/.*traj_data\.json: trajectory file does not exist "
                                        r"\(listed in the split file as train: ") as e:
        pp.preprocess_root(root, None, ["valid_seen"], progress=False)
    # ... and says how to train on the part that is there
    assert f"write the split file of the trajectories present with `python -m moca_jax.data subset-splits " \
           f"--root {root}`" in str(e.value)
    assert main(["subset-splits", "--root", str(root)]) == 0
    assert len(pp.preprocess_root(root, None, ["valid_seen"], progress=False, vocab_from="all")
               .splits["valid_seen"]) == 1


def test_the_simulators_output_is_read_unchanged(tmp_path):
    generate = pytest.importorskip("moca_jax.env.generate", reason="the simulator's generator is not there yet")
    root = generate.generate_dataset(tmp_path / "sim", {"train": 2, "valid_seen": 1}, seed=0, progress=False)
    stats = root_stats(root, progress=False)  # <root>/splits.json, every file validated
    assert stats["train"].trajectories == 2 and stats["train"].annotations >= 2
    assert stats["train"].interaction_steps > 0
    res = pp.preprocess_root(root, None, ["train", "valid_seen"], progress=False)
    assert len(res.splits["train"]) == stats["train"].annotations
    assert res.rebuilt == stats["train"].annotations + stats["valid_seen"].annotations
