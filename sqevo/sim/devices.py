"""Spreading a bucket's robots over accelerators (and processes) with JAX's own sharding.

A bucket's rollout is one ``jax.shard_map`` over a one-axis mesh ``("robots",)`` of the devices
``sim.devices`` names: every device simulates its slice of the batch with the vmapped
single-robot rollout, and nothing crosses devices during the simulation. Robots are
independent and each keeps its own noise key, so the result of a robot does not depend on how
many devices share the batch (tests/sim/test_devices.py checks it bit for bit).

Several processes (one per host) join through ``jax.distributed`` (:func:`initialize`): the
mesh then spans every process's devices. Every process runs the same evolution loop from the
same seed, so all build the same buckets; each process hands JAX only the rows of its own
devices (:func:`place`) and every process receives every robot's result (:func:`gather`), so
the archive update that follows is the same everywhere and stays on one local device.
"""

from __future__ import annotations

import functools
import itertools
import logging
from typing import Literal

import jax
import numpy as np
from jax.experimental import multihost_utils
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from sqevo.config import Config, ConfigError
from sqevo.types import Array, ArrayLike, PyTree

log = logging.getLogger(__name__)

__all__ = ["AXIS", "batch_specs", "gather", "initialize", "place", "robot_mesh"]

AXIS = "robots"
BATCH = PartitionSpec(AXIS)  # split along the leading (robot) axis
SHARED = PartitionSpec()  # the same on every device


def initialize(cfg: Config) -> None:
    """Joins ``cfg.dist``'s processes (``jax.distributed.initialize``); alone, does nothing.

    Call once per process before JAX touches a device.
    """
    dist = cfg.dist
    if not dist.coordinator:
        if dist.num_processes > 1:
            raise ConfigError("dist.num_processes > 1 needs dist.coordinator (host:port)")
        return
    jax.distributed.initialize(
        coordinator_address=dist.coordinator,
        num_processes=dist.num_processes,
        process_id=dist.process_id,
    )
    log.info(
        "process %d of %d joined %s: %d local, %d global devices",
        jax.process_index(),
        jax.process_count(),
        dist.coordinator,
        jax.local_device_count(),
        jax.device_count(),
    )


def robot_mesh(cfg: Config) -> Mesh:
    """The mesh of the devices ``sim.devices`` names (all, or the first N of ``jax.devices()``)."""
    return _mesh(cfg.sim.devices, tuple(d.id for d in jax.devices()))


@functools.cache
def _mesh(devices: Literal["all"] | int, ids: tuple[int, ...]) -> Mesh:
    available = jax.devices()
    n = len(available) if devices == "all" else devices
    if n > len(available):
        raise ConfigError(
            f"sim.devices: got {n}; JAX sees {len(available)} device(s) "
            f"({', '.join(str(d) for d in available)})"
        )
    return Mesh(np.array(available[:n]), (AXIS,))


def batch_specs(in_axes: PyTree) -> PyTree:
    """PartitionSpecs for a bucket's model: split the batched leaves (axis 0), share the rest."""
    return jax.tree.map(
        lambda a: SHARED if a is None else BATCH, in_axes, is_leaf=lambda a: a is None
    )


def place(tree: PyTree, specs: PyTree, mesh: Mesh) -> PyTree:
    """Global arrays of ``tree``'s leaves laid out by ``specs`` on ``mesh``.

    Every process holds the whole host value (the loop is replicated) and supplies only the
    slices its own devices hold, so the same call works for one device, several, or several
    hosts.
    """

    def one(leaf: ArrayLike, spec: PartitionSpec) -> Array:
        host = np.asarray(leaf)
        sharding = NamedSharding(mesh, spec)
        return jax.make_array_from_callback(host.shape, sharding, lambda index: host[index])

    # ``specs`` may be a prefix of ``tree``: one spec for a whole subtree (e.g. HKParams rows)
    return jax.tree.map(
        lambda spec, sub: jax.tree.map(lambda leaf: one(leaf, spec), sub),
        specs,
        tree,
        is_leaf=lambda x: isinstance(x, PartitionSpec),
    )


_GATHERS = itertools.count()  # every process gathers the same results in the same order
BARRIER_TIMEOUT_S = 900


def gather(tree: PyTree) -> PyTree:
    """Host (numpy) values of global arrays: every process gets every robot's rows."""
    if jax.process_count() == 1:
        return jax.device_get(tree)
    # Gloo sets up its context at the first collective and waits only 30 s for the others: a
    # process still compiling its rollout (seen on a loaded 2-core CPU) made the others fail
    # with DEADLINE_EXCEEDED. The coordination service's barrier, whose timeout is ours, lines
    # the processes up before every gather.
    _barrier(f"sqevo-gather-{next(_GATHERS)}")
    return multihost_utils.process_allgather(tree, tiled=True)


def _barrier(name: str) -> None:
    # jax has no public barrier with a timeout (sync_global_devices is itself a collective)
    from jax._src import distributed

    client = distributed.global_state.client
    if client is not None:
        client.wait_at_barrier(name, timeout_in_ms=BARRIER_TIMEOUT_S * 1000)
