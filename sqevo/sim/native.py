"""The ``mujoco`` backend: the MuJoCo C engine, threaded over robots, closed loop with the HKC.

MJX is the GPU path; on a CPU the C engine is far faster (docs/performance.md: ≈200k
robot-steps/s on two cores against ≈3k for MJX). This backend simulates the same MJCF robots
and arenas as MJX:

- each control period, one ``mujoco.rollout.rollout`` call advances every robot of a bucket by
  ``control.period / sim.dt`` physics steps on a persistent thread pool (the GIL is released);
- in between, the controller runs for the whole bucket as one jitted, vmapped call of
  :func:`sqevo.sim.rollout.control` — the same function, readings and noise keys as the MJX
  rollout, so nothing about the controller or the score is implemented twice;
- tiles, trajectory points and the instability rule are those of the MJX path: a robot whose
  state turns non-finite, whose |qvel| exceeds ``sim.unstable_speed``, or which MuJoCo resets
  after a numerical failure (its clock jumps back) is frozen where it last was sane and scores 0.

``submit`` runs a bucket's closed loop in a worker thread, so the caller can build the next
bucket while this one simulates, as with MJX's asynchronous dispatch.
"""

from __future__ import annotations

import concurrent.futures
import functools
import os
from collections.abc import Callable
from typing import cast

import jax
import jax.numpy as jnp
import mujoco
import mujoco.rollout
import numpy as np

from sqevo.config import Config
from sqevo.control import Controller
from sqevo.registry import BACKENDS
from sqevo.sim.bucket import padded_size, slot_count
from sqevo.sim.closed_loop import (
    ReadingScales,
    RolloutOut,
    control,
    controller_io,
    init_controller,
    readings,
    rollout_shape,
    schedule,
    step_keys,
)
from sqevo.sim.jobs import Cancelled, FuturePart, StepCounter
from sqevo.sim.robot import RobotSpec, compile_models
from sqevo.types import Array, PyTree, RNGKey
from sqevo.utils import pad_rows

__all__ = ["NativeBackend", "NativeBucket", "executor", "rollout_native", "threads"]

_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS


def threads(cfg: Config) -> int:
    """Worker threads for the C engine: ``sim.threads``, or every core when it is 0."""
    return cfg.sim.threads or os.cpu_count() or 1


class NativeBucket:
    """Robots of one slot count as MuJoCo C models, their controller wiring, initial state."""

    def __init__(self, specs: list[RobotSpec], env: str, cfg: Config):
        self.k = k = slot_count(specs)
        self.models = compile_models(specs, env, cfg)
        io = [controller_io(s, cfg) for s in specs]
        self.in_select = np.stack([i[0] for i in io])
        self.out_channel = np.stack([i[1] for i in io]).reshape(len(specs), 2 * k)
        self.out_scale = np.stack([i[2] for i in io]).reshape(len(specs), 2 * k)
        m0 = self.models[0]
        self.nq, self.nv, self.nsensor = m0.nq, m0.nv, m0.nsensordata
        self.state = np.empty((len(specs), mujoco.mj_stateSize(m0, _STATE)))
        self.sensordata = np.zeros((len(specs), m0.nsensordata))
        for i, m in enumerate(self.models):
            d = mujoco.MjData(m)
            mujoco.mj_forward(m, d)
            mujoco.mj_getState(m, d, self.state[i], _STATE)
            self.sensordata[i] = d.sensordata


@functools.cache
def _step_key_table(n_steps: int) -> Callable[[np.ndarray], Array]:
    """jit: robots' key data [B, 2] -> the key data of their controller noise keys, step-major
    [n_steps, B, 2]: each robot's :func:`step_keys` (eagerly the vmapped split and the
    transpose compiled a program each per batch size at every job; keyed on the step count
    alone, one program serves every bucket). Raw key data, not typed keys, so the host can take
    it apart into steps (iterating a device array of keys compiled an ``unstack`` per chunk
    length and batch size, 0.5-0.9 s each)."""

    def table(key_data: Array) -> Array:
        keys = jax.random.wrap_key_data(key_data)
        steps = jnp.swapaxes(jax.vmap(step_keys, in_axes=(0, None))(keys, n_steps), 0, 1)
        return jax.random.key_data(steps)

    return jax.jit(table)


@functools.cache
def _controller(
    slots: int, scales: ReadingScales, controller: Controller, open_loop: bool
) -> tuple[Callable[..., PyTree], Callable[..., tuple[PyTree, Array]]]:
    """jit(vmap) of init and of one control step, for robots of any component count.

    Keyed on what shapes the programs (``slots`` = ``grid.max_components``, the reading scales,
    the static branches); the controller's hyperparameters are per-robot arguments of init, so
    runs that differ in seed, rates or physics share them. The step reads its inputs laid out
    for ``slots`` slots (:func:`_slots`), so one program per batch size serves every bucket:
    the controller is padded to 2 x max_components channels anyway, and a robot's channels
    index only its own slots, so the empty slots are never read (with one program per K, a
    CPU run compiled up to nine per batch size, ≈ 3.5 s each on two cores).
    """
    k = slots

    def init_one(in_select: Array, out_channel: Array, params: PyTree) -> PyTree:
        return init_controller(controller, in_select, out_channel, params)

    def step_one(
        hs: PyTree,
        qpos: Array,
        qvel: Array,
        sens: Array,
        in_select: Array,
        out_channel: Array,
        out_scale: Array,
        key_data: Array,
        command: Array,
    ) -> tuple[PyTree, Array]:
        sensed = readings(qpos, qvel, sens, k, scales)
        return control(
            hs,
            sensed,
            in_select,
            out_channel,
            out_scale,
            jax.random.wrap_key_data(key_data),
            command,
            k=k,
            open_loop=open_loop,
            controller=controller,
        )

    return jax.jit(jax.vmap(init_one)), jax.jit(jax.vmap(step_one))


def _slots(a: np.ndarray, head: int, used: int, width: int, fill: float) -> np.ndarray:
    """``a`` [n, head + used (+ rest)] as [n, head + width]: its first ``head + used`` columns,
    then ``fill`` (float32 for floats). The controller's inputs and outputs for max_components
    slots from a bucket's K (``used`` = its columns for K slots, ``width`` for the maximum)."""
    dtype = np.float32 if np.issubdtype(a.dtype, np.floating) else a.dtype
    out = np.full((a.shape[0], head + width), fill, dtype)
    out[:, : head + used] = a[:, : head + used]
    return out


class _Group:
    """Robots of a bucket with their controller batch and preallocated MuJoCo buffers."""

    def __init__(
        self,
        bucket: NativeBucket,
        rows: np.ndarray,
        size: int,
        keys: RNGKey,
        commands: np.ndarray,
        params: PyTree,
        cfg: Config,
        open_loop: bool,
        controls_out: np.ndarray | None,
    ) -> None:
        self.bucket, self.rows, self.cfg = bucket, rows, cfg
        self.substeps, _, _, _ = schedule(cfg)
        n = self.n = len(rows)
        # the controller runs on ``size`` rows (>= len(rows)), padded: few compiled shapes;
        # its actuator columns are those of max_components slots (no channel: -1, scale 0)
        slots = cfg.grid.max_components
        shape = rollout_shape(bucket.k, cfg, open_loop)
        init_fn, self.step_fn = _controller(slots, shape.scales, shape.controller, open_loop)
        out_channel = _slots(bucket.out_channel[rows], 0, 2 * bucket.k, 2 * slots, -1)
        out_scale = _slots(bucket.out_scale[rows], 0, 2 * bucket.k, 2 * slots, 0.0)
        # device_put, not jnp.asarray, which compiles a small program per shape
        self.in_select = jax.device_put(pad_rows(bucket.in_select[rows], size))
        self.out_channel = jax.device_put(pad_rows(out_channel, size))
        self.out_scale = jax.device_put(pad_rows(out_scale, size))
        self.command = jax.device_put(pad_rows(np.asarray(commands, np.float32)[rows], size))
        # step-major, so each control step takes one contiguous row without an eager gather;
        # the rows picked and padded on the host (eager gathers of key arrays compiled a
        # program per row count at every job)
        key_data = pad_rows(np.asarray(jax.random.key_data(keys))[rows], size)
        self.keys = list(np.asarray(_step_key_table(shape.n_steps)(key_data)))
        # committed to its device, as the step's outputs are: jit keys its cache on that, so an
        # uncommitted first state compiled the step a second time (≈ 3.5 s per batch size)
        device = next(iter(self.in_select.devices()))
        params = jax.tree.map(lambda a: jax.device_put(pad_rows(np.asarray(a)[rows], size)), params)
        self.hs = jax.device_put(init_fn(self.in_select, self.out_channel, params), device)
        self.size = size
        self.state = bucket.state[rows].copy()
        self.sens = bucket.sensordata[rows].copy()
        self.models = [bucket.models[i] for i in rows]
        self.bad = np.zeros(n, bool)
        self.controls_out = controls_out
        nu = bucket.models[0].nu
        self.ctrl_buf = np.zeros((n, self.substeps, nu))
        self.state_buf = np.zeros((n, self.substeps, self.state.shape[1]))
        self.sens_buf = np.zeros((n, self.substeps, bucket.nsensor))
        # the solver's warm start (qacc of the previous step), carried from one control period
        # to the next as an uninterrupted simulation carries it; zeros at the start, as MjData
        self.warmstart = np.zeros((n, bucket.nv))
        self.pending: Array | None = None
        self.trajectory: np.ndarray | None = None  # filled by run
        self.lowest: np.ndarray | None = None

    def run(
        self,
        roller: mujoco.rollout.Rollout,
        visited: np.ndarray,
        tiles_of: Callable[[np.ndarray], np.ndarray],
        counter: StepCounter,
    ) -> None:
        """The group's whole closed loop; leaves ``trajectory`` and ``lowest`` (chassis z).

        Counts its control steps in ``counter`` and stops with :class:`Cancelled` before the
        next one once ``counter.cancel`` is set (a control period takes milliseconds)."""
        _, n_control, per_point, n_points = schedule(self.cfg)
        # one MjData per pool thread, reused by every call of this loop
        datas = [mujoco.MjData(self.models[0]) for _ in range(threads(self.cfg))]
        self.trajectory = np.zeros((self.n, n_points, 2))
        self.lowest = self.state[:, 3].copy()  # state = (time, qpos, ...): qpos[2] is chassis z
        for t in range(n_points * per_point):
            if t < n_control:
                if counter.cancel.is_set():
                    raise Cancelled(f"cancelled after {t} of {n_control} control steps")
                self.dispatch_control(t)
                self.physics(t, roller, datas, visited, tiles_of)
                np.minimum(self.lowest, self.state[:, 3], out=self.lowest)  # unstable stay frozen
                counter.add(self.n)
            if (t + 1) % per_point == 0:
                self.trajectory[:, (t + 1) // per_point - 1] = self.state[:, 1:3]

    def dispatch_control(self, t: int) -> None:
        """Starts the controller step ``t`` (JAX returns at once; XLA computes meanwhile)."""
        nq, nv, size, k = self.bucket.nq, self.bucket.nv, self.size, self.bucket.k
        slots = self.cfg.grid.max_components
        # numpy in, one transfer per argument inside the jitted call (no eager conversions);
        # laid out for max_components slots: free joint, two hinges per slot, one rangefinder
        qpos = _slots(self.state[:, 1 : 1 + nq], 7, 2 * k, 2 * slots, 0.0)
        qvel = _slots(self.state[:, 1 + nq : 1 + nq + nv], 6, 2 * k, 2 * slots, 0.0)
        sens = _slots(self.sens, 0, k, slots, -1.0)  # -1: nothing in range
        self.hs, self.pending = self.step_fn(
            self.hs,
            pad_rows(qpos, size),
            pad_rows(qvel, size),
            pad_rows(sens, size),
            self.in_select,
            self.out_channel,
            self.out_scale,
            self.keys[t],
            self.command,
        )
        # a failed robot is frozen for good and its controls ignored, so its controller state
        # need not be held back (the MJX path holds it; both score it 0)

    def physics(
        self,
        t: int,
        roller: mujoco.rollout.Rollout,
        datas: list[mujoco.MjData],
        visited: np.ndarray,
        tiles_of: Callable[[np.ndarray], np.ndarray],
    ) -> None:
        """Waits for control step ``t`` and advances the group's live robots by one period."""
        ctrl = np.asarray(self.pending, np.float64)[: self.n, : 2 * self.bucket.k]
        if self.controls_out is not None:
            self.controls_out[self.rows, t] = ctrl
        live = np.flatnonzero(~self.bad)
        if len(live) == 0:
            return
        if len(live) == self.n:  # the common case: no copies, preallocated outputs
            models, init, warm = self.models, self.state, self.warmstart
            ctrl_in, out_state, out_sens = self.ctrl_buf, self.state_buf, self.sens_buf
        else:
            models, init, warm = (
                [self.models[i] for i in live],
                self.state[live],
                self.warmstart[live],
            )
            ctrl_in, out_state, out_sens = (
                self.ctrl_buf[live],
                self.state_buf[live],
                self.sens_buf[live],
            )
        ctrl_in[:] = ctrl[live, None, :]
        # shapes and dtypes are ours and fixed, so the wrapper's checks are skipped
        roller.rollout(
            models,
            datas,
            np.ascontiguousarray(init),
            ctrl_in,
            initial_warmstart=np.ascontiguousarray(warm),
            skip_checks=True,
            nstep=self.substeps,
            state=out_state,
            sensordata=out_sens,
        )
        cfg, nq, nv = self.cfg, self.bucket.nq, self.bucket.nv
        new, new_sens = out_state[:, -1], out_sens[:, -1]
        qvel = new[:, 1 + nq : 1 + nq + nv]
        finite = np.isfinite(new).all(axis=1)
        fast = np.abs(np.where(np.isfinite(qvel), qvel, 0.0)).max(axis=1, initial=0.0)
        # MuJoCo resets a robot's data after a numerical failure: its clock jumps back
        period = self.substeps * cfg.sim.dt
        reset = new[:, 0] < init[:, 0] + period - 0.5 * cfg.sim.dt
        failed = ~finite | (fast > cfg.sim.unstable_speed) | reset
        ok = live[~failed]
        self.bad[live[failed]] = True
        # rollout does not return qacc; the last step's velocity change is its estimate (exact
        # for Euler; implicitfast's damping term makes it approximate, fine for a warm start)
        before = out_state[:, -2] if self.substeps > 1 else init
        accel = (qvel - before[:, 1 + nq : 1 + nq + nv]) / cfg.sim.dt
        self.warmstart[ok] = accel[~failed]
        self.state[ok] = new[~failed]
        self.sens[ok] = new_sens[~failed]
        tl = tiles_of(self.state[ok])
        visited[self.rows[ok], tl[:, 0], tl[:, 1]] = True


def rollout_native(
    bucket: NativeBucket,
    keys: jax.Array,
    commands: np.ndarray,
    cfg: Config,
    open_loop: bool = False,
    controls_out: np.ndarray | None = None,
    counter: StepCounter | None = None,
    params: PyTree | None = None,
) -> RolloutOut:
    """Closed-loop simulation of a bucket with the C engine; RolloutOut with a leading axis B.

    Each control step waits for the controller (one jitted call for the batch), then advances
    every live robot by one control period in one ``rollout`` call. With ``sim.streams`` = S > 1
    the bucket is split into S independent closed loops, each in its own thread with its own C
    thread pool of ``sim.threads``: while one stream waits for its controller, the others' physics
    keeps the cores busy (the cores are shared, not divided). Robots do not interact, so the
    split changes no robot's result (tests/sim/test_native.py).

    ``controls_out``, if given (float [B, control steps, nu]), receives the actuator targets of
    every control step, e.g. to replay the same motion open loop (benchmarks/throughput.py).
    ``counter``, if given, counts the robot control steps done and cancels the loop when its
    ``cancel`` event is set (:class:`~sqevo.sim.jobs.Cancelled` is raised within one control
    period). ``params``: the robots' controller hyperparameters ([B] rows; ``cfg.control``
    for every robot when omitted).
    """
    counter = StepCounter() if counter is None else counter
    n = len(bucket.models)
    if params is None:
        params = rollout_shape(bucket.k, cfg, open_loop).controller.params(cfg.control, n)
    n, arena = len(bucket.models), cfg.arena
    tile = arena.size / arena.tiles

    def tiles_of(s: np.ndarray) -> np.ndarray:
        idx = np.floor((s[:, 1:3] + arena.size / 2) / tile).astype(np.int64)
        return np.clip(idx, 0, arena.tiles - 1)

    visited = np.zeros((n, arena.tiles, arena.tiles), bool)
    t0 = tiles_of(bucket.state)
    visited[np.arange(n), t0[:, 0], t0[:, 1]] = True
    # the controller runs next to the physics, on the CPU, even where JAX's default is a GPU:
    # a per-step round trip to an accelerator would cost more than the step itself
    cpu = jax.local_devices(backend="cpu")[0]
    keys = jax.device_put(keys, cpu)
    # no more streams than robots; contiguous rows, so outputs are written back in order. The
    # controller batch, padded to a sim.batch_sizes entry, is split evenly between the streams:
    # one compiled shape per (batch size, stream count), no stream padded to a whole batch
    parts = [r for r in np.array_split(np.arange(n), min(cfg.sim.streams, n)) if len(r)]
    size = -(-padded_size(n, cfg) // len(parts))

    def run(i: int, rows: np.ndarray) -> _Group:
        # the default device is thread-local, so each stream sets its own
        with jax.default_device(cpu):
            g = _Group(bucket, rows, size, keys, commands, params, cfg, open_loop, controls_out)
            g.run(_roller(threads(cfg), i), visited, tiles_of, counter)
        return g

    if len(parts) == 1:
        groups = [run(0, parts[0])]
    else:
        futures = [_stream_pool(len(parts)).submit(run, i, r) for i, r in enumerate(parts)]
        concurrent.futures.wait(futures)  # all finish before a stream's exception is re-raised
        groups = [f.result() for f in futures]
    cat = lambda name: np.concatenate([getattr(g, name) for g in groups])  # noqa: E731
    state = cat("state")
    return RolloutOut(
        visited=visited,
        unstable=cat("bad"),
        final_pos=state[:, 1:4].astype(np.float32),
        trajectory=cat("trajectory").astype(np.float32),
        lowest_z=cat("lowest").astype(np.float32),
    )


@functools.cache
def _roller(n_threads: int, stream: int = 0) -> mujoco.rollout.Rollout:
    """A persistent MuJoCo thread pool of ``n_threads`` for one stream (kept for the process);
    streams run at the same time, so each has its own pool."""
    return mujoco.rollout.Rollout(nthread=n_threads)


@functools.cache
def _stream_pool(streams: int) -> concurrent.futures.ThreadPoolExecutor:
    """The Python threads that drive a bucket's streams (kept for the process)."""
    return concurrent.futures.ThreadPoolExecutor(streams, thread_name_prefix="sqevo-stream")


_EXECUTOR: concurrent.futures.ThreadPoolExecutor | None = None


def executor() -> concurrent.futures.ThreadPoolExecutor:
    """The one worker thread that runs closed loops (the C engine's own pool does the physics)."""
    global _EXECUTOR
    if _EXECUTOR is None:
        _EXECUTOR = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="sqevo-mujoco")
    return _EXECUTOR


class NativeBackend:
    """``sim.backend=mujoco``: each bucket's closed loop on the one worker thread
    (:func:`executor`), its physics on the C engine's thread pool."""

    name = "mujoco"

    def build(self, specs: list[RobotSpec], env: str, cfg: Config) -> NativeBucket:
        return NativeBucket(specs, env, cfg)

    def dispatch(
        self,
        bucket: object,
        keys: RNGKey,
        commands: np.ndarray,
        params: PyTree,
        env: str,
        cfg: Config,
        open_loop: bool,
    ) -> FuturePart:
        counter = StepCounter()
        future = executor().submit(
            rollout_native,
            cast(NativeBucket, bucket),  # what build returned
            keys,
            commands,
            cfg,
            open_loop,
            counter=counter,
            params=params,
        )
        return FuturePart(future, counter)


BACKENDS.register(NativeBackend())
