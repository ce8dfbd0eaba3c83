"""Plug-ins from outside the package: a toy container (a 1-D grid on one descriptor) and a toy
arena, registered from here without editing sqevo, run a whole evolution on the synthetic
evaluator and on the simulator."""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from sqevo import config, encoders, genome, sim
from sqevo.evo import SimEvaluator, SyntheticEvaluator, checkpoint, containers
from sqevo.evo.algorithms import Algorithm
from sqevo.evo.run import train
from sqevo.registry import ALGORITHMS, ARENAS
from sqevo.sim.arena import Arena, crack_heights, top_view
from tests.evo.common import TEST_GRID

D = encoders.DESCRIPTORS.index("height")  # a descriptor with many distinct values


@flax.struct.dataclass
class LineArchive:
    """One elite per bin of descriptor ``axis`` alone: a GridArchive over that descriptor,
    with the bins of the run's grid on that axis (so each of its bins is a slab of the 6-D
    grid's cells)."""

    inner: containers.GridArchive
    axis: int = flax.struct.field(pytree_node=False)

    @classmethod
    def init(cls, example, evo: config.EvoConfig) -> LineArchive:
        grid = containers.CellGrid(
            (evo.archive_bins[D],), (evo.archive_low[D],), (evo.archive_high[D],)
        )
        return cls(containers.GridArchive.init(example, grid), D)

    @property
    def count(self):
        return self.inner.count

    def insert(self, genomes, descriptors, fitness, valid=None):
        inner, added = self.inner.insert(
            genomes, descriptors[:, self.axis : self.axis + 1], fitness, valid
        )
        return self.replace(inner=inner), added

    def select(self, key, n):
        return self.inner.select(key, n)

    def metrics(self):
        return self.inner.metrics()

    def project(self, grid, batch=None):
        return grid if batch is None else containers.insert(grid, *batch)[0]

    def to_arrays(self):
        return self.inner.to_arrays()

    def from_arrays(self, arrays):
        return self.replace(inner=self.inner.from_arrays(arrays))

    def summary_arrays(self):
        return self.inner.summary_arrays()


def _pit_floor(cfg, attrs):
    half = cfg.size / 2
    plane = f'<geom name="floor" type="plane" size="{half} {half} 0.1" {attrs}/>'
    # a low block in one corner: something a robot in the other corner never reaches
    block = f'<geom name="block" type="box" pos="1.5 1.5 0.02" size="0.2 0.2 0.02" {attrs}/>'
    return [], [plane, block]


PIT_START = (-1.0, 0.5)


def _pit_top_view(cfg):
    """The floor as a 2 × 2 grid over the arena (rows y, columns x) in [0, 1]: the plane at
    0.5 (no hollow, for the figures), the block's corner high."""
    return np.array([[0.5, 0.5], [0.5, 1.0]])


@pytest.fixture(scope="module")
def plugins():
    algo = ALGORITHMS.register(Algorithm("line", "linehk", LineArchive.init, output="line"))
    arena = ARENAS.register(
        Arena("pit", _pit_floor, lambda cfg: PIT_START, "a toy arena", heights=_pit_top_view)
    )
    yield algo, arena
    ALGORITHMS.unregister("line")
    ARENAS.unregister("pit")


def test_a_registered_algorithm_is_a_variant_and_an_unregistered_one_is_refused(plugins):
    assert config.variants()["linehk_s"] == ("line", "sq_cppn")
    cfg = config.load(["variant=linehk_c", "env=pit"])
    assert (cfg.algo, cfg.encoding, cfg.env) == ("line", "dual_cppn", "pit")
    with pytest.raises(config.ConfigError, match="algo: got 'lines'; allowed: .*line"):
        config.load(["algo=lines"])
    with pytest.raises(config.ConfigError, match="env: got 'pits'; allowed: flat, cracks, pit"):
        config.load(["env=pits"])


def test_an_arena_gives_its_top_view_to_figures_through_the_registry(plugins):
    cfg = config.load([])
    np.testing.assert_array_equal(top_view("pit", cfg.arena), _pit_top_view(cfg.arena))
    np.testing.assert_array_equal(top_view("cracks", cfg.arena), crack_heights(cfg.arena))
    assert top_view("flat", cfg.arena) is None


def test_a_toy_container_evolves_checkpoints_and_resumes_on_the_synthetic_evaluator(
    plugins, tmp_path
):
    cfg = config.load(
        [
            "algo=line",
            TEST_GRID,
            "budget=96",
            "evo.queue_size=16",
            "evo.checkpoint_every=32",
            "evo.plots=false",
            "evo.export_elites=2",
            "cache_dir=",
        ]
    )
    summary = train(cfg, tmp_path / "run", evaluator=SyntheticEvaluator(cfg))
    assert summary["status"] == "finished" and summary["evaluated"] == 96
    assert summary["variant"] == "linehk_s"
    state, _ = checkpoint.load_latest(tmp_path / "run", cfg)
    line, grid = jax.device_get(state.container), jax.device_get(state.grid)
    assert isinstance(line, LineArchive) and state.container is not state.grid
    # independent expectation: each bin's elite is the best evaluated design in its slab of the
    # 6-D report grid (which holds the best design of every 6-D cell ever evaluated)
    coords = np.asarray(containers.cell_coords(grid.descriptors, cfg.evo))[:, D]
    fit = np.asarray(grid.fitness)
    for b in range(cfg.evo.archive_bins[D]):
        slab = np.asarray(grid.filled) & (coords == b)
        assert bool(line.inner.filled[b]) == bool(slab.any())
        if slab.any():
            assert line.inner.fitness[b] == fit[slab].max()
    assert 0 < int(line.count) <= cfg.evo.archive_bins[D]
    with np.load(tmp_path / "run" / "line.npz") as z:
        assert len(z["cells"]) == int(line.count)
    # resuming with a larger budget continues from the toy container's checkpoint
    more = config.replace(cfg, {"budget": 128})
    summary = train(more, tmp_path / "run", resume=True, evaluator=SyntheticEvaluator(more))
    assert summary["evaluated"] == 128


def test_a_toy_arena_builds_starts_where_it_says_and_runs_an_evolution_on_the_simulator(
    plugins, tmp_path
):
    cfg = config.load(
        [
            "variant=linehk_s",
            TEST_GRID,
            "env=pit",
            "budget=8",
            "evo.queue_size=4",  # the CLI test's loop shapes (tests/test_train.py): its programs
            "evo.plots=false",
            "evo.export_elites=1",
            "sim.duration=0.5",
            "sim.backend=mujoco",
            "grid.max_components=2",
            "cache_dir=",
        ]
    )
    one = encoders.decode(genome.random_one(jax.random.key(3), cfg.encoding, cfg), cfg)
    morphs = jax.tree.map(lambda a: np.asarray(a)[None], one)
    xml = sim.to_mjcf(jax.tree.map(lambda a: a[0], morphs), "pit", cfg)
    model = mujoco.MjModel.from_xml_string(xml)
    assert model.geom("block").type == mujoco.mjtGeom.mjGEOM_BOX
    # held still (open loop, zero commands) the robot stays near the toy arena's start
    n_io = 2 * cfg.grid.max_components
    res = sim.evaluate(morphs, "pit", None, cfg, commands=jnp.zeros((1, n_io)))
    np.testing.assert_allclose(np.asarray(res.final_pos)[0, :2], PIT_START, atol=0.1)
    summary = train(cfg, tmp_path / "run", evaluator=SimEvaluator(cfg))
    assert summary["status"] == "finished" and summary["env"] == "pit"
    assert summary["evaluated"] == 8 and summary["coverage"] >= 1
    (elite, *_) = sorted((tmp_path / "run" / "elites").glob("*.xml"))
    assert '<geom name="block"' in elite.read_text()
