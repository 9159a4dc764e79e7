"""Frames per second of the frozen encoder (224x224 and the quick config's size) and of the
instance segmenter, on this machine's CPU/accelerator.

Weights are random with the real shapes (speed does not depend on their values). Encoder rows
time `FrozenEncoder.encode` on uint8 300x300 frames, resize and normalisation included; the
segmenter rows time the network alone and the full `detect` (network + connected components
+ masks at 300x300; give trained weights with --features-segmenter-weights for a realistic
figure). The region segmenter's rows (`perception.segmenter_kind=regions`) time its stages one
frame at a time on frames the simulator renders (its cost depends on how many regions a frame
has, so random pixels would mislead): the proposals, the descriptors, the full `detect` (MLP and
instances included) and the features of `perception.mode=predicted`; with
--features-region-weights a trained segmenter, else random MLP weights of its default shape.
`load_1m` is the machine's 1-minute load average when the row was measured.
"""

from __future__ import annotations

import os

import numpy as np

from moca_jax.bench import measure

FRAME = 300


def add_arguments(parser) -> None:
    parser.add_argument("--features-sizes", type=int, nargs="+", default=[224, 112],
                        help="encoder input sizes (default: 224 = MOCA, 112 = configs/quick.py)")
    parser.add_argument("--features-segmenter-size", type=int, default=160,
                        help="segmenter resolution (default: perception.segmenter_size)")
    parser.add_argument("--features-segmenter-width", type=int, default=16)
    parser.add_argument("--features-segmenter-levels", type=int, default=5)
    parser.add_argument("--features-segmenter-stem", type=int, default=2)
    parser.add_argument("--features-segmenter-weights", default="",
                        help="trained segmenter .npz (the detect row depends on what the net predicts: random "
                             "weights give many tiny components)")
    parser.add_argument("--features-region-weights", default="",
                        help="trained region segmenter .npz (default: random MLP weights of the default shape)")
    parser.add_argument("--features-region-frames", type=int, default=40,
                        help="simulator frames the region segmenter is timed on (default 40)")
    parser.add_argument("--features-extraction-trajs", type=int, default=24,
                        help="expert trajectories (300 px, valid_seen) of a fresh root on which whole feature "
                             "extraction (replay, encode, write) is timed in 1 process and in one per core, "
                             "semantic and, with --features-region-weights, predicted (default 24; 0: skip)")


def run(args) -> list[dict]:
    import jax

    from moca_jax.perception.encoder import random_encoder
    from moca_jax.perception.segmenter import Segmenter, init_variables

    batches = args.batch or [32]
    rows = []
    rng = np.random.default_rng(0)
    load = os.getloadavg()[0]  # the machine is shared: say how busy it was
    device = jax.devices()[0].platform
    for size in getattr(args, "features_sizes", [224, 112]):
        for b in batches:
            enc = random_encoder(size, width=64, batch_size=b)
            frames = rng.integers(0, 256, (b, FRAME, FRAME, 3), dtype=np.uint8)
            t = measure(lambda enc=enc, frames=frames: enc.encode(frames), repeats=args.repeats, warmup=args.warmup)
            rows.append({"model": "encoder ResNet-18", "input": f"{size}x{size}", "grid": f"{enc.grid}x{enc.grid}x512",
                         "batch": b, "device": device, "frames_per_s": b / t["median_s"],
                         "ms_per_frame": 1e3 * t["median_s"] / b, "first_call_s": t["first_s"], "load_1m": load})
    s = getattr(args, "features_segmenter_size", 128)
    w = getattr(args, "features_segmenter_width", 16)
    lv = getattr(args, "features_segmenter_levels", 5)
    st = getattr(args, "features_segmenter_stem", 2)
    weights = getattr(args, "features_segmenter_weights", "")
    for b in batches:
        if weights:
            seg = Segmenter.from_file(weights, batch_size=b)
            s, w, lv, st = seg.size, seg.width, seg.levels, seg.stem
        else:
            seg = Segmenter(init_variables(w, s, lv, 0, st), size=s, width=w, levels=lv, stem=st, batch_size=b)
        frames = rng.integers(0, 256, (b, FRAME, FRAME, 3), dtype=np.uint8)
        small = frames[:, :s, :s]
        t = measure(lambda seg=seg, small=small: jax.block_until_ready(seg._predict(seg.variables, small, 0.0)),
                    repeats=args.repeats, warmup=args.warmup)
        rows.append({"model": f"segmenter net (width {w}, {lv} levels, stem {st})", "input": f"{s}x{s}",
                     "grid": f"{s}x{s}x120", "batch": b,
                     "device": device, "frames_per_s": b / t["median_s"], "ms_per_frame": 1e3 * t["median_s"] / b,
                     "first_call_s": t["first_s"], "load_1m": load})
        t = measure(lambda seg=seg, frames=frames: seg.detect(frames), repeats=max(1, args.repeats // 2), warmup=1)
        rows.append({"model": "segmenter detect (+CC, masks)", "input": f"{FRAME}->{s}", "grid": f"{FRAME}x{FRAME}",
                     "batch": b, "device": device, "frames_per_s": b / t["median_s"],
                     "ms_per_frame": 1e3 * t["median_s"] / b, "first_call_s": t["first_s"], "load_1m": load})
    return rows + _region_rows(args, load) + _extraction_rows(args)


def simulator_frames(n: int, size: int = FRAME, seed: int = 0) -> np.ndarray:
    """(n, size, size, 3) uint8 frames the simulator renders in procedural scenes, the agent
    turning and walking."""
    from moca_jax.env import Env, generate_scene

    env = Env(size)
    rng = np.random.default_rng(seed)
    frames = []
    scenes = [s for k in (1, 201, 301, 401) for s in range(k, k + 30)]  # every room kind in turn
    scenes = scenes[::30] + [s for s in scenes if s not in scenes[::30]]
    for scene in scenes:
        if len(frames) >= n:
            break
        obs = env.reset_scene(generate_scene(scene, seed))
        for _ in range(10):
            frames.append(np.asarray(obs.rgb))
            action = ("RotateLeft_90", "RotateRight_90", "MoveAhead_25", "LookDown_15")[int(rng.integers(4))]
            obs, _ = env.step(action)
    return np.stack(frames[:n])


def _region_rows(args, load: float) -> list[dict]:
    from moca_jax.config import PerceptionConfig
    from moca_jax.perception.predicted import PredictedEncoder
    from moca_jax.perception.segmenter import RegionSegmenter
    from moca_jax.perception.segmenter.classifier import init_mlp
    from moca_jax.perception.segmenter.regions import N_FEATURES, describe, propose

    weights_file = getattr(args, "features_region_weights", "")
    if weights_file:
        seg = RegionSegmenter.from_file(weights_file)
        source = weights_file
    else:
        p = PerceptionConfig()
        layers = init_mlp([N_FEATURES] + [p.region_hidden] * p.region_layers + [119], 0)
        seg = RegionSegmenter({"layers": layers, "mean": np.zeros(N_FEATURES, np.float32),
                               "std": np.ones(N_FEATURES, np.float32)}, threshold=p.region_threshold)
        source = "random MLP"
    frames = simulator_frames(getattr(args, "features_region_frames", 40))
    labels = [propose(f, seg.threshold) for f in frames]
    enc = PredictedEncoder(seg, 7, 20.0, FRAME)
    stages = [("proposals", lambda: [propose(f, seg.threshold) for f in frames]),
              ("descriptors", lambda: [describe(f, lab) for f, lab in zip(frames, labels)]),
              ("detect (all stages, instances)", lambda: [seg.detect(f[None]) for f in frames]),
              ("predicted features 7x7x122", lambda: [enc.encode(f[None]) for f in frames])]
    rows = []
    for name, fn in stages:
        t = measure(fn, repeats=max(1, args.repeats // 5), warmup=1)
        rows.append({"model": f"region segmenter: {name}", "input": f"{FRAME}x{FRAME}",
                     "grid": f"{np.mean([lab.max() for lab in labels]):.0f} regions/frame ({source})", "batch": 1,
                     "device": "cpu (NumPy, OpenCV)", "frames_per_s": len(frames) / t["median_s"],
                     "ms_per_frame": 1e3 * t["median_s"] / len(frames), "first_call_s": t["first_s"],
                     "load_1m": load})
    return rows


def _extraction_rows(args) -> list[dict]:
    """Whole feature extraction (`extract_features`: replay, encode, write) of a fresh root, in
    one process and in `default_processes`; the features must be the same."""
    import shutil
    import tempfile
    import time
    from pathlib import Path

    from moca_jax.config import load_config
    from moca_jax.data import schema
    from moca_jax.data.features import FeatureStore
    from moca_jax.env.generate import generate_dataset
    from moca_jax.perception.encoder import config_encoder
    from moca_jax.perception.features import default_processes, extract_features

    n = getattr(args, "features_extraction_trajs", 0)
    if n <= 0:
        return []
    cfg = load_config(Path(__file__).resolve().parents[2] / "configs" / "cpu.py")
    modes = [("semantic", cfg.replace("perception.mode=semantic"))]
    if getattr(args, "features_region_weights", ""):
        modes.append(("predicted", cfg.replace("perception.mode=predicted", "perception.segmenter_kind=regions",
                                               f"perception.segmenter_weights={args.features_region_weights}")))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp) / "base"
        generate_dataset(base, {"valid_seen": n}, seed=0, workers=min(os.cpu_count() or 1, 8),
                         frame_size=FRAME, progress=False)

        def features(root: Path) -> list[np.ndarray]:
            return [np.asarray(FeatureStore(ref.dir).read("orig"))
                    for ref in schema.iter_split(root, root / "splits.json", "valid_seen")]

        for mode, mcfg in modes:
            many = default_processes(config_encoder(mcfg, build=False), 1 << 30)  # one per core
            first = None
            for processes in dict.fromkeys((1, many)):
                root = Path(tmp) / f"{mode}-{processes}"
                shutil.copytree(base, root)
                load = os.getloadavg()[0]
                t0 = time.perf_counter()
                summary = extract_features(mcfg, root, ["valid_seen"], progress=False, processes=processes)
                seconds = time.perf_counter() - t0
                out = features(root)
                first = first or (summary["frames"] / seconds, out)
                rows.append({"model": f"feature extraction, {mode} (replay, encode, write)",
                             "input": f"{FRAME}x{FRAME}, {n} trajectories", "grid": "7x7x122",
                             "batch": 1, "device": f"cpu, {processes} process(es)",
                             "frames_per_s": summary["frames"] / seconds, "ms_per_frame": 1e3 * seconds /
                             summary["frames"], "first_call_s": float("nan"), "load_1m": load,
                             "speedup": summary["frames"] / seconds / first[0],
                             "same_features": all(np.array_equal(a, b) for a, b in zip(out, first[1]))})
                shutil.rmtree(root)
    return rows
