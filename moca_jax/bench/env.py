"""Simulator speed: the whole `Env.step` (action, world update, render RGB + instances) and the
render alone, per room kind, under an agent-like action mix.

    python -m moca_jax.bench env [--env-frame-size 300] [--env-steps 400] [--env-scenes 2,219,...]
                                 [--env-depth off|on|both]

The action mix follows ALFRED's expert statistics roughly (mostly navigation; interactions get
the exact mask of a visible object, so that they succeed and change the world); failed steps
are included, as an agent makes them. A step that changes nothing reuses its frame, so it is
cheap: the table also gives the rendering steps alone. Times are wall clock; the CPU-time
column is this process's own time, which stays meaningful on a machine shared with other jobs.
`--env-depth both` runs every scene's action sequence twice, without and with the depth
(`Env(depth=True)`), so that its cost is a ratio taken side by side.
"""

from __future__ import annotations

import time

import numpy as np

from moca_jax import alfred_spec
from moca_jax.env import Env, generate_scene, room_kind

DEFAULT_SCENES = (2, 10, 205, 219, 310, 308, 415, 424)


def add_arguments(parser) -> None:
    g = parser.add_argument_group("env")
    g.add_argument("--env-frame-size", type=int, default=alfred_spec.FRAME_SIZE, help="frame size (default 300)")
    g.add_argument("--env-steps", type=int, default=400, help="steps per scene (default 400)")
    g.add_argument("--env-scenes", default=",".join(map(str, DEFAULT_SCENES)),
                   help="comma-separated scene numbers (default: two per room kind, one seen, one unseen)")
    g.add_argument("--env-seed", type=int, default=0, help="scene seed and action-mix seed (default 0)")
    g.add_argument("--env-depth", choices=("off", "on", "both"), default="off",
                   help="render depth too (perception.semantic_depth): off, on, or both side by side (default off)")


def _percentiles(xs) -> tuple[float, float]:
    a = np.asarray(xs) * 1e3
    return float(np.median(a)), float(np.percentile(a, 90))


def run(args) -> list[dict]:
    depths = {"off": (False,), "on": (True,), "both": (False, True)}[args.env_depth]
    rows = []
    for depth in depths:
        rows += _run(args, depth)
    return rows


def _run(args, depth: bool) -> list[dict]:
    size = int(args.env_frame_size)
    scenes = [int(s) for s in str(args.env_scenes).split(",") if s.strip()]
    rng = np.random.default_rng(args.env_seed)
    env = Env(size, depth=depth)
    nav_weights = np.array([0.62, 0.12, 0.12, 0.07, 0.07])
    per_kind: dict[str, dict[str, list]] = {}
    for num in scenes:
        env.reset_scene(generate_scene(num, args.env_seed))
        renderer = env.renderer
        render_times: list[float] = []
        orig = renderer.render

        def timed(world, *a, _orig=orig, _rt=render_times, **kw):
            t0 = time.perf_counter()
            out = _orig(world, *a, **kw)
            _rt.append(time.perf_counter() - t0)
            return out

        renderer.render = timed
        rec = per_kind.setdefault(room_kind(num), {"step": [], "cpu": [], "render_step": [], "render": [], "ok": []})
        for k in range(args.warmup + args.env_steps):
            obs = env.observation()
            near = [i for i, (oid, _) in obs.objects.items() if oid in env.world.visible_ids]
            mask = None
            if near and rng.random() < 0.2:
                action = alfred_spec.INTERACT_ACTIONS[rng.integers(7)]
                mask = obs.instances == near[rng.integers(len(near))]
            else:
                action = alfred_spec.NAV_ACTIONS[rng.choice(5, p=nav_weights)]
            n_before = len(render_times)
            c0 = time.process_time()
            t0 = time.perf_counter()
            _, info = env.step(action, mask)
            dt = time.perf_counter() - t0
            dc = time.process_time() - c0
            if k < args.warmup:
                continue
            rec["step"].append(dt)
            rec["cpu"].append(dc)
            rec["ok"].append(info.success)
            if len(render_times) > n_before:
                rec["render_step"].append(dt)
                rec["render"].append(render_times[-1])
        renderer.render = orig
    rows = []
    allrec = {"step": [], "cpu": [], "render_step": [], "render": [], "ok": []}
    for kind, rec in list(per_kind.items()) + [("all", allrec)]:
        if kind != "all":
            for key in allrec:
                allrec[key] += rec[key]
        step_med, step_p90 = _percentiles(rec["step"])
        rs_med, rs_p90 = _percentiles(rec["render_step"] or [0.0])
        r_med, r_p90 = _percentiles(rec["render"] or [0.0])
        rows.append({"rooms": kind, "frame": f"{size}x{size}", "depth": "yes" if depth else "no",
                     "steps": len(rec["step"]),
                     "success %": 100.0 * float(np.mean(rec["ok"])),
                     "step median ms": step_med, "step p90 ms": step_p90,
                     "step CPU median ms": _percentiles(rec["cpu"])[0],
                     "rendering step median ms": rs_med, "render median ms": r_med, "render p90 ms": r_p90,
                     "frames/s": 1000.0 / rs_med if rs_med else 0.0})
    return rows
