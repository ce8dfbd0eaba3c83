"""Small assertion helpers shared by the tests."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def trees_equal(a, b) -> bool:
    """Exact equality of two pytrees with the same structure."""
    return bool(jax.tree.all(jax.tree.map(lambda x, y: bool(jnp.array_equal(x, y)), a, b)))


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
