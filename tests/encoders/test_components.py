"""Surface, normals, component typing and manufacturability against hand results and NumPy."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sqevo import config, encoders
from sqevo.encoders import components as comp
from sqevo.genome import cppn
from tests.helpers import index, random_genomes

GRID = config.GridConfig()
G = GRID.size
RADIUS = {2: 1.5, 3: 0.5, 4: 1.0, 5: 0.5}
assert tuple(RADIUS.values()) == GRID.component_radius


def _box_chassis() -> np.ndarray:
    c = np.zeros((G, G, G), bool)
    c[3:8, 3:8, 0:4] = True
    return c


def test_surface_and_normals_of_a_box():
    surface, normals = (
        np.asarray(a) for a in encoders.surface_and_normals(jnp.asarray(_box_chassis()))
    )
    interior = np.zeros((G, G, G), bool)
    interior[4:7, 4:7, 1:3] = True
    np.testing.assert_array_equal(surface, _box_chassis() & ~interior)
    np.testing.assert_allclose(normals[5, 5, 3], [0, 0, 1])  # top face
    np.testing.assert_allclose(normals[5, 5, 0], [0, 0, -1])  # base: the ground counts as empty
    np.testing.assert_allclose(normals[7, 5, 2], [1, 0, 0])  # +x side
    np.testing.assert_allclose(normals[5, 3, 1], [0, -1, 0])  # -y side
    np.testing.assert_allclose(normals[7, 7, 2], [2**-0.5, 2**-0.5, 0], atol=1e-6)  # vertical edge
    np.testing.assert_allclose(
        normals[3, 7, 3], [-(3**-0.5), 3**-0.5, 3**-0.5], atol=1e-6
    )  # corner
    assert np.all(normals[~surface] == 0)
    np.testing.assert_allclose(np.linalg.norm(normals[surface], axis=-1), 1.0, atol=1e-6)


def test_thin_wall_normal_falls_back_to_the_first_empty_direction():
    c = np.zeros((G, G, G), bool)
    c[5, 2:9, 0:5] = True  # one voxel thick in x
    _, normals = encoders.surface_and_normals(jnp.asarray(c))
    np.testing.assert_allclose(np.asarray(normals)[5, 5, 2], [1, 0, 0])


@pytest.mark.parametrize(
    "value, code",
    [
        (-1.0, 0),
        (-0.61, 0),
        (-0.6, 2),
        (-0.21, 2),
        (-0.2, 3),
        (0.0, 3),
        (0.19, 3),
        (0.2, 4),
        (0.59, 4),
        (0.6, 5),
        (1.0, 5),
    ],
)
def test_type_intervals_at_their_edges(value, code):
    assert int(encoders.type_from_output(jnp.float32(value))) == code


@pytest.mark.parametrize("value, code", [(-0.9, 0), (-0.4, 2), (0.05, 3), (0.4, 4), (0.8, 5)])
def test_constant_component_cppn_outputs_land_in_their_interval(value, code):
    surface = jnp.asarray(_box_chassis())
    surface, _ = encoders.surface_and_normals(surface)
    types = np.asarray(encoders.component_types(cppn.constant_cppn(value), surface, GRID))
    assert np.all(types[np.asarray(surface)] == code)
    assert np.all(types[~np.asarray(surface)] == 0)


def reference_placement(chassis, types, normals, k_max=8):
    """Brute force in float64: explicit envelope centres and distances to every chassis voxel."""
    cands = []
    for v in map(tuple, np.argwhere(types > 0)):
        r = RADIUS[int(types[v])]
        centre = np.asarray(v, float) + normals[v].astype(float) * (0.5 + r)
        cands.append((v[2] * G**3 + np.ravel_multi_index(v, chassis.shape), v, r, centre))
    cands.sort(key=lambda c: c[0])
    solid = np.argwhere(chassis).astype(float)
    kept = []
    for _, v, r, centre in cands:
        others = solid[np.any(solid != np.asarray(v, float), axis=1)]
        if np.any(np.linalg.norm(others - centre, axis=1) < r + 0.5 - 1e-5):
            continue  # collides with the chassis
        if any(np.linalg.norm(centre - c2) < r + r2 - 1e-5 for _, _, r2, c2 in kept):
            continue  # collides with a kept component
        kept.append((None, v, r, centre))
        if len(kept) == k_max:
            break
    return [v for _, v, _, _ in kept]


def test_manufacturability_matches_brute_force_greedy_on_random_robots(decode_batch):
    # jitted once each: run eagerly, op by op, these two took most of the test's time
    surface_and_normals = jax.jit(encoders.surface_and_normals)
    component_types = jax.jit(lambda g, s: encoders.component_types(g, s, GRID))
    for encoding in ("sq_cppn", "dual_cppn"):
        pop = random_genomes(jax.random.key(7), 128, encoding=encoding)
        morph = decode_batch(pop)
        chassis = np.asarray(encoders.chassis_of(morph))
        n_kept = []
        for i in range(0, 128, 4):
            c = chassis[i]
            surface, normals = surface_and_normals(jnp.asarray(c))
            types = np.asarray(component_types(index(pop.components, i), surface))
            expected = reference_placement(c, types, np.asarray(normals))
            got = [tuple(v) for v in np.asarray(morph.comp_voxel[i]) if v[0] >= 0]
            assert got == expected, (encoding, i)
            assert [int(t) for t in np.asarray(morph.comp_type[i]) if t] == [
                int(types[v]) for v in expected
            ]
            n_kept.append(len(got))
        assert max(n_kept) == 8 and min(n_kept) < 8  # both the cap and the collisions bite


def test_kept_components_do_not_collide_and_are_the_lowest(decode_batch):
    pop = random_genomes(jax.random.key(8), 128, encoding="sq_cppn")
    morph = decode_batch(pop)
    for i in range(128):
        on = np.asarray(morph.comp_type[i]) > 0
        vox = np.asarray(morph.comp_voxel[i])[on]
        normals = np.asarray(morph.comp_normal[i])[on]
        radii = np.array([RADIUS[int(t)] for t in np.asarray(morph.comp_type[i])[on]])
        centres = vox + normals * (0.5 + radii)[:, None]
        assert on.sum() <= 8 and np.all(on[: on.sum()])  # kept slots first
        for a in range(len(vox)):
            for b in range(a + 1, len(vox)):
                assert np.linalg.norm(centres[a] - centres[b]) >= radii[a] + radii[b] - 1e-5
        assert np.all(np.diff(vox[:, 2]) >= 0)  # lowest first
        # the voxel grid marks exactly the kept mounts with their codes
        marks = np.asarray(morph.voxels[i])
        assert np.sum(marks >= 2) == on.sum()
        for v, t in zip(vox, np.asarray(morph.comp_type[i])[on], strict=True):
            assert marks[tuple(v)] == t


def test_positions_are_on_the_chassis_surface_in_metres(decode_batch):
    morph = decode_batch(random_genomes(jax.random.key(9), 128, encoding="sq_cppn"))
    on = np.asarray(morph.comp_type) > 0
    vox = np.asarray(morph.comp_voxel)[on]
    centre = (vox + 0.5 - np.array([G / 2, G / 2, 0])) * GRID.voxel_size
    expected = centre + 0.5 * GRID.voxel_size * np.asarray(morph.comp_normal)[on]
    np.testing.assert_allclose(np.asarray(morph.comp_pos)[on], expected, atol=1e-6)
    assert np.all(np.asarray(morph.comp_pos)[~on] == 0)
    assert np.all(np.abs(np.asarray(morph.comp_pos)[on][:, :2]) <= G / 2 * GRID.voxel_size)


def test_a_concave_corner_blocks_a_wheel_but_not_a_sensor():
    # An L-shaped chassis: the floor voxel next to the wall has the wall right above its
    # neighbour; a big wheel envelope on its top face would overlap the wall, a sensor does not.
    c = np.zeros((G, G, G), bool)
    c[4:7, 4:7, 0:2] = True  # head
    c[4:7, 7, 0:5] = True  # a wall at y = 7
    surface, normals = encoders.surface_and_normals(jnp.asarray(c))
    types = np.zeros((G, G, G), np.int8)
    v = (5, 6, 1)  # top of the head, next to the wall
    assert bool(surface[v])
    for code, blocked in ((2, True), (3, False)):
        types[v] = code
        hit = np.asarray(comp.chassis_collisions(jnp.asarray(c), jnp.asarray(types), normals, GRID))
        assert bool(hit[v]) is blocked


def test_descriptors_by_hand():
    chassis = np.zeros((G, G, G), bool)
    chassis[2:9, 4:7, 0:3] = True  # x extent 7, y extent 3, z extent 3
    chassis[5, 5, 3:6] = True  # z extent 6
    comp_type = jnp.asarray([2, 2, 4, 3, 5, 4, 0, 0], jnp.int8)
    d = np.asarray(encoders.descriptors(jnp.asarray(chassis), comp_type, GRID))
    np.testing.assert_allclose(d, [2, 4, 1, 6 / 11, 7 / 11, 3 / 11], atol=1e-6)
