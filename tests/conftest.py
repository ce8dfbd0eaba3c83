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
# the same for the processes tests start (the CLI, interrupted children, device workers): JAX
# reads these variables at import, and sqevo keeps a cache that is already set, so their
# sub-second programs are cached too instead of recompiled in every process
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(_CACHE))
os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
os.environ["JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES"] = "0"

from sqevo import config, encoders  # noqa: E402


@pytest.fixture(scope="session")
def cfg() -> config.Config:
    return config.Config()


@pytest.fixture(scope="session")
def decode_batch():
    """The package's batched decode with the default config (``encoders.batch_decoder``): one
    program per batch shape, shared with the loop and the fidelity set."""
    return encoders.batch_decoder()


# The files that take longest (cold), first: with pytest-xdist's whole-file distribution (and
# --no-loadscope-reorder, which keeps this order) they overlap the many short files instead of
# running alone at the end. Files that compile the same programs are kept apart in the order,
# so the second finds the first's programs in the cache instead of compiling them alongside.
_FIRST = (
    # MuJoCo Warp's tests (warp-lang is in the test extra): among the longest files
    "test_warp.py",
    "test_closed_loop.py",
    "test_devices.py",
    "test_sim.py",
    "test_interrupts.py",
    "test_train.py",
    "test_cppn.py",
    "test_solver.py",
    "test_fidelity.py",
    "test_study.py",
    "test_components.py",
    "test_plugins.py",
)
_LAST = ("test_native.py", "test_loop.py", "test_checkpoint.py", "test_benchmarks.py")


def pytest_collection_modifyitems(session, config, items):
    rank = {name: i for i, name in enumerate(_FIRST)}
    rank.update({name: 1000 + i for i, name in enumerate(_LAST)})
    items.sort(key=lambda item: rank.get(item.path.name, len(_FIRST)))  # stable otherwise
