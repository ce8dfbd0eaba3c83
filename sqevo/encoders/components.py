"""Chassis surface, component typing by the component CPPN, and manufacturability (paper §3).

Pipeline for one robot (all arrays over the grid are ``[G, G, G]``, see ``grid``):

1. :func:`surface_and_normals`: a surface voxel is a chassis voxel with an empty face neighbour
   (outside the grid counts as empty, so the base is surface too); its outward normal is the
   normalised sum of the directions to its empty face neighbours.
2. :func:`component_types`: the component CPPN's output at each surface voxel picks a type from
   five equal intervals of [-1, 1]: none, wheel, sensor, limb, castor.
3. :func:`place_components`: manufacturability. Each typed surface voxel is a candidate whose
   body is approximated by an envelope sphere of the type's radius (``grid.component_radius``,
   in voxels) resting on the mounting face along the normal. Candidates are visited from the
   lowest (smallest z, then C-order index) up; one is kept if its envelope overlaps no chassis
   voxel other than its mount and no already kept envelope, until ``grid.max_components`` are
   kept. So the kept components never collide and are the lowest that fit (decided: dropping
   both members of every colliding pair would empty whole patches of one type).

Overlap tests: a chassis voxel (a unit cube) counts as overlapping an envelope when its centre
is closer than ``r + 0.5`` to the envelope centre; two envelopes overlap when their centres are
closer than the sum of their radii.
"""

from __future__ import annotations

import itertools
import math

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from sqevo.config import CPPN_INPUTS, GridConfig
from sqevo.encoders.grid import FACE_DIRECTIONS, cppn_inputs
from sqevo.genome.cppn import CPPNGenome, query
from sqevo.types import Array

__all__ = [
    "TYPE_EDGES",
    "Placement",
    "surface_and_normals",
    "type_from_output",
    "component_types",
    "envelope_radius",
    "chassis_collisions",
    "place_components",
]

TYPE_EDGES = (-0.6, -0.2, 0.2, 0.6)
"""Interval edges of the component CPPN output: [-1,-0.6) none, [-0.6,-0.2) wheel,
[-0.2,0.2) sensor, [0.2,0.6) limb, [0.6,1] castor."""

_TOL = 1e-5  # touching is not overlapping


@flax.struct.dataclass
class Placement:
    """Components kept by manufacturability, lowest first; K = ``grid.max_components``."""

    comp_type: Array  # int8 [K]: 0 none, else WHEEL/SENSOR/LIMB/CASTOR
    comp_voxel: Array  # int32 [K, 3]: mount voxel index, -1 when none
    comp_normal: Array  # float32 [K, 3]: outward unit normal, 0 when none


def surface_and_normals(chassis: Array) -> tuple[Array, Array]:
    """Surface voxels and their outward normals.

    Args:
      chassis: bool [G, G, G].

    Returns:
      surface: bool [G, G, G]; normals: float32 [G, G, G, 3], unit length on the surface and 0
      elsewhere. Where the empty directions cancel (a one-voxel-thin wall), the first empty
      direction in the order +x, -x, +y, -y, +z, -z is used.
    """
    p = jnp.pad(chassis, 1)
    g = chassis.shape[0]
    faces = []
    for d in FACE_DIRECTIONS:
        sl = tuple(slice(1 + int(k), 1 + int(k) + g) for k in d)
        faces.append(~p[sl])
    empty = jnp.stack(faces, -1)  # [G, G, G, 6]
    surface = chassis & jnp.any(empty, -1)
    dirs = jnp.asarray(FACE_DIRECTIONS, jnp.float32)
    total = empty.astype(jnp.float32) @ dirs
    norm = jnp.linalg.norm(total, axis=-1, keepdims=True)
    fallback = dirs[jnp.argmax(empty, -1)]
    normal = jnp.where(norm > 1e-6, total / jnp.maximum(norm, 1e-6), fallback)
    return surface, jnp.where(surface[..., None], normal, 0.0)


def type_from_output(out: Array) -> Array:
    """int8: component code for CPPN outputs in [-1, 1] (docs/paper.md §3's five intervals)."""
    codes = jnp.searchsorted(jnp.asarray(TYPE_EDGES, jnp.float32), out, side="right")
    # searchsorted gives 0..4 for none..castor; component codes are 0, 2, 3, 4, 5.
    return jnp.where(codes == 0, 0, codes + 1).astype(jnp.int8)


def component_types(
    g: CPPNGenome, surface: Array, cfg: GridConfig, inputs: tuple[str, ...] = CPPN_INPUTS
) -> Array:
    """int8 [G, G, G]: the component CPPN's type at each surface voxel, 0 elsewhere
    (``inputs``: the CPPN inputs used, ``cppn.inputs``)."""
    out = query(g, cppn_inputs(cfg, inputs)).reshape(surface.shape)
    return jnp.where(surface, type_from_output(out), 0).astype(jnp.int8)


def envelope_radius(types: Array, cfg: GridConfig) -> Array:
    """float32, same shape as ``types``: envelope radius in voxels (0 where no component)."""
    radii = jnp.asarray((0.0, 0.0) + tuple(cfg.component_radius), jnp.float32)
    return radii[types.astype(jnp.int32)]


def _neighbour_offsets(cfg: GridConfig) -> np.ndarray:
    """Integer offsets o != 0 at which a chassis voxel can overlap an envelope of any radius."""
    r = max(cfg.component_radius)
    reach = 2 * r + 1  # |o - n (0.5 + r)| < r + 0.5 implies |o| < 2r + 1
    k = math.ceil(reach)
    offsets = [
        o
        for o in itertools.product(range(-k, k + 1), repeat=3)
        if any(o) and np.linalg.norm(o) < reach
    ]
    return np.asarray(offsets, np.int32)


def chassis_collisions(chassis: Array, types: Array, normals: Array, cfg: GridConfig) -> Array:
    """bool [G, G, G]: candidates whose envelope overlaps a chassis voxel other than their mount."""
    g = chassis.shape[0]
    # |o - n (r + 1/2)| < r + 1/2 with |n| = 1 expands to |o|^2 < (1 + 2r) (o . n): one dot
    # product per offset and voxel, no square roots.
    scale = 1.0 + 2.0 * envelope_radius(types, cfg)
    offsets = _neighbour_offsets(cfg)
    k = int(np.abs(offsets).max())
    p = jnp.pad(chassis, k)
    hit = jnp.zeros_like(chassis)
    for o in offsets:  # static unrolled loop: XLA fuses it into one elementwise kernel
        sl = tuple(slice(k + int(d), k + int(d) + g) for d in o)
        along = (
            normals[..., 0] * int(o[0]) + normals[..., 1] * int(o[1]) + normals[..., 2] * int(o[2])
        )
        hit = hit | (p[sl] & (scale * along > float(o @ o) + _TOL))
    return hit & (types > 0)


def place_components(chassis: Array, types: Array, normals: Array, cfg: GridConfig) -> Placement:
    """Manufacturability: keeps at most ``max_components`` non-colliding components, lowest first.

    Args:
      chassis: bool [G, G, G].
      types: int8 [G, G, G] from :func:`component_types` (0 off the surface).
      normals: float32 [G, G, G, 3] from :func:`surface_and_normals`.
      cfg: grid config.

    Returns:
      The kept components, in the order they were accepted (lowest first).
    """
    g = chassis.shape[0]
    k_max = cfg.max_components
    candidate = ((types > 0) & ~chassis_collisions(chassis, types, normals, cfg)).reshape(-1)
    # Height first, then C-order index: a strict total order, so ties are deterministic.
    iz = jnp.broadcast_to(jnp.arange(g), chassis.shape).reshape(-1)
    priority = iz * g**3 + jnp.arange(g**3)
    radius = envelope_radius(types, cfg).reshape(-1)
    idx = jnp.stack(jnp.unravel_index(jnp.arange(g**3), chassis.shape), -1).astype(jnp.float32)
    centre = idx + normals.reshape(-1, 3) * (0.5 + radius)[:, None]

    # Lowest-first greedy in k_max rounds: each round keeps the lowest remaining candidate and
    # removes every candidate whose envelope overlaps the kept one. This visits candidates in
    # the same order as a sequential scan would, with vector work instead of a long loop.
    def round_(remaining: Array, _: None) -> tuple[Array, tuple[Array, Array]]:
        best = jnp.argmin(jnp.where(remaining, priority, 2 * g**6))
        found = remaining[best]
        gap = jnp.sum((centre - centre[best]) ** 2, -1)
        limit = radius + radius[best] - _TOL
        overlaps = gap < jnp.where(limit > 0, limit, 0.0) ** 2
        remaining = remaining & ~(found & (overlaps | (jnp.arange(g**3) == best)))
        return remaining, (best, found)

    _, (kept, on) = jax.lax.scan(round_, candidate, None, length=k_max)
    voxel = jnp.stack(jnp.unravel_index(kept, chassis.shape), -1).astype(jnp.int32)
    return Placement(
        comp_type=jnp.where(on, types.reshape(-1)[kept], 0).astype(jnp.int8),
        comp_voxel=jnp.where(on[:, None], voxel, -1),
        comp_normal=jnp.where(on[:, None], normals.reshape(-1, 3)[kept], 0.0),
    )
