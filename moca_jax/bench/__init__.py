"""Benchmarks that print tables: `python -m moca_jax.bench [NAME ...]`.

Each benchmark is a module `moca_jax/bench/<name>.py` with
    add_arguments(parser)  -- optional; its own options, named `--<name>-...` so that the whole
                              suite can share one parser
    run(args) -> list[dict] -- the rows it measured (each a flat dict of label -> value)
and is listed in BENCHMARKS. The common options (`--config`, `--batch`, `--repeats`,
`--warmup`) are defined once in `__main__`. Figures are medians over repeated runs after a warm-up; nothing here
is asserted by tests.
"""

# name -> one-line description; order = order of the full suite
BENCHMARKS: dict[str, str] = {
    "env": "simulator step / render time and frames per second",
    "train": "full train step (forward, loss, backward, Adam): median time, compile time, peak memory",
    "features": "frozen encoder and instance segmenter frames per second",
    "agent": "agent step latency (encoder + decoder + OCL)",
    "eval": "evaluation episodes per minute, 1 and N episodes in lockstep",
}
