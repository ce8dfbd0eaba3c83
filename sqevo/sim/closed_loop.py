"""The closed loop both engines share: schedule, readings, control step, tiles, result type.

Nothing here depends on the engine: the MJX rollout (:mod:`sqevo.sim.rollout`) and the C
engine (:mod:`sqevo.sim.native`) call these same functions, so the controller, the readings,
the noise keys and the score are implemented once. A :class:`RolloutShape` is the static
description of one bucket's closed loop (what compiled programs are keyed on); everything else
reaches them as data.
"""

from __future__ import annotations

import dataclasses
import math

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from sqevo.config import Config, RobotConfig
from sqevo.control import Controller, controller_of
from sqevo.encoders.grid import LIMB, SENSOR, WHEEL
from sqevo.sim.robot import RobotSpec
from sqevo.types import Array, PyTree, RNGKey

__all__ = [
    "ReadingScales",
    "RolloutOut",
    "RolloutShape",
    "TileGrid",
    "control",
    "controller_io",
    "init_controller",
    "io_masks",
    "readings",
    "rollout_shape",
    "schedule",
    "step_keys",
]


@flax.struct.dataclass
class RolloutOut:
    """Per-robot results of a rollout (a batch adds a leading axis): jax arrays from the MJX
    rollout, numpy arrays from the C engine and once fetched to the host."""

    visited: Array | np.ndarray  # bool [T, T] (tiles along x, tiles along y)
    unstable: Array | np.ndarray  # bool []
    final_pos: Array | np.ndarray  # float32 [3], chassis frame origin
    trajectory: Array | np.ndarray  # float32 [P, 2], chassis xy every sim.trajectory_every s
    # float32 [], the chassis frame origin's lowest z, once per control step: a diagnostic of
    # contact softness (a solver short of iterations lets robots sink into the terrain)
    lowest_z: Array | np.ndarray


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
    models' physics data, the keys, the controller's params) share one program. Both engines
    read their schedule and closed loop from it. Build it with :func:`rollout_shape`.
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
    controller: Controller  # static (hashable); its hyperparameters are arguments
    open_loop: bool  # fixed commands instead of the controller
    mjx_impl: str = "jax"  # MJX's engine: jax or warp (sim.mjx_impl)
    warp_contacts: int = 0  # with warp: contacts allocated per robot (sim.warp_contacts)
    warp_rows: int = 0  # with warp: constraint rows per robot (sim.warp_rows); 0 on jax

    @property
    def n_steps(self) -> int:
        """Control steps simulated, the last chunk's overrun included (``n_points * per_point``)."""
        return self.n_points * self.per_point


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
        controller=controller_of(cfg.control),
        open_loop=bool(open_loop),
        mjx_impl=cfg.sim.mjx_impl,
        # MuJoCo Warp's array sizes shape its program only: on MJX's own engine they would
        # only split the compiled-program cache
        **(
            {"warp_contacts": cfg.sim.warp_contacts, "warp_rows": cfg.sim.warp_rows}
            if cfg.sim.mjx_impl == "warp"
            else {}
        ),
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


def init_controller(
    controller: Controller, in_select: Array, out_channel: Array, params: PyTree
) -> PyTree:
    """One robot's controller state, its channels from the robot's wiring."""
    return controller.init(*io_masks(in_select, out_channel), params)


def control(
    hs: PyTree,
    sensed: Array,
    in_select: Array,
    out_channel: Array,
    out_scale: Array,
    key: RNGKey,
    command: Array,
    *,
    k: int,
    open_loop: bool,
    controller: Controller,
) -> tuple[PyTree, Array]:
    """One control step of one robot, for both backends: readings -> controller -> actuator
    targets (float [2K]). With ``open_loop`` the outputs are the fixed ``command``."""
    n_io = in_select.shape[0]
    in_mask, out_mask = io_masks(in_select, out_channel)
    x = jnp.where(in_mask, sensed[jnp.clip(in_select, 0, max(4 * k - 1, 0))] if k else 0.0, 0.0)
    if open_loop:  # static: the controller is not even traced
        hs_new, y = hs, jnp.clip(command, -1.0, 1.0) * out_mask
    else:
        hs_new, y = controller.step(hs, x, key)
    ctrl = jnp.where(out_channel >= 0, y[jnp.clip(out_channel, 0, n_io - 1)] * out_scale, 0.0)
    return hs_new, ctrl


def step_keys(key: RNGKey, n_steps: int) -> Array:
    """The controller noise key of every control step [n_steps] (both backends; ``n_steps`` is
    :attr:`RolloutShape.n_steps`)."""
    return jax.random.split(key, n_steps)


def controller_io(spec: RobotSpec, cfg: Config) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """How the controller's padded channels map onto one robot (the wiring :func:`readings`
    and :func:`control` use).

    The controller has ``2 * grid.max_components`` inputs and outputs. Readings are gathered
    per slot i as ``[q1 / limb_range, q2 / limb_range, qdot1 / wheel_max_speed, proximity]``
    (``4 K`` values); inputs take limb angles (2 per limb), wheel speeds (1 per wheel) and
    proximities (1 per sensor), in slot order.

    Returns:
      in_select: int32 [2 * max_components], index into the readings or -1 (padded channel);
      out_channel: int32 [2 K], the output channel driving each actuator, or -1 (held at 0);
      out_scale: float32 [2 K], output-to-target scale (rad/s for wheels, rad for limbs).
    """
    n_io = 2 * cfg.grid.max_components
    rc = cfg.robot
    in_select = np.full(n_io, -1, np.int32)
    out_channel = np.full(2 * len(spec.slots), -1, np.int32)
    out_scale = np.zeros(2 * len(spec.slots), np.float32)
    n_in = n_out = 0
    for i, s in enumerate(spec.slots):
        if s.kind == LIMB:
            in_select[n_in : n_in + 2] = (4 * i, 4 * i + 1)
            n_in += 2
            out_channel[2 * i : 2 * i + 2] = (n_out, n_out + 1)
            out_scale[2 * i : 2 * i + 2] = rc.limb_range
            n_out += 2
        elif s.kind == WHEEL:
            in_select[n_in] = 4 * i + 2
            n_in += 1
            out_channel[2 * i] = n_out
            out_scale[2 * i] = rc.wheel_max_speed
            n_out += 1
        elif s.kind == SENSOR:
            in_select[n_in] = 4 * i + 3
            n_in += 1
    return in_select, out_channel, out_scale
