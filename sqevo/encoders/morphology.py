"""Genome -> Morphology: the whole encoder pipeline, and the six archive descriptors (paper §5).

``decode`` takes one :class:`~sqevo.genome.RobotGenome` and is pure and jit-able; the caller
vmaps it, or takes :func:`batch_decoder`, the compiled batched decode every part of sqevo uses.
The encoding is chosen by the chassis genome's type at trace time.
"""

from __future__ import annotations

import functools
from typing import cast

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
from jax.stages import Wrapped

from sqevo.config import Config, GridConfig
from sqevo.encoders.chassis import connected_to_head, voxelise_cppn, voxelise_superquadrics
from sqevo.encoders.components import (
    Placement,
    component_types,
    place_components,
    surface_and_normals,
)
from sqevo.encoders.grid import CHASSIS, LIMB, SENSOR, WHEEL, metric_centres
from sqevo.genome.cppn import CPPNGenome
from sqevo.genome.robot import DesignSpace, RobotGenome, encoding_of
from sqevo.genome.superquadric import SQGenome
from sqevo.types import Array
from sqevo.utils import pad_rows

__all__ = [
    "DESCRIPTORS",
    "Morphology",
    "batch_decoder",
    "chassis_of",
    "decode",
    "decode_in_chunks",
    "descriptors",
]

DESCRIPTORS = ("wheels", "joints", "sensors", "height", "depth", "width")
"""Order of ``Morphology.descriptors``. Depth is the x extent, width the y extent."""


@flax.struct.dataclass
class Morphology:
    """A decoded robot; K = ``grid.max_components``, G = ``grid.size``. A batch adds an axis."""

    voxels: Array  # int8 [G, G, G]: 0 empty, 1 chassis, 2 wheel, 3 sensor, 4 limb, 5 castor
    comp_type: Array  # int8 [K]: 0 none, else the voxel code of the component, lowest first
    comp_pos: Array  # float32 [K, 3]: mounting point (metres, robot frame), 0 when none
    comp_normal: Array  # float32 [K, 3]: outward unit mounting direction, 0 when none
    comp_voxel: Array  # int32 [K, 3]: mounting voxel index, -1 when none
    descriptors: Array  # float32 [6]: see DESCRIPTORS


def chassis_of(m: Morphology) -> Array:
    """bool [..., G, G, G]: chassis voxels, including the ones that carry a component."""
    return m.voxels > 0


def descriptors(chassis: Array, comp_type: Array, cfg: GridConfig) -> Array:
    """float32 [6]: wheels, joints (2 per limb), sensors, height, depth, width (docs/paper.md §5).

    Height, depth and width are the chassis' z, x and y extents in voxels divided by the grid
    size; the chassis always holds the head, so they are never 0.
    """
    g = cfg.size
    idx = jnp.arange(g)

    def extent(axis_any: Array) -> Array:
        lo = jnp.min(jnp.where(axis_any, idx, g))
        hi = jnp.max(jnp.where(axis_any, idx, -1))
        return (hi - lo + 1).astype(jnp.float32) / g

    depth = extent(jnp.any(chassis, axis=(1, 2)))
    width = extent(jnp.any(chassis, axis=(0, 2)))
    height = extent(jnp.any(chassis, axis=(0, 1)))
    count = lambda code: jnp.sum(comp_type == code).astype(jnp.float32)  # noqa: E731
    return jnp.stack([count(WHEEL), 2 * count(LIMB), count(SENSOR), height, depth, width])


def _assemble(chassis: Array, placement: Placement, cfg: GridConfig) -> Morphology:
    voxels = chassis.astype(jnp.int8) * CHASSIS
    on = placement.comp_type > 0
    vi = jnp.where(on[:, None], placement.comp_voxel, cfg.size)  # out of range -> dropped
    voxels = voxels.at[vi[:, 0], vi[:, 1], vi[:, 2]].set(placement.comp_type, mode="drop")
    centres = metric_centres(cfg)[
        jnp.clip(placement.comp_voxel[:, 0], 0),
        jnp.clip(placement.comp_voxel[:, 1], 0),
        jnp.clip(placement.comp_voxel[:, 2], 0),
    ]
    pos = centres + 0.5 * cfg.voxel_size * placement.comp_normal
    return Morphology(
        voxels=voxels,
        comp_type=placement.comp_type,
        comp_pos=jnp.where(on[:, None], pos, 0.0),
        comp_normal=placement.comp_normal,
        comp_voxel=placement.comp_voxel,
        descriptors=descriptors(chassis, placement.comp_type, cfg),
    )


def decode(genome: RobotGenome, cfg: Config | DesignSpace | None = None) -> Morphology:
    """Decodes one robot genome into its morphology.

    Steps: chassis voxelisation (superquadrics or chassis CPPN, plus the head), connectivity to
    the head, surface and normals, component typing, manufacturability, descriptors.

    Args:
      genome: one RobotGenome (no batch axis; vmap for a batch).
      cfg: run config (``cfg.grid`` and ``cfg.cppn.inputs`` are read); the package defaults
        when omitted.

    Returns:
      The Morphology.
    """
    space = cfg or Config()
    grid = space.grid
    if encoding_of(genome) == "sq_cppn":
        raw = voxelise_superquadrics(cast(SQGenome, genome.chassis), grid)
    else:
        raw = voxelise_cppn(cast(CPPNGenome, genome.chassis), grid, space.cppn.inputs)
    chassis = connected_to_head(raw, grid)
    surface, normals = surface_and_normals(chassis)
    types = component_types(genome.components, surface, grid, space.cppn.inputs)
    placement = place_components(chassis, types, normals, grid)
    return _assemble(chassis, placement, grid)


def batch_decoder(cfg: Config | DesignSpace | None = None) -> Wrapped:
    """``jit(vmap(decode))`` for a design space (the package defaults when omitted), one per
    process: the evolution loop, the fidelity set, replays, tests and benchmarks decode through
    it, so they share its compiled programs (one per batch size; a decode is seconds of
    compiling on a CPU), in memory and, under one name, in the persistent compilation cache."""
    return _batch_decoder(DesignSpace.of(cfg or Config()))


@functools.cache
def _batch_decoder(space: DesignSpace) -> Wrapped:
    def decode_batch(genomes: RobotGenome) -> Morphology:
        return jax.vmap(lambda g: decode(g, space))(genomes)

    return jax.jit(decode_batch)


def decode_in_chunks(
    genomes: RobotGenome, chunk: int, cfg: Config | DesignSpace | None = None
) -> Morphology:
    """Decodes any number of genomes (leading axis the rows, at least one) with
    :func:`batch_decoder`'s program for ``chunk`` rows, the last chunk padded by repeating its
    first row; returns host arrays. One compiled shape serves every row count."""
    n = int(jax.tree.leaves(genomes)[0].shape[0])
    decode = batch_decoder(cfg)
    genomes = jax.device_get(genomes)  # sliced on the host: no eager slicing program per chunk
    rows = lambda i: pad_rows(jax.tree.map(lambda a: a[i : i + chunk], genomes), chunk)  # noqa: E731
    parts = [jax.device_get(decode(rows(i))) for i in range(0, n, chunk)]
    return jax.tree.map(lambda *a: np.concatenate(a)[:n], *parts)
