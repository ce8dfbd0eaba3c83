"""Semantic type aliases shared across sqevo."""

from __future__ import annotations

from typing import Any, TypeAlias

import jax

RNGKey: TypeAlias = jax.Array
"""A typed PRNG key from ``jax.random.key``."""

Array: TypeAlias = jax.Array
ArrayLike: TypeAlias = jax.typing.ArrayLike
"""What ``jax.numpy`` takes as an array: a jax or numpy array, or a scalar."""
PyTree: TypeAlias = Any
