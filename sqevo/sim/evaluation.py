"""One evaluation of a batch of robots: buckets, the engine, the pending result.

``evaluate(morphs, env, key, cfg)`` is the whole evaluation of docs/paper.md §4 for a batch of
robots (``submit`` is its non-blocking half). Robots are grouped into buckets of one slot
count (:mod:`sqevo.sim.bucket`), and each bucket goes to the engine ``sim.backend`` names
(:mod:`sqevo.sim.backends`).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import jax
import numpy as np

from sqevo.config import Config
from sqevo.control import controller_of
from sqevo.registry import ARENAS
from sqevo.sim import backends
from sqevo.sim.arena import envs
from sqevo.sim.bucket import bucket_keys, specs_of
from sqevo.sim.jobs import EvalResult, PendingEvaluation
from sqevo.sim.robot import pad_slots
from sqevo.types import ArrayLike, PyTree, RNGKey
from sqevo.utils import enable_compilation_cache, take_rows

if TYPE_CHECKING:
    from sqevo.encoders import Morphology

__all__ = ["evaluate", "submit"]


def evaluate(
    morphs: Morphology,
    env: str = "flat",
    key: RNGKey | None = None,
    cfg: Config | None = None,
    trajectory: bool = False,
    commands: ArrayLike | None = None,
    params: PyTree | None = None,
) -> EvalResult:
    """Simulates a batch of robots under the homeokinetic controller and scores their exploration.

    Robots are grouped by component count into buckets that share one model structure. With
    the ``mjx`` backend each bucket is padded to a size from ``sim.batch_sizes`` and simulated
    by one jitted rollout; with ``mujoco`` (the default on a CPU, see
    :func:`sqevo.sim.backends.backend_of`) by the C engine on a thread pool, closed loop with
    the same controller code.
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
    morphs: Morphology,
    env: str = "flat",
    key: RNGKey | None = None,
    cfg: Config | None = None,
    trajectory: bool = False,
    commands: ArrayLike | None = None,
    params: PyTree | None = None,
) -> PendingEvaluation:
    """Builds the buckets' models on the host and dispatches their rollouts without waiting.

    Same arguments as :func:`evaluate`, which is ``submit(...).result()``. The C engine
    simulates in worker threads, so the host may build the next batch meanwhile; on a GPU,
    MJX's rollout call returns only when the rollout is done (XLA's while loops read their
    condition back to the host), so there building and simulating take turns.
    """
    cfg = cfg or Config()
    enable_compilation_cache(cfg.cache_dir)
    engine = backends.get(cfg)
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
    host_commands = (
        np.zeros((n, n_io), np.float32) if commands is None else np.asarray(commands, np.float32)
    )
    if host_commands.shape != (n, n_io):
        raise ValueError(f"commands must have shape {(n, n_io)}, got {host_commands.shape}")
    if params is None:
        params = controller_of(cfg.control).params(cfg.control, n)
    params = jax.tree.map(lambda a: np.asarray(a, np.float32), params)
    leaves = jax.tree_util.tree_flatten_with_path(params)[0]
    if bad := [jax.tree_util.keystr(p).lstrip(".") for p, a in leaves if np.shape(a) != (n,)]:
        raise ValueError(f"params: every field must have shape ({n},); not {', '.join(bad)}")
    row_params = lambda rows: jax.tree.map(lambda a: a[rows], params)  # noqa: E731
    pending = PendingEvaluation(n, trajectory, cfg)
    # robots of one bucket key, padded to its slot count (a no-op without component_buckets)
    groups = []
    for k in np.unique(sizes):
        idx = np.flatnonzero(sizes == k)
        groups.append((k, idx, [pad_slots(specs[i], k, cfg) for i in idx]))
    for _, idx, bucket_specs in groups:
        bucket = engine.build(bucket_specs, env, cfg)
        t_run = time.perf_counter()
        part = engine.dispatch(
            bucket, take_rows(keys, idx), host_commands[idx], row_params(idx), env, cfg, open_loop
        )
        pending.dispatch_seconds += time.perf_counter() - t_run
        pending.add(idx, part)
    pending.build_seconds = time.perf_counter() - start - pending.dispatch_seconds
    return pending
