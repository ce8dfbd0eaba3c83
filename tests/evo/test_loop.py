"""The evolution loop with a synthetic evaluator (fitness = share of the grid filled by chassis)."""

from __future__ import annotations

import math

import jax
import numpy as np
import pytest

from sqevo import config, encoders, genome
from sqevo.evo import Evolution, SyntheticEvaluator, chassis_fill, loop
from sqevo.evo.loop import decode_rows
from sqevo.genome import DesignSpace
from tests.evo.common import Recording, Unstable, small
from tests.helpers import trees_equal


def run(cfg, evaluator=None):
    rec = Recording(evaluator or SyntheticEvaluator(cfg))
    updates, pop_best, queue_len = [], [], []

    def on_update(u, s):
        updates.append(u)
        pop_best.append(float(np.max(np.asarray(s.container.fitness))))
        queue_len.append((s.created, len(s.queue_ids)))

    evo = Evolution(cfg, rec)
    state = evo.run(on_update)
    return state, updates, pop_best, queue_len, rec


@pytest.fixture(scope="module")
def me_run():
    return run(small("me2hk_s"))


@pytest.fixture(scope="module")
def ame_run():
    return run(small("mehk_s"))


def test_budget_is_spent_exactly_and_each_design_evaluated_once(me_run):
    state, updates, _, _, rec = me_run
    cfg = small("me2hk_s")
    assert state.evaluated == state.created == cfg.budget
    assert len(state.queue_ids) == 0 and len(state.inflight) == 0
    assert sum(u.batch for u in updates) == cfg.budget
    keys = np.concatenate([j["keys"] for j in rec.jobs])
    assert len(np.unique(keys, axis=0)) == cfg.budget  # one distinct key per design, no repeats


def test_queue_stays_full_until_the_budget_is_created(me_run):
    _, _, _, queue_len, _ = me_run
    cfg = small("me2hk_s")
    for created, length in queue_len:
        if created < cfg.budget:
            assert length == cfg.evo.queue_size


def test_each_job_is_one_bucket_of_equal_component_count(me_run):
    _, updates, _, _, rec = me_run
    for job in rec.jobs:
        assert len(set(job["components"].tolist())) == 1
    assert len({u.components for u in updates}) > 1  # and buckets of several counts occurred


def test_padded_buckets_let_one_job_mix_component_counts():
    # sim.component_buckets = [max]: every design is simulated with max slots, so a job takes
    # every waiting design (up to the largest batch) whatever its count: fewer, larger jobs
    k = small().grid.max_components
    cfg = small("me2hk_s", f"sim.component_buckets=[{k}]", "budget=48")
    state, updates, _, _, rec = run(cfg)
    assert state.evaluated == 48
    assert {u.components for u in updates} == {k}
    assert any(len(set(job["components"].tolist())) > 1 for job in rec.jobs)
    # the first job is the whole initial queue (the default bucketing split it by count)
    assert len(rec.jobs[0]["components"]) == cfg.evo.queue_size


def test_next_job_is_dispatched_before_waiting_for_the_current_one(me_run):
    _, _, _, _, rec = me_run
    ev = rec.events
    for j in range(len(rec.jobs) - 1):
        assert ev.index(("submit", j + 1)) < ev.index(("result", j))


def test_without_overlap_jobs_run_one_after_another():
    _, _, _, _, rec = run(small("me2hk_s", "evo.overlap=false", "budget=48"))
    ev = rec.events
    for j in range(len(rec.jobs) - 1):
        assert ev.index(("result", j)) < ev.index(("submit", j + 1))


def test_map_elites_fills_more_cells_than_ame_at_the_same_budget(me_run, ame_run):
    me_cov = me_run[1][-1].coverage
    ame_cov = ame_run[1][-1].coverage
    assert me_cov > 1.2 * ame_cov, (me_cov, ame_cov)
    # and AME, which only climbs fitness, reaches a fitter best design
    assert ame_run[1][-1].max_fitness >= me_run[1][-1].max_fitness


def test_ame_best_fitness_never_decreases_and_improves(ame_run):
    _, updates, pop_best, _, _ = ame_run
    assert np.all(np.diff(pop_best) >= 0)
    assert pop_best[-1] > pop_best[0]
    # the projection grid holds every evaluated design's niche, so its metrics exist for AME
    assert updates[-1].coverage > 16 and updates[-1].max_fitness == pytest.approx(pop_best[-1])


def test_population_is_the_fittest_designs_evaluated(ame_run):
    state, _, _, _, _ = ame_run
    pop = jax.device_get(state.container)
    assert bool(np.all(pop.filled))
    # the population's genomes decode to designs whose synthetic fitness equals what it stored
    morphs = decode_rows(small("mehk_s"), pop.genomes)
    np.testing.assert_allclose(np.asarray(chassis_fill(morphs)), pop.fitness, rtol=1e-6)
    # nothing in the grid (every evaluated design's niche) is fitter than the population's best
    grid = jax.device_get(state.grid)
    assert np.max(grid.fitness) == pytest.approx(float(pop.fitness[0]))


def test_archive_elites_decode_to_their_cell_and_fitness(me_run):
    state, _, _, _, _ = me_run
    grid = jax.device_get(state.grid)
    cells = np.flatnonzero(grid.filled)
    genomes = grid.genomes_at(cells)
    # the loop's own decode program (chunks of the queue), which the run compiled: a decode of
    # this one-off row count would be a program of its own (≈ 7 s of compiling)
    morphs = decode_rows(small(), genomes)
    np.testing.assert_allclose(np.asarray(chassis_fill(morphs)), grid.fitness[cells], rtol=1e-6)
    from sqevo.evo import cell_index

    np.testing.assert_array_equal(np.asarray(cell_index(morphs.descriptors, small().evo)), cells)


def test_a_runs_grid_stores_one_genome_row_per_design_it_can_evaluate(me_run):
    state, _, _, _, _ = me_run
    cfg = small()
    cells = math.prod(cfg.evo.archive_bins)
    assert state.grid.cells == cells and state.grid.capacity == cfg.budget < cells
    assert state.lineage.capacity == cfg.budget
    assert loop.run_evo_config(config.replace(cfg, {"budget": 5000})).archive_capacity == cells
    fixed = config.replace(cfg, {"evo.archive_capacity": 64})
    assert loop.run_evo_config(fixed).archive_capacity == 64


def test_same_seed_same_archive_other_seed_another(me_run):
    again = run(small("me2hk_s"))[0]
    assert trees_equal(me_run[0].grid, again.grid)
    other = run(small("me2hk_s", "seed=1"))[0]
    assert not np.array_equal(np.asarray(other.grid.filled), np.asarray(me_run[0].grid.filled))


def test_map_elites_and_ame_runs_of_one_design_space_share_the_mutation_program(me_run, ame_run):
    # the two containers select with programs of their own, and hand the one mutation program
    # parents of the same structure: one compile of it serves both algorithms
    ops = loop._ops(small("me2hk_s"))
    assert ops is loop._ops(small("mehk_s"))
    assert ops["select_parents"]._cache_size() >= 2  # the grid's and the population's
    assert ops["mutate_parents"]._cache_size() == 1


def test_decode_rows_of_no_genomes_is_a_morphology_of_no_rows():
    cfg = small("me2hk_s")
    none = loop._empty_rows(genome.example(DesignSpace.of(cfg)))
    morphs = loop.decode_rows(cfg, none)
    assert morphs.descriptors.shape == (0, len(encoders.DESCRIPTORS))


def test_decode_rows_over_several_chunks_decodes_each_row_as_alone():
    # 40 genomes: two full chunks of evo.queue_size (16) and a padded third; each row must come
    # out as it does decoded alone (row 0 of a chunk padded with copies of it), whatever chunk
    # and position it had
    from sqevo.evo import loop

    cfg = small("me2hk_s")
    draw = loop._ops(cfg)["random_designs"]  # one queue of genomes, the loop's own program
    genomes = jax.tree.map(
        lambda *a: np.concatenate(a)[:40],
        *(jax.device_get(draw(jax.random.key(i))) for i in (1, 2, 3)),
    )
    morphs = loop.decode_rows(cfg, genomes)
    assert morphs.descriptors.shape == (40, len(encoders.DESCRIPTORS))
    for i in (0, 15, 16, 31, 32, 39):
        alone = loop.decode_rows(cfg, jax.tree.map(lambda a, i=i: a[i : i + 1], genomes))
        for a, b in zip(jax.tree.leaves(morphs), jax.tree.leaves(alone), strict=True):
            np.testing.assert_array_equal(a[i], b[0])
    # and the rows differ: the check is not comparing copies of one design
    assert len({morphs.descriptors[i].tobytes() for i in range(40)}) > 30


def test_unstable_designs_are_counted_and_kept_out(tmp_path):
    cfg = small("me2hk_s", "budget=64")
    state, updates, _, _, _ = run(cfg, Unstable(cfg, threshold=0.2))
    assert state.unstable > 0 and state.unstable == sum(u.unstable for u in updates)
    grid = jax.device_get(state.grid)
    assert np.all(grid.fitness[grid.filled] > 0) and np.all(grid.fitness[grid.filled] <= 0.2)
    assert state.evaluated == 64


def test_runs_differing_in_seed_budget_arena_and_loop_settings_share_the_loop_programs():
    from sqevo.evo import loop

    a = small("me2hk_s")
    b = small(
        "me2hk_s",
        "seed=9",
        "budget=100",
        "env=cracks",
        "evo.checkpoint_every=7",
        "evo.overlap=false",
        "sim.dt=0.005",
        "control.eps_c=0.3",
    )
    assert loop._ops(a)["offspring"] is loop._ops(b)["offspring"]
    assert encoders.batch_decoder(a) is encoders.batch_decoder(b)
    # the containers have one pytree structure, so the jitted insert and select are reused
    sa, sb = loop.init_state(a), loop.init_state(b)
    assert jax.tree.structure(sa.grid) == jax.tree.structure(sb.grid)
    # which can fail: another design space is another program
    c = small("me2hk_s", "grid.max_components=4")
    assert loop._ops(c)["offspring"] is not loop._ops(a)["offspring"]
