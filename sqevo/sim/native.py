"""The ``mujoco`` backend: the MuJoCo C engine, threaded over robots, closed loop with the HKC.

MJX is the GPU path; on a CPU the C engine is far faster (DESIGN.md: ≈200k robot-steps/s on two
cores against ≈3k for MJX). This backend simulates the same MJCF robots and arenas as MJX:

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

import jax
import jax.numpy as jnp
import mujoco
import mujoco.rollout
import numpy as np

from sqevo.config import Config
from sqevo.control import homeokinesis as hk
from sqevo.sim.robot import RobotSpec, controller_io, scene_xml
from sqevo.sim.rollout import RolloutOut, control, io_masks, readings, schedule, step_keys

__all__ = ["NativeBucket", "compile_model", "executor", "rollout_native", "threads"]

_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS


def threads(cfg: Config) -> int:
    """Worker threads for the C engine: ``sim.threads``, or every core when it is 0."""
    return cfg.sim.threads or os.cpu_count() or 1


def compile_model(spec: RobotSpec, env: str, cfg: Config) -> mujoco.MjModel:
    """One robot in its arena as a MuJoCo C model, with the run's solver settings."""
    model = mujoco.MjModel.from_xml_string(scene_xml(spec, env, cfg, visual_boxes=False))
    model.opt.iterations = cfg.sim.solver_iterations
    model.opt.ls_iterations = cfg.sim.ls_iterations
    return model


class NativeBucket:
    """Robots of one component count as MuJoCo C models, their controller wiring, initial state."""

    def __init__(self, specs: list[RobotSpec], env: str, cfg: Config):
        k = len(specs[0].slots)
        if any(len(s.slots) != k for s in specs):
            raise ValueError("a bucket holds robots of one component count")
        self.k = k
        self.models = [compile_model(s, env, cfg) for s in specs]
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


def _padded(n: int, cfg: Config) -> int:
    sizes = sorted(cfg.sim.batch_sizes)
    return next((s for s in sizes if s >= n), -(-n // sizes[-1]) * sizes[-1])


@functools.cache
def _controller(k: int, cfg: Config, open_loop: bool):
    """jit(vmap) of init and of one control step for a bucket of K-component robots."""
    n_io = 2 * cfg.grid.max_components

    def init_one(in_select, out_channel):
        return hk.init(n_io, n_io, *io_masks(in_select, out_channel), cfg.control)

    def step_one(hs, qpos, qvel, sens, in_select, out_channel, out_scale, key, command):
        sensed = readings(qpos, qvel, sens, k, cfg)
        return control(
            hs, sensed, in_select, out_channel, out_scale, key, command, k=k, open_loop=open_loop
        )

    return jax.jit(jax.vmap(init_one)), jax.jit(jax.vmap(step_one))


def _pad(a: np.ndarray, n: int) -> np.ndarray:
    return a if len(a) == n else np.concatenate([a, np.repeat(a[:1], n - len(a), axis=0)])


def rollout_native(
    bucket: NativeBucket,
    keys: jax.Array,
    commands: np.ndarray,
    cfg: Config,
    open_loop: bool = False,
) -> RolloutOut:
    """Closed-loop simulation of a bucket with the C engine; RolloutOut with a leading axis B."""
    substeps, n_control, per_point, n_points = schedule(cfg)
    n, k, arena = len(bucket.models), bucket.k, cfg.arena
    size = _padded(n, cfg)  # the controller runs on padded batches: few compiled shapes
    init_fn, step_fn = _controller(k, cfg, open_loop)
    in_select = jnp.asarray(_pad(bucket.in_select, size))
    out_channel = jnp.asarray(_pad(bucket.out_channel, size))
    out_scale = jnp.asarray(_pad(bucket.out_scale, size))
    command = jnp.asarray(_pad(np.asarray(commands, np.float32), size))
    all_keys = jax.vmap(lambda kk: step_keys(kk, cfg))(jnp.asarray(_pad_keys(keys, size)))
    hs = init_fn(in_select, out_channel)
    state = bucket.state.copy()
    sens = bucket.sensordata.copy()
    nq, nv = bucket.nq, bucket.nv
    tile = arena.size / arena.tiles

    def tiles_of(s):
        idx = np.floor((s[:, 1:3] + arena.size / 2) / tile).astype(np.int64)
        return np.clip(idx, 0, arena.tiles - 1)

    visited = np.zeros((n, arena.tiles, arena.tiles), bool)
    t0 = tiles_of(state)
    visited[np.arange(n), t0[:, 0], t0[:, 1]] = True
    bad = np.zeros(n, bool)
    trajectory = np.zeros((n, n_points, 2))
    # one MjData per pool thread; a constant count keeps mujoco's persistent pool alive
    datas = [mujoco.MjData(bucket.models[0]) for _ in range(threads(cfg))]
    period = substeps * cfg.sim.dt
    for t in range(n_points * per_point):
        if t < n_control and not bad.all():
            hs_new, ctrl = step_fn(
                hs,
                jnp.asarray(_pad(state[:, 1 : 1 + nq], size), jnp.float32),
                jnp.asarray(_pad(state[:, 1 + nq : 1 + nq + nv], size), jnp.float32),
                jnp.asarray(_pad(sens, size), jnp.float32),
                in_select,
                out_channel,
                out_scale,
                all_keys[:, t],
                command,
            )
            ctrl = np.asarray(ctrl, np.float64)[:n]
            live = np.flatnonzero(~bad)
            out_state, out_sens = mujoco.rollout.rollout(
                [bucket.models[i] for i in live],
                datas,
                state[live],
                ctrl[live, None, :],
                nstep=substeps,
                persistent_pool=True,
            )
            new, new_sens = out_state[:, -1], out_sens[:, -1]
            qvel = new[:, 1 + nq : 1 + nq + nv]
            finite = np.isfinite(new).all(axis=1)
            fast = np.abs(np.where(np.isfinite(qvel), qvel, 0.0)).max(axis=1, initial=0.0)
            # MuJoCo resets a robot's data after a numerical failure: its clock jumps back
            reset = new[:, 0] < state[live, 0] + period - 0.5 * cfg.sim.dt
            failed = ~finite | (fast > cfg.sim.unstable_speed) | reset
            ok = live[~failed]
            bad[live[failed]] = True
            state[ok] = new[~failed]
            sens[ok] = new_sens[~failed]
            # a failed robot is frozen for good and its controls ignored, so its controller state
            # need not be held back (the MJX path holds it; both score it 0)
            hs = hs_new
            tl = tiles_of(state[ok])
            visited[ok, tl[:, 0], tl[:, 1]] = True
        if (t + 1) % per_point == 0:
            trajectory[:, (t + 1) // per_point - 1] = state[:, 1:3]
    return RolloutOut(
        visited=visited,
        unstable=bad,
        final_pos=state[:, 1:4].astype(np.float32),
        trajectory=trajectory.astype(np.float32),
    )


def _pad_keys(keys: jax.Array, n: int) -> jax.Array:
    have = keys.shape[0]
    if have == n:
        return keys
    return jnp.concatenate([keys, jnp.repeat(keys[:1], n - have, axis=0)])


_EXECUTOR: concurrent.futures.ThreadPoolExecutor | None = None


def executor() -> concurrent.futures.ThreadPoolExecutor:
    """The one worker thread that runs closed loops (the C engine's own pool does the physics)."""
    global _EXECUTOR
    if _EXECUTOR is None:
        _EXECUTOR = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="sqevo-mujoco")
    return _EXECUTOR
