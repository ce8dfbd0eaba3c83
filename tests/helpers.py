"""Small assertion helpers shared by the tests."""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Iterator

import jax
import numpy as np

from sqevo import genome
from sqevo.config import Config
from sqevo.genome import DesignSpace

COMPILE = "/jax/core/compile/backend_compile_duration"
TRACE = "/jax/core/compile/jaxpr_trace_duration"


@contextlib.contextmanager
def jax_events(event: str) -> Iterator[list[str]]:
    """The ``fun_name`` of every ``event`` (:data:`COMPILE`, :data:`TRACE`) JAX reports inside
    the block, in order, from JAX's own monitoring."""
    names: list[str] = []

    def listener(name, duration, **kwargs):
        if name == event:
            names.append(kwargs.get("fun_name"))

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        yield names
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)


def trees_equal(a, b) -> bool:
    """Exact equality of two pytrees with the same structure (compared on the host: an eager
    ``jnp.array_equal`` compiles a program per shape and dtype)."""
    a, b = jax.device_get((a, b))
    return bool(jax.tree.all(jax.tree.map(lambda x, y: bool(np.array_equal(x, y)), a, b)))


def trees_close(a, b, atol: float = 1e-6) -> bool:
    """Integer and boolean leaves equal, floating leaves within ``atol``."""

    def close(x, y):
        x, y = np.asarray(x), np.asarray(y)
        if np.issubdtype(x.dtype, np.floating):
            return x.shape == y.shape and bool(np.allclose(x, y, atol=atol, rtol=0))
        return bool(np.array_equal(x, y))

    return bool(jax.tree.all(jax.tree.map(close, a, b)))


def index(tree, i):
    """The i-th element along the leading axis of every leaf."""
    return jax.tree.map(lambda a: a[i], tree)


@functools.cache
def _draw(n: int, encoding: str, space: DesignSpace):
    return jax.jit(lambda key: genome.random(key, n, encoding, space))


def random_genomes(key, n: int, encoding: str = "sq_cppn", cfg=None):
    """``genome.random`` under jit, for tests that need random designs, not the eager draw.

    One compiled program per (n, encoding, design space); eagerly, each draw compiles a dozen
    small programs per shape, about twice the compile time (e.g. 10 s against 5 s for 128
    SQ-CPPN genomes on two cores). Under jit XLA fuses a scaled normal draw with its offset, so
    ~1% of the superquadric parameters differ from the eager draw's in the last bit; no test
    that uses this depends on those bits (the fidelity set is drawn by ``sqevo`` itself).
    """
    return _draw(n, encoding, DesignSpace.of(cfg or Config()))(key)
