"""decode: the public API as the README shows it, batch behaviour, retracing, determinism."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from sqevo import config, encoders, genome
from tests.helpers import TRACE, index, jax_events, random_genomes, trees_close, trees_equal


@pytest.mark.parametrize("encoding", ["sq_cppn", "dual_cppn"])
def test_decode_runs_under_jit_and_vmap_for_1024_without_retracing(encoding):
    # traces counted with JAX's own monitoring: a counting wrapper around decode would be a
    # program of its own name, compiled for this test alone (~8 s an encoding on two cores),
    # where this one is, by name and content, encoders.batch_decoder's 1024-design decode,
    # which the fidelity set and other files use too
    def decode_batch(genomes):
        return jax.vmap(encoders.decode)(genomes)

    decode = jax.jit(decode_batch)  # a new jit object: its first call traces
    genomes = [random_genomes(jax.random.key(i), 1024, encoding=encoding) for i in (0, 1)]
    with jax_events(TRACE) as traces:
        first, second = (decode(g) for g in genomes)
    assert traces.count("decode_batch") == 1
    assert first.voxels.shape == (1024, 11, 11, 11) and first.voxels.dtype == np.int8
    assert first.comp_type.shape == (1024, 8) and first.comp_type.dtype == np.int8
    assert first.comp_pos.shape == (1024, 8, 3) and first.comp_normal.shape == (1024, 8, 3)
    assert first.descriptors.shape == (1024, 6) and first.descriptors.dtype == np.float32
    assert not trees_equal(first, second)
    d = np.asarray(first.descriptors)
    # descriptors are consistent with the rest of the morphology
    np.testing.assert_array_equal(d[:, 0], (np.asarray(first.comp_type) == encoders.WHEEL).sum(1))
    np.testing.assert_array_equal(
        d[:, 1], 2 * (np.asarray(first.comp_type) == encoders.LIMB).sum(1)
    )
    np.testing.assert_array_equal(d[:, 2], (np.asarray(first.comp_type) == encoders.SENSOR).sum(1))
    assert np.all((d[:, 3:] > 0) & (d[:, 3:] <= 1))
    # a random population is diverse: several component counts and shapes
    assert len(np.unique((np.asarray(first.comp_type) > 0).sum(1))) >= 4
    assert len(np.unique(d[:, 3:], axis=0)) > 30


def test_readme_api_example():
    cfg = config.load(["env=flat", "encoding=sq_cppn", "sim.duration=5"])
    assert cfg.sim.duration == 5.0 and "duration: 5.0" in config.dump(cfg)
    # eager, at the README example's size: the two share their programs
    pop = genome.random(jax.random.key(0), 64, encoding="sq_cppn")
    child = genome.mutate(jax.random.key(1), jax.tree.map(lambda a: a[0], pop))
    assert jax.tree.structure(child) == jax.tree.structure(index(pop, 0))
    one = encoders.decode(child)  # eager, one genome
    assert one.voxels.shape == (11, 11, 11)


def test_decode_agrees_eagerly_jitted_and_batched(decode_batch):
    pop = random_genomes(jax.random.key(4), 128, encoding="dual_cppn")
    batched = decode_batch(pop)
    for i in (0, 17):
        # integers and booleans exactly, positions to float32 rounding
        assert trees_close(encoders.decode(index(pop, i)), index(batched, i), atol=1e-7)


def test_decode_is_deterministic_and_respects_the_config(decode_batch):
    pop = random_genomes(jax.random.key(2), 128, encoding="sq_cppn")  # a size others use
    # jitted (eagerly each operation compiles alone: 12-19 s a call on a 2-core CPU); that
    # jit, vmap and eager agree is tested above
    a = decode_batch(pop)
    assert trees_equal(a, decode_batch(pop))
    cfg = config.load(["grid.max_components=3"])
    b = jax.jit(jax.vmap(lambda g: encoders.decode(g, cfg)))(pop)
    assert b.comp_type.shape == (128, 3)
    np.testing.assert_array_equal(np.asarray(b.comp_type), np.asarray(a.comp_type)[:, :3])
