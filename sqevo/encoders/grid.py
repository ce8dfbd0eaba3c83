"""The voxel design grid (docs/paper.md §2): coordinates, the head block, voxel codes.

Arrays over the grid are indexed ``[ix, iy, iz]`` with shape ``[G, G, G]`` (G = ``grid.size``).
Normalised voxel-centre coordinates are x, y in [-1, 1] and z in [0, 1]; the robot frame in
metres has its origin at the bottom centre of the grid (z = 0 is the base, which rests on the
ground).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from sqevo.config import CPPN_INPUTS, GridConfig
from sqevo.types import Array

__all__ = [
    "EMPTY",
    "CHASSIS",
    "WHEEL",
    "SENSOR",
    "LIMB",
    "CASTOR",
    "COMPONENT_TYPES",
    "normalised_centres",
    "metric_centres",
    "head_mask",
    "cppn_inputs",
]

EMPTY, CHASSIS, WHEEL, SENSOR, LIMB, CASTOR = 0, 1, 2, 3, 4, 5
COMPONENT_TYPES = (WHEEL, SENSOR, LIMB, CASTOR)
"""Voxel and component codes; ``comp_type`` uses the same codes, 0 meaning no component."""

# Unit vectors of the six face neighbours, in the order used by surface detection.
FACE_DIRECTIONS = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], np.int32
)


def normalised_centres(cfg: GridConfig) -> tuple[Array, Array, Array]:
    """Voxel-centre coordinates, each float32 [G, G, G]: x, y in [-1, 1], z in [0, 1]."""
    g = cfg.size
    idx = (np.arange(g) + 0.5) / g
    x, y, z = np.meshgrid(2 * idx - 1, 2 * idx - 1, idx, indexing="ij")
    return jnp.asarray(x, jnp.float32), jnp.asarray(y, jnp.float32), jnp.asarray(z, jnp.float32)


def metric_centres(cfg: GridConfig) -> Array:
    """float32 [G, G, G, 3]: voxel centres in metres in the robot frame."""
    g = cfg.size
    idx = np.arange(g) + 0.5
    x, y, z = np.meshgrid(idx - g / 2, idx - g / 2, idx, indexing="ij")
    return jnp.asarray(np.stack([x, y, z], -1) * cfg.voxel_size, jnp.float32)


def head_mask(cfg: GridConfig) -> Array:
    """bool [G, G, G]: the head block, centred in x and y, on the bottom layer(s)."""
    g = cfg.size
    hx, hy, hz = cfg.head_size
    mask = np.zeros((g, g, g), bool)
    x0, y0 = (g - hx) // 2, (g - hy) // 2
    mask[x0 : x0 + hx, y0 : y0 + hy, :hz] = True
    return jnp.asarray(mask)


def cppn_inputs(cfg: GridConfig, used: tuple[str, ...] = CPPN_INPUTS) -> Array:
    """float32 [G^3, 5]: CPPN inputs (x, y, z, distance to the grid centre, 1) per voxel.

    The distance is to the centre (0, 0, 0.5) in normalised coordinates (docs/paper.md §3, decided).
    The row order is the C-order flattening of ``[ix, iy, iz]``. Inputs not in ``used``
    (``cppn.inputs``) read 0.
    """
    x, y, z = normalised_centres(cfg)
    d = jnp.sqrt(x**2 + y**2 + (z - 0.5) ** 2)
    columns = jnp.stack([x, y, z, d, jnp.ones_like(x)], -1).reshape(-1, 5)
    keep = jnp.asarray([name in used for name in CPPN_INPUTS], jnp.float32)
    return columns * keep
