"""Superquadric chassis genome: families, bounds, tied quarters, flags never mutated."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from sqevo import config, genome
from sqevo.genome import superquadric as sq
from tests.helpers import index, random_genomes, trees_equal

CFG = config.SQConfig()


def _assert_tied(params: np.ndarray, sym_x: bool, sym_y: bool) -> None:
    q1, q2, q3, q4 = params
    if sym_x:
        np.testing.assert_array_equal(q1, q2)
        np.testing.assert_array_equal(q3, q4)
    if sym_y:
        np.testing.assert_array_equal(q1, q3)
        np.testing.assert_array_equal(q2, q4)


def test_initial_population_uses_the_nine_families_and_keeps_ties():
    # jitted: one program (an eager vmap compiles one per operation and shape, ~4x the time)
    draw = jax.jit(jax.vmap(lambda k: sq.random_sq(k, CFG)))
    pop = draw(jax.random.split(jax.random.key(0), 2000))
    params = np.asarray(pop.params)
    lo, hi = (np.asarray(b) for b in sq.param_bounds(CFG))
    assert np.all(params >= lo) and np.all(params <= hi)
    for p, sx, sy in zip(params, np.asarray(pop.sym_x), np.asarray(pop.sym_y), strict=True):
        _assert_tied(p, sx, sy)
    # u, v cluster around the three family values; all 9 (u, v) families occur
    uv = params[..., 6:].reshape(-1, 2)
    family = np.argmin(np.abs(uv[..., None] - np.asarray(CFG.init_uv)), axis=-1)
    assert np.max(np.abs(uv - np.asarray(CFG.init_uv)[family])) < 6 * CFG.init_uv_noise
    assert len({tuple(f) for f in family}) == 9
    np.testing.assert_allclose(params[..., 3:6].mean(), 1.0, atol=0.01)  # R = S = T ~ 1
    # both flags are fair coins
    assert 0.45 < float(pop.sym_x.mean()) < 0.55 and 0.45 < float(pop.sym_y.mean()) < 0.55


def test_mutation_keeps_flags_bounds_and_ties_over_a_long_chain():
    mutate = jax.jit(lambda k, g: sq.mutate_sq(k, g, CFG))
    for seed in range(8):
        g = sq.random_sq(jax.random.key(seed), CFG)
        start = g
        for k in jax.random.split(jax.random.key(100 + seed), 60):
            g = mutate(k, g)
            _assert_tied(np.asarray(g.params), bool(g.sym_x), bool(g.sym_y))
        assert bool(g.sym_x) == bool(start.sym_x) and bool(g.sym_y) == bool(start.sym_y)
        lo, hi = sq.param_bounds(CFG)
        assert bool(jnp.all((g.params >= lo) & (g.params <= hi)))
        assert not np.array_equal(g.params, start.params)


def test_mutation_rate_and_sigma():
    g = sq.random_sq(jax.random.key(0), CFG).replace(sym_x=jnp.bool_(False), sym_y=jnp.bool_(False))
    g = g.replace(params=jnp.full((4, 8), 1.0))  # well inside every bound: no clipping
    mutate = jax.jit(jax.vmap(lambda k, g: sq.mutate_sq(k, g, CFG), in_axes=(0, None)))
    kids = mutate(jax.random.split(jax.random.key(1), 4000), g)
    delta = np.asarray(kids.params) - 1.0
    changed = delta != 0
    assert abs(changed.mean() - CFG.mutation_rate) < 0.01
    np.testing.assert_allclose(delta[..., :3][changed[..., :3]].std(), CFG.sigma_size, rtol=0.05)
    np.testing.assert_allclose(delta[..., 6:][changed[..., 6:]].std(), CFG.sigma_uv, rtol=0.05)


def test_tie_quarters_copies_from_the_source_quarter():
    params = jnp.arange(32.0).reshape(4, 8)
    for sx in (False, True):
        for sy in (False, True):
            g = sq.tie_quarters(
                sq.SQGenome(params=params, sym_x=jnp.bool_(sx), sym_y=jnp.bool_(sy))
            )
            _assert_tied(np.asarray(g.params), sx, sy)
            n_distinct = len({tuple(q) for q in np.asarray(g.params)})
            assert n_distinct == 4 // (2 if sx else 1) // (2 if sy else 1)


def test_robot_genome_batches_and_mutates_both_encodings():
    # the draw and the batched mutation at the size tests/encoders/test_chassis.py compiles
    mutate = jax.jit(jax.vmap(genome.mutate))
    keys = jax.random.split(jax.random.key(1), 128)
    for encoding in genome.ENCODINGS:
        pop = random_genomes(jax.random.key(0), 128, encoding=encoding)
        assert genome.encoding_of(pop) == encoding
        assert all(leaf.shape[0] == 128 for leaf in jax.tree.leaves(pop))
        child = mutate(keys, pop)
        assert jax.tree.structure(child) == jax.tree.structure(pop)
        assert trees_equal(child, mutate(keys, pop))
        for i in range(0, 128, 16):  # each genome changes, not only the batch
            assert not trees_equal(index(child, i), index(pop, i))
    same = random_genomes(jax.random.key(0), 128)
    assert trees_equal(same, random_genomes(jax.random.key(0), 128))
    assert not trees_equal(same, random_genomes(jax.random.key(1), 128))
