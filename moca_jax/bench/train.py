"""Train-step benchmark: a full jitted step (forward, loss, backward, Adam) on MOCA's shapes.

Shapes: T = 51 steps (ALFRED's mean trajectory length incl. stop), 10 goal tokens, 50 instruction
tokens, 7x7x512 frames, a 2,360-word vocabulary (overridable). Also the agent's decoder-step
latency (one frame, B = 1, jitted `decode_step`).

Memory: XLA's buffers for one step (`xla_buffers_MB`: arguments + temporaries, from the compiled
step's memory analysis) and the process's peak resident set (resource.getrusage ru_maxrss), read
after each config's measurements; the latter is a high-water mark of the whole process (runtime and
compiler included), so it only grows from row to row.
There is no column against MOCA's PyTorch step: a ratio means something only when both steps
are timed side by side, in one run on one machine (docs/results.md has those, with the machine);
a fixed reference measured on another CPU once read 1.5x where the side-by-side ratio was 3.2x.
"""

from __future__ import annotations

import os
import statistics
import time
from pathlib import Path

import jax
import jax.numpy as jnp

from moca_jax.bench import peak_rss_mb
from moca_jax.config import load_config
from moca_jax.models import build_model, count_params
from moca_jax.models.fake_batch import random_batch
from moca_jax.training.step import TrainState, init_params, make_optimizer, make_train_step

REPO = Path(__file__).resolve().parents[2]
DEFAULT_CONFIGS = ("configs/paper.py", "configs/quick.py")
DEFAULT_BATCHES = (4, 16)


def add_arguments(parser):
    g = parser.add_argument_group("train benchmark")
    g.add_argument("--train-steps", type=int, default=51, help="trajectory length T (default 51)")
    g.add_argument("--train-goal-len", type=int, default=10, help="goal tokens (default 10)")
    g.add_argument("--train-instr-len", type=int, default=50, help="instruction tokens (default 50)")
    g.add_argument("--train-vocab", type=int, default=2360, help="word vocabulary size (default 2360)")
    g.add_argument("--train-grid", type=int, default=7, help="feature grid h = w (default 7)")
    g.add_argument("--train-channels", type=int, default=512,
                   help="feature channels (default 512, ResNet-18; semantic perception: 122)")
    g.add_argument("--train-set", action="append", default=[],
                   help="config override key=value applied to every config (repeatable)")
    g.add_argument("--train-plain-grads", action="store_true",
                   help="differentiate the plain scan (no deferred weight gradients), for comparison")
    g.add_argument("--train-no-decode", action="store_true", help="skip the decoder-step latency")


def _time(fn, repeats: int, warmup: int) -> tuple[float, float]:
    """Median wall-clock ms and median process CPU ms (user + system, all threads) per call.

    On a shared machine the wall time grows with the other processes' load; the CPU time
    much less so: with 2 cores an unloaded run's wall time lies between cpu/2 and cpu.
    """
    for _ in range(warmup):
        fn()
    walls, cpus = [], []
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return statistics.median(walls) * 1e3, statistics.median(cpus) * 1e3


def _bench_config(path: str, batch: int, args) -> dict:
    cfg = load_config(path if Path(path).is_file() else REPO / path, args.train_set)
    vocab = args.train_vocab
    b = random_batch(0, B=batch, T=args.train_steps, Lg=args.train_goal_len,
                     Li=args.train_instr_len, vocab_size=vocab, hw=args.train_grid, C=args.train_channels,
                     mask_size=None if cfg.model.ocl else cfg.model.mask_size,
                     lengths=[args.train_steps] * batch, goal_len=[args.train_goal_len] * batch,
                     instr_len=[args.train_instr_len] * batch)
    model = build_model(cfg.model, vocab, train=True)
    params = init_params(model, b, cfg.train.seed)
    tx = make_optimizer(cfg.train, 1000)
    state = TrainState.create(params, tx)
    step = jax.jit(make_train_step(model, tx, cfg, deferred_grads=not args.train_plain_grads),
                   donate_argnums=0)
    rng = jax.random.key(0)
    b = jax.device_put(b)
    t0 = time.perf_counter()
    compiled = step.lower(state, b, rng).compile()
    compile_s = time.perf_counter() - t0
    # XLA's own buffers for one step: arguments (state + batch; the donated state is reused for
    # the output) plus temporaries. Unlike the process's RSS this excludes the runtime/compiler.
    mem = compiled.memory_analysis()
    xla_mb = ((mem.argument_size_in_bytes + mem.temp_size_in_bytes) / 2 ** 20
              if mem is not None else float("nan"))

    holder = [state]

    def run():
        s, m = compiled(holder[0], b, rng)
        jax.block_until_ready(m["loss"])
        holder[0] = s

    ms, cpu_ms = _time(run, args.repeats, args.warmup)
    row = {"config": Path(path).stem, "batch": batch, "T": args.train_steps,
           "grads": "plain" if args.train_plain_grads else "deferred",
           "params_M": count_params(params) / 1e6, "step_ms": ms, "step_cpu_ms": cpu_ms,
           "compile_s": compile_s, "xla_buffers_MB": xla_mb}
    if not args.train_no_decode:
        row["decode_step_ms"], row["decode_cpu_ms"] = _decode_latency(cfg, holder[0].params, b,
                                                                      vocab, args)
    row["peak_rss_MB"] = peak_rss_mb()
    row["load_avg"] = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return row


def _decode_latency(cfg, params, batch, vocab, args) -> tuple[float, float]:
    model = build_model(cfg.model, vocab, train=False)
    one = jax.tree_util.tree_map(lambda x: x[:1], batch)
    enc = jax.jit(lambda p, b: model.apply({"params": p}, b, method=model.encode))(params, one)
    step = jax.jit(lambda p, e, c, f, a: model.apply({"params": p}, e, c, f, a,
                                                     method=model.decode_step))
    frame = one["frames"][:, 0]
    prev = jnp.full((1,), -1, jnp.int32)
    holder = [enc["carry"]]

    def run():
        carry, out = step(params, enc, holder[0], frame, prev)
        jax.block_until_ready(out["action_logits"])
        holder[0] = carry

    return _time(run, max(args.repeats, 20) * 5, max(args.warmup, 3))


def run(args) -> list[dict]:
    configs = args.config or list(DEFAULT_CONFIGS)
    batches = args.batch or list(DEFAULT_BATCHES)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"jax {jax.__version__} on {jax.devices()[0].platform} ({os.cpu_count()} CPUs, "
          f"load average {load:.1f} at start); "
          f"T={args.train_steps}, goal={args.train_goal_len}, instr={args.train_instr_len} tokens, "
          f"{args.train_grid}x{args.train_grid}x{args.train_channels} frames, vocab {args.train_vocab}")
    rows = []
    for path in configs:
        for batch in batches:
            rows.append(_bench_config(path, batch, args))
            print("  ", rows[-1], flush=True)
    return rows
