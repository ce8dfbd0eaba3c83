"""Small process-wide helpers."""

from __future__ import annotations

import logging
import os
from pathlib import Path

import jax

log = logging.getLogger(__name__)

__all__ = ["enable_compilation_cache"]


def enable_compilation_cache(path: str | None) -> str | None:
    """Turns on JAX's persistent compilation cache at ``path`` unless a cache is already set.

    Rollout programs take 10-100 s to compile (DESIGN.md); the cache makes every later run with
    the same shapes skip that. An empty ``path`` leaves the cache off. Returns the cache
    directory in use (or None).
    """
    current = jax.config.jax_compilation_cache_dir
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
