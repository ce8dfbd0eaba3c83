"""Small process-wide helpers."""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any, cast

import jax
import numpy as np

from sqevo.types import PyTree

log = logging.getLogger(__name__)

__all__ = ["concat_rows", "enable_compilation_cache", "pad_rows", "take_rows"]


def enable_compilation_cache(path: str | None) -> str | None:
    """Turns on JAX's persistent compilation cache at ``path`` unless a cache is already set.

    Rollout programs take 10-100 s to compile (docs/performance.md); the cache makes every
    later run with the same shapes skip that. An empty ``path`` leaves the cache off. Returns
    the cache directory in use (or None).
    """
    # jax.config's flags are attributes set at run time, which mypy cannot see
    current = jax.config.jax_compilation_cache_dir  # type: ignore[attr-defined]
    if current:
        return current
    if not path:
        return None
    directory = Path(os.path.expanduser(path))
    directory.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(directory))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    log.info("JAX persistent compilation cache: %s", directory)
    return str(directory)


def pad_rows(tree: PyTree, n: int) -> PyTree:
    """Pads every leaf of a pytree (numpy, jax or key arrays; leading axis m <= n) to ``n`` rows
    by repeating its first row: the one padding rule of the batched code (padded rows are
    computed and ignored, so a few batch shapes serve every batch size)."""
    leaves = jax.tree.leaves(tree)
    if not leaves:  # e.g. a controller without parameters
        return tree
    have = leaves[0].shape[0]
    if have == n:
        return tree
    rows = np.concatenate([np.arange(have), np.zeros(n - have, np.int64)])
    return jax.tree.map(lambda a: take_rows(a, rows), tree)


def _is_key(a: object) -> bool:
    return isinstance(a, jax.Array) and jax.dtypes.issubdtype(a.dtype, jax.dtypes.prng_key)


def take_rows(a: Any, rows: Any) -> Any:
    """``a[rows]``; a typed key array is indexed as its key data on the host and wrapped again.

    Indexing or slicing a device array of keys runs an eager gather, which XLA compiles for
    every new row count (five small programs, ~0.2 s on a CPU); the loop's jobs come in many
    sizes. Unwrapping and wrapping key data compiles nothing.
    """
    if _is_key(a):
        return _keys_like(a, np.asarray(jax.random.key_data(a))[rows])
    return a[rows]


def concat_rows(arrays: Sequence[Any]) -> Any:
    """``concatenate(arrays)`` along the rows, on the host for typed key arrays (see
    :func:`take_rows`) and numpy arrays alike."""
    if arrays and _is_key(arrays[0]):
        data = np.concatenate([np.asarray(jax.random.key_data(a)) for a in arrays])
        return _keys_like(arrays[0], data)
    return np.concatenate([np.asarray(a) for a in arrays])


def _keys_like(keys: jax.Array, data: np.ndarray) -> jax.Array:
    # numpy key data is wrapped as it is (no device program); the stubs want a jax.Array
    return jax.random.wrap_key_data(cast(jax.Array, data), impl=jax.random.key_impl(keys))
