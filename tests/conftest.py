"""Shared test set-up: JAX on CPU with the persistent compilation cache, shared jitted functions."""

from __future__ import annotations

import os
from pathlib import Path

import jax
import pytest

# The persistent cache makes a second run of the suite (and CI's re-runs) skip most compiles.
_CACHE = Path(os.environ.get("SQEVO_JAX_CACHE", Path(__file__).resolve().parents[1] / ".jax_cache"))
jax.config.update("jax_compilation_cache_dir", str(_CACHE))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)

from sqevo import config, encoders  # noqa: E402


@pytest.fixture(scope="session")
def cfg() -> config.Config:
    return config.Config()


@pytest.fixture(scope="session")
def decode_batch():
    """jit(vmap(decode)) with the default config, compiled once per batch shape for the session."""
    return jax.jit(jax.vmap(encoders.decode))


# Files whose tests run subprocesses or long simulations; scheduled first so that, with
# pytest-xdist's whole-file distribution, they overlap the many short files instead of
# running alone at the end (the cold suite's tail on two cores).
_FIRST = ("test_devices.py", "test_checkpoint.py", "test_fidelity.py", "test_train.py")


def pytest_collection_modifyitems(session, config, items):
    rank = {name: i for i, name in enumerate(_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(_FIRST)))  # stable otherwise
