"""The simulator under the homeokinetic controller: hand-made robots, padding and batch position,
per-robot controller rates in one compiled rollout (CPU, short).

The open-loop and arena tests are in test_sim.py; the split lets the two files, which share no
compiled program, run on two workers at once."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sqevo import config, sim
from sqevo.sim import jobs
from sqevo.sim import rollout as rollout_mod
from tests.helpers import TRACE, index, jax_events, random_genomes
from tests.sim.conftest import SIM_CFG, brick, stack, two_wheeler

N_IO = 2 * SIM_CFG.grid.max_components
TILE = SIM_CFG.arena.size / SIM_CFG.arena.tiles
WHEEL_R = SIM_CFG.grid.component_radius[0] * SIM_CFG.grid.voxel_size


def test_robot_without_actuators_scores_exactly_its_start_tile():
    res = sim.evaluate(stack(brick(), brick()), "flat", jax.random.key(0), SIM_CFG)
    np.testing.assert_array_equal(np.asarray(res.score), 1 / 256)
    start = np.floor((np.asarray(SIM_CFG.arena.start_flat) + 2) / TILE).astype(int)
    assert bool(res.visited[0, start[0], start[1]]) and int(res.visited[0].sum()) == 1
    assert not bool(res.unstable.any())
    np.testing.assert_allclose(
        np.asarray(res.final_pos)[:, :2], [SIM_CFG.arena.start_flat] * 2, atol=1e-3
    )
    # it starts with its skids 1 mm above the floor and settles onto them: the lowest chassis
    # height lies between the start and a few mm of contact penetration
    assert np.all((np.asarray(res.lowest_z) > -3e-3) & (np.asarray(res.lowest_z) < 1e-3))
    assert np.all(np.asarray(res.lowest_z) <= np.asarray(res.final_pos)[:, 2])


def test_two_wheeler_under_homeokinesis_leaves_its_start_tile():
    robots = stack(two_wheeler(), two_wheeler(), two_wheeler(), two_wheeler())
    res = sim.evaluate(robots, "flat", jax.random.key(3), SIM_CFG, trajectory=True)
    assert not bool(res.unstable.any())
    moved = np.linalg.norm(np.asarray(res.final_pos)[:, :2] - SIM_CFG.arena.start_flat, axis=1)
    # eight seconds of homeokinesis from rest (noise only): every robot moves, and most leave
    # the start tile, 12.5 cm from its edge (seen: 3 of 4, after 5-19 cm of travel)
    assert np.all(moved > 0.02), moved
    assert int((np.asarray(res.visited).sum(axis=(1, 2)) > 1).sum()) >= 2
    np.testing.assert_allclose(res.score, np.asarray(res.visited).sum(axis=(1, 2)) / 256)


@pytest.fixture(scope="module")
def alone():
    """The two-wheeler alone with key 7 (4 rows padded): the reference of the padding tests."""
    return sim.evaluate(
        stack(two_wheeler()), "flat", jax.random.key(7)[None], SIM_CFG, trajectory=True
    )


def test_padding_and_batch_position_are_invisible(alone):
    key = jax.random.key(7)

    def in_batch(n, slot, seed):
        keys = jax.random.split(jax.random.key(seed), n).at[slot].set(key)
        return sim.evaluate(stack(*[two_wheeler()] * n), "flat", keys, SIM_CFG, trajectory=True)

    # The same robot and key second of two, third of three and alone: all pad to 4 rows (one
    # or two or three of them padding), so one compiled program, and any difference is a leak
    # between slots (a wrong key, a shared field, padding rows that count): the result must be
    # bit-identical. (Across programs, e.g. padded to 4 and to 16 rows, float32 reductions
    # round differently and contact physics amplifies it: docs/performance.md §9. That only
    # the padding changes nothing is checked within one program; one batch size fewer saves a
    # rollout compile.)
    b2, b3 = in_batch(2, 1, 8), in_batch(3, 2, 9)
    for batch, slot in ((b2, 1), (b3, 2)):
        np.testing.assert_array_equal(
            np.asarray(batch.trajectory[slot]), np.asarray(alone.trajectory[0])
        )
        np.testing.assert_array_equal(np.asarray(batch.visited[slot]), np.asarray(alone.visited[0]))
        assert float(batch.score[slot]) == float(alone.score[0])
    # and the other robots, with other keys, did something else
    assert not np.allclose(np.asarray(b3.trajectory[0]), np.asarray(b3.trajectory[2]), atol=1e-3)
    assert np.abs(np.asarray(b3.trajectory[0, 0] - b3.trajectory[2, 0])).max() > 1e-4


def test_a_rollout_called_on_the_dispatch_thread_returns_at_once_and_gives_the_same_result(
    alone, monkeypatch
):
    # sim.dispatch_thread: submit returns while the rollout call is still running (held here
    # until released), and the result is bit-identical to the call made in place (one program)
    import threading

    cfg = config.replace(SIM_CFG, {"sim.dispatch_thread": True})
    release, called = threading.Event(), threading.Event()
    rollout = rollout_mod.rollout_bucket

    def held(*args):
        called.set()
        assert threading.current_thread() is not threading.main_thread()
        release.wait(60)
        return rollout(*args)

    monkeypatch.setattr(rollout_mod, "rollout_bucket", held)
    pending = sim.submit(
        stack(two_wheeler()), "flat", jax.random.key(7)[None], cfg, trajectory=True
    )
    try:
        assert called.wait(60) and not pending.done()
    finally:
        release.set()  # a failed assertion must not leave the shared worker held
    threaded = pending.result()
    np.testing.assert_array_equal(np.asarray(threaded.trajectory), np.asarray(alone.trajectory))
    np.testing.assert_array_equal(np.asarray(threaded.score), np.asarray(alone.score))


def test_a_rollout_that_fails_on_the_dispatch_thread_raises_where_its_result_is_read(
    monkeypatch,
):
    def broken(*args):
        raise FloatingPointError("the device said no")

    monkeypatch.setattr(rollout_mod, "rollout_bucket", broken)
    cfg = config.replace(SIM_CFG, {"sim.dispatch_thread": True})
    pending = sim.submit(stack(two_wheeler()), "flat", jax.random.key(7)[None], cfg)
    assert pending.wait(60)
    with pytest.raises(FloatingPointError, match="said no"):
        pending.result()


def test_a_call_queued_on_the_dispatch_thread_can_be_cancelled_and_the_next_still_runs():
    import threading

    pool = rollout_mod._dispatch_pool()
    release = threading.Event()
    running = pool.submit(release.wait, 60)
    queued = pool.submit(lambda: "never")
    after = pool.submit(lambda: "ran")
    try:
        part = jobs.ThreadPart(queued, robots=1, control_steps=1)
        part.cancel()
        assert queued.cancelled() and part.done()
    finally:
        release.set()
    assert running.result(60) is True and after.result(60) == "ran"


def test_a_process_exiting_while_the_dispatch_thread_runs_a_program_exits_with_its_status():
    # an XLA call still running while the interpreter finalises aborts the process (SIGABRT,
    # seen on this CPU before the exit hook waited for it)
    import subprocess
    import sys
    import textwrap

    script = textwrap.dedent(
        """
        import time, jax, jax.numpy as jnp
        from sqevo.sim import rollout
        f = jax.jit(lambda x: jnp.tanh(x @ x))
        x = jnp.ones((1000, 1000))
        def busy():
            for _ in range(150):
                jax.block_until_ready(f(x))
        rollout._dispatch_pool().submit(busy)
        time.sleep(0.5)
        raise RuntimeError("the main thread failed")
        """
    )
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 1 and "the main thread failed" in done.stderr, done.stderr[-500:]


def test_a_padded_bucket_serves_robots_of_fewer_components_unchanged(alone):
    # sim.component_buckets = [4]: a chassis without components joins the two-wheeler's
    # 4-slot bucket (one rollout for both) instead of a 0-slot bucket of its own
    cfg = config.replace(SIM_CFG, {"sim.component_buckets": (4,)})
    key = jax.random.key(7)
    keys = jnp.stack([key, jax.random.key(8)])
    both = stack(two_wheeler(), brick())
    np.testing.assert_array_equal(sim.bucket_keys(both.comp_type, cfg), [4, 4])
    merged = sim.evaluate(both, "flat", keys, cfg, trajectory=True)
    # the two-wheeler: the same program as alone (4 slots, 4 rows), so bit-identical
    np.testing.assert_array_equal(np.asarray(merged.trajectory[0]), np.asarray(alone.trajectory[0]))
    assert float(merged.score[0]) == float(alone.score[0]) > 1 / 256
    # the padded brick: as in its own 0-slot bucket, never unstable, its start tile only.
    # Another program, so float32 rounding differs: the first sample (0.5 s) within 1e-5 m as
    # for batch padding; later a resting chassis creeps on its skids by ~1e-5 m either way
    # (seen: 2.3e-5 m apart at 4 s), so 0.1 mm over the 8 s (the physics itself is checked
    # unchanged in float64 on the C engine, tests/sim/test_bucket.py)
    own = sim.evaluate(stack(brick()), "flat", keys[1:], SIM_CFG, trajectory=True)
    assert not bool(merged.unstable[1]) and float(merged.score[1]) == float(own.score[0]) == 1 / 256
    pad_path, own_path = np.asarray(merged.trajectory[1]), np.asarray(own.trajectory[0])
    np.testing.assert_allclose(pad_path[0], own_path[0], atol=1e-5, rtol=0)
    np.testing.assert_allclose(pad_path, own_path, atol=1e-4, rtol=0)


def test_random_designs_from_the_encoders_simulate_and_score_in_range(decode_batch):
    # jitted: decode run eagerly compiles each operation alone (≈ 20 s on a 2-core CPU)
    # 1024: the batch size other files draw and decode (one program for them all)
    pool = decode_batch(random_genomes(jax.random.key(5), 1024, encoding="sq_cppn"))
    # three robots of one bucket (K = 4, compiled above; 3 pads to the batch of 4)
    four = np.flatnonzero((np.asarray(pool.comp_type) > 0).sum(1) == 4)[:3]
    assert len(four) == 3
    res = sim.evaluate(index(pool, four), "flat", jax.random.key(1), SIM_CFG)
    score = np.asarray(res.score)
    assert np.all((score >= 0) & (score <= 1))
    ok = ~np.asarray(res.unstable)
    np.testing.assert_allclose(score[ok], np.asarray(res.visited)[ok].sum(axis=(1, 2)) / 256)


def _rollout_traces(fn):
    """``fn()`` and how many times the MJX rollout program was traced meanwhile (each trace
    precedes a compile or a compilation-cache lookup), counted with JAX's own monitoring."""
    with jax_events(TRACE) as traces:
        out = fn()
    return out, traces.count("mjx_rollout")


def _variant(**control):
    # another seed, another budget and other controller rates: none of them shapes a program
    base = config.load(["sim.duration=8", "sim.trajectory_every=0.5", "sim.backend=mjx"])
    return dataclasses.replace(
        base,
        seed=base.seed + 11,
        budget=base.budget + 5,
        control=dataclasses.replace(base.control, **control),
    )


EPS_C = (0.05, SIM_CFG.control.eps_c, 1.5)  # per robot: slow, the default, fast


@pytest.fixture(scope="module")
def per_robot_rates():
    """Three two-wheelers with their own eps_C in one batch, then each alone with that eps_C
    in the config; the number of rollout traces of each part."""
    from sqevo.control import homeokinesis as hk

    keys = jax.random.split(jax.random.key(5), 3)
    robots = stack(*[two_wheeler()] * 3)
    params = hk.params_from_config(SIM_CFG.control, 3)
    params = params.replace(eps_c=jnp.asarray(EPS_C, jnp.float32))
    rollout_mod._COMPILED.clear()  # the batch below must build its program afresh
    batch, batch_traces = _rollout_traces(
        lambda: sim.evaluate(robots, "flat", keys, SIM_CFG, trajectory=True, params=params)
    )
    alone, alone_traces = [], 0
    for i, eps in enumerate(EPS_C):
        cfg = _variant(eps_c=eps)
        res, n = _rollout_traces(
            lambda cfg=cfg, i=i: sim.evaluate(
                stack(two_wheeler()), "flat", keys[i : i + 1], cfg, trajectory=True
            )
        )
        alone.append(res)
        alone_traces += n
    return batch, batch_traces, alone, alone_traces


def test_runs_differing_in_seed_budget_and_controller_rates_share_one_compiled_rollout(
    per_robot_rates,
):
    _, batch_traces, _, alone_traces = per_robot_rates
    assert batch_traces == 1  # the counter sees the program being built
    assert alone_traces == 0  # three other configs, the same program (batch 3 and 1 pad to 4)
    assert len(rollout_mod._COMPILED) == 1
    # and the eps_A sweep below reuses it too
    cfg = _variant(eps_a=2 * SIM_CFG.control.eps_a)
    _, n = _rollout_traces(lambda: sim.evaluate(stack(two_wheeler()), "flat", None, cfg))
    assert n == 0


def test_buckets_built_under_other_static_solver_settings_get_their_own_rollout():
    # Newton iterations and the contact cap are static model metadata, not RolloutShape: a
    # process that simulates two such settings (a benchmark, a sweep) needs two programs whose
    # shard_map specs match their own model, not one shared by the first bucket it saw
    from sqevo.sim import bucket as bucket_mod
    from sqevo.sim import devices
    from sqevo.sim.closed_loop import rollout_shape

    spec = sim.spec_of(two_wheeler(), SIM_CFG)
    other = config.replace(SIM_CFG, {"sim.solver_iterations": 7, "sim.max_contacts": 4})
    a, b, a_again = (
        bucket_mod.build_bucket([spec], "cracks", cfg) for cfg in (SIM_CFG, other, SIM_CFG)
    )
    shape = rollout_shape(a.n_components, SIM_CFG)
    assert rollout_shape(b.n_components, other) == shape  # the same shape, other metadata
    mesh = devices.robot_mesh(SIM_CFG)
    run_a = rollout_mod.compiled_rollout(shape, "cracks", a.in_axes, mesh)
    run_b = rollout_mod.compiled_rollout(shape, "cracks", b.in_axes, mesh)
    assert run_b is not run_a
    assert rollout_mod.compiled_rollout(shape, "cracks", a_again.in_axes, mesh) is run_a
    # the second program accepts its own bucket (it raised a pytree mismatch when shared)
    keys = jax.random.split(jax.random.key(0), b.in_select.shape[0])
    commands = jnp.zeros((b.in_select.shape[0], 2 * other.grid.max_components))
    params = shape.controller.params(other.control, int(keys.shape[0]))
    run_b.trace(*rollout_mod.rollout_args(b, keys, commands, params, mesh))


def test_robots_with_their_own_controller_rates_match_each_run_alone(per_robot_rates):
    batch, _, alone, _ = per_robot_rates
    for i, res in enumerate(alone):
        # one program (4 rows) for both: bit-identical, as for batch position and padding
        np.testing.assert_array_equal(
            np.asarray(batch.trajectory[i]), np.asarray(res.trajectory[0])
        )
        np.testing.assert_array_equal(np.asarray(batch.visited[i]), np.asarray(res.visited[0]))
    # which can fail: the rates change what the robots do
    assert not np.allclose(
        np.asarray(batch.trajectory[0]), np.asarray(batch.trajectory[2]), atol=1e-3
    )


def test_per_robot_controller_parameters_of_the_wrong_shape_are_rejected():
    from sqevo.control import homeokinesis as hk

    with pytest.raises(ValueError, match="params: every field must have shape"):
        sim.submit(
            stack(two_wheeler()),
            "flat",
            None,
            SIM_CFG,
            params=hk.params_from_config(SIM_CFG.control, 2),
        )
