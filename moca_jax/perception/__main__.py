"""`python -m moca_jax.perception COMMAND ...`: perception weights, features and conversions."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

EPILOG = """commands:
  pretrain        pretrain the frozen ResNet-18 on simulator frames (training split), report
                  its cell accuracy on valid_unseen frames; resumable and cached
  segmenter       train the instance segmenter (mask generator; perception.segmenter_kind) on
                  simulator frames; report mean IoU, AP@0.5, the small pickupables, noisy and
                  JPEG frames and the experts' interaction targets on valid_unseen frames;
                  resumable and cached
  features        extract encoder features for every trajectory (train: + DA variants);
                  resumable, cached per variant
  eval-masks      mask quality of a generator on a split's frames: mean IoU, AP@0.5, per
                  class, and how often it finds the experts' interaction targets
  probe           linear probes of the stored 'orig' features, one frame at a time: the expert's
                  next action, and whether the next interaction's target class is visible;
                  accuracy per split against the majority class (table; JSON with --out)
  convert-weights torchvision ResNet-18 state dict (.npz / .pt) -> the project's encoder .npz
  convert-feat    ALFRED feat_conv.pt (N, 512, 7, 7) -> features .npy (T+1, 7, 7, 512): a whole
                  root (--root DIR: every <traj>/features/orig.npy, resumable, N workers) or one file
  raw-features    ALFRED's raw images (the full release's <traj>/raw_images/*.jpg) -> the features
                  of every DA variant (MOCA's augmentation), with given encoder weights; resumable

examples:
  python -m moca_jax.perception pretrain --config configs/quick.py
  python -m moca_jax.perception features --config configs/quick.py --data data/sim_quick
  python -m moca_jax.perception probe --config configs/cpu.py --out probe_cpu.json
  python -m moca_jax.perception convert-weights resnet18.pth encoder.npz
  python -m moca_jax.perception convert-feat --root data/json_feat_2.1.0 --workers 4
  python -m moca_jax.perception convert-feat traj/feat_conv.pt traj/features/orig.npy
  python -m moca_jax.perception raw-features --root data/full_2.1.0 --config configs/alfred_feat_quick.py \
      --set perception.encoder_weights=resnet18_imagenet.npz
"""


def _add_config(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", default="configs/default.py", help="config file (default: %(default)s)")
    p.add_argument("--data", default=None, help="data root (overrides data.root)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="dotted config override, repeatable (e.g. --set perception.pretrain_steps=100)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def _load(args):
    from moca_jax.config import load_config

    overrides = list(args.set)
    if args.data:
        overrides.append(f"data.root={args.data}")
    return load_config(args.config, overrides)


def _print(obj) -> None:
    print(json.dumps(obj, indent=1, sort_keys=True, default=str))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m moca_jax.perception", description=__doc__, epilog=EPILOG,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("pretrain", help="pretrain the encoder on simulator frames")
    _add_config(p)
    p.add_argument("--out", default=None, help="weights file (default: the cached <data>/perception/encoder-<key>.npz)")

    p = sub.add_parser("segmenter", help="train the instance segmenter on simulator frames")
    _add_config(p)
    p.add_argument("--out", default=None, help="weights file (default: <data>/perception/segmenter-<key>.npz)")

    p = sub.add_parser("features", help="extract encoder features (+ DA variants) for every trajectory")
    _add_config(p)
    p.add_argument("--splits", nargs="+", default=None, help="splits (default: data.train_split + data.valid_splits)")
    p.add_argument("--processes", type=int, default=None,
                   help="processes sharing the trajectories, for the semantic and predicted features (NumPy "
                        "and OpenCV on the host); default: one per core, at most 8 (the ResNet: 1, its XLA "
                        "threads take every core)")

    p = sub.add_parser("eval-masks", help="mean IoU / AP@0.5 / interaction-target hits of a mask generator")
    _add_config(p)
    p.add_argument("--split", default="valid_unseen")
    p.add_argument("--generator", choices=("learned", "oracle", "precomputed"), default="learned")
    p.add_argument("--precomputed-dir", default="", help="for --generator precomputed")
    p.add_argument("--frames", type=int, default=None, help="frames to evaluate (default: perception.eval_max_frames)")

    from moca_jax.perception.probe import ProbeSettings

    d = ProbeSettings()
    p = sub.add_parser(
        "probe", help="linear probes of the stored features: next expert action, target class visible",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="""Linear probes of the config's stored 'orig' features (<traj>/features/orig.npy), one frame
at a time, fitted on the training split and scored on it and on the validation splits:

  next action     the expert's next low action (12 actions + <<stop>> for the final frame), by a
                  softmax regression on the frame's flattened features;
  target visible  whether the class of the object of the trajectory's next interaction has pixels
                  in the frame (the simulator re-renders the frame), by a logistic regression on
                  the features max-pooled over the grid cells, the class's one-hot and their
                  product (per class its own weights: the probe must read the class's presence).

Each probe's L2 strength is chosen on held-out training trajectories, then refitted on all
training frames. Reported: accuracy, the split's majority-class accuracy, balanced accuracy, and
for the visibility probe the class prior (per class, the training frames' usual answer).
Features must exist: `python train.py --config C --prepare-only` makes them. The time is mostly
the replay of the frames (a few ms each) for the visibility truth.""")
    _add_config(p)
    p.add_argument("--max-train", type=int, default=d.max_train, metavar="N",
                   help="training frames, whole trajectories in a seeded order (default: %(default)s)")
    p.add_argument("--max-valid", type=int, default=d.max_valid, metavar="N",
                   help="frames per validation split (default: %(default)s)")
    p.add_argument("--steps", type=int, default=d.steps, help="Adam steps per fit (default: %(default)s)")
    p.add_argument("--batch-size", type=int, default=d.batch_size, help="frames per step (default: %(default)s)")
    p.add_argument("--lr", type=float, default=d.lr, help="peak learning rate, cosine decay (default: %(default)s)")
    p.add_argument("--l2", default=",".join(f"{v:g}" for v in d.l2), metavar="A,B,...",
                   help="L2 strengths to choose from on held-out training trajectories; one value: "
                        "no choice (default: %(default)s)")
    p.add_argument("--seed", type=int, default=d.seed, help="frame order, held-out trajectories, batches")
    p.add_argument("--out", default=None, help="also write the report as JSON here")

    p = sub.add_parser("convert-weights", help="torchvision ResNet-18 state dict -> encoder .npz")
    p.add_argument("src", help="state dict: .npz of name -> array with torchvision's names, or .pt/.pth (needs torch)")
    p.add_argument("out", help="output .npz")

    p = sub.add_parser(
        "convert-feat", help="ALFRED feat_conv.pt -> channels-last .npy feature files (a whole root, or one file)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="""ALFRED's ResNet-18 features (feat_conv*.pt, (N, 512, 7, 7), channels-first) -> the
project's (T+1, 7, 7, 512) .npy, T = len(plan.low_actions), read from each traj_data.json.

  --root DIR   every DIR/<split>/<task>/<trial>/ with a traj_data.json: feat_conv.pt ->
               features/orig.npy (MOCA's feat_conv_colorSwapK.pt -> colorswapK.npy, ABP's
               *_panoramic.pt and feat_conv_onlyAutoAugK_panoramic.pt likewise); resumable
               (a rerun skips what is done), atomic, in --workers processes (PyTorch is imported
               once per worker). Test splits (no expert plan) are skipped.
  SRC OUT      one file (frame count from the traj_data.json beside SRC, --traj or --length).

The rows' layout is told by their count: T+1 rows (json_feat_2.1.0, one per low action and the
stop frame) are kept as they are; one row per image of traj_data['images'] (the full release,
optionally with its 10 copies of the last frame) is reduced as ALFRED's loader does: the first
image of each low action, then the last row. Any other count is refused, naming the file, and so is
a frame of other than --frame-shape (default 512 x 7 x 7: ALFRED's ResNet-18 at 224 x 224, what the
encoder makes and training expects). A file that cannot be converted leaves no feature file; its
reason is kept (<traj>/features/errors.json) and training names it.""")
    p.add_argument("src", nargs="?", help="feat_conv*.pt (needs torch) or an .npy in the same (N, C, h, w) layout")
    p.add_argument("out", nargs="?", help="output .npy, e.g. <traj>/features/orig.npy")
    p.add_argument("--root", default=None, help="convert every trajectory under this root (ALFRED's json_feat_2.1.0)")
    p.add_argument("--workers", type=int, default=1, help="with --root: worker processes (default: %(default)s)")
    p.add_argument("--force", action="store_true", help="with --root: convert again what is already converted, "
                   "and replace the features raw-features made from raw images (kept otherwise)")
    p.add_argument("--traj", default=None, help="the trajectory's traj_data.json (default: the one beside SRC)")
    p.add_argument("--length", type=int, default=None,
                   help="T+1 (= len(low_actions) + 1) when no traj_data.json is at hand: then only a file of "
                        "exactly LENGTH rows (or a panoramic one) is accepted")
    p.add_argument("--dtype", choices=("float16", "float32"), default="float16")
    p.add_argument("--view", type=int, default=2, help="view of a panoramic (5, N, C, h, w) file (2 = front)")
    p.add_argument("--frame-shape", default="512,7,7", metavar="C,H,W",
                   help="the (C, h, w) every frame must have (default %(default)s, ALFRED's; features of another "
                        "encoder need a config whose perception.image_size / encoder_width make that shape)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")

    p = sub.add_parser(
        "raw-features", help="features of every DA variant from ALFRED's raw images (the full release)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="""Features of ALFRED's trajectories made as MOCA made its augmented ones: from the full
release's raw images (<root>/<split>/<task>/<trial>/raw_images/*.jpg), each augmented (colour swap,
AutoAugment) and encoded by the frozen ResNet-18 of perception.encoder_weights (ImageNet's, through
convert-weights), into <traj>/features/<variant>.npy.

Every trajectory of the split file's training split gets every variant of data.feature_variants
(whatever data.da says: the command exists to make them), the validation splits 'orig', as MOCA.
The T+1 frames are the JPEGs convert-feat would pick as rows: the first image of each low action,
then the last one for the stop. Resumable (a rerun skips the files made with the same encoder and
settings; features/orig.npy converted from feat_conv.pt is replaced, so all variants come from one
encoder), atomic, with progress. A trajectory without raw_images/, with an image count that maps
to none of its actions' layouts, or with an unreadable JPEG is listed at the end (exit code 2);
the others are done. Use the config (and --set overrides) you train with.""")
    _add_config(p)
    p.add_argument("--root", dest="data", help="the ALFRED root holding train/, valid_seen/, ... (= --data)")
    p.add_argument("--splits", nargs="+", default=None, help="splits (default: data.train_split + data.valid_splits)")
    p.add_argument("--workers", type=int, default=2,
                   help="threads decoding and augmenting the next trajectories' JPEGs while the encoder runs "
                        "(default: %(default)s)")

    args = parser.parse_args(argv)
    try:
        return _run(args)
    except (ValueError, FileNotFoundError, RuntimeError, KeyError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


def _run(args) -> int:
    if args.command == "convert-weights":
        from moca_jax.perception.convert import convert_file

        print(convert_file(args.src, args.out))
        return 0
    if args.command == "convert-feat":
        return _convert_feat(args)

    cfg = _load(args)
    progress = not args.quiet
    if args.command == "pretrain":
        from moca_jax.perception.pretrain import default_encoder_path, pretrain_encoder

        out = Path(args.out) if args.out else default_encoder_path(cfg)
        if out.is_file():
            print(f"cached: {out}")
        else:
            out = pretrain_encoder(cfg, out=out, progress=progress)
        _print({"weights": str(out), **json.loads(out.with_suffix(".json").read_text())}
               if out.with_suffix(".json").is_file() else {"weights": str(out)})
        return 0
    if args.command == "segmenter":
        from moca_jax.perception.pretrain import default_segmenter_path, train_default_segmenter

        out = Path(args.out) if args.out else default_segmenter_path(cfg)
        if out.is_file():
            print(f"cached: {out}")
        else:
            out = train_default_segmenter(cfg, out=out, progress=progress)
        _print({"weights": str(out), **json.loads(out.with_suffix(".json").read_text())}
               if out.with_suffix(".json").is_file() else {"weights": str(out)})
        return 0
    if args.command == "features":
        from moca_jax.perception.features import extract_features

        _print(extract_features(cfg, cfg.data.root, args.splits, progress=progress, processes=args.processes))
        return 0
    if args.command == "raw-features":
        from moca_jax.perception.features import extract_features

        summary = extract_features(cfg.replace("data.da=true"), cfg.data.root, args.splits, progress=progress,
                                   raw_images=True, workers=args.workers)
        errors = summary.pop("errors")
        _print(summary)
        return _report_errors(errors, "trajectory(ies) without features")
    if args.command == "probe":
        from moca_jax.perception.probe import ProbeSettings, format_report, run_probe, write_report

        try:
            l2 = tuple(float(v) for v in args.l2.split(",") if v.strip())
        except ValueError:
            raise ValueError(f"--l2 {args.l2!r}: expected comma-separated numbers, e.g. 0.01,0.1,1") from None
        if not l2 or min(l2) < 0 or min(args.max_train, args.max_valid, args.steps, args.batch_size) <= 0:
            raise ValueError("--l2 needs non-negative values; --max-train, --max-valid, --steps and "
                             "--batch-size must be positive")
        settings = ProbeSettings(max_train=args.max_train, max_valid=args.max_valid, steps=args.steps,
                                 batch_size=args.batch_size, lr=args.lr, l2=l2, seed=args.seed)
        sets = "".join(f" --set {s}" for s in args.set) + (f" --set data.root={args.data}" if args.data else "")
        hint = f"python train.py --config {args.config}{sets} --prepare-only"
        report = run_probe(cfg, settings, hint=hint, progress=progress)
        print(format_report(report))
        if args.out:
            print(f"wrote {write_report(args.out, report)}")
        return 0
    if args.command == "eval-masks":
        from moca_jax.perception import masks
        from moca_jax.perception.pretrain import collect
        from moca_jax.perception.segmenter import evaluate_detections

        from moca_jax.perception.frames import interaction_frames
        from moca_jax.perception.segmenter import evaluate_interactions

        n = args.frames or cfg.perception.eval_max_frames
        frames = collect(cfg, args.split, n, progress=progress)
        its = interaction_frames(cfg.data.root, args.split, max_frames=n, frame_size=cfg.env.frame_size,
                                 splits_file=cfg.data.splits_file, seed=cfg.data.sim_seed)
        if args.generator == "oracle":
            gen = masks.OracleMasks()
        elif args.generator == "precomputed":
            gen = masks.PrecomputedMasks(args.precomputed_dir)
        else:
            gen = masks.load_learned_masks(cfg)
        dets = [[(d.class_id, d.mask, d.score) for d in gen(f)] for f in frames]
        idets = [[(d.class_id, d.mask, d.score) for d in gen(it.frame)] for it in its]
        _print({"split": args.split, "generator": args.generator,
                **evaluate_detections(frames, dets, focus={it.class_id for it in its}),
                "interactions": evaluate_interactions(its, idets)})
        return 0
    raise AssertionError(args.command)


def _convert_feat(args) -> int:
    from moca_jax.data.features import convert_feat_conv, convert_root
    from moca_jax.util import plural

    try:
        frame_shape = tuple(int(v) for v in args.frame_shape.split(","))
    except ValueError:
        frame_shape = ()
    if len(frame_shape) != 3 or min(frame_shape) <= 0:
        raise ValueError(f"--frame-shape {args.frame_shape!r}: expected three positive integers C,H,W, e.g. 512,7,7")
    if args.root is None:
        if not (args.src and args.out):
            raise ValueError("convert-feat needs SRC OUT (one file) or --root DIR (every trajectory of a root)")
        print(convert_feat_conv(args.src, args.out, length=args.length, traj=args.traj, dtype=args.dtype,
                                view=args.view, frame_shape=frame_shape))
        return 0
    if args.src or args.out or args.traj or args.length is not None:
        raise ValueError("convert-feat --root DIR takes no SRC, OUT, --traj or --length: each trajectory's "
                         "frame count comes from its traj_data.json")
    summary = convert_root(args.root, workers=args.workers, dtype=args.dtype, view=args.view, force=args.force,
                           progress=not args.quiet, frame_shape=frame_shape)
    errors = summary.pop("errors")
    _print(summary)
    if summary["converted"] + summary["cached"] == 0 and not errors:
        print(f"error: no feat_conv*.pt under {args.root} (expected <split>/<task>/<trial>/feat_conv.pt, "
              "as in ALFRED's json_feat_2.1.0)", file=sys.stderr)
        return 2
    if not errors:
        return 0
    shown = 20
    for e in errors[:shown]:
        print(f"error: {e}", file=sys.stderr)
    what = [f"{plural(n, *words)} {why}" for n, words, why in (
        (summary["failed_files"], ("feature file",), "not converted"),
        (summary["failed_trajectories"], ("trajectory", "trajectories"), "with an unreadable traj_data.json"))
        if n]
    more = f" (the first {shown} above)" if len(errors) > shown else ""
    print(f"error: {' and '.join(what)}{more}; the others were done. Converting again fails the same way: "
          "replace those files, or drop a trajectory (delete its folder, then write the split file of the "
          f"trajectories left with `python -m moca_jax.data subset-splits --root {args.root}`)", file=sys.stderr)
    return 2


def _report_errors(errors: list[str], what: str, shown: int = 20) -> int:
    """A whole root's failures on stderr (the first `shown`) and the exit code: 2 if any."""
    if not errors:
        return 0
    for e in errors[:shown]:
        print(f"error: {e}", file=sys.stderr)
    more = f" (the first {shown} above)" if len(errors) > shown else ""
    print(f"error: {len(errors)} {what}{more}; the others were done; fix or remove them and rerun (what is "
          "done is skipped)", file=sys.stderr)
    return 2


if __name__ == "__main__":
    raise SystemExit(main())
