import os

import pytest

from moca_jax.training import loop

from tests.conftest import xla_flags
from tests.multiprocess import gloo_available

from .helpers import REFERENCE_OVERRIDES, make_synthetic_prepared, make_tiny_config, start_script
from .test_multiprocess import BackgroundRuns
from .test_sharding import FOUR_DEVICES


@pytest.fixture(scope="session", autouse=True)
def _shared_compilation_cache(tmp_path_factory):
    """One persistent XLA cache for every run in these tests (subprocesses too)."""
    if "MOCA_TEST_JAX_CACHE" not in os.environ:
        os.environ["MOCA_TEST_JAX_CACHE"] = str(tmp_path_factory.mktemp("jax_cache"))
    yield


@pytest.fixture(scope="session")
def four_devices(request, tmp_path_factory, _shared_compilation_cache):
    """The 4-device run, started in a subprocess before the reference run compiles: XLA
    compiles on one core, so the two compiles overlap on a 2-core machine."""
    if not any("four_cpu_devices" in item.nodeid for item in request.session.items):
        yield None
        return
    tmp = tmp_path_factory.mktemp("four_devices")
    proc = start_script(FOUR_DEVICES.replace("sys.argv[1]", repr(str(tmp))),
                        {"XLA_FLAGS": xla_flags("--xla_force_host_platform_device_count=4")})
    yield proc, tmp
    if proc.poll() is None:
        proc.kill()
        proc.communicate()


@pytest.fixture(scope="session")
def uninterrupted(tmp_path_factory, four_devices, _start_multiprocess_runs):
    """The reference: the tiny model on synthetic data, 2 epochs of 4 steps, never stopped.
    Runs in the same process reuse its compiled steps (loop's step cache)."""
    tmp = tmp_path_factory.mktemp("uninterrupted")
    cfg = make_tiny_config(tmp, *REFERENCE_OVERRIDES)
    run = loop.train(cfg, tmp / "run", progress=False, prepared=make_synthetic_prepared(tmp))
    return cfg, run


@pytest.fixture(scope="session")
def _start_multiprocess_runs(request, tmp_path_factory, _shared_compilation_cache):
    """test_multiprocess's first runs, started with the reference run (BackgroundRuns): in the
    worker that runs the tests of the shared fixtures (tests/conftest.py groups them)."""
    if not gloo_available() or not any("test_two_processes_equal" in item.nodeid for item in request.session.items):
        yield None
        return
    runs = BackgroundRuns(tmp_path_factory.mktemp("multiprocess"))
    yield runs
    runs.stop()


@pytest.fixture(scope="session")
def multiprocess_runs(_start_multiprocess_runs):
    return _start_multiprocess_runs
