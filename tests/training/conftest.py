import os

import pytest


@pytest.fixture(scope="session", autouse=True)
def _shared_compilation_cache(tmp_path_factory):
    """One persistent XLA cache for every run in these tests (subprocesses too): each run
    re-traces its steps but compiles them only once per shape."""
    if "MOCA_TEST_JAX_CACHE" not in os.environ:
        os.environ["MOCA_TEST_JAX_CACHE"] = str(tmp_path_factory.mktemp("jax_cache"))
    yield
