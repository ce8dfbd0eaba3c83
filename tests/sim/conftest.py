"""Hand-made robots and a shared short-run config for the simulator tests."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from sqevo import config, encoders

# One config for every simulator test, so each bucket compiles once per session.
SIM_CFG = config.load(["sim.duration=8", "sim.trajectory_every=0.5", "sim.backend=mjx"])
G = SIM_CFG.grid.size


def make_morphology(chassis: np.ndarray, comps: list[tuple[tuple[int, int, int], int, tuple]]):
    """A Morphology from a chassis mask and (voxel, type code, normal) components."""
    cfg = SIM_CFG.grid
    k = cfg.max_components
    voxels = chassis.astype(np.int8)
    comp_type = np.zeros(k, np.int8)
    comp_pos = np.zeros((k, 3), np.float32)
    comp_normal = np.zeros((k, 3), np.float32)
    comp_voxel = -np.ones((k, 3), np.int32)
    centres = np.asarray(encoders.metric_centres(cfg))
    for i, (v, code, n) in enumerate(comps):
        n = np.asarray(n, np.float32) / np.linalg.norm(n)
        voxels[v] = code
        comp_type[i] = code
        comp_normal[i] = n
        comp_voxel[i] = v
        comp_pos[i] = centres[v] + 0.5 * cfg.voxel_size * n
    desc = encoders.descriptors(jnp.asarray(chassis), jnp.asarray(comp_type), cfg)
    return encoders.Morphology(
        voxels=jnp.asarray(voxels),
        comp_type=jnp.asarray(comp_type),
        comp_pos=jnp.asarray(comp_pos),
        comp_normal=jnp.asarray(comp_normal),
        comp_voxel=jnp.asarray(comp_voxel),
        descriptors=desc,
    )


def block(x=(3, 8), y=(4, 7), z=(0, 2)) -> np.ndarray:
    c = np.zeros((G, G, G), bool)
    c[x[0] : x[1], y[0] : y[1], z[0] : z[1]] = True
    return c


def two_wheeler():
    """Wheels on the -y and +y sides of the bottom layer, castors under the front and back."""
    return make_morphology(
        block(),
        [
            ((3, 5, 0), encoders.CASTOR, (0, 0, -1)),
            ((5, 4, 0), encoders.WHEEL, (0, -1, 0)),
            ((5, 6, 0), encoders.WHEEL, (0, 1, 0)),
            ((7, 5, 0), encoders.CASTOR, (0, 0, -1)),
        ],
    )


def brick():
    """A chassis with no components: nothing can move it."""
    return make_morphology(block(), [])


def stack(*morphs):
    import jax

    return jax.tree.map(lambda *a: jnp.stack(a), *morphs)


@pytest.fixture(scope="session")
def sim_cfg():
    return SIM_CFG
