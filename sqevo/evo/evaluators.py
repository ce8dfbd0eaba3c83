"""What the evolution loop calls to score designs.

An evaluator has one method, ``submit(morphs, keys) -> pending``: it starts the evaluation of a
batch (leading axis B) and returns at once; ``pending.result()`` blocks and returns a
:class:`~sqevo.sim.EvalResult`. ``pending.build_seconds``, ``pending.dispatch_seconds`` and
``pending.wait_seconds`` say how long the host spent preparing the batch, launching it (with any
compile) and how long ``result()`` waited.

- :class:`SimEvaluator`: the real thing, the MJX simulator of ``sqevo.sim``.
- :class:`SyntheticEvaluator`: a cheap, deterministic stand-in whose fitness is a known function of
  the morphology, for testing and comparing algorithms without physics.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Protocol

import jax
import jax.numpy as jnp
import numpy as np

from sqevo import sim
from sqevo.config import Config
from sqevo.encoders import CHASSIS, Morphology
from sqevo.sim import EvalResult
from sqevo.sim.bucket import padded_size
from sqevo.types import Array
from sqevo.utils import pad_rows

__all__ = ["Evaluator", "Pending", "SimEvaluator", "SyntheticEvaluator", "chassis_fill"]


class Pending(Protocol):
    build_seconds: float  # host time preparing the batch (MuJoCo models)
    dispatch_seconds: float  # host time launching it (including compiles on first use)
    wait_seconds: float  # time result() blocked

    def result(self) -> EvalResult: ...


class Evaluator(Protocol):
    def submit(self, morphs: Morphology, keys: Array) -> Pending: ...


class SimEvaluator:
    """Scores designs with :func:`sqevo.sim.submit` in the config's arena."""

    def __init__(self, cfg: Config, env: str | None = None):
        self.cfg = cfg
        self.env = env or cfg.env

    def submit(self, morphs: Morphology, keys: Array) -> Pending:
        return sim.submit(morphs, self.env, keys, self.cfg)


def chassis_fill(morphs: Morphology) -> Array:
    """Share of the design grid filled with chassis voxels, in [0, 1] (a synthetic fitness)."""
    voxels = jnp.asarray(morphs.voxels)
    return (voxels == CHASSIS).mean(axis=(-3, -2, -1))


class _Done:
    def __init__(self, result: EvalResult, build_seconds: float):
        self._result = result
        self.build_seconds = build_seconds
        self.dispatch_seconds = 0.0
        self.wait_seconds = 0.0

    def result(self) -> EvalResult:
        return self._result


class SyntheticEvaluator:
    """Fitness = ``fitness_fn(morphs)`` (default :func:`chassis_fill`); no physics.

    Every design is stable, ``visited`` marks one tile per design, ``final_pos`` and
    ``lowest_z`` are 0. The
    score is a deterministic function of the design, so runs are reproducible bit for bit.
    """

    def __init__(self, cfg: Config, fitness_fn: Callable[[Morphology], Array] = chassis_fill):
        self.cfg = cfg
        self._fitness = jax.jit(fitness_fn)

    def submit(self, morphs: Morphology, keys: Array) -> Pending:
        start = time.perf_counter()
        n, tiles = np.shape(morphs.comp_type)[0], self.cfg.arena.tiles
        # padded to a size of sim.batch_sizes, as the simulator does: a few shapes, few compiles
        padded = pad_rows(jax.tree.map(np.asarray, morphs), padded_size(n, self.cfg))
        score = np.asarray(self._fitness(padded), np.float32)[:n]
        visited = np.zeros((n, tiles, tiles), bool)
        visited[:, 0, 0] = True
        result = EvalResult(
            score=jnp.asarray(score),
            visited=jnp.asarray(visited),
            unstable=jnp.zeros(n, bool),
            final_pos=jnp.zeros((n, 3), jnp.float32),
            trajectory=None,
            lowest_z=jnp.zeros(n, jnp.float32),
        )
        return _Done(result, time.perf_counter() - start)
