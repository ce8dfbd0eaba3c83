"""Chassis voxelisation (docs/paper.md §3) and connectivity to the head.

All functions take one genome or one grid and are pure and jit-able; ``vmap`` them for a batch.
Grids are bool ``[G, G, G]`` indexed ``[ix, iy, iz]`` (see :mod:`sqevo.encoders.grid`).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from sqevo.config import CPPN_INPUTS, GridConfig
from sqevo.encoders.grid import cppn_inputs, head_mask, normalised_centres
from sqevo.genome.cppn import CPPNGenome, query
from sqevo.genome.superquadric import SQGenome
from sqevo.types import Array

__all__ = [
    "superquadric_field",
    "voxelise_superquadrics",
    "voxelise_cppn",
    "dilate6",
    "connected_to_head",
]

# Powers are evaluated as exp(e * log|b|) with the exponent capped here, so that box-like
# exponents (2/u up to 20) cannot overflow float32; any value this large is far outside Q <= 1.
_LOG_CAP = math.log(1e6)


def _signed_power(base: Array, exponent: Array) -> Array:
    """sign(base) * |base|^exponent, capped at 1e6 in magnitude; 0 at base = 0."""
    mag = jnp.exp(jnp.minimum(exponent * jnp.log(jnp.abs(base)), _LOG_CAP))
    return jnp.sign(base) * mag


def superquadric_field(g: SQGenome, cfg: GridConfig) -> Array:
    """float32 [G, G, G]: the in-out function Q at each voxel centre, with its quarter's parameters.

    Q(x, y, z) = (R (|x|/A)^(2/u) + S (|y|/B)^(2/u))^(u/v) + T (|z|/C)^(2/v); a negative
    base is raised with its sign kept (a signed power), which is how negative R, S, T change the
    shape type without leaving the reals.
    """
    x, y, z = normalised_centres(cfg)
    quarter = jnp.where(x >= 0, jnp.where(y >= 0, 0, 1), jnp.where(y >= 0, 2, 3))
    p = g.params[quarter]  # [G, G, G, 8]
    a, b, c, r, s, t, u, v = (p[..., i] for i in range(8))
    horizontal = r * _signed_power(jnp.abs(x) / a, 2.0 / u) + s * _signed_power(
        jnp.abs(y) / b, 2.0 / u
    )
    return _signed_power(horizontal, u / v) + t * _signed_power(jnp.abs(z) / c, 2.0 / v)


def voxelise_superquadrics(g: SQGenome, cfg: GridConfig) -> Array:
    """bool [G, G, G]: voxels with Q <= 1, plus the head block (before the connectivity pass)."""
    return (superquadric_field(g, cfg) <= 1.0) | head_mask(cfg)


def voxelise_cppn(g: CPPNGenome, cfg: GridConfig, inputs: tuple[str, ...] = CPPN_INPUTS) -> Array:
    """bool [G, G, G]: voxels where the chassis CPPN's output is > 0, plus the head block
    (``inputs``: the CPPN inputs used, ``cppn.inputs``)."""
    out = query(g, cppn_inputs(cfg, inputs)).reshape((cfg.size,) * 3)
    return (out > 0) | head_mask(cfg)


def dilate6(mask: Array) -> Array:
    """bool [G, G, G]: ``mask`` grown by one voxel along the six face directions."""
    p = jnp.pad(mask, 1)
    return (
        mask
        | p[2:, 1:-1, 1:-1]
        | p[:-2, 1:-1, 1:-1]
        | p[1:-1, 2:, 1:-1]
        | p[1:-1, :-2, 1:-1]
        | p[1:-1, 1:-1, 2:]
        | p[1:-1, 1:-1, :-2]
    )


def connected_to_head(mask: Array, cfg: GridConfig) -> Array:
    """bool [G, G, G]: the voxels of ``mask`` 6-connected to the head (floating pieces dropped).

    A flood fill from the head that stops when it no longer grows (``lax.while_loop``; at most
    G^3 sweeps).
    """
    seed = mask & head_mask(cfg)

    def grow(state: tuple[Array, Array]) -> tuple[Array, Array]:
        _, current = state
        return current, mask & dilate6(current)

    def growing(state: tuple[Array, Array]) -> Array:
        previous, current = state
        return jnp.any(previous != current)

    _, connected = jax.lax.while_loop(growing, grow, (jnp.zeros_like(seed), seed))
    return connected
