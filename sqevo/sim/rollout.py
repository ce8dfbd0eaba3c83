"""The MJX engine: one jitted ``lax.scan`` per bucket, behind the backend interface.

Each control step reads the robot's inputs, runs the homeokinetic controller, sets the actuator
targets and advances ``round(control.period / sim.dt)`` physics steps; the tile grid, the
instability flag and an optional subsampled trajectory ride in the carry. The control step is
written for one robot and vmapped over the bucket (the model's batched fields follow
``Bucket.in_axes``); the scans run over time outside it.
"""

from __future__ import annotations

import atexit
import concurrent.futures
import functools
import logging
import os
import queue
import threading
from typing import Any, cast

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh
from jax.stages import Wrapped
from mujoco import mjx

from sqevo.config import Config
from sqevo.registry import BACKENDS
from sqevo.sim import devices
from sqevo.sim import solver as physics
from sqevo.sim.arena import tile_index
from sqevo.sim.bucket import Bucket, build_bucket
from sqevo.sim.closed_loop import (
    RolloutOut,
    RolloutShape,
    control,
    init_controller,
    readings,
    rollout_shape,
    schedule,
    step_keys,
)
from sqevo.sim.jobs import DevicePart, ThreadPart
from sqevo.sim.robot import RobotSpec
from sqevo.types import Array, ArrayLike, PyTree, RNGKey
from sqevo.utils import pad_rows

log = logging.getLogger(__name__)

__all__ = [
    "MJXBackend",
    "advance",
    "compiled_rollout",
    "data_template",
    "rollout_args",
    "rollout_batch",
    "rollout_bucket",
    "rollout_program",
    "without_sensors",
]

# a robot's scan carry: its data, controller state, visited tiles, unstable flag, lowest z
_Carry = tuple[mjx.Data, PyTree, Array, Array, Array]


def rollout_batch(
    m: mjx.Model,
    in_axes: mjx.Model,
    in_select: Array,
    out_channel: Array,
    out_scale: Array,
    keys: RNGKey,
    commands: Array,
    params: PyTree,
    template: mjx.Data | None = None,
    *,
    shape: RolloutShape,
) -> RolloutOut:
    """Simulates a bucket of K-component robots for ``sim.duration`` seconds.

    ``m`` is the bucket's model, batched along the fields ``in_axes`` marks; every other
    argument has one row per robot: ``keys`` [B], ``commands`` [B, 2 * max_components] and the
    controller hyperparameters ``params`` (traced: each robot may have its own). ``template``
    is MuJoCo Warp's fresh data for the batch (:func:`data_template`; None on MJX's own
    engine, whose data each robot makes itself). With
    ``shape.open_loop`` the controller is replaced by the fixed outputs ``commands`` (clipped to
    [-1, 1]); otherwise they are ignored.

    The loops run over the batch: each control step is one robot's step vmapped. (Vmapping a
    whole scanned rollout instead computes the same values, but JAX then batches every loop
    body by fixed-point iteration over which carries are batched, once per nesting level:
    it traced twice as long, ~10 s against ~5 s for 8-component robots on two CPU cores.)
    """
    k, substeps, n_control = shape.k, shape.substeps, shape.n_control
    per_point, n_points, arena = shape.per_point, shape.n_points, shape.grid

    def start(m: mjx.Model, in_select: Array, out_channel: Array, params: PyTree) -> _Carry:
        hs = init_controller(shape.controller, in_select, out_channel, params)
        fresh = mjx.make_data(m) if template is None else template.replace(qpos=m.qpos0)
        d = mjx.forward(m, fresh)
        tile = tile_index(d.qpos[:2], arena)
        visited = jnp.zeros((arena.tiles, arena.tiles), bool).at[tile[0], tile[1]].set(True)
        return d, hs, visited, jnp.bool_(False), d.qpos[2]

    def robot_step(
        m: mjx.Model,
        in_select: Array,
        out_channel: Array,
        out_scale: Array,
        command: Array,
        carry: _Carry,
        t: Array,
        step_key: RNGKey,
    ) -> _Carry:  # one control step of one robot
        d, hs, visited, bad, lowest = carry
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
            controller=shape.controller,
        )
        d_new = advance(
            _parked_model(m, bad),
            _parked(d.replace(ctrl=ctrl), bad),
            substeps,
            shape.solver_first_pass,
            shape.solver_tail,
            shape.solver_fixed,
            shape.mjx_impl,
        )
        finite = jnp.all(jnp.isfinite(d_new.qpos)) & jnp.all(jnp.isfinite(d_new.qvel))
        fast = jnp.max(jnp.abs(jnp.where(jnp.isfinite(d_new.qvel), d_new.qvel, 0.0)), initial=0.0)
        active = t < n_control  # the last chunk may run past the end: those steps are ignored
        broken = ~finite | (fast > shape.unstable_speed)
        if shape.mjx_impl == "warp":  # static
            # MuJoCo Warp drops what its arrays cannot hold (a robot then falls through the
            # floor): a robot whose step ran out of contacts or rows is flagged like an
            # unstable one (the contact pool is the batch's, so its overflow flags them all)
            broken = broken | ((d_new._impl.overflow & _WARP_OVERFLOW) != 0)
        bad_new = bad | (active & broken)
        moves = active & ~bad_new  # an unstable robot stays frozen where it last was sane
        # Data.where keeps MuJoCo Warp's pooled contact arrays whole (for MJX's own engine it is
        # this same select on every field)
        d = d_new.where(~moves, d)
        hs = jax.tree.map(lambda new, old: jnp.where(moves, new, old), hs_new, hs)
        tile = tile_index(d.qpos[:2], arena)
        visited = visited.at[tile[0], tile[1]].set(visited[tile[0], tile[1]] | moves)
        lowest = jnp.where(moves, jnp.minimum(lowest, d.qpos[2]), lowest)
        return d, hs, visited, bad_new, lowest

    batch_step = jax.vmap(robot_step, in_axes=(in_axes, 0, 0, 0, 0, 0, None, 0))

    def control_step(carry: _Carry, inputs: tuple[Array, RNGKey]) -> tuple[_Carry, None]:
        t, step_key = inputs
        carry = batch_step(m, in_select, out_channel, out_scale, commands, carry, t, step_key)
        return carry, None

    def chunk(carry: _Carry, inputs: tuple[Array, RNGKey]) -> tuple[_Carry, Array]:
        carry, _ = jax.lax.scan(control_step, carry, inputs)
        return carry, carry[0].qpos[:, :2]

    carry = jax.vmap(start, in_axes=(in_axes, 0, 0, 0))(m, in_select, out_channel, params)
    steps = jnp.arange(shape.n_steps).reshape(n_points, per_point)
    # [B, steps] -> [points, per point, B]: the scans run over time, each step over the batch
    step_key = jax.vmap(step_keys, in_axes=(0, None))(keys, shape.n_steps)
    step_key = jnp.moveaxis(step_key, 0, 1).reshape(n_points, per_point, -1)
    (d, _, visited, bad, lowest), trajectory = jax.lax.scan(chunk, carry, (steps, step_key))
    return RolloutOut(
        visited=visited,
        unstable=bad,
        final_pos=d.qpos[:, :3].astype(jnp.float32),
        trajectory=jnp.moveaxis(trajectory, 0, 1).astype(jnp.float32),
        lowest_z=lowest.astype(jnp.float32),
    )


def without_sensors(m: mjx.Model) -> mjx.Model:
    """The model with its sensors switched off (the substeps between two readings)."""
    return m.replace(opt=m.opt.replace(disableflags=m.opt.disableflags | mjx.DisableBit.SENSOR))


# MuJoCo Warp's overflow bits (mujoco_warp's OverflowType) for arrays too small: constraint
# rows (NEFC 1, NJMAX_NNZ 2), contacts (BROADPHASE 4, NARROWPHASE 8, CCD 16) and height-field
# candidates (HFIELD 32); not the iteration caps (which MJX's own engine has too, silently)
_WARP_OVERFLOW = 1 | 2 | 4 | 8 | 16 | 32

# how far above the arena's centre a flagged robot is put for the step whose result is thrown
# away (see _parked): far beyond any arena's floor relief, and the centre is where every
# arena's walls (planes) are furthest
_PARK_HEIGHT = 100.0


def _parked(d: mjx.Data, bad: Array) -> mjx.Data:
    """The physics input of a robot: ``d`` itself, or, once it is flagged unstable (``bad``),
    its last sane pose moved ``_PARK_HEIGHT`` m above the arena's centre, at rest, motors off.

    A flagged robot stays frozen (its steps' results are discarded), but under vmap its step
    still runs, and stepping it from its last sane state re-runs its explosion every control
    step: the Newton loop and its line search then run to their limits, and every robot of the
    batch waits for it (a vmapped while loop stops when its last robot does). Out of contact,
    at rest and without actuator forces (:func:`_parked_model`) its solve converges at once.
    Only inputs that ``mjx.step`` recomputes the rest from change, and only for flagged
    robots: with the plain solve every other robot's result is bit for bit what it was. With
    the two-pass solve (``sim.solver_first_pass`` > 0) a parked robot no longer takes one of
    the tail's full solves, which then goes to the next robot furthest from converged.
    """
    # the free joint comes first: qpos[:3] is the chassis position
    lifted = d.qpos.at[:3].set(jnp.array([0.0, 0.0, _PARK_HEIGHT], d.qpos.dtype))
    return d.replace(
        qpos=jnp.where(bad, lifted, d.qpos),
        qvel=jnp.where(bad, 0.0, d.qvel),
        qacc_warmstart=jnp.where(bad, 0.0, d.qacc_warmstart),
        ctrl=jnp.where(bad, 0.0, d.ctrl),
    )


def _parked_model(m: mjx.Model, bad: Array) -> mjx.Model:
    """One robot's model, with no actuator gain or bias once it is flagged (``bad``): no
    actuator force whatever its state (positive velocity feedback re-explodes a robot from
    rest)."""
    return m.replace(
        actuator_gainprm=jnp.where(bad, 0.0, m.actuator_gainprm),
        actuator_biasprm=jnp.where(bad, 0.0, m.actuator_biasprm),
    )


# MuJoCo Warp data templates by model structure and sizes: buckets of one slot count in one
# arena share the structure (sqevo.sim.bucket), so a study's jobs reuse one template
_TEMPLATES: dict[tuple[Any, str, int, int, int], mjx.Data] = {}


def data_template(bucket: Bucket, env: str, shape: RolloutShape, n_robots: int) -> mjx.Data | None:
    """MuJoCo Warp's fresh ``mjx.Data`` for ``n_robots`` robots of a bucket (one device's
    share), its contact arrays pooled over them (``sim.warp_contacts`` each); None for MJX's
    own engine. MJX makes Warp data only from a MuJoCo model (the bucket's first robot), so it
    is made on the host and passed to the rollout, each robot then taking its own ``qpos0``;
    nothing else in it depends on the robot (the poses of the arena's geoms, fixed from here
    on, are every robot's), so the buckets of one model structure in one arena share it."""
    if shape.mjx_impl == "jax":
        return None
    if bucket.mj_model is None:
        raise ValueError("sim.mjx_impl=warp needs the bucket's MuJoCo model (build_bucket)")
    if bucket.mj_model.nmocap or bucket.mj_model.neq:
        raise ValueError(
            "sim.mjx_impl=warp: models with mocap bodies or equality constraints are not "
            "supported (the shared data template would give every robot the first one's)"
        )
    key = (jax.tree.structure(bucket.in_axes), env, n_robots, shape.warp_contacts, shape.warp_rows)
    if key not in _TEMPLATES:
        if len(_TEMPLATES) >= 8:  # a run has a few bucket shapes; the arrays are large
            _TEMPLATES.clear()
        _TEMPLATES[key] = mjx.make_data(
            bucket.mj_model,
            device=jax.local_devices(backend="cpu")[0],
            impl="warp",
            naconmax=n_robots * shape.warp_contacts,
            njmax=shape.warp_rows,
        )
    return _TEMPLATES[key]


def advance(
    m: mjx.Model,
    d: mjx.Data,
    substeps: int,
    first_pass: int = 0,
    tail: float = 0.05,
    fixed: bool = False,
    impl: str = "jax",
) -> mjx.Data:
    """``substeps`` physics steps, the rangefinders evaluated once, after the last.

    ``first_pass``, ``tail`` and ``fixed`` are ``sim.solver_first_pass``, ``sim.solver_tail``
    and ``sim.solver_fixed_iterations``: the Newton solve settings of :mod:`sqevo.sim.solver`
    (0, _, False: the plain ``mjx.step``). With ``impl`` warp (``sim.mjx_impl``) every substep
    is a plain ``mjx.step`` with its sensors: MJX evaluates sensors apart only on its own
    engine.

    The controller reads the sensors once per control step, so the substeps skip them
    (docs/performance.md: eight rays against every geom each step). ``mjx.step`` leaves the
    kinematics of its forward pass (before integration) in ``d``, and a sensor reads only
    those, so ``sensor_pos`` afterwards gives what the last step itself would have written.
    """
    if impl == "warp":
        return jax.lax.fori_loop(0, substeps, lambda _, dd: mjx.step(m, dd), d)
    quiet = without_sensors(m)
    step = functools.partial(physics.step, first_pass=first_pass, tail=tail, fixed=fixed)
    d = jax.lax.fori_loop(0, substeps, lambda _, dd: step(quiet, dd), d)
    return mjx.sensor_pos(m, d)


_COMPILED: dict[tuple[RolloutShape, str, Mesh, Any], Wrapped] = {}


def compiled_rollout(shape: RolloutShape, env: str, in_axes: mjx.Model, mesh: Mesh) -> Wrapped:
    """jit(shard_map(rollout_batch)) for a bucket of robots in one arena.

    Takes (model, in_select, out_channel, out_scale, key_data, commands, params, template)
    laid out on
    ``mesh`` (:func:`sqevo.sim.devices.robot_mesh`; use :func:`rollout_bucket`, which places
    them); ``key_data`` is ``jax.random.key_data`` of the robots' keys and ``params`` the
    robots' controller params rows. Each device runs the vmapped rollout on its slice of the
    batch. Cached per (shape, env, mesh) and the model's static structure: which fields are
    batched is fixed (``sqevo.sim.bucket.BATCHED_FIELDS``), but the model's static options
    (Newton and line-search iterations, the contact cap's array sizes) are tree metadata that
    the shard_map specs must match, so buckets built under other such settings in one process
    get their own program, as ``jit`` would retrace for them anyway. Every other setting
    reaches the program as data.
    """
    cache_key = (shape, env, mesh, jax.tree.structure(in_axes))
    if cache_key not in _COMPILED:

        def mjx_rollout(
            m: mjx.Model,
            in_select: Array,
            out_channel: Array,
            out_scale: Array,
            key_data: Array,
            commands: Array,
            params: PyTree,
            template: mjx.Data | None,
        ) -> RolloutOut:
            keys = jax.random.wrap_key_data(key_data)
            return rollout_batch(
                m,
                in_axes,
                in_select,
                out_channel,
                out_scale,
                keys,
                commands,
                params,
                template,
                shape=shape,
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
    # MuJoCo Warp's data template: one per device, whole (each device has as many robots)
    return (devices.batch_specs(in_axes), batch, batch, batch, batch, batch, batch, devices.SHARED)


def rollout_args(
    bucket: Bucket,
    keys: RNGKey,
    commands: ArrayLike,
    params: PyTree,
    mesh: Mesh,
    template: mjx.Data | None = None,
) -> tuple:
    """The arguments of :func:`compiled_rollout` for a bucket, placed on ``mesh``.

    ``keys`` [B], ``commands`` [B, 2 * max_components] and ``params`` (controller params of
    [B] rows) follow the bucket's (padded) rows; ``template`` is :func:`data_template`'s.
    """
    host = (
        bucket.model,
        bucket.in_select,
        bucket.out_channel,
        bucket.out_scale,
        jax.random.key_data(keys),
        commands,
        params,
        template,
    )
    return devices.place(host, _arg_specs(bucket.in_axes), mesh)


_SHAPES_SEEN: set = set()


def rollout_program(
    bucket: Bucket,
    keys: RNGKey,
    commands: ArrayLike,
    env: str,
    cfg: Config,
    open_loop: bool = False,
    params: PyTree | None = None,
) -> tuple[Wrapped, tuple]:
    """The compiled rollout of a bucket and its placed arguments: ``run(*args)`` dispatches it
    (``run.lower(*args)`` and ``run.trace(*args)`` inspect it).

    ``keys`` [B], ``commands`` [B, 2 * max_components] and ``params`` (controller params of
    [B] rows; ``cfg.control`` for every robot when omitted) follow the bucket's (padded) rows.
    """
    mesh = devices.robot_mesh(cfg)
    shape = rollout_shape(bucket.n_components, cfg, open_loop)
    run = compiled_rollout(shape, env, bucket.in_axes, mesh)
    if params is None:
        params = shape.controller.params(cfg.control, int(keys.shape[0]))
    template = data_template(bucket, env, shape, int(keys.shape[0]) // mesh.size)
    return run, rollout_args(bucket, keys, commands, params, mesh, template)


def rollout_bucket(
    bucket: Bucket,
    keys: RNGKey,
    commands: ArrayLike,
    env: str,
    cfg: Config,
    open_loop: bool,
    params: PyTree | None = None,
) -> RolloutOut:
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


class MJXBackend:
    """``sim.backend=mjx``: each bucket stacked into one batched ``mjx.Model`` (padded to a size
    of ``sim.batch_sizes``) and simulated by one compiled rollout on the robot mesh."""

    name = "mjx"

    def build(self, specs: list[RobotSpec], env: str, cfg: Config) -> Bucket:
        return build_bucket(specs, env, cfg)

    def dispatch(
        self,
        bucket: object,
        keys: RNGKey,
        commands: np.ndarray,
        params: PyTree,
        env: str,
        cfg: Config,
        open_loop: bool,
    ) -> DevicePart | ThreadPart:
        bucket = cast(Bucket, bucket)  # what build returned
        n, size = int(keys.shape[0]), len(bucket.in_select)
        pad = lambda tree: pad_rows(tree, size)  # noqa: E731 - padding repeats the first robot
        args = (bucket, pad(keys), pad(commands), env, cfg, open_loop, pad(params))
        log.debug("bucket K=%d: %d robots (padded to %d) dispatched", bucket.n_components, n, size)
        _, n_control, _, _ = schedule(cfg)
        if cfg.sim.dispatch_thread:
            return ThreadPart(_dispatch_pool().submit(rollout_bucket, *args), n, n_control)
        return DevicePart(rollout_bucket(*args), n, n_control)


class _DispatchThread:
    """One daemon thread that makes the rollout calls in the order they were dispatched.

    At exit (``close``, registered with atexit) the calls not yet started are cancelled and the
    one running is waited for: an XLA call still running while the interpreter finalises
    aborts the process (seen on a CPU: SIGABRT instead of the exit status). A
    ThreadPoolExecutor would also run every queued call first. Ctrl-C in ``train`` and
    ``study`` leaves with ``os._exit`` and waits for nothing."""

    def __init__(self) -> None:
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._idle = threading.Event()
        self._idle.set()
        self._closed = False
        threading.Thread(target=self._work, name="sqevo-dispatch", daemon=True).start()
        atexit.register(self.close)

    def submit(self, fn: Any, *args: Any) -> concurrent.futures.Future:
        future: concurrent.futures.Future = concurrent.futures.Future()
        self._queue.put((future, fn, args))
        return future

    def close(self) -> None:
        with self._lock:
            self._closed = True
        while True:
            try:
                future, _, _ = self._queue.get_nowait()
            except queue.Empty:
                break
            future.cancel()
        self._idle.wait()

    def _work(self) -> None:
        while True:
            future, fn, args = self._queue.get()
            with self._lock:
                if self._closed or not future.set_running_or_notify_cancel():
                    future.cancel()
                    continue  # cancelled, or the interpreter is exiting
                self._idle.clear()
            try:
                future.set_result(fn(*args))
            except BaseException as exc:  # noqa: BLE001 - handed to whoever reads the result
                future.set_exception(exc)
            finally:
                self._idle.set()


@functools.cache
def _dispatch_pool() -> _DispatchThread:
    return _DispatchThread()


def _after_fork_in_child() -> None:
    # the child inherits the object (and its atexit hook) but not its thread: the old one
    # holds no call to wait for there, and the child starts its own
    if _dispatch_pool.cache_info().currsize:
        old = _dispatch_pool()
        old._closed = True
        old._idle.set()
    _dispatch_pool.cache_clear()


os.register_at_fork(after_in_child=_after_fork_in_child)


BACKENDS.register(MJXBackend())
