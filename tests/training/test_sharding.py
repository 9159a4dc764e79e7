"""Data parallel: a run on 4 forced CPU devices equals the same run on 1 device."""

from __future__ import annotations

import json

import numpy as np

from moca_jax.training.checkpoints import RunCheckpoints, read_metrics

from .helpers import assert_same_losses, finish_script, flat_params

FOUR_DEVICES = """
import json, sys
from pathlib import Path
import jax, numpy as np
from tests.training.helpers import REFERENCE_OVERRIDES, make_synthetic_prepared, make_tiny_config
from moca_jax.training import loop, sharding

assert jax.device_count() == 4, jax.devices()
tmp = Path(sys.argv[1])
mesh = sharding.make_mesh()
prepared = make_synthetic_prepared(tmp)
batch = sharding.shard_batch(prepared.example_batch(4), mesh)
shards = {k: v.sharding.shard_shape(v.shape)[0] for k, v in batch.items()}

try:  # 6 rows do not split over 4 devices: one clear error before anything is built
    loop.train(make_tiny_config(tmp, "train.batch_size=6"), tmp / "bad", progress=False, prepared=prepared)
    bad = "no error"
except ValueError as e:
    bad = str(e)
loop.train(make_tiny_config(tmp, *REFERENCE_OVERRIDES), tmp / "run", progress=False, prepared=prepared)
print(json.dumps({"shards": shards, "bad": bad}))
"""


def _params(run):
    ckpts = RunCheckpoints(run, create=False)
    try:
        return flat_params(ckpts.restore("latest")[0]["params"])
    finally:
        ckpts.close()


def test_four_cpu_devices_equal_one(uninterrupted, four_devices):
    _, one = uninterrupted
    proc, tmp_path = four_devices  # started by conftest, in parallel with the reference run
    out = finish_script(proc)
    info = json.loads(out.strip().splitlines()[-1])
    assert set(info["shards"].values()) == {1}  # every array split 4 ways along the batch
    assert "does not divide over the 4 devices" in info["bad"] and "train.batch_size" in info["bad"]

    p1, p4 = _params(one), _params(tmp_path / "run")
    assert p1.keys() == p4.keys()
    # 8 Adam steps of lr 1e-3 move a weight by at most 8e-3; summation order across devices
    # differs, and Adam's normalisation amplifies it where a gradient is near zero.
    for k in p1:
        np.testing.assert_allclose(p4[k], p1[k], rtol=1e-3, atol=2e-4, err_msg=k)
    m1, m4 = read_metrics(one), read_metrics(tmp_path / "run")
    assert [r["step"] for r in m1] == [r["step"] for r in m4]
    assert_same_losses(m4, m1, rtol=1e-4)
