"""Simulation: morphology -> MuJoCo robot -> bucketed, batched rollouts -> exploration score.

``evaluate(morphs, env, key, cfg)`` is the whole evaluation of paper §4 for a batch of robots
(``submit`` is its non-blocking half); ``sim.backend`` picks MJX (GPU path) or the MuJoCo C
engine (CPU path, ``native.py``). ``to_mjcf(morph, env)`` exports one robot and its arena for
plain MuJoCo.
"""

from __future__ import annotations

import contextlib
import io
import logging
import time

import jax
import numpy as np


def _import_mjx_quietly() -> None:
    """Imports ``mujoco.mjx`` without its "Failed to import warp" lines: mujoco-mjx prints them
    on stdout whenever the optional MJX-Warp backend is absent, and sqevo uses MJX-JAX only."""
    captured = io.StringIO()
    with contextlib.redirect_stdout(captured):
        import mujoco.mjx  # noqa: F401
    for line in captured.getvalue().splitlines():
        if not (line.startswith("Failed to import warp") or "import mujoco_warp" in line):
            print(line)


_import_mjx_quietly()

# the package's modules import mujoco.mjx: they come after the quiet import
from sqevo.config import Config
from sqevo.control import homeokinesis as hk
from sqevo.sim import native
from sqevo.sim.arena import ARENAS, Arena, arena_xml, crack_heights, envs, start_xy, tile_index
from sqevo.sim.bucket import bucket_keys, bucket_sizes, build_bucket, specs_of
from sqevo.sim.jobs import Cancelled, EvalResult, JobProgress, PendingEvaluation, StepCounter
from sqevo.sim.robot import controller_io, pad_slots, robot_spec, scene_xml, spec_of, to_mjcf
from sqevo.sim.rollout import rollout_bucket
from sqevo.types import Array, RNGKey
from sqevo.utils import enable_compilation_cache, pad_rows

log = logging.getLogger(__name__)

__all__ = [
    "ARENAS",
    "Arena",
    "envs",
    "Cancelled",
    "EvalResult",
    "JobProgress",
    "arena_xml",
    "backend_of",
    "bucket_keys",
    "bucket_sizes",
    "controller_io",
    "crack_heights",
    "evaluate",
    "PendingEvaluation",
    "submit",
    "robot_spec",
    "scene_xml",
    "spec_of",
    "start_xy",
    "tile_index",
    "to_mjcf",
]


def backend_of(cfg: Config) -> str:
    """The physics backend ``sim.backend`` resolves to: ``auto`` is ``mjx`` when JAX's default
    device is a GPU or TPU, else ``mujoco``."""
    if cfg.sim.backend != "auto":
        return cfg.sim.backend
    return "mjx" if jax.default_backend() in ("gpu", "cuda", "rocm", "tpu") else "mujoco"


def evaluate(
    morphs,
    env: str = "flat",
    key: RNGKey | None = None,
    cfg: Config | None = None,
    trajectory: bool = False,
    commands: Array | None = None,
    params: hk.HKParams | None = None,
) -> EvalResult:
    """Simulates a batch of robots under the homeokinetic controller and scores their exploration.

    Robots are grouped by component count into buckets that share one model structure. With
    the ``mjx`` backend each bucket is padded to a size from ``sim.batch_sizes`` and simulated
    by one jitted rollout; with ``mujoco`` (the default on a CPU, see :func:`backend_of`) by the
    C engine on a thread pool, closed loop with the same controller code.
    JAX's persistent compilation cache is turned on at ``cfg.cache_dir`` unless one is set.

    Args:
      morphs: a batched Morphology (leading axis B).
      env: ``"flat"`` or ``"cracks"``.
      key: PRNG key for the controllers' sensor noise (``jax.random.key(0)`` when omitted),
        split into one key per robot; or a batch of B keys, one per robot.
      cfg: run config; the package defaults when omitted.
      trajectory: also return the chassis xy every ``sim.trajectory_every`` seconds.
      commands: optional float [B, 2 * max_components]: fixed controller outputs in [-1, 1]
        (open loop, no homeokinesis), e.g. to drive a robot straight or to validate physics.
      params: optional controller hyperparameters per robot (HKParams with [B] leaves, e.g.
        from ``homeokinesis.params_from_config(cfg.control, B)`` with some rows changed);
        ``cfg.control`` for every robot when omitted. They are data to the compiled programs,
        so a sweep compiles nothing new (``control.causeaware`` being zero or not is static).

    Returns:
      EvalResult in input order.
    """
    return submit(morphs, env, key, cfg, trajectory, commands, params).result()


def submit(
    morphs,
    env: str = "flat",
    key: RNGKey | None = None,
    cfg: Config | None = None,
    trajectory: bool = False,
    commands: Array | None = None,
    params: hk.HKParams | None = None,
) -> PendingEvaluation:
    """Builds the buckets' models on the host and dispatches their rollouts without waiting.

    Same arguments as :func:`evaluate`, which is ``submit(...).result()``. JAX dispatches
    asynchronously, so the host may build the next batch while the device runs this one.
    """
    cfg = cfg or Config()
    enable_compilation_cache(cfg.cache_dir)
    if env not in ARENAS:
        raise ValueError(f"env: got {env!r}; allowed: {', '.join(envs())}")
    key = jax.random.key(0) if key is None else key
    comp_type = np.asarray(morphs.comp_type)
    if comp_type.ndim != 2:
        raise ValueError(
            f"evaluate takes a batched Morphology; comp_type has shape {comp_type.shape}"
        )
    n = comp_type.shape[0]
    g, k_max = cfg.grid.size, cfg.grid.max_components
    if np.shape(morphs.voxels)[1:] != (g, g, g) or comp_type.shape[1] != k_max:
        raise ValueError(
            f"morphology shapes voxels {np.shape(morphs.voxels)[1:]}, comp_type "
            f"{comp_type.shape[1:]} do not match the config's grid ({g}^3 voxels, "
            f"{k_max} components)"
        )
    start = time.perf_counter()
    specs = specs_of(morphs, cfg)
    sizes = bucket_keys(comp_type, cfg)  # slots per robot: its bucket
    # one key per robot, whatever bucket or batch position it lands in
    keys = key if key.shape == (n,) else jax.random.split(key, n)
    n_io = 2 * cfg.grid.max_components
    open_loop = commands is not None
    commands = (
        np.zeros((n, n_io), np.float32) if commands is None else np.asarray(commands, np.float32)
    )
    if commands.shape != (n, n_io):
        raise ValueError(f"commands must have shape {(n, n_io)}, got {commands.shape}")
    if params is None:
        params = hk.params_from_config(cfg.control, n)
    params = jax.tree.map(lambda a: np.asarray(a, np.float32), params)
    shapes = {f: np.shape(getattr(params, f)) for f in hk.HKParams.__dataclass_fields__}
    if bad := [f for f, shape in shapes.items() if shape != (n,)]:
        raise ValueError(f"params: every field must have shape ({n},); not {', '.join(bad)}")
    row_params = lambda rows: jax.tree.map(lambda a: a[rows], params)  # noqa: E731
    pending = PendingEvaluation(n, trajectory, cfg)
    # robots of one bucket key, padded to its slot count (a no-op without component_buckets)
    groups = []
    for k in np.unique(sizes):
        idx = np.flatnonzero(sizes == k)
        groups.append((k, idx, [pad_slots(specs[i], k, cfg) for i in idx]))
    if backend_of(cfg) == "mujoco":
        for _, idx, bucket_specs in groups:
            bucket = native.NativeBucket(bucket_specs, env, cfg)
            t_run = time.perf_counter()
            counter = StepCounter()
            future = native.executor().submit(
                native.rollout_native,
                bucket,
                keys[idx],
                commands[idx],
                cfg,
                open_loop,
                counter=counter,
                params=row_params(idx),
            )
            pending.dispatch_seconds += time.perf_counter() - t_run
            pending.add(idx, future, counter)
        pending.build_seconds = time.perf_counter() - start - pending.dispatch_seconds
        return pending
    for k, idx, bucket_specs in groups:
        bucket = build_bucket(bucket_specs, env, cfg)
        t_run = time.perf_counter()
        pad = len(bucket.in_select) - len(idx)
        rows = pad_rows(idx, len(idx) + pad)  # padding repeats the first robot
        out = rollout_bucket(
            bucket, keys[rows], commands[rows], env, cfg, open_loop, row_params(rows)
        )
        pending.dispatch_seconds += time.perf_counter() - t_run
        pending.add(idx, out)
        log.debug("bucket K=%d: %d robots (padded to %d) dispatched", k, len(idx), len(idx) + pad)
    pending.build_seconds = time.perf_counter() - start - pending.dispatch_seconds
    return pending
