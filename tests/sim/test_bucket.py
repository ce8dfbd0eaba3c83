"""Buckets: random designs of every component count stack into one batched model (host only)."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from sqevo import encoders, genome
from sqevo.sim import bucket as bucket_mod
from tests.sim.conftest import SIM_CFG


@pytest.fixture(scope="module")
def pool():
    decode = jax.jit(jax.vmap(encoders.decode))
    sq = decode(genome.random(jax.random.key(0), 256, encoding="sq_cppn"))
    dual = decode(genome.random(jax.random.key(1), 256, encoding="dual_cppn"))
    return jax.tree.map(lambda a, b: np.concatenate([a, b]), sq, dual)


@pytest.mark.parametrize("env", ["flat", "cracks"])
def test_random_designs_of_each_component_count_share_one_structure(pool, env):
    specs = bucket_mod.specs_of(pool, SIM_CFG)
    counts = bucket_mod.bucket_sizes(pool.comp_type)
    treedefs = {}
    for k in range(SIM_CFG.grid.max_components + 1):
        idx = np.flatnonzero(counts == k)
        # both encodings in one bucket where the pool has them
        idx = np.concatenate([idx[idx < 256][:3], idx[idx >= 256][:3]])
        if len(idx) == 0:
            continue
        b = bucket_mod.build_bucket([specs[i] for i in idx], env, SIM_CFG)
        size = bucket_mod.padded_size(len(idx), SIM_CFG)
        assert b.n_real == len(idx) and b.in_select.shape == (size, 16)
        assert b.model.body_mass.shape[0] == size
        assert b.out_channel.shape == (size, 2 * k)
        if size > len(idx):  # the padded rows repeat the first robot, in every batched field
            batched = jax.tree.map(
                lambda x, a: x if a is not None else None,
                b.model,
                b.in_axes,
                is_leaf=lambda x: x is None,
            )
            for leaf in jax.tree.leaves(batched):
                for row in range(len(idx), size):
                    np.testing.assert_array_equal(np.asarray(leaf[row]), np.asarray(leaf[0]))
        # the height-field window of each geom: the skids' own radius, a wheel's for the rest
        names = [bucket_mod._name(b.model, a) for a in b.model.name_geomadr]
        window = dict(zip(names, b.model._impl.geom_rbound_hfield, strict=True))
        assert window["skid0"] == 0.5 * SIM_CFG.grid.voxel_size
        assert (
            k == 0
            or window["c0_tip"] == max(SIM_CFG.grid.component_radius) * SIM_CFG.grid.voxel_size
        )
        treedefs[k] = jax.tree.structure(b.in_axes)
    assert len(treedefs) >= 6


def test_padded_sizes():
    assert [bucket_mod.padded_size(n, SIM_CFG) for n in (1, 4, 5, 16, 17, 4096, 4097)] == [
        4,
        4,
        16,
        16,
        64,
        4096,
        8192,
    ]
