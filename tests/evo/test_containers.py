"""Grid archive and AME population: bins, insertion semantics, selection pressure."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sqevo.config import EvoConfig
from sqevo.evo import GridArchive, Population, cell_coords, cell_index

EVO = EvoConfig()
# a genome-like pytree: the containers store any pytree, so tests use a tag and a vector
EXAMPLE = {"tag": jnp.int32(0), "vec": jnp.zeros(3, jnp.float32)}


def genomes(tags):
    tags = jnp.asarray(tags, jnp.int32)
    return {"tag": tags, "vec": jnp.stack([tags, tags, tags], 1).astype(jnp.float32)}


def desc(wheels=0, joints=0, sensors=0, height=0.5, depth=0.75, width=0.75):
    return [wheels, joints, sensors, height, depth, width]


insert_grid = jax.jit(GridArchive.insert)


def tag(g, cell):
    return int(g.genomes_at([cell])["tag"][0])


insert_pop = jax.jit(Population.insert)


def test_grid_has_the_spec_cells():
    assert GridArchive.init(EXAMPLE, EVO).cells == 165_888 == 8 * 6 * 8 * 12 * 6 * 6


@pytest.mark.parametrize(
    "column, value, expected_bin",
    [
        (0, 0, 0),
        (0, 1, 1),
        (0, 7, 7),
        (0, 8, 7),  # the range's upper end falls in the last bin
        (0, 9, 7),  # above the range: end bin
        (0, -1, 0),  # below the range: end bin
        (1, 1, 0),  # joints: 6 bins of width 2 over [0, 12]
        (1, 2, 1),
        (1, 11.99, 5),
        (1, 12, 5),
        (1, 16, 5),  # 8 limbs = 16 joints, beyond the range
        (3, 0.0, 0),  # height: 12 bins over [0, 1]
        (3, 0.5, 6),
        (3, 1 / 12, 1),
        (3, 1.0, 11),
        (4, 0.5, 0),  # depth: 6 bins over [0.5, 1]
        (4, 0.2, 0),  # below the range
        (4, 0.75, 3),
        (4, 1.0, 5),
        (5, 0.5 + 1 / 12 - 1e-6, 0),
        (5, 0.5 + 1 / 12 + 1e-6, 1),
    ],
)
def test_bin_edges_and_out_of_range_values(column, value, expected_bin):
    d = np.asarray(desc(), np.float32)
    d[column] = value
    assert int(cell_coords(jnp.asarray(d), EVO)[column]) == expected_bin


def test_cell_index_is_c_order_over_the_bins():
    rng = np.random.default_rng(0)
    d = np.stack(
        [
            rng.integers(0, 9, 500),
            rng.integers(0, 13, 500),
            rng.integers(0, 9, 500),
            rng.uniform(0, 1, 500),
            rng.uniform(0.5, 1, 500),
            rng.uniform(0.5, 1, 500),
        ],
        1,
    ).astype(np.float32)
    coords = np.asarray(cell_coords(jnp.asarray(d), EVO))
    expected = np.ravel_multi_index(tuple(coords.T), EVO.archive_bins)
    np.testing.assert_array_equal(np.asarray(cell_index(jnp.asarray(d), EVO)), expected)


def test_grid_insert_empty_better_worse_and_equal():
    g = GridArchive.init(EXAMPLE, EVO)
    cell = int(cell_index(jnp.asarray(desc(wheels=2)), EVO))
    g, added = insert_grid(g, genomes([1]), jnp.asarray([desc(wheels=2)]), jnp.asarray([0.5]), None)
    assert added.tolist() == [True] and int(g.count) == 1 and tag(g, cell) == 1
    g, added = insert_grid(g, genomes([2]), jnp.asarray([desc(wheels=2)]), jnp.asarray([0.4]), None)
    assert added.tolist() == [False] and tag(g, cell) == 1  # worse: rejected
    g, added = insert_grid(g, genomes([3]), jnp.asarray([desc(wheels=2)]), jnp.asarray([0.5]), None)
    assert added.tolist() == [False] and tag(g, cell) == 1  # equal: incumbent stays
    g, added = insert_grid(g, genomes([4]), jnp.asarray([desc(wheels=2)]), jnp.asarray([0.6]), None)
    assert added.tolist() == [True] and tag(g, cell) == 4  # better: replaces
    assert float(g.fitness[cell]) == pytest.approx(0.6)
    np.testing.assert_allclose(g.descriptors[cell], desc(wheels=2))
    np.testing.assert_array_equal(g.genomes_at([cell])["vec"][0], [4, 4, 4])
    assert int(g.count) == 1 and float(g.qd_score()) == pytest.approx(0.6)


def test_grid_insert_resolves_several_candidates_for_one_cell_in_one_batch():
    g = GridArchive.init(EXAMPLE, EVO)
    d = jnp.asarray([desc(sensors=3)] * 5 + [desc(sensors=4)])
    fit = jnp.asarray([0.2, 0.7, 0.1, 0.7, 0.3, 0.05])
    valid = jnp.asarray([True, True, True, True, True, False])
    g, added = insert_grid(g, genomes([10, 11, 12, 13, 14, 15]), d, fit, valid)
    # the fittest wins; between the two 0.7s the earlier one; the invalid one never enters
    assert added.tolist() == [False, True, False, False, False, False]
    assert int(g.count) == 1
    assert tag(g, int(cell_index(d[0], EVO))) == 11


def _reference_sequential(cells, fitness, valid, n_cells):
    """Insert one candidate at a time: the textbook MAP-Elites rule with strict improvement."""
    best = np.full(n_cells, -np.inf)
    owner = np.full(n_cells, -1)
    for i, (c, f, v) in enumerate(zip(cells, fitness, valid, strict=True)):
        if v and f > best[c]:
            best[c], owner[c] = f, i
    return best, owner


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_batched_insertion_equals_one_at_a_time(seed):
    rng = np.random.default_rng(seed)
    n = 64
    d = np.tile(np.asarray(desc(), np.float32), (n, 1))
    d[:, 0] = rng.integers(0, 3, n)  # few cells: many collisions
    d[:, 2] = rng.integers(0, 2, n)
    fit = rng.integers(0, 4, n).astype(np.float32) / 4  # coarse values: many ties
    valid = rng.random(n) < 0.8
    g = GridArchive.init(EXAMPLE, EVO)
    # two batches: the second meets incumbents from the first
    g, _ = insert_grid(g, genomes(np.arange(32)), jnp.asarray(d[:32]), fit[:32], valid[:32])
    g, _ = insert_grid(g, genomes(np.arange(32, n)), jnp.asarray(d[32:]), fit[32:], valid[32:])
    cells = np.asarray(cell_index(jnp.asarray(d), EVO))
    best, owner = _reference_sequential(cells, fit, valid, g.cells)
    filled = owner >= 0
    np.testing.assert_array_equal(np.asarray(g.filled), filled)
    np.testing.assert_array_equal(g.genomes_at(np.flatnonzero(filled))["tag"], owner[filled])
    np.testing.assert_array_equal(np.asarray(g.fitness)[filled], best[filled])


def test_grid_select_is_uniform_over_filled_cells():
    g = GridArchive.init(EXAMPLE, EVO)
    d = jnp.asarray([desc(wheels=w) for w in range(4)])
    g, _ = insert_grid(g, genomes([0, 1, 2, 3]), d, jnp.asarray([0.9, 0.1, 0.5, 0.01]), None)
    tags = np.asarray(jax.jit(g.select, static_argnums=1)(jax.random.key(0), 8000)["tag"])
    counts = np.bincount(tags, minlength=5)
    assert counts[4] == 0
    # uniform: each of the 4 cells ~2000 (binomial sd ~39); fitness does not matter
    assert np.all(np.abs(counts[:4] - 2000) < 200), counts


def _reference_batches(batches, n_cells, capacity):
    """The grid's rule in NumPy, one batch at a time: each cell's winner is its fittest valid
    candidate (the earliest on a tie); the winners, in batch order, replace a strictly less fit
    elite or, while the store has rows left, fill an empty cell."""
    best, owner, used = np.full(n_cells, -np.inf), np.full(n_cells, -1), 0
    for cells, fit, valid, tags in batches:
        winners: dict[int, int] = {}
        for i, (c, f, v) in enumerate(zip(cells, fit, valid, strict=True)):
            if v and (c not in winners or f > fit[winners[c]]):
                winners[c] = i
        for i in sorted(winners.values()):
            c = cells[i]
            if owner[c] >= 0 and fit[i] > best[c]:
                best[c], owner[c] = fit[i], tags[i]
            elif owner[c] < 0 and used < capacity:
                best[c], owner[c], used = fit[i], tags[i], used + 1
    return best, owner


def _random_batch(rng, n=16):
    d = np.tile(np.asarray(desc(), np.float32), (n, 1))
    d[:, 0] = rng.integers(0, 4, n)  # 12 cells: collisions within and across batches
    d[:, 2] = rng.integers(0, 3, n)
    return d, rng.integers(0, 4, n).astype(np.float32) / 4, rng.random(n) < 0.8


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from([3, 7]))
def test_a_small_store_fills_cells_in_batch_order_then_only_replaces(seed, capacity):
    rng = np.random.default_rng(seed)
    g = GridArchive.init(EXAMPLE, EVO, capacity=capacity)
    assert g.capacity == capacity and g.cells == 165_888
    batches = []
    for b in range(3):
        d, fit, valid = _random_batch(rng)
        tags = 16 * b + np.arange(16)
        g, added = insert_grid(g, genomes(tags), jnp.asarray(d), fit, valid)
        cells = np.asarray(cell_index(jnp.asarray(d), EVO))
        before = _reference_batches(batches, g.cells, capacity)[1]
        batches.append((cells, fit, valid, tags))
        after = _reference_batches(batches, g.cells, capacity)[1]
        # a candidate entered exactly when it became its cell's elite
        np.testing.assert_array_equal(np.asarray(added), np.isin(tags, after[after != before]))
    best, owner = _reference_batches(batches, g.cells, capacity)
    filled = owner >= 0
    assert int(g.count) == filled.sum() <= capacity
    np.testing.assert_array_equal(np.asarray(g.filled), filled)
    np.testing.assert_array_equal(g.genomes_at(np.flatnonzero(filled))["tag"], owner[filled])
    np.testing.assert_array_equal(np.asarray(g.fitness)[filled], best[filled])


def test_the_store_size_changes_no_result_while_it_has_room():
    # one row per cell (a grid outside a run) against the 40 rows a 40-design run keeps
    rng = np.random.default_rng(3)
    dense, small = GridArchive.init(EXAMPLE, EVO), GridArchive.init(EXAMPLE, EVO, capacity=40)
    assert dense.capacity == dense.cells
    for b in range(2):
        d, fit, valid = _random_batch(rng)
        batch = (genomes(16 * b + np.arange(16)), jnp.asarray(d), fit, valid)
        dense, added_dense = insert_grid(dense, *batch)
        small, added_small = insert_grid(small, *batch)
        np.testing.assert_array_equal(np.asarray(added_dense), np.asarray(added_small))
    a, b = dense.to_arrays(), small.to_arrays()
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    select = jax.jit(GridArchive.select, static_argnums=2)
    key = jax.random.key(5)
    np.testing.assert_array_equal(select(dense, key, 64)["tag"], select(small, key, 64)["tag"])
    # restored from its arrays (rows in cell order, not insertion order) it answers the same
    restored = GridArchive.init(EXAMPLE, EVO, capacity=40).from_arrays(jax.tree.map(np.asarray, b))
    np.testing.assert_array_equal(select(restored, key, 64)["tag"], select(small, key, 64)["tag"])
    d, fit, valid = _random_batch(rng)
    batch = (genomes(100 + np.arange(16)), jnp.asarray(d), fit, valid)
    c, e = insert_grid(restored, *batch)[0].to_arrays(), insert_grid(small, *batch)[0].to_arrays()
    for k in c:
        np.testing.assert_array_equal(c[k], e[k], err_msg=k)
    # cells, not masks or out-of-range indices
    with pytest.raises(TypeError, match="cell indices"):
        small.genomes_at(np.asarray(small.filled))
    with pytest.raises(ValueError, match="out of range"):
        small.genomes_at([-1])
    # and a store too small for the saved cells is refused, naming both counts
    with pytest.raises(ValueError, match=f"{len(b['cells'])} filled cells do not fit a store of 2"):
        GridArchive.init(EXAMPLE, EVO, capacity=2).from_arrays(b)


def test_population_keeps_the_fittest_and_prefers_incumbents_on_ties():
    cfg = EvoConfig(population_size=4)
    p = Population.init(EXAMPLE, cfg)
    d = jnp.zeros((3, 6))
    p, kept = insert_pop(p, genomes([1, 2, 3]), d, jnp.asarray([0.3, 0.1, 0.2]), None)
    assert kept.tolist() == [True, True, True] and int(p.count) == 3
    assert p.genomes["tag"][:3].tolist() == [1, 3, 2]  # sorted fittest first
    d = jnp.zeros((4, 6))
    p, kept = insert_pop(
        p,
        genomes([4, 5, 6, 7]),
        d,
        jnp.asarray([0.2, 0.05, 0.4, 0.2]),
        jnp.asarray([True, True, True, False]),
    )
    # pool: 0.3(1) 0.1(2) 0.2(3) | 0.2(4) 0.05(5) 0.4(6) [0.2(7) invalid]; keep 4 fittest,
    # the incumbent 3 before the newcomer 4 at 0.2
    assert p.genomes["tag"].tolist() == [6, 1, 3, 4]
    assert kept.tolist() == [True, False, True, False]
    np.testing.assert_allclose(p.fitness, [0.4, 0.3, 0.2, 0.2])


def test_tournament_pressure_matches_the_order_statistic():
    """With P entries of distinct fitness and tournaments of size t drawn with replacement, the
    winner's rank r (0 = worst) has P(r < k) = (k / P)^t; so the mean normalised rank is about
    t / (t + 1): 0.8 for t = 4, 0.5 for t = 1."""
    n_pop = 100
    for t, expected_mean in ((1, 0.5), (4, 0.8)):
        cfg = EvoConfig(population_size=n_pop, tournament_size=t)
        p = Population.init(EXAMPLE, cfg)
        fit = jnp.arange(n_pop, dtype=jnp.float32) / n_pop
        p, _ = insert_pop(p, genomes(np.arange(n_pop)), jnp.zeros((n_pop, 6)), fit, None)
        tags = np.asarray(jax.jit(p.select, static_argnums=1)(jax.random.key(1), 20000)["tag"])
        assert abs(tags.mean() / n_pop - expected_mean) < 0.01 + 0.5 / n_pop
        # the whole distribution: the largest CDF gap stays within a KS bound (alpha ~ 1e-3)
        k = np.arange(1, n_pop + 1)
        empirical = np.searchsorted(np.sort(tags), k, side="left") / len(tags)
        assert np.max(np.abs(empirical - (k / n_pop) ** t)) < 1.95 / math.sqrt(len(tags))


def test_population_selects_only_filled_entries():
    cfg = EvoConfig(population_size=10, tournament_size=4)
    p = Population.init(EXAMPLE, cfg)
    p, _ = insert_pop(p, genomes([7, 8]), jnp.zeros((2, 6)), jnp.asarray([0.5, 0.9]), None)
    tags = np.asarray(jax.jit(p.select, static_argnums=1)(jax.random.key(2), 1000)["tag"])
    assert set(tags.tolist()) <= {7, 8}
    assert (tags == 8).mean() > 0.9  # 1 - 0.5^4 ≈ 0.94 of tournaments contain the better one
