"""The `mujoco` backend (MuJoCo C, threaded) against the MJX path and hand expectations."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
import pytest

from sqevo import config, sim
from sqevo.control import controller_of
from sqevo.sim.closed_loop import ReadingScales
from tests.helpers import COMPILE, index, jax_events, random_genomes
from tests.sim.conftest import SIM_CFG, brick, stack, two_wheeler

C_CFG = dataclasses.replace(SIM_CFG, sim=dataclasses.replace(SIM_CFG.sim, backend="mujoco"))
N_IO = 2 * SIM_CFG.grid.max_components
TILE = SIM_CFG.arena.size / SIM_CFG.arena.tiles


def _straight(c: float) -> np.ndarray:
    cmd = np.zeros(N_IO, np.float32)
    cmd[:2] = (c, -c)
    return cmd


def test_auto_picks_mujoco_on_a_cpu_only_machine_and_mjx_on_a_gpu(monkeypatch):
    assert jax.default_backend() == "cpu"  # CI has no accelerator
    assert sim.backend_of(config.Config()) == "mujoco"
    assert sim.backend_of(config.load(["sim.backend=mjx"])) == "mjx"
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    assert sim.backend_of(config.Config()) == "mjx"
    assert sim.backend_of(config.load(["sim.backend=mujoco"])) == "mujoco"


def test_robot_without_actuators_scores_exactly_its_start_tile():
    res = sim.evaluate(stack(brick(), brick()), "flat", jax.random.key(0), C_CFG)
    np.testing.assert_array_equal(np.asarray(res.score), 1 / 256)
    assert int(np.asarray(res.visited).sum()) == 2 and not bool(res.unstable.any())
    np.testing.assert_allclose(
        np.asarray(res.final_pos)[:, :2], [SIM_CFG.arena.start_flat] * 2, atol=1e-3
    )
    # skids 1 mm above the floor at the start, then resting on it (test_sim checks MJX alike)
    assert np.all((np.asarray(res.lowest_z) > -3e-3) & (np.asarray(res.lowest_z) < 1e-3))
    assert np.all(np.asarray(res.lowest_z) <= np.asarray(res.final_pos)[:, 2])


def test_open_loop_drive_matches_mjx_tile_for_tile():
    cmd = np.stack([_straight(0.5), _straight(-0.8)])
    robots = stack(two_wheeler(), two_wheeler())
    c = sim.evaluate(robots, "flat", jax.random.key(0), C_CFG, trajectory=True, commands=cmd)
    m = sim.evaluate(robots, "flat", jax.random.key(0), SIM_CFG, trajectory=True, commands=cmd)
    np.testing.assert_array_equal(np.asarray(c.visited), np.asarray(m.visited))
    # 1.7 m of driving in 8 s: float64 C and float32 MJX end within 1 cm (seen: a few mm)
    np.testing.assert_allclose(np.asarray(c.final_pos), np.asarray(m.final_pos), atol=1e-2)
    # the chassis' lowest height while driving: contact depth, the engines' shared physics
    np.testing.assert_allclose(np.asarray(c.lowest_z), np.asarray(m.lowest_z), atol=1e-3)
    assert np.linalg.norm(np.asarray(c.final_pos)[0, :2] - SIM_CFG.arena.start_flat) > 1.5


def test_closed_loop_first_steps_agree_with_mjx():
    """Same robots, same keys, same controller code: after 0.5 s (10 control steps, 50 physics
    steps) the chassis positions agree within 2 mm — the tolerance of the open-loop MJX/C check
    in test_sim, since the controller sees the same noise and near-identical readings, so any
    difference is the engines' float32/float64 rounding. A wrong input channel, sign or scale
    moves a robot by centimetres."""
    robots = stack(*[two_wheeler()] * 4)
    keys = jax.random.split(jax.random.key(11), 4)
    c = sim.evaluate(robots, "flat", keys, C_CFG, trajectory=True)
    m = sim.evaluate(robots, "flat", keys, SIM_CFG, trajectory=True)
    np.testing.assert_allclose(
        np.asarray(c.trajectory)[:, 0], np.asarray(m.trajectory)[:, 0], atol=2e-3
    )
    # and the controller did act: the robots are no longer all where they started
    moved = np.linalg.norm(np.asarray(c.final_pos)[:, :2] - SIM_CFG.arena.start_flat, axis=1)
    assert np.all(moved > 0.02), moved


@pytest.fixture(scope="module")
def random_fours(decode_batch):
    """32 random SQ-CPPN designs with 4 components as eight batches of 4: the MJX program of
    bucket K = 4 at 4 rows is the one the closed-loop tests compile, so no new compile (a batch
    of 16 compiled a program of its own, ≈ 40 s on two cores)."""
    found = []
    for seed in range(8):
        pool = decode_batch(random_genomes(jax.random.key(40 + seed), 1024))
        fours = np.flatnonzero((np.asarray(pool.comp_type) > 0).sum(1) == 4)
        found += [index(pool, i) for i in fours]
        if len(found) >= 32:
            break
    assert len(found) >= 32
    return [stack(*found[i : i + 4]) for i in range(0, 32, 4)]


def test_random_population_scores_agree_in_distribution(random_fours):
    """Two-sample Kolmogorov-Smirnov test on the scores of 32 random robots under HKC for 8 s:
    D must stay below the 1% critical value 1.63 * sqrt(2 / 32) = 0.41. Robot by robot the
    engines may part ways (homeokinesis amplifies small differences), so most, not all, scores
    must match exactly (seen: 31 of 32)."""
    c_scores, m_scores = [], []
    for i, batch in enumerate(random_fours):
        keys = jax.random.split(jax.random.key(100 + i), 4)
        c = sim.evaluate(batch, "flat", keys, C_CFG)
        m = sim.evaluate(batch, "flat", keys, SIM_CFG)
        np.testing.assert_array_equal(np.asarray(c.unstable), np.asarray(m.unstable))
        c_scores.append(np.asarray(c.score))
        m_scores.append(np.asarray(m.score))
    c_scores, m_scores = np.concatenate(c_scores), np.concatenate(m_scores)
    grid = np.union1d(c_scores, m_scores)
    cdf_c = np.searchsorted(np.sort(c_scores), grid, side="right") / 32
    cdf_m = np.searchsorted(np.sort(m_scores), grid, side="right") / 32
    assert np.max(np.abs(cdf_c - cdf_m)) < 1.63 * np.sqrt(2 / 32)
    assert np.mean(c_scores == m_scores) >= 0.75, (c_scores * 256, m_scores * 256)
    assert abs(c_scores.mean() - m_scores.mean()) < 1 / 256


def test_unstable_robot_is_flagged_and_its_batch_mates_untouched(monkeypatch):
    robots = stack(*[two_wheeler()] * 3)
    cmd = np.tile(_straight(0.5), (3, 1))
    clean = sim.evaluate(robots, "flat", jax.random.key(0), C_CFG, trajectory=True, commands=cmd)
    from sqevo.sim import native

    real = native.NativeBucket.__init__

    def sabotage(self, specs, env, cfg):
        # robot 1's motors get positive velocity feedback and no torque limit, as in the MJX
        # test: the wheels spin up exponentially until the state explodes
        real(self, specs, env, cfg)
        m = self.models[1]
        m.actuator_gainprm[:] *= 1e3
        m.actuator_biasprm[:] *= -1e3
        m.actuator_forcerange[:] *= 1e9

    monkeypatch.setattr(native.NativeBucket, "__init__", sabotage)
    res = sim.evaluate(robots, "flat", jax.random.key(0), C_CFG, trajectory=True, commands=cmd)
    assert res.unstable.tolist() == [False, True, False]
    assert float(res.score[1]) == 0.0
    for i in (0, 2):
        np.testing.assert_array_equal(np.asarray(res.visited[i]), np.asarray(clean.visited[i]))
        np.testing.assert_array_equal(np.asarray(res.final_pos[i]), np.asarray(clean.final_pos[i]))
    assert np.all(np.isfinite(np.asarray(res.final_pos)))


def test_streams_change_no_robots_result(random_fours):
    """A bucket split into three streams (6, 5 and 5 robots, each its own thread, C pool and
    controller batch of 6 rows: the 16-row batch split three ways) gives every robot exactly
    the result of one stream: robots do not interact, and a controller row is computed alone
    (vmap), whatever the batch's size."""
    keys = jax.random.split(jax.random.key(100), 16)
    three = dataclasses.replace(C_CFG, sim=dataclasses.replace(C_CFG.sim, streams=3))
    robots = jax.tree.map(lambda *rows: np.concatenate(rows), *random_fours[:4])  # 16
    one = sim.evaluate(robots, "flat", keys, C_CFG, trajectory=True)
    split = sim.evaluate(robots, "flat", keys, three, trajectory=True)
    for field in ("score", "visited", "unstable", "final_pos", "trajectory", "lowest_z"):
        np.testing.assert_array_equal(
            np.asarray(getattr(split, field)), np.asarray(getattr(one, field)), err_msg=field
        )
    assert len(np.unique(np.asarray(one.score))) > 1  # distinct robots, not one repeated


def test_one_controller_program_serves_every_component_count(random_fours):
    """Buckets of 0, 2 and 4 components of one padded size run one compiled controller step:
    its inputs and outputs are laid out for max_components slots (a program per K cost a CPU
    run up to nine compiles per batch size). The layout itself is checked by the agreement
    tests above (C against MJX, per K). The first step's controller state is committed to its
    device as the later ones are, or jit compiles the step twice."""
    from sqevo.sim import native

    native._controller.cache_clear()
    robots = stack(brick(), two_wheeler(), two_wheeler(), index(random_fours[0], 0))
    res = sim.evaluate(robots, "flat", jax.random.key(3), C_CFG)
    scales = ReadingScales.of(C_CFG.robot)
    controller = controller_of(C_CFG.control)
    _, step = native._controller(C_CFG.grid.max_components, scales, controller, False)
    # three buckets, each padded to 4 rows, the first step included: one program
    assert step._cache_size() == 1
    assert float(res.score[0]) == 1 / 256  # the brick still scores exactly its start tile


def test_jobs_of_new_sizes_that_pad_to_one_batch_size_compile_nothing(random_fours):
    """The host glue around a job (keys taken per bucket, results put on the device) compiles
    nothing per job size: a study's shared jobs come in hundreds of sizes, and each eager
    gather or ``jnp.asarray`` of a new shape was a compile (≈ 0.2 s on a CPU)."""
    robots = jax.tree.map(lambda *a: np.concatenate([np.asarray(x) for x in a]), *random_fours[:3])
    cfg = config.replace(C_CFG, {"sim.duration": 0.5, "sim.component_buckets": [8]})
    every = jax.random.split(jax.random.key(4), 12)
    keys = {n: every[:n] for n in (5, 7, 10, 12)}  # sliced before the count starts
    part = lambda n: jax.tree.map(lambda a: a[:n], robots)  # noqa: E731
    first = sim.evaluate(part(5), "flat", keys[5], cfg)  # every robot padded to 8 slots, 16 rows
    with jax_events(COMPILE) as compiled:
        results = {n: sim.evaluate(part(n), "flat", keys[n], cfg) for n in (7, 10, 12)}
    assert compiled == []
    assert all(r.score.shape == (n,) for n, r in results.items())
    # and a robot's result does not depend on who else is in the job
    for r in results.values():
        np.testing.assert_array_equal(np.asarray(r.final_pos)[:5], np.asarray(first.final_pos))


def test_a_job_counts_the_time_a_loop_waits_for_it():
    # the C engine simulates in a worker thread, and the loop blocks in wait() until it is
    # done: that time is the simulator's, so it goes into wait_seconds (a study's time split)
    import time

    from sqevo.sim.jobs import PendingEvaluation

    class SlowPart:  # done 0.3 s after it starts, like a bucket simulating in a thread
        started = True

        def __init__(self):
            self.until = time.perf_counter() + 0.3

        def done(self):
            return time.perf_counter() >= self.until

        def wait(self, timeout):
            time.sleep(max(0.0, min(timeout, self.until - time.perf_counter())))
            return self.done()

    pending = PendingEvaluation(1, False, SIM_CFG)
    pending.add(np.array([0]), SlowPart())
    polls = 0
    while not pending.wait(0.05):
        polls += 1
    assert polls >= 3  # it polled, as the loop does, and each poll's wait was counted
    assert 0.25 <= pending.wait_seconds <= 0.6
