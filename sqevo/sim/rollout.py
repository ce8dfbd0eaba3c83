"""Device side of the batched simulator: one jitted ``lax.scan`` per bucket.

Each control step reads the robot's inputs, runs the homeokinetic controller, sets the actuator
targets and advances ``round(control.period / sim.dt)`` physics steps; the tile grid, the
instability flag and an optional subsampled trajectory ride in the carry. Written for one robot
and vmapped over the bucket (the model's batched fields follow ``Bucket.in_axes``).
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math

import flax.struct
import jax
import jax.numpy as jnp
from mujoco import mjx

from sqevo.config import Config, RobotConfig
from sqevo.control import homeokinesis as hk
from sqevo.sim import devices
from sqevo.sim import solver as physics
from sqevo.sim.arena import tile_index
from sqevo.types import Array, RNGKey

log = logging.getLogger(__name__)

__all__ = [
    "ReadingScales",
    "RolloutOut",
    "RolloutShape",
    "advance",
    "compiled_rollout",
    "control",
    "io_masks",
    "readings",
    "rollout_args",
    "rollout_bucket",
    "rollout_one",
    "rollout_program",
    "rollout_shape",
    "schedule",
    "step_keys",
    "without_sensors",
]


@flax.struct.dataclass
class RolloutOut:
    """Per-robot results of a rollout (a batch adds a leading axis)."""

    visited: Array  # bool [T, T] (tiles along x, tiles along y)
    unstable: Array  # bool []
    final_pos: Array  # float32 [3], chassis frame origin
    trajectory: Array  # float32 [P, 2], chassis xy every sim.trajectory_every seconds
    # float32 [], the chassis frame origin's lowest z, once per control step: a diagnostic of
    # contact softness (a solver short of iterations lets robots sink into the terrain)
    lowest_z: Array


def schedule(cfg: Config) -> tuple[int, int, int, int]:
    """(physics steps per control step, control steps, control steps per point, points)."""
    substeps = max(1, round(cfg.control.period / cfg.sim.dt))
    period = substeps * cfg.sim.dt
    n_control = max(1, round(cfg.sim.duration / period))
    per_point = max(1, min(n_control, round(cfg.sim.trajectory_every / period)))
    return substeps, n_control, per_point, math.ceil(n_control / per_point)


@dataclasses.dataclass(frozen=True)
class ReadingScales:
    """How raw joint and sensor values are scaled into controller inputs (``robot.*``)."""

    limb_range: float
    wheel_max_speed: float
    sensor_range: float

    @classmethod
    def of(cls, robot: RobotConfig) -> ReadingScales:
        return cls(robot.limb_range, robot.wheel_max_speed, robot.sensor_range)


@dataclasses.dataclass(frozen=True)
class TileGrid:
    """The exploration grid as the rollout reads it (see :func:`sqevo.sim.arena.tile_index`)."""

    size: float
    tiles: int


@dataclasses.dataclass(frozen=True)
class RolloutShape:
    """Everything a compiled rollout is specialised on besides its arguments' shapes.

    Compiled programs are keyed on this, not on the run config: runs that differ in seed,
    budget, controller rates or anything else that reaches the rollout as an argument (the
    models' physics data, the keys, :class:`~sqevo.control.homeokinesis.HKParams`) share one
    program. Build it with :func:`rollout_shape`.
    """

    k: int  # component slots of the bucket's robots
    substeps: int  # physics steps per control step
    n_control: int  # control steps
    per_point: int  # control steps per trajectory point
    n_points: int  # trajectory points
    solver_first_pass: int
    solver_tail: float
    solver_fixed: bool
    unstable_speed: float
    grid: TileGrid
    scales: ReadingScales
    cause_aware: bool  # control.causeaware != 0 (a static branch of hk.step)
    open_loop: bool  # fixed commands instead of the controller


def rollout_shape(k: int, cfg: Config, open_loop: bool = False) -> RolloutShape:
    """The static description of a K-slot bucket's rollout under ``cfg``."""
    substeps, n_control, per_point, n_points = schedule(cfg)
    return RolloutShape(
        k=int(k),
        substeps=substeps,
        n_control=n_control,
        per_point=per_point,
        n_points=n_points,
        solver_first_pass=cfg.sim.solver_first_pass,
        solver_tail=cfg.sim.solver_tail,
        solver_fixed=cfg.sim.solver_fixed_iterations,
        unstable_speed=cfg.sim.unstable_speed,
        grid=TileGrid(cfg.arena.size, cfg.arena.tiles),
        scales=ReadingScales.of(cfg.robot),
        cause_aware=cfg.control.causeaware != 0,
        open_loop=bool(open_loop),
    )


def readings(qpos: Array, qvel: Array, sensordata: Array, k: int, scales: ReadingScales) -> Array:
    """float32 [4K]: per slot q1, q2 (/ limb_range), qdot1 (/ wheel_max_speed), proximity.

    Shared by both backends: ``qpos``, ``qvel``, ``sensordata`` of one robot (MJX ``Data`` or
    MuJoCo C state), the free joint first, then two hinges per component slot.
    """
    if k == 0:
        return jnp.zeros((0,), jnp.float32)
    q = qpos[7 : 7 + 2 * k].reshape(k, 2) / scales.limb_range
    w = qvel[6 : 6 + 2 * k : 2] / scales.wheel_max_speed
    dist = sensordata[:k]
    prox = jnp.where(dist < 0, 0.0, jnp.clip(1.0 - dist / scales.sensor_range, 0.0, 1.0))
    return jnp.stack([q[:, 0], q[:, 1], w, prox], axis=1).reshape(-1).astype(jnp.float32)


def io_masks(in_select: Array, out_channel: Array) -> tuple[Array, Array]:
    """The controller's real input and output channels (bool [n_io] each)."""
    n_io = in_select.shape[0]
    in_mask = in_select >= 0
    out_mask = jnp.any(out_channel[None, :] == jnp.arange(n_io)[:, None], axis=1)
    return in_mask, out_mask


def control(
    hs: hk.HKState,
    sensed: Array,
    in_select: Array,
    out_channel: Array,
    out_scale: Array,
    key: RNGKey,
    command: Array,
    *,
    k: int,
    open_loop: bool,
    cause_aware: bool,
) -> tuple[hk.HKState, Array]:
    """One control step of one robot, for both backends: readings -> controller -> actuator
    targets (float [2K]). With ``open_loop`` the outputs are the fixed ``command``;
    ``cause_aware`` is ``control.causeaware != 0`` (static, see :func:`hk.step`)."""
    n_io = in_select.shape[0]
    in_mask, out_mask = io_masks(in_select, out_channel)
    x = jnp.where(in_mask, sensed[jnp.clip(in_select, 0, max(4 * k - 1, 0))] if k else 0.0, 0.0)
    if open_loop:  # static: the controller is not even traced
        hs_new, y = hs, jnp.clip(command, -1.0, 1.0) * out_mask
    else:
        hs_new, y = hk.step(hs, x, key, cause_aware=cause_aware)
    ctrl = jnp.where(out_channel >= 0, y[jnp.clip(out_channel, 0, n_io - 1)] * out_scale, 0.0)
    return hs_new, ctrl


def step_keys(key: RNGKey, shape: RolloutShape) -> Array:
    """The controller noise key of every control step [n_points * per_point] (both backends)."""
    return jax.random.split(key, shape.n_points * shape.per_point)


def rollout_one(
    m: mjx.Model,
    in_select: Array,
    out_channel: Array,
    out_scale: Array,
    key: RNGKey,
    command: Array,
    params: hk.HKParams,
    *,
    shape: RolloutShape,
) -> RolloutOut:
    """Simulates one robot of a bucket of K-component robots for ``sim.duration`` seconds.

    ``params`` are the robot's controller hyperparameters (traced: a batch may give each robot
    its own). With ``shape.open_loop`` the controller is replaced by the fixed outputs
    ``command`` [2 * max_components] (clipped to [-1, 1]); otherwise ``command`` is ignored.
    """
    k, substeps, n_control = shape.k, shape.substeps, shape.n_control
    per_point, n_points, arena = shape.per_point, shape.n_points, shape.grid
    n_io = in_select.shape[0]
    hs = hk.init(n_io, n_io, *io_masks(in_select, out_channel), params=params)
    d = mjx.forward(m, mjx.make_data(m))
    start_tile = tile_index(d.qpos[:2], arena)
    visited = jnp.zeros((arena.tiles, arena.tiles), bool).at[start_tile[0], start_tile[1]].set(True)

    def control_step(carry, inputs):
        d, hs, visited, bad, lowest = carry
        t, step_key = inputs
        sensed = readings(d.qpos, d.qvel, d.sensordata, k, shape.scales)
        hs_new, ctrl = control(
            hs,
            sensed,
            in_select,
            out_channel,
            out_scale,
            step_key,
            command,
            k=k,
            open_loop=shape.open_loop,
            cause_aware=shape.cause_aware,
        )
        d_new = advance(
            m,
            d.replace(ctrl=ctrl),
            substeps,
            shape.solver_first_pass,
            shape.solver_tail,
            shape.solver_fixed,
        )
        finite = jnp.all(jnp.isfinite(d_new.qpos)) & jnp.all(jnp.isfinite(d_new.qvel))
        fast = jnp.max(jnp.abs(jnp.where(jnp.isfinite(d_new.qvel), d_new.qvel, 0.0)), initial=0.0)
        active = t < n_control  # the last chunk may run past the end: those steps are ignored
        bad_new = bad | (active & (~finite | (fast > shape.unstable_speed)))
        moves = active & ~bad_new  # an unstable robot stays frozen where it last was sane
        d = jax.tree.map(lambda new, old: jnp.where(moves, new, old), d_new, d)
        hs = jax.tree.map(lambda new, old: jnp.where(moves, new, old), hs_new, hs)
        tile = tile_index(d.qpos[:2], arena)
        visited = visited.at[tile[0], tile[1]].set(visited[tile[0], tile[1]] | moves)
        lowest = jnp.where(moves, jnp.minimum(lowest, d.qpos[2]), lowest)
        return (d, hs, visited, bad_new, lowest), None

    def chunk(carry, inputs):
        carry, _ = jax.lax.scan(control_step, carry, inputs)
        return carry, carry[0].qpos[:2]

    steps = jnp.arange(n_points * per_point).reshape(n_points, per_point)
    keys = step_keys(key, shape).reshape(n_points, per_point)
    carry = (d, hs, visited, jnp.bool_(False), d.qpos[2])
    (d, _, visited, bad, lowest), trajectory = jax.lax.scan(chunk, carry, (steps, keys))
    return RolloutOut(
        visited=visited,
        unstable=bad,
        final_pos=d.qpos[:3].astype(jnp.float32),
        trajectory=trajectory.astype(jnp.float32),
        lowest_z=lowest.astype(jnp.float32),
    )


def without_sensors(m: mjx.Model) -> mjx.Model:
    """The model with its sensors switched off (the substeps between two readings)."""
    return m.replace(opt=m.opt.replace(disableflags=m.opt.disableflags | mjx.DisableBit.SENSOR))


def advance(
    m: mjx.Model,
    d: mjx.Data,
    substeps: int,
    first_pass: int = 0,
    tail: float = 0.05,
    fixed: bool = False,
) -> mjx.Data:
    """``substeps`` physics steps, the rangefinders evaluated once, after the last.

    ``first_pass``, ``tail`` and ``fixed`` are ``sim.solver_first_pass``, ``sim.solver_tail``
    and ``sim.solver_fixed_iterations``: the Newton solve settings of :mod:`sqevo.sim.solver`
    (0, _, False: the plain ``mjx.step``).

    The controller reads the sensors once per control step, so the substeps skip them
    (docs/performance.md: eight rays against every geom each step). ``mjx.step`` leaves the
    kinematics of its forward pass (before integration) in ``d``, and a sensor reads only
    those, so ``sensor_pos`` afterwards gives what the last step itself would have written.
    """
    quiet = without_sensors(m)
    step = functools.partial(physics.step, first_pass=first_pass, tail=tail, fixed=fixed)
    d = jax.lax.fori_loop(0, substeps, lambda _, dd: step(quiet, dd), d)
    return mjx.sensor_pos(m, d)


_COMPILED: dict = {}


def compiled_rollout(shape: RolloutShape, env: str, in_axes: mjx.Model, mesh):
    """jit(shard_map(vmap(rollout_one))) for a bucket of robots in one arena.

    Takes (model, in_select, out_channel, out_scale, key_data, commands, params) laid out on
    ``mesh`` (:func:`sqevo.sim.devices.robot_mesh`; use :func:`rollout_bucket`, which places
    them); ``key_data`` is ``jax.random.key_data`` of the robots' keys and ``params`` the
    robots' :class:`HKParams` rows. Each device runs the vmapped rollout on its slice of the
    batch. Cached per (shape, env, mesh) only: the bucket's ``in_axes`` is fixed by the
    structure (see ``sqevo.sim.bucket.BATCHED_FIELDS``), so it is the same for every bucket of
    that key, and every other setting reaches the program as data.
    """
    cache_key = (shape, env, mesh)
    if cache_key not in _COMPILED:

        def mjx_rollout(m, in_select, out_channel, out_scale, key_data, commands, params):
            one = functools.partial(rollout_one, shape=shape)
            axes = (in_axes, 0, 0, 0, 0, 0, 0)
            keys = jax.random.wrap_key_data(key_data)
            return jax.vmap(one, in_axes=axes)(
                m, in_select, out_channel, out_scale, keys, commands, params
            )

        specs = _arg_specs(in_axes)
        # check_vma off: MJX's solver has conds whose branches mix per-device and shared values
        sharded = jax.shard_map(
            mjx_rollout, mesh=mesh, in_specs=specs, out_specs=devices.BATCH, check_vma=False
        )
        _COMPILED[cache_key] = jax.jit(sharded)
    return _COMPILED[cache_key]


def _arg_specs(in_axes: mjx.Model) -> tuple:
    """How the rollout's arguments lie on the mesh: the model's batched fields and every
    per-robot argument split by robot, the model's shared fields on every device."""
    batch = devices.BATCH
    return (devices.batch_specs(in_axes), batch, batch, batch, batch, batch, batch)


def rollout_args(bucket, keys: RNGKey, commands, params: hk.HKParams, mesh) -> tuple:
    """The arguments of :func:`compiled_rollout` for a bucket, placed on ``mesh``.

    ``keys`` [B], ``commands`` [B, 2 * max_components] and ``params`` (HKParams of [B] rows)
    follow the bucket's (padded) rows.
    """
    host = (
        bucket.model,
        bucket.in_select,
        bucket.out_channel,
        bucket.out_scale,
        jax.random.key_data(keys),
        commands,
        params,
    )
    return devices.place(host, _arg_specs(bucket.in_axes), mesh)


_SHAPES_SEEN: set = set()


def rollout_program(
    bucket,
    keys: RNGKey,
    commands,
    env: str,
    cfg: Config,
    open_loop: bool = False,
    params: hk.HKParams | None = None,
) -> tuple:
    """The compiled rollout of a bucket and its placed arguments: ``run(*args)`` dispatches it
    (``run.lower(*args)`` and ``run.trace(*args)`` inspect it).

    ``keys`` [B], ``commands`` [B, 2 * max_components] and ``params`` (HKParams of [B] rows;
    ``cfg.control`` for every robot when omitted) follow the bucket's (padded) rows.
    """
    mesh = devices.robot_mesh(cfg)
    run = compiled_rollout(
        rollout_shape(bucket.n_components, cfg, open_loop), env, bucket.in_axes, mesh
    )
    if params is None:
        params = hk.params_from_config(cfg.control, int(keys.shape[0]))
    return run, rollout_args(bucket, keys, commands, params, mesh)


def rollout_bucket(
    bucket,
    keys: RNGKey,
    commands,
    env: str,
    cfg: Config,
    open_loop: bool,
    params: hk.HKParams | None = None,
):
    """Dispatches a bucket's rollout on the robot mesh; returns the (global) RolloutOut.

    Arguments as :func:`rollout_program`. The call compiles (or loads from the compilation
    cache) on a shape's first use, before it returns: that is said in the log, since it can
    take minutes and shows no other progress.
    """
    run, args = rollout_program(bucket, keys, commands, env, cfg, open_loop, params)
    shape = (run, int(keys.shape[0]))
    if shape not in _SHAPES_SEEN:
        _SHAPES_SEEN.add(shape)
        log.info(
            "preparing the MJX rollout for %d robots with %d components (XLA compiles a "
            "shape on first use, or loads it from the compilation cache)",
            shape[1],
            bucket.n_components,
        )
    return run(*args)
