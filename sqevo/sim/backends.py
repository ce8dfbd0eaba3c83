"""The engines that simulate a bucket of robots, behind one interface (:class:`Backend`).

``sim.backend`` names one: ``mjx`` (MuJoCo MJX, one jitted rollout per bucket: the GPU path,
:mod:`sqevo.sim.rollout`) or ``mujoco`` (the MuJoCo C engine on a thread pool: the CPU path,
:mod:`sqevo.sim.native`); ``auto`` picks by JAX's default device. :func:`sqevo.sim.submit`
groups robots into buckets and hands each bucket to the engine in two steps, so the host's
model building and the engine's dispatch are timed apart:

- ``build(specs, env, cfg) -> bucket``: the robots' models, on the host;
- ``dispatch(bucket, keys, commands, params, env, cfg, open_loop) -> Part``: starts the
  simulation and returns at once with a :class:`~sqevo.sim.jobs.Part` to wait on, poll,
  cancel and read.

Both engines run the closed loop of :mod:`sqevo.sim.closed_loop` (the same readings, controller
and score). Another engine registers itself in :data:`BACKENDS` (``sqevo.registry.BACKENDS``)
under a new name, which ``sim.backend`` then accepts.
"""

from __future__ import annotations

from typing import Protocol

import jax
import numpy as np

from sqevo.config import Config, ConfigError
from sqevo.registry import BACKENDS
from sqevo.sim.jobs import Part
from sqevo.sim.robot import RobotSpec
from sqevo.types import PyTree, RNGKey

__all__ = ["BACKENDS", "Backend", "backend_of", "check_available", "get"]

WARP_MISSING = (
    "sim.mjx_impl=warp (preset=gpu sets it) needs NVIDIA's warp-lang: pip install "
    "'mujoco-mjx[warp]==3.17.0' (this package's [warp] extra); preset=gpu_jax is MJX's own "
    "engine, which needs nothing more"
)


class Backend(Protocol):
    """One simulation engine (see the module docstring)."""

    name: str

    def build(self, specs: list[RobotSpec], env: str, cfg: Config) -> object:
        """The models of one bucket's robots (all with the same slot count)."""
        ...

    def dispatch(
        self,
        bucket: object,
        keys: RNGKey,
        commands: np.ndarray,
        params: PyTree,
        env: str,
        cfg: Config,
        open_loop: bool,
    ) -> Part:
        """Starts simulating ``bucket``: ``keys`` [B], ``commands`` [B, 2 * max_components] and
        the controller ``params`` ([B] rows) follow the bucket's robots; returns at once."""
        ...


def backend_of(cfg: Config) -> str:
    """The backend ``sim.backend`` resolves to: ``auto`` is ``mjx`` when JAX's default
    device is a GPU or TPU, else ``mujoco``."""
    if cfg.sim.backend != "auto":
        return cfg.sim.backend
    return "mjx" if jax.default_backend() in ("gpu", "cuda", "rocm", "tpu") else "mujoco"


def check_available(cfg: Config) -> None:
    """Raises :class:`ConfigError` when the engine ``cfg`` runs on is not installed here, so a
    run or study stops before it writes anything (MuJoCo Warp is an optional dependency)."""
    # mjx_impl first: backend_of may start JAX's backends, which must wait for
    # jax.distributed.initialize in a multi-process run
    if cfg.sim.mjx_impl == "warp" and backend_of(cfg) == "mjx":
        from mujoco.mjx import warp as mjx_warp

        if not mjx_warp.WARP_INSTALLED:
            raise ConfigError(WARP_MISSING)


def get(cfg: Config) -> Backend:
    """The engine a config runs on."""
    name = backend_of(cfg)
    if name not in BACKENDS:
        allowed = ", ".join(("auto", *BACKENDS.names()))
        raise ValueError(f"sim.backend: got {name!r}; allowed: {allowed}")
    return BACKENDS[name]
