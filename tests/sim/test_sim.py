"""The simulator: fixed commands (open loop), MuJoCo C agreement, faults, arenas, sensing,
solver settings (CPU, short). Closed-loop tests are in test_closed_loop.py."""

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

    # one program: the first forward pass, then six control steps of sensing once (separate
    # programs for the forward pass and the control step cost 27 s more of compiling on a
    # 2-core CPU); the model is an argument, not a closed-over constant (XLA compiles those
    # slowly)
    @jax.jit
    def six_control_steps(m, d, ctrl):
        d = mjx.forward(m, d).replace(ctrl=ctrl)

        def control_step(dd, _):
            dd = rollout_mod.advance(m, dd, 5)
            return dd, (dd.sensordata[4], dd.qpos[:3])

        return jax.lax.scan(control_step, d, None, length=6)[1]

    sensed, qpos = six_control_steps(m, mjx.make_data(m), jnp.asarray(data.ctrl, jnp.float32))
    seen = []
    for i in range(6):
        for _ in range(5):
            mujoco.mj_step(model, data)
        # the sensor slot only: the other slots' rays start inside their own component, where
        # MJX and C disagree (0 against the distance to the geom); the controller reads only
        # sensor slots
        # 5 mm: float32 against float64 heading, times the 0.6 m ray (2.7 mm seen at the end)
        np.testing.assert_allclose(sensed[i], data.sensordata[4], atol=5e-3)
        np.testing.assert_allclose(qpos[i], data.qpos[:3], atol=2e-3)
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
