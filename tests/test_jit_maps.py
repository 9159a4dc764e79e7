"""MapGuard: compiled XLA code released before the process reaches the kernel's mapping limit."""

import jax
import jax.numpy as jnp
import pytest

from moca_jax.jit_maps import MapGuard, map_limit, mappings

linux = pytest.mark.skipif(mappings() is None or map_limit() is None, reason="needs /proc (Linux)")


def _compile_shapes(f, n):
    for t in range(2, 2 + n):
        f(jnp.ones((t, 8))).block_until_ready()


@linux
def test_clearing_compiled_code_gives_the_mappings_back():
    f = jax.jit(lambda x: jnp.tanh(x @ x.T).sum())
    before = mappings()
    _compile_shapes(f, 24)
    grown = mappings()
    assert grown > before + 24  # each executable maps its kernels
    guard = MapGuard(share=0.5, limit=grown, verbose=False)  # over half the "limit" now
    assert guard.check() and guard.releases == 1
    assert f._cache_size() == 0 and mappings() < grown
    assert not guard.check()  # read again only after interval_s
    assert float(f(jnp.ones((3, 8)))) == pytest.approx(float(jnp.tanh(jnp.ones((3, 3)) * 8).sum()))


@linux
def test_below_the_share_nothing_is_released():
    f = jax.jit(lambda x: x * 2)
    f(jnp.ones(3))
    guard = MapGuard(share=0.9, limit=10 * mappings(), verbose=False)
    assert not guard.check() and f._cache_size() == 1


def test_share_must_be_a_fraction():
    with pytest.raises(ValueError, match="share"):
        MapGuard(share=1.5)
