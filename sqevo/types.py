"""Semantic type aliases shared across sqevo."""

from __future__ import annotations

from typing import Any, TypeAlias

import jax

RNGKey: TypeAlias = jax.Array
"""A typed PRNG key from ``jax.random.key``."""

Array: TypeAlias = jax.Array
PyTree: TypeAlias = Any
