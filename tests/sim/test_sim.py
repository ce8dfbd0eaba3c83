"""The simulator: hand-made robots, MuJoCo C agreement, padding, faults, arenas (CPU, short)."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from sqevo import config, encoders, sim
from sqevo.sim import bucket as bucket_mod
from sqevo.sim import rollout as rollout_mod
from tests.helpers import index
from tests.sim.conftest import SIM_CFG, block, brick, make_morphology, stack, two_wheeler

N_IO = 2 * SIM_CFG.grid.max_components
TILE = SIM_CFG.arena.size / SIM_CFG.arena.tiles
WHEEL_R = SIM_CFG.grid.component_radius[0] * SIM_CFG.grid.voxel_size


def _straight(c: float) -> np.ndarray:
    # the wheels' axes are the mounting normals, -y and +y: opposite commands roll both one way
    cmd = np.zeros(N_IO, np.float32)
    cmd[:2] = (c, -c)
    return cmd


def _tiles_on_segment(a, b, n=2000) -> set[tuple[int, int]]:
    pts = np.linspace(a, b, n)
    idx = np.floor((pts + SIM_CFG.arena.size / 2) / TILE).astype(int)
    return {tuple(i) for i in idx}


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


def test_driving_straight_crosses_the_expected_tiles():
    c = 0.5
    res = sim.evaluate(
        stack(two_wheeler()),
        "flat",
        jax.random.key(0),
        SIM_CFG,
        trajectory=True,
        commands=_straight(c)[None],
    )
    start = np.asarray(SIM_CFG.arena.start_flat)
    end = np.asarray(res.final_pos)[0, :2]
    # rolling without slip at the commanded wheel speed, minus a short spin-up
    expected = c * SIM_CFG.robot.wheel_max_speed * WHEEL_R * SIM_CFG.sim.duration
    assert 0.85 * expected < np.linalg.norm(end - start) < 1.02 * expected
    assert abs(end[1] - start[1]) < 0.05 * expected  # straight along x
    visited = {tuple(t) for t in np.argwhere(np.asarray(res.visited[0]))}
    assert visited == _tiles_on_segment(start, end)
    assert float(res.score[0]) == len(visited) / 256
    # the trajectory is sampled every 0.5 s and ends where the robot ends
    traj = np.asarray(res.trajectory[0])
    assert traj.shape == (16, 2)
    np.testing.assert_allclose(traj[-1], end, atol=1e-6)
    assert np.all(np.diff(np.abs(traj[:, 0] - start[0])) > 0)


def test_exported_mjcf_and_batched_mjx_agree_on_the_first_steps():
    robot = two_wheeler()
    cmd = _straight(0.8)
    res = sim.evaluate(
        stack(robot), "flat", jax.random.key(0), SIM_CFG, trajectory=True, commands=cmd[None]
    )
    model = mujoco.MjModel.from_xml_string(sim.to_mjcf(robot, "flat", SIM_CFG))
    data = mujoco.MjData(model)
    spec = sim.spec_of(robot, SIM_CFG)
    _, channel, scale = sim.controller_io(spec, SIM_CFG)
    data.ctrl[:] = np.where(channel >= 0, cmd[np.clip(channel, 0, N_IO - 1)] * scale, 0.0)
    steps = round(0.5 / SIM_CFG.sim.dt)
    for _ in range(steps):
        mujoco.mj_step(model, data)
    # The same model in float64 C and float32 MJX over 50 contact-rich steps: the robot has
    # moved ~15 cm by then; 2 mm is ~1% of that, far above float32 rounding yet far below any
    # modelling difference (a missing contact or a wrong gain moves it by centimetres).
    np.testing.assert_allclose(np.asarray(res.trajectory[0, 0]), data.qpos[:2], atol=2e-3)
    assert np.linalg.norm(data.qpos[:2] - SIM_CFG.arena.start_flat) > 0.1


def test_padding_and_batch_position_are_invisible():
    robot = two_wheeler()
    key = jax.random.key(7)

    def in_batch(n, slot, seed):
        keys = jax.random.split(jax.random.key(seed), n).at[slot].set(key)
        return sim.evaluate(stack(*[two_wheeler()] * n), "flat", keys, SIM_CFG, trajectory=True)

    # The same robot and key third of five and seventh of nine: both pad to 16 rows, so one
    # compiled program, and any difference is a leak between slots (a wrong key, a shared
    # field, padding rows that count): the result must be bit-identical.
    i5, i9 = 2, 6
    b5, b9 = in_batch(5, i5, 8), in_batch(9, i9, 9)
    np.testing.assert_array_equal(np.asarray(b5.trajectory[i5]), np.asarray(b9.trajectory[i9]))
    np.testing.assert_array_equal(np.asarray(b5.visited[i5]), np.asarray(b9.visited[i9]))
    assert float(b5.score[i5]) == float(b9.score[i9])
    # and the other robots, with other keys, did something else
    assert not np.allclose(np.asarray(b5.trajectory[0]), np.asarray(b5.trajectory[i5]), atol=1e-3)

    # Alone it pads to 4 rows: another program, whose float32 reductions round differently,
    # and the contact physics amplifies that rounding (docs/performance.md §9, 2026-12-16: on
    # three CPUs the 4- and 16-row programs agreed to < 1e-6 m at 0.5 s, then drifted apart,
    # by 1e-4 m at 1 s on one, 4.6 mm at 7 s on another; open loop, without the controller,
    # by 3 cm at 8 s). So only the first sample, at 0.5 s, is compared across programs: a
    # wrong key changes the noise-driven motion by millimetres by then.
    alone = sim.evaluate(stack(robot), "flat", key[None], SIM_CFG, trajectory=True)
    np.testing.assert_allclose(
        np.asarray(b5.trajectory[i5, 0]), np.asarray(alone.trajectory[0, 0]), atol=1e-5
    )
    # which is a check that can fail: a batch mate with another key is far off by 0.5 s
    assert np.abs(np.asarray(b5.trajectory[0, 0] - b5.trajectory[i5, 0])).max() > 1e-4


def test_a_padded_bucket_serves_robots_of_fewer_components_unchanged():
    # sim.component_buckets = [4]: a chassis without components joins the two-wheeler's
    # 4-slot bucket (one rollout for both) instead of a 0-slot bucket of its own
    cfg = config.replace(SIM_CFG, {"sim.component_buckets": (4,)})
    key = jax.random.key(7)
    keys = jnp.stack([key, jax.random.key(8)])
    both = stack(two_wheeler(), brick())
    np.testing.assert_array_equal(sim.bucket_keys(both.comp_type, cfg), [4, 4])
    merged = sim.evaluate(both, "flat", keys, cfg, trajectory=True)
    # the two-wheeler: the same program as alone (4 slots, 4 rows), so bit-identical
    alone = sim.evaluate(stack(two_wheeler()), "flat", key[None], SIM_CFG, trajectory=True)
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


def test_unstable_robot_is_flagged_and_scores_zero_without_touching_its_batch_mates():
    specs = bucket_mod.specs_of(stack(*[two_wheeler() for _ in range(4)]), SIM_CFG)
    b = bucket_mod.build_bucket(specs, "flat", SIM_CFG)
    keys = jax.random.split(jax.random.key(0), 4)
    cmd = jnp.asarray(np.tile(_straight(0.5), (4, 1)))

    def run(model):
        bucket = dataclasses.replace(b, model=model)
        return rollout_mod.rollout_bucket(bucket, keys, cmd, "flat", SIM_CFG, open_loop=True)

    clean = run(b.model)
    # robot 1's motors get positive velocity feedback and no torque limit: the wheels spin up
    # exponentially until the state explodes
    gain = b.model.actuator_gainprm.at[1].multiply(1e3)
    bias = b.model.actuator_biasprm.at[1].multiply(-1e3)
    limits = b.model.actuator_forcerange.at[1].multiply(1e9)
    broken = b.model.replace(
        actuator_gainprm=gain, actuator_biasprm=bias, actuator_forcerange=limits
    )
    out = run(broken)
    unstable = np.asarray(out.unstable)
    assert unstable[1] and not unstable[[0, 2, 3]].any()
    for i in (0, 2, 3):
        np.testing.assert_array_equal(np.asarray(out.visited[i]), np.asarray(clean.visited[i]))
        np.testing.assert_allclose(
            np.asarray(out.final_pos[i]), np.asarray(clean.final_pos[i]), atol=1e-6
        )
    assert np.all(np.isfinite(np.asarray(out.final_pos)))


def test_both_arenas_build_and_the_cracks_floor_has_cracks_where_the_pattern_says():
    heights = sim.crack_heights(SIM_CFG.arena)
    assert 0.05 < (heights < 1).mean() < 0.5
    for env in sim.envs():
        model = mujoco.MjModel.from_xml_string(sim.to_mjcf(two_wheeler(), env, SIM_CFG))
        data = mujoco.MjData(model)
        for _ in range(50):
            mujoco.mj_step(model, data)
        assert np.all(np.isfinite(data.qpos))
    model = mujoco.MjModel.from_xml_string(sim.to_mjcf(brick(), "cracks", SIM_CFG))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    n = SIM_CFG.arena.hfield_cells
    coords = np.linspace(-2, 2, n)
    geomid = np.zeros(1, np.int32)
    floor = model.geom("floor").id
    for row, col in [(r, c) for r in range(0, n, 7) for c in range(0, n, 5)]:
        x, y = coords[col], coords[row]
        dist = mujoco.mj_ray(
            model, data, np.array([x, y, 1.0]), np.array([0, 0, -1.0]), None, 1, -1, geomid
        )
        if int(geomid[0]) != floor:
            continue  # the robot is in the way
        z = 1.0 - dist
        if heights[row, col] == 0:
            assert z == pytest.approx(-SIM_CFG.arena.crack_depth, abs=1e-6)
        else:
            assert z == pytest.approx(0.0, abs=1e-6) or heights[row, col] < 1


def test_random_designs_from_the_encoders_simulate_and_score_in_range(decode_batch):
    from sqevo import genome

    # jitted: decode run eagerly compiles each operation alone (≈ 20 s on a 2-core CPU)
    pool = decode_batch(genome.random(jax.random.key(5), 256, encoding="sq_cppn"))
    # three robots of one bucket (K = 4, compiled above; 3 pads to the batch of 4)
    four = np.flatnonzero((np.asarray(pool.comp_type) > 0).sum(1) == 4)[:3]
    assert len(four) == 3
    res = sim.evaluate(index(pool, four), "flat", jax.random.key(1), SIM_CFG)
    score = np.asarray(res.score)
    assert np.all((score >= 0) & (score <= 1))
    ok = ~np.asarray(res.unstable)
    np.testing.assert_allclose(score[ok], np.asarray(res.visited)[ok].sum(axis=(1, 2)) / 256)


def test_batched_mjx_simulates_the_cracks_arena_without_sinking_into_the_terrain():
    cmd = np.stack([_straight(-0.5), np.zeros(N_IO, np.float32)])  # towards +x; standing still
    res = sim.evaluate(
        stack(two_wheeler(), two_wheeler()),
        "cracks",
        jax.random.key(0),
        SIM_CFG,
        trajectory=True,
        commands=cmd,
    )
    assert not bool(res.unstable.any())
    final = np.asarray(res.final_pos)
    start = np.asarray(SIM_CFG.arena.start_cracks)
    # the idle robot rests on the terrain's top (z = 0 plus its 2.5 cm wheel clearance)
    np.testing.assert_allclose(final[1, :2], start, atol=2e-3)
    assert 0.015 < final[1, 2] < 0.035
    # the driven one goes off along +x and stays on (or in a crack of) the terrain
    assert final[0, 0] - start[0] > 0.5
    assert -SIM_CFG.arena.crack_depth < final[0, 2] < 0.05
    assert float(res.score[0]) > 2 / 256


def test_bad_inputs_are_rejected_before_anything_is_built():
    robots = stack(two_wheeler())
    with pytest.raises(ValueError, match="env: got 'moon'"):
        sim.evaluate(robots, "moon", cfg=SIM_CFG)
    with pytest.raises(ValueError, match="batched Morphology"):
        sim.evaluate(two_wheeler(), "flat", cfg=SIM_CFG)
    with pytest.raises(ValueError, match="commands must have shape"):
        sim.evaluate(robots, "flat", cfg=SIM_CFG, commands=np.zeros((1, 3)))
    small = config.load(["grid.max_components=4", "sim.duration=8"])
    with pytest.raises(ValueError, match="do not match the config's grid"):
        sim.evaluate(robots, "flat", cfg=small)


def test_sensing_once_per_control_step_equals_sensing_every_step():
    # rollout.advance skips the rangefinders in all but the last physics step of a control
    # step; the readings the controller sees must be those of sensing every step, as the C
    # engine does (in float64, hence the tolerances below).
    from mujoco import mjx

    from sqevo.sim.robot import compile_model

    # a two-wheeler with a proximity sensor facing +y (slot 4), started 0.5 m from the +y
    # wall, so the sensor measures a real distance
    cfg = config.replace(SIM_CFG, {"arena.start_flat": (0.0, 1.5)})
    robot = make_morphology(
        block(),
        [
            ((3, 5, 0), encoders.CASTOR, (0, 0, -1)),
            ((5, 4, 0), encoders.WHEEL, (0, -1, 0)),
            ((5, 6, 0), encoders.WHEEL, (0, 1, 0)),
            ((7, 5, 0), encoders.CASTOR, (0, 0, -1)),
            ((7, 6, 1), encoders.SENSOR, (0, 1, 0)),
        ],
    )
    model = compile_model(sim.spec_of(robot, cfg), "flat", cfg)
    data = mujoco.MjData(model)
    data.ctrl[[2, 4]] = (8.0, -3.0)  # the two wheels' speed targets, unequal: the robot turns
    m = mjx.put_model(model)
    # jitted, with the model as an argument (not a closed-over constant, which XLA compiles
    # slowly): run eagerly, MJX's forward pass took 37 s on a 2-core CPU, jitted 9 s
    d = jax.jit(mjx.forward)(m, mjx.make_data(m))
    d = d.replace(ctrl=jnp.asarray(data.ctrl, jnp.float32))
    once = jax.jit(rollout_mod.advance, static_argnums=2)
    seen = []
    for _ in range(6):
        d = once(m, d, 5)
        for _ in range(5):
            mujoco.mj_step(model, data)
        # the sensor slot only: the other slots' rays start inside their own component, where
        # MJX and C disagree (0 against the distance to the geom); the controller reads only
        # sensor slots
        # 5 mm: float32 against float64 heading, times the 0.6 m ray (2.7 mm seen at the end)
        np.testing.assert_allclose(d.sensordata[4], data.sensordata[4], atol=5e-3)
        np.testing.assert_allclose(d.qpos[:3], data.qpos[:3], atol=2e-3)
        seen.append(float(data.sensordata[4]))
    assert all(0.2 < r < 0.8 for r in seen), seen
    # the readings move with the robot, by far more than the tolerance: a stale reading fails
    assert abs(seen[-1] - seen[0]) > 0.02, seen


def test_solver_settings_reach_the_c_model_and_the_mjx_bucket():
    # both backends simulate compile_model's MjModel; the MJX bucket is put from it, so the
    # config's solver fields must arrive in both (a default left behind would go unnoticed:
    # the physics still runs)
    from sqevo.sim.robot import compile_model

    cfg = config.replace(
        SIM_CFG,
        {"sim.solver_iterations": 7, "sim.ls_iterations": 3, "sim.solver_tolerance": 2.5e-6},
    )
    spec = sim.spec_of(two_wheeler(), cfg)
    model = compile_model(spec, "flat", cfg)
    assert (model.opt.iterations, model.opt.ls_iterations) == (7, 3)
    assert model.opt.tolerance == pytest.approx(2.5e-6)
    b = bucket_mod.build_bucket([spec], "flat", cfg)
    assert (b.model.opt.iterations, b.model.opt.ls_iterations) == (7, 3)
    assert float(np.asarray(b.model.opt.tolerance).ravel()[0]) == pytest.approx(2.5e-6)


def _rollout_traces(fn):
    """``fn()`` and how many times the MJX rollout program was traced meanwhile (each trace
    precedes a compile or a compilation-cache lookup), counted with JAX's own monitoring."""
    seen = []

    def listener(event, duration, **kwargs):
        if event == "/jax/core/compile/jaxpr_trace_duration" and kwargs.get("fun_name") == (
            "mjx_rollout"
        ):
            seen.append(duration)

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        out = fn()
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)
    return out, len(seen)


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
