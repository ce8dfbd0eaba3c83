"""Chassis voxelisation and connectivity against analytic shapes and a NumPy flood fill."""

from __future__ import annotations

import collections

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sqevo import config, encoders, genome
from sqevo.genome import superquadric as sq
from tests.helpers import random_genomes

GRID = config.GridConfig()
G = GRID.size


def _sq(quarter_params, sym_x=False, sym_y=False) -> sq.SQGenome:
    params = jnp.tile(jnp.asarray(quarter_params, jnp.float32), (4, 1))
    return sq.SQGenome(params=params, sym_x=jnp.bool_(sym_x), sym_y=jnp.bool_(sym_y))


def reference_connected(mask: np.ndarray, head: np.ndarray) -> np.ndarray:
    """Breadth-first search over face neighbours from the head voxels."""
    out = np.zeros_like(mask)
    queue = collections.deque(map(tuple, np.argwhere(mask & head)))
    for v in queue:
        out[v] = True
    while queue:
        v = queue.popleft()
        for axis in range(3):
            for step in (-1, 1):
                w = list(v)
                w[axis] += step
                w = tuple(w)
                if all(0 <= c < mask.shape[0] for c in w) and mask[w] and not out[w]:
                    out[w] = True
                    queue.append(w)
    return out


@pytest.mark.parametrize("a, c", [(0.8, 0.4), (0.9, 0.6), (0.7, 0.3)])
def test_ellipsoid_quarters_match_the_analytic_half_ellipsoid_volume(a, c):
    # u = v = 1, R = S = T = 1: (x/A)^2 + (y/A)^2 + (z/C)^2 <= 1, a half ellipsoid above z = 0.
    # x, y in [-1, 1] span G voxels (1 unit = G/2 voxels); z in [0, 1] spans G voxels.
    vox = np.asarray(encoders.voxelise_superquadrics(_sq([a, a, c, 1, 1, 1, 1, 1]), GRID))
    semi_xy, semi_z = a * G / 2, c * G
    volume = 2.0 / 3.0 * np.pi * semi_xy**2 * semi_z
    # a voxel-sized tolerance (half a voxel layer over the curved surface is larger still)
    assert abs(vox.sum() - volume) < 0.08 * volume, (vox.sum(), volume)
    # the extents: voxel centres sit at integer offsets from the centre column in x and y,
    # and at k + 1/2 in z
    assert vox.any(axis=(1, 2)).sum() == 2 * np.floor(semi_xy) + 1
    assert vox.any(axis=(0, 1)).sum() == np.floor(semi_z - 0.5) + 1


def test_box_like_exponents_fill_the_box():
    # u = v = 0.1 (exponents 20): the region is the box |x| < A, |y| < B, z < C up to the corners,
    # and with A = B = 0.85, C = 0.55 every voxel centre inside the box is well inside.
    vox = np.asarray(
        encoders.voxelise_superquadrics(_sq([0.85, 0.85, 0.55, 1, 1, 1, 0.1, 0.1]), GRID)
    )
    expected = np.zeros((G, G, G), bool)
    expected[1:10, 1:10, 0:6] = True
    np.testing.assert_array_equal(vox, expected)


def test_negative_coefficients_stay_finite():
    field = encoders.superquadric_field(_sq([0.6, 0.6, 0.5, -1.5, 1.0, -0.5, 0.1, 3.0]), GRID)
    assert bool(jnp.all(jnp.isfinite(field)))


def test_symmetry_flags_give_mirror_symmetric_chassis(decode_batch):
    pop = random_genomes(jax.random.key(3), 128, encoding="sq_cppn")
    morph = decode_batch(pop)
    chassis = np.asarray(encoders.chassis_of(morph))
    sym_x, sym_y = np.asarray(pop.chassis.sym_x), np.asarray(pop.chassis.sym_y)
    assert sym_x.any() and sym_y.any() and (~sym_x & ~sym_y).any()
    for c, sx, sy in zip(chassis, sym_x, sym_y, strict=True):
        if sx:  # Q1 = Q2, Q3 = Q4: mirror about y = 0
            np.testing.assert_array_equal(c, c[:, ::-1, :])
        if sy:  # Q1 = Q3, Q2 = Q4: mirror about x = 0
            np.testing.assert_array_equal(c, c[::-1, :, :])
    # without flags, random quarters are almost never symmetric
    free = [c for c, sx, sy in zip(chassis, sym_x, sym_y, strict=True) if not (sx or sy)]
    assert np.mean([np.array_equal(c, c[::-1]) for c in free]) < 0.5


def test_connectivity_drops_floating_pieces_and_keeps_the_rest():
    head = np.asarray(encoders.head_mask(GRID))
    mask = head.copy()
    mask[5, 5, 2:6] = True  # a tower on the head: connected
    mask[0:2, 0:2, 0:2] = True  # a detached block in a corner: dropped
    mask[7, 7, 2] = True  # touches the head only along an edge (diagonal): dropped
    got = np.asarray(encoders.connected_to_head(jnp.asarray(mask), GRID))
    expected = head.copy()
    expected[5, 5, 2:6] = True
    np.testing.assert_array_equal(got, expected)
    np.testing.assert_array_equal(got, reference_connected(mask, head))


def test_connectivity_matches_breadth_first_search_on_random_masks():
    head = np.asarray(encoders.head_mask(GRID))
    masks = (np.random.default_rng(0).random((12, G, G, G)) < 0.45) | head  # host: no compile
    got = np.asarray(jax.jit(jax.vmap(lambda m: encoders.connected_to_head(m, GRID)))(masks))
    for g, m in zip(got, masks, strict=True):
        np.testing.assert_array_equal(g, reference_connected(m, head))


def test_superquadric_chassis_never_float_so_connectivity_is_a_no_op():
    pop = random_genomes(jax.random.key(1), 1024, encoding="sq_cppn")  # a size others draw
    raw = jax.jit(jax.vmap(lambda g: encoders.voxelise_superquadrics(g, GRID)))(pop.chassis)
    connected = jax.jit(jax.vmap(lambda m: encoders.connected_to_head(m, GRID)))(raw)
    np.testing.assert_array_equal(np.asarray(raw), np.asarray(connected))


@pytest.mark.parametrize("encoding", ["sq_cppn", "dual_cppn"])
def test_every_chassis_holds_the_head_and_no_floating_voxel(encoding, decode_batch):
    pop = random_genomes(jax.random.key(2), 128, encoding=encoding)
    mutate = jax.jit(jax.vmap(genome.mutate))
    keys = jax.random.split(jax.random.key(5), 128)
    for _ in range(3):  # mutated designs too
        pop = mutate(keys, pop)
        keys = jax.vmap(lambda k: jax.random.fold_in(k, 1))(keys)
    chassis = np.asarray(encoders.chassis_of(decode_batch(pop)))
    head = np.asarray(encoders.head_mask(GRID))
    for c in chassis:
        assert c[head].all()
        np.testing.assert_array_equal(reference_connected(c, head), c)


def test_a_chassis_cppn_without_the_xy_inputs_fills_whole_layers():
    # with only z and the bias as inputs, the CPPN's output depends on the layer alone, so each
    # layer above the head is all chassis or all empty (before the connectivity pass)
    cfg = config.load(["encoding=dual_cppn", "cppn.inputs=[z, bias]"])
    pop = random_genomes(jax.random.key(6), 32, encoding="dual_cppn", cfg=cfg)
    head = np.asarray(encoders.head_mask(cfg.grid))
    varied = 0
    for i in range(32):
        g = jax.tree.map(lambda a, i=i: a[i], pop.chassis)
        raw = np.asarray(encoders.voxelise_cppn(g, cfg.grid, cfg.cppn.inputs))
        for z in range(head.shape[2]):
            layer = raw[:, :, z][~head[:, :, z]]
            assert layer.all() or not layer.any()
        varied += len({bool(raw[0, 0, z]) for z in range(raw.shape[2])}) > 1
    assert varied > 0  # some CPPNs do change with z
