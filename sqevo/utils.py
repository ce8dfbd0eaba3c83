"""Small process-wide helpers."""

from __future__ import annotations

import logging
import os
from pathlib import Path

import jax
import numpy as np

from sqevo.types import PyTree

log = logging.getLogger(__name__)

__all__ = ["enable_compilation_cache", "pad_rows"]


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
    return jax.tree.map(lambda a: a[rows], tree)
