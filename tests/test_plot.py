"""Learning-curve pictures (moca_jax.plot) and the metrics -> TensorBoard scalar mapping, on
hand-written metrics.jsonl files in the loop's record layout (docs/contracts.md §5)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from moca_jax import plot
from moca_jax.config import ConfigError
from moca_jax.training import tensorboard

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _make_records(loss0: float, epochs: int = 3, steps_per_epoch: int = 4, log_every: int = 3,
                  best_epoch: int = 1) -> list[dict]:
    """The loop's layout: train records at log steps and epoch ends, one valid record per epoch."""
    out = []
    for epoch in range(epochs):
        steps = sorted({s for s in range(epoch * steps_per_epoch + 1, (epoch + 1) * steps_per_epoch + 1)
                        if s % log_every == 0} | {(epoch + 1) * steps_per_epoch})
        for s in steps:
            out.append({"kind": "train", "step": s, "epoch": epoch, "lr": 1e-3, "steps_per_s": 2.5,
                        "loss": loss0 / s, "loss_action": 0.5 * loss0 / s, "loss_class": 0.2,
                        "action_acc": 0.5 + 0.01 * s, "class_acc": 0.3, "grad_norm": 1.5,
                        "n_steps": 40.0, "n_interact": 6.0})
        valid = {"kind": "valid", "epoch": epoch, "step": (epoch + 1) * steps_per_epoch,
                 "train_time_s": 3.0, "eval_time_s": 1.0}
        for split, shift in (("valid_seen", 0.0), ("valid_unseen", 0.1)):
            valid[split] = {"loss": loss0 - 0.1 * epoch + shift, "action_acc": 0.68 + 0.01 * epoch,
                            "class_acc": 0.4 - shift, "n_steps": 20.0, "n_interact": 3.0}
        if epoch <= best_epoch:
            valid["best_seen"] = valid["best_unseen"] = True
        out.append(valid)
    return out


def _write_run(folder, records) -> None:
    folder.mkdir(parents=True)
    (folder / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))


@pytest.fixture
def two_runs(tmp_path):
    a, b = tmp_path / "runs" / "full", tmp_path / "runs" / "no_fpp"
    _write_run(a, _make_records(2.0))
    _write_run(b, _make_records(2.5, best_epoch=2))
    return a, b


def test_curves_follow_the_records(two_runs):
    run = plot.load_run(two_runs[0])
    assert run.label == "full" and run.steps_per_epoch == 4 and run.splits == ["valid_seen", "valid_unseen"]
    assert plot.metric_names([run])[:3] == ["loss", "action_acc", "class_acc"]
    assert "n_steps" not in plot.metric_names([run])
    c = plot.curves(run, "loss")
    # train records at steps 3, 4 | 6, 8 | 9, 12 -> x = step / 4
    assert c["train"][0] == [0.75, 1.0, 1.5, 2.0, 2.25, 3.0]
    # epoch means weighted by each window's steps: epoch 0 = (3 * 2/3 + 1 * 2/4) / 4
    assert c["train (epoch)"][0] == [1.0, 2.0, 3.0]
    assert c["train (epoch)"][1][0] == pytest.approx((3 * 2.0 / 3 + 1 * 2.0 / 4) / 4)
    assert c["valid_seen"] == ([1.0, 2.0, 3.0], [2.0, 1.9, 1.8])
    assert c["best valid_seen"] == ([2.0], [1.9])  # the last flagged epoch is the kept checkpoint
    assert plot.curves(run, "loss", x="step")["valid_unseen"][0] == [4.0, 8.0, 12.0]
    assert "train" not in plot.curves(run, "loss", train="epoch")
    assert "valid_seen" not in plot.curves(run, "grad_norm")  # a train-only metric


def test_plot_two_runs_writes_pngs(two_runs, tmp_path, capsys):
    pytest.importorskip("matplotlib")
    out = tmp_path / "pictures"
    assert plot.main([str(two_runs[0]), str(two_runs[1] / "metrics.jsonl"), "--out", str(out),
                      "--label", "full", "--label", "w/o FPP"]) == 0
    names = {p.name for p in out.iterdir()}
    assert {"loss.png", "action_acc.png", "class_acc.png", "loss_action.png", "grad_norm.png",
            "curves.png"} <= names
    assert not [n for n in names if not n.endswith(".png")], names  # no temporary files left
    for name in names:
        data = (out / name).read_bytes()
        assert data[:8] == PNG_MAGIC and len(data) > 5000, name
        from matplotlib.image import imread  # optional, as plotting itself: only after the importorskip

        image = imread(out / name)
        assert image.ndim == 3 and image.shape[0] > 200 and image.shape[1] > 200
        assert image.std() > 0.01, f"{name} is blank"
    assert str(out / "loss.png") in capsys.readouterr().out
    # a subset of metrics, a step axis and per-epoch train curves only
    assert plot.main([str(two_runs[0]), "--out", str(tmp_path / "sub"), "--metrics",
                      "loss,action_acc", "--x", "step", "--train", "epoch", "--no-overview"]) == 0
    assert sorted(p.name for p in (tmp_path / "sub").iterdir()) == ["action_acc.png", "loss.png"]


def test_bad_runs_give_clear_errors(two_runs, tmp_path, capsys):
    bad = tmp_path / "bad"
    _write_run(bad, _make_records(2.0)[:2])
    with open(bad / "metrics.jsonl", "a") as f:
        f.write('{"kind": "train", "step": 9, \n{"kind": "valid"}\n')
    path = bad / "metrics.jsonl"
    with pytest.raises(plot.PlotError, match=rf"{path}:3: not a JSON record"):
        plot.load_run(bad)
    assert plot.main([str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"{path}:3" in err and "Traceback" not in err
    (bad / "metrics.jsonl").write_text('{"kind": "train", "epoch": 0, "loss": 1.0}\n')
    with pytest.raises(plot.PlotError, match=r"metrics.jsonl:1: a 'train' record needs .*'step'"):
        plot.load_run(bad)
    (bad / "metrics.jsonl").write_text("[1, 2]\n")
    with pytest.raises(plot.PlotError, match=r"metrics.jsonl:1: expected a JSON object"):
        plot.load_run(bad)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(plot.PlotError, match=rf"{empty}' has no metrics.jsonl"):
        plot.load_runs([two_runs[0], empty])
    with pytest.raises(plot.PlotError, match="1 --label for 2 runs"):
        plot.load_runs(list(two_runs), ["only one"])
    with pytest.raises(plot.PlotError, match="no metric 'nope'.*they hold loss, action_acc"):
        plot.plot_runs(plot.load_runs(two_runs[:1]), tmp_path / "o", metrics=["nope"])


def test_an_unfinished_last_line_is_skipped(tmp_path):
    """A training that is writing its next record: the complete records are plotted."""
    run = tmp_path / "running"
    _write_run(run, _make_records(2.0, epochs=1))
    with open(run / "metrics.jsonl", "a") as f:
        f.write('{"kind": "train", "step": 6, "ep')
    assert len(plot.load_run(run).train) == 2


def test_missing_matplotlib_says_how_to_install(two_runs, tmp_path, monkeypatch):
    for name in ("matplotlib", "matplotlib.figure", "matplotlib.backends.backend_agg",
                 "matplotlib.lines"):
        monkeypatch.setitem(sys.modules, name, None)
    with pytest.raises(plot.PlotError, match=r"pip install 'moca-jax\[plot\]'"):
        plot.plot_runs(plot.load_runs(two_runs), tmp_path / "o")


def test_same_folder_names_get_their_parents():
    paths = [Path("sweep/a1/run/metrics.jsonl"), Path("sweep/b2/run/metrics.jsonl")]
    assert plot.unique_labels(paths) == ["a1/run", "b2/run"]


def test_record_to_tensorboard_scalars():
    step, scalars = tensorboard.record_scalars(
        {"kind": "valid", "epoch": 1, "step": 8, "best_seen": True, "train_time_s": 2.5,
         "valid_seen": {"loss": 1.5, "action_acc": 0.7}, "valid_unseen": {"loss": 2.0}})
    assert step == 8
    assert scalars == {"valid/epoch": 1.0, "valid/train_time_s": 2.5, "valid_seen/loss": 1.5,
                       "valid_seen/action_acc": 0.7, "valid_unseen/loss": 2.0}
    step, scalars = tensorboard.record_scalars(
        {"kind": "train", "step": 3, "epoch": 0, "loss": 4.0, "action_acc": 0.25, "lr": 1e-3})
    assert (step, scalars) == (3, {"train/epoch": 0.0, "train/loss": 4.0,
                                   "train/action_acc": 0.25, "train/lr": 1e-3})


def test_event_files_read_back(two_runs):
    pytest.importorskip("tensorboardX")
    run = two_runs[0]
    (run / tensorboard.SUBDIR).mkdir()
    (run / tensorboard.SUBDIR / "events.out.tfevents.stale").write_bytes(b"old")  # replaced
    event_dir = tensorboard.write_events(run)
    got = tensorboard.read_scalars(event_dir)
    want = [(step, tag, value) for record in plot.read_records(run / "metrics.jsonl")
            for step, scalars in [tensorboard.record_scalars(record)]
            for tag, value in scalars.items()]
    assert [(s, t) for s, t, _ in got] == [(s, t) for s, t, _ in want]
    assert [v for *_, v in got] == pytest.approx([v for *_, v in want], rel=1e-6)
    assert ("valid_seen/loss" in {t for _, t, _ in got}
            and (8, "train/action_acc") in {(s, t) for s, t, _ in got})


def test_plot_cli_writes_event_files(two_runs, tmp_path):
    pytest.importorskip("matplotlib")
    pytest.importorskip("tensorboardX")
    assert plot.main([str(two_runs[1]), "--out", str(tmp_path / "o"), "--metrics", "loss",
                      "--tensorboard"]) == 0
    assert tensorboard.read_scalars(two_runs[1] / tensorboard.SUBDIR)


def test_missing_tensorboardx_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "tensorboardX", None)
    with pytest.raises(ConfigError, match=r"train.tensorboard.*pip install 'moca-jax\[tensorboard\]'"):
        tensorboard.require_tensorboardx()
