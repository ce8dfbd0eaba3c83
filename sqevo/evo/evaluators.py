"""What the evolution loop calls to score designs.

An evaluator has two methods. ``job_keys(morphs)`` says how designs group into jobs: designs
with equal keys may be evaluated together (for the simulator, one bucket: one model structure,
one compiled program), so the loop never needs to know what a bucket is. ``submit(morphs,
keys) -> pending`` starts the evaluation of a batch (leading axis B, one job key) and returns
at once. The pending evaluation (:class:`Pending`, e.g. :class:`sqevo.sim.PendingEvaluation`)
can be waited for with a timeout (``wait``), asked how far it has got (``progress``),
cancelled (``cancel``), and ``result()`` blocks and returns a :class:`~sqevo.sim.EvalResult`.
``pending.build_seconds``, ``pending.dispatch_seconds`` and ``pending.wait_seconds`` say how
long the host spent preparing the batch, launching it (with any compile) and how long
``result()`` waited. The loop only ever blocks in ``wait``, so Ctrl-C reaches it within one
timeout.

- :class:`SimEvaluator`: the real thing, the MJX simulator of ``sqevo.sim``.
- :class:`SyntheticEvaluator`: a cheap, deterministic stand-in whose fitness is a known function of
  the morphology, for testing and comparing algorithms without physics.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from typing import Protocol

import jax
import jax.numpy as jnp
import numpy as np

from sqevo import config, sim
from sqevo.config import Config
from sqevo.encoders import CHASSIS, Morphology
from sqevo.sim import EvalResult, JobProgress
from sqevo.sim.bucket import bucket_keys, padded_size
from sqevo.types import Array
from sqevo.utils import pad_rows

__all__ = [
    "Completed",
    "Evaluator",
    "Pending",
    "SimEvaluator",
    "SyntheticEvaluator",
    "chassis_fill",
    "simulation_key",
]


class Pending(Protocol):
    """An evaluation in flight."""

    @property
    def build_seconds(self) -> float:
        """Host time preparing the batch (MuJoCo models)."""
        ...

    @property
    def dispatch_seconds(self) -> float:
        """Host time launching it (including compiles on first use)."""
        ...

    @property
    def wait_seconds(self) -> float:
        """Time ``wait()`` and ``result()`` blocked."""
        ...

    def wait(self, timeout: float) -> bool:
        """Blocks at most ``timeout`` seconds; whether the result is ready."""
        ...

    def progress(self) -> JobProgress:
        """How far the evaluation has got."""
        ...

    def cancel(self) -> None:
        """Stops (or abandons) the evaluation; ``result()`` is not called afterwards."""
        ...

    def result(self) -> EvalResult:
        """The result (blocks until it is ready)."""
        ...


class Evaluator(Protocol):
    def job_keys(self, morphs: Morphology) -> np.ndarray:
        """int [B]: designs with equal keys can share one job (one submit)."""
        ...

    def submit(self, morphs: Morphology, keys: Array) -> Pending:
        """Starts evaluating a batch of designs of one job key; returns at once."""
        ...


def simulation_key(cfg: Config, env: str) -> str:
    """What a simulation's result depends on besides the designs and their keys: the arena and
    the ``sim``, ``control``, ``robot``, ``arena`` and ``grid`` settings. Runs with equal keys
    may share simulation batches (a study's runs of one arena; the algorithm, encoding, seed
    and budget do not enter)."""
    d = config.to_dict(cfg)
    sections = ("sim", "control", "robot", "arena", "grid")
    return json.dumps({"env": env, **{k: d[k] for k in sections}})


class SimEvaluator:
    """Scores designs with :func:`sqevo.sim.submit` in the config's arena.

    ``share_key``: evaluators with equal keys simulate the same way, so their designs may go
    out in one submission (:func:`sqevo.evo.loop.run_together`).
    """

    def __init__(self, cfg: Config, env: str | None = None):
        self.cfg = cfg
        self.env = env or cfg.env
        self.share_key = ("sim", simulation_key(cfg, self.env))

    def job_keys(self, morphs: Morphology) -> np.ndarray:
        """The simulator bucket of each design (its component slots, ``sim.component_buckets``)."""
        return bucket_keys(np.asarray(morphs.comp_type), self.cfg)

    def submit(self, morphs: Morphology, keys: Array) -> Pending:
        return sim.submit(morphs, self.env, keys, self.cfg)


def chassis_fill(morphs: Morphology) -> Array:
    """Share of the design grid filled with chassis voxels, in [0, 1] (a synthetic fitness)."""
    voxels = jnp.asarray(morphs.voxels)
    return (voxels == CHASSIS).mean(axis=(-3, -2, -1))


class Completed:
    """A :class:`Pending` whose result is already there (for evaluators that finish in
    ``submit``)."""

    def __init__(self, result: EvalResult, build_seconds: float = 0.0):
        self._result = result
        self.build_seconds = build_seconds
        self.dispatch_seconds = 0.0
        self.wait_seconds = 0.0

    def wait(self, timeout: float) -> bool:
        return True

    def progress(self) -> JobProgress:
        n = int(np.shape(self._result.score)[0])
        return JobProgress(
            robots=n,
            control_steps=1,
            period_s=0.0,
            substeps=1,
            done=n,
            started=True,
            finished=True,
        )

    def cancel(self) -> None:
        pass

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
        # the same function and padding: any two such evaluators score alike
        self.share_key = ("synthetic", fitness_fn, cfg.arena.tiles, tuple(cfg.sim.batch_sizes))

    # the simulator's buckets, so algorithms tested here see the simulator's jobs
    job_keys = SimEvaluator.job_keys

    def submit(self, morphs: Morphology, keys: Array) -> Pending:
        start = time.perf_counter()
        n, tiles = np.shape(morphs.comp_type)[0], self.cfg.arena.tiles
        # padded to a size of sim.batch_sizes, as the simulator does: a few shapes, few compiles
        padded = pad_rows(jax.tree.map(np.asarray, morphs), padded_size(n, self.cfg))
        score = np.asarray(self._fitness(padded), np.float32)[:n]
        visited = np.zeros((n, tiles, tiles), bool)
        visited[:, 0, 0] = True
        # host arrays put on the device as they are (jnp.asarray and jnp.zeros compile a
        # program for every job size)
        result = EvalResult(
            score=jax.device_put(score),
            visited=jax.device_put(visited),
            unstable=jax.device_put(np.zeros(n, bool)),
            final_pos=jax.device_put(np.zeros((n, 3), np.float32)),
            trajectory=None,
            lowest_z=jax.device_put(np.zeros(n, np.float32)),
        )
        return Completed(result, time.perf_counter() - start)
