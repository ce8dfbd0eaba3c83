"""The asynchronous evolution loop of docs/paper.md §5, shared by AME and MAP-Elites.

The loop keeps an evaluation queue of ``evo.queue_size`` designs. Designs are evaluated in
*jobs*: each job takes every waiting design with the same job key as the oldest waiting design
(the evaluator's ``job_keys``; for the simulator its bucket: the same component count, or with
``sim.component_buckets`` the same padded count), at most ``max(sim.batch_sizes)`` designs, so
results come back job by job and update the container as they arrive; then as many
offspring as came back join the queue. With ``evo.overlap`` the next job is built and dispatched
before the current one is waited for, so the host builds MuJoCo models while the device
simulates.

Everything random is derived from the run's seed and counters (the id of a design, the number
of designs created so far), never from wall-clock order, so a run resumed from a checkpoint
repeats exactly what the uninterrupted run would have done.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.stages import Wrapped

from sqevo import encoders, genome
from sqevo.config import Config
from sqevo.evo import algorithms
from sqevo.evo.containers import Container, GridArchive, insert
from sqevo.evo.evaluators import Evaluator, Pending
from sqevo.genome import DesignSpace, RobotGenome
from sqevo.sim.jobs import JobProgress
from sqevo.types import Array, PyTree, RNGKey
from sqevo.utils import pad_rows

__all__ = ["EvoState", "Evolution", "Update", "Waiting", "decoder", "init_state", "max_job"]

log = logging.getLogger(__name__)


@dataclasses.dataclass
class EvoState:
    """Everything a run needs to continue: containers, the queue, the counters.

    Queue rows (``queue_ids``, ``queue_genomes``, ``queue_morphs``) are in creation order;
    ``inflight`` holds the ids of the jobs dispatched but not yet applied, and
    ``inflight_job`` beside it the job of each: the id of its oldest design (jobs are
    dispatched oldest first, so these labels sort in dispatch order).
    """

    container: Container  # the algorithm's (sqevo.evo.algorithms)
    grid: GridArchive  # the report grid: the container itself, or its projection (AME)
    queue_ids: np.ndarray  # int64 [q]
    queue_genomes: object  # numpy pytree, leading axis q
    queue_morphs: encoders.Morphology  # numpy pytree, leading axis q
    inflight: np.ndarray  # int64 ids of the dispatched jobs
    inflight_job: np.ndarray  # int64, per inflight id: the oldest id of its job
    created: int = 0  # designs created (ids 0 .. created - 1)
    evaluated: int = 0
    updates: int = 0
    unstable: int = 0  # evaluated designs whose simulation went unstable
    elapsed: float = 0.0  # wall seconds of loop time in earlier sessions of this run


@dataclasses.dataclass(frozen=True)
class Update:
    """One applied job, as reported to ``on_update`` and written to metrics.jsonl."""

    update: int
    evaluated: int
    coverage: int
    qd_score: float
    max_fitness: float
    evals_per_s: float
    wall_s: float
    batch: int
    components: int  # slots of the job's bucket (its component count unless padded)
    added: int
    unstable: int
    build_s: float  # host time building this job's models
    dispatch_s: float  # host time launching it (compiles on first use of a bucket shape)
    wait_s: float  # time spent blocked on its result

    def row(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class Waiting:
    """The job the loop is waiting for, as reported to ``on_wait`` (about twice a second)."""

    job: int  # 1 for the run's first job (this update's number once applied)
    progress: JobProgress  # how far it has got
    in_flight: int  # jobs dispatched and not applied (this one included)
    waited_s: float  # seconds since the loop began waiting for it


POLL_S = 0.5  # seconds between checks of the stop flag (and progress reports) while waiting


def max_job(cfg: Config) -> int:
    """The most designs one job (one bucket) holds."""
    return min(cfg.evo.queue_size, max(cfg.sim.batch_sizes))


def _keys(cfg: Config) -> tuple[RNGKey, RNGKey, RNGKey]:
    k_init, k_breed, k_eval = jax.random.split(jax.random.key(cfg.seed), 3)
    return k_init, k_breed, k_eval


def _ops(cfg: Config) -> dict[str, Callable[..., Any]]:
    """Jitted, fixed-shape operations of the loop for ``cfg``'s design space and queue size."""
    return _ops_for(DesignSpace.of(cfg), cfg.evo.queue_size)


@functools.cache
def _ops_for(space: DesignSpace, q: int) -> dict[str, Callable[..., Any]]:
    """The loop's programs, keyed on what shapes them: runs that differ in anything else
    (seed, budget, arena, physics, checkpointing, the container's settings, which reach
    ``offspring`` as its argument's static fields) share them; the insert is
    :func:`sqevo.evo.containers.insert`, shared by every run."""
    # one decode program for random designs and offspring alike (decoding dominates compile time)
    decode = decoder(space)

    @jax.jit
    def random_designs(key: RNGKey) -> RobotGenome:
        return genome.random(key, q, space.encoding, space)

    @jax.jit
    def offspring(container: Container, key: RNGKey) -> RobotGenome:
        k_sel, k_mut = jax.random.split(key)
        parents = container.select(k_sel, q)
        mutate = jax.vmap(lambda k, g: genome.mutate(k, g, space))
        return mutate(jax.random.split(k_mut, q), parents)

    @jax.jit
    def grid_metrics(grid: GridArchive) -> dict[str, Array]:
        return grid.metrics()

    eval_keys = jax.jit(jax.vmap(jax.random.fold_in, in_axes=(None, 0)))
    return dict(
        decode=decode,
        random_designs=random_designs,
        offspring=offspring,
        grid_metrics=grid_metrics,
        eval_keys=eval_keys,
    )


@functools.cache
def _example(space: DesignSpace) -> PyTree:
    """The shapes and dtypes of one genome (traced, never run: drawing it eagerly, op by op,
    took ~10 s on two CPU cores at every start)."""
    return jax.eval_shape(lambda: genome.random_one(jax.random.key(0), space.encoding, space))


@functools.cache
def _example_morph(space: DesignSpace) -> PyTree:
    return jax.eval_shape(
        lambda: encoders.decode(genome.random_one(jax.random.key(0), space.encoding, space), space)
    )


def decoder(cfg: Config | DesignSpace) -> Wrapped:
    """jit(vmap(decode)) for a config's design space, kept for the process (one trace per
    batch shape; configs with the same design space share it)."""
    return _decoder(DesignSpace.of(cfg))


@functools.cache
def _decoder(space: DesignSpace) -> Wrapped:
    return jax.jit(jax.vmap(lambda g: encoders.decode(g, space)))


def _empty_rows(tree_shape: PyTree) -> PyTree:
    return jax.tree.map(lambda s: np.zeros((0, *s.shape), s.dtype), tree_shape)


def init_state(cfg: Config) -> EvoState:
    """A fresh run: empty containers, empty queue."""
    space = DesignSpace.of(cfg)
    example = _example(space)
    container = algorithms.get(cfg.algo).init(example, cfg.evo)
    grid = container.project(GridArchive.init(example, cfg.evo))
    return EvoState(
        container=container,
        grid=grid,
        queue_ids=np.zeros(0, np.int64),
        queue_genomes=_empty_rows(example),
        queue_morphs=_empty_rows(_example_morph(space)),
        inflight=np.zeros(0, np.int64),
        inflight_job=np.zeros(0, np.int64),
    )


def _take(tree: PyTree, rows: np.ndarray | slice) -> PyTree:
    return jax.tree.map(lambda a: a[rows], tree)


def _concat(a: PyTree, b: PyTree) -> PyTree:
    return jax.tree.map(lambda x, y: np.concatenate([x, np.asarray(y).astype(x.dtype)]), a, b)


class Evolution:
    """Runs a state forward with an evaluator until the budget is spent.

    Args:
      cfg: the run config (``algo``, ``encoding``, ``budget``, ``seed``, ``evo.*``).
      evaluator: see :mod:`sqevo.evo.evaluators`.
      state: where to start; a fresh run when omitted.

    Every change of ``self.state`` is one assignment of a new :class:`EvoState`, so an interrupt
    (Ctrl-C) arriving anywhere leaves either the state before a job was applied or after it.
    """

    def __init__(self, cfg: Config, evaluator: Evaluator, state: EvoState | None = None):
        self.cfg = cfg
        self.evaluator = evaluator
        self.state = state if state is not None else init_state(cfg)
        self._ops = _ops(cfg)
        self._k_init, self._k_breed, self._k_eval = _keys(cfg)
        self.stopped = False  # whether the last run() returned because ``stop`` was set

    # -- queue -------------------------------------------------------------------------------

    def fill_queue(self) -> int:
        """Tops the queue up to ``evo.queue_size`` with new designs (random ones while the
        container is empty, offspring otherwise), never beyond the budget. Returns how many."""
        before = self.state.created
        self.state = self._filled(self.state)
        return self.state.created - before

    def _filled(self, s: EvoState) -> EvoState:
        cfg = self.cfg
        n = min(cfg.evo.queue_size - len(s.queue_ids), cfg.budget - s.created)
        if n <= 0:
            return s
        if int(s.container.count) == 0:
            genomes = self._ops["random_designs"](jax.random.fold_in(self._k_init, s.created))
        else:
            genomes = self._ops["offspring"](
                s.container, jax.random.fold_in(self._k_breed, s.created)
            )
        morphs = self._ops["decode"](genomes)
        genomes, morphs = jax.device_get((_take(genomes, slice(0, n)), _take(morphs, slice(0, n))))
        return dataclasses.replace(
            s,
            queue_ids=np.concatenate([s.queue_ids, s.created + np.arange(n, dtype=np.int64)]),
            queue_genomes=_concat(s.queue_genomes, genomes),
            queue_morphs=_concat(s.queue_morphs, morphs),
            created=s.created + n,
        )

    def next_job(self) -> np.ndarray:
        """Queue rows of the next job: the waiting designs in the oldest one's bucket."""
        s = self.state
        return self._first_job(np.flatnonzero(~np.isin(s.queue_ids, s.inflight)))

    def _first_job(self, rows: np.ndarray) -> np.ndarray:
        """Of queue ``rows`` (creation order), those in the first one's bucket, at most a job."""
        if len(rows) == 0:
            return rows
        job_keys = np.asarray(self.evaluator.job_keys(self.state.queue_morphs))
        same = rows[job_keys[rows] == job_keys[rows[0]]]
        return same[: max_job(self.cfg)]

    def _inflight_jobs(self) -> Iterator[np.ndarray]:
        """Queue rows of the jobs in flight when the state was saved, in dispatch order."""
        s = self.state
        for label in np.unique(s.inflight_job):  # sorted: dispatch order
            ids = s.inflight[s.inflight_job == label]
            yield np.flatnonzero(np.isin(s.queue_ids, ids))

    def _submit(self, rows: np.ndarray) -> tuple[np.ndarray, Pending]:
        s = self.state
        ids = s.queue_ids[rows]
        morphs = _take(s.queue_morphs, rows)
        padded = pad_rows(ids.astype(np.uint32), max_job(self.cfg))  # one shape: one compile
        keys = self._ops["eval_keys"](self._k_eval, jnp.asarray(padded))[: len(ids)]
        return ids, self.evaluator.submit(morphs, keys)

    def _dispatch(self, rows: np.ndarray) -> tuple[np.ndarray, Pending]:
        s = self.state
        ids = s.queue_ids[rows]
        self.state = dataclasses.replace(
            s,
            inflight=np.concatenate([s.inflight, ids]),
            inflight_job=np.concatenate([s.inflight_job, np.full(len(ids), ids.min())]),
        )
        return self._submit(rows)

    # -- applying results --------------------------------------------------------------------

    def apply(self, ids: np.ndarray, job: Pending, wall_s: float) -> Update:
        """Inserts a finished job (its ids and pending evaluation) into the container and the
        grid, removes it from the queue, refills the queue. Returns the update's metrics."""
        s, cfg, ops = self.state, self.cfg, self._ops
        result = job.result()
        rows = np.flatnonzero(np.isin(s.queue_ids, ids))
        rows = rows[np.argsort(s.queue_ids[rows])]  # creation order, as the job was dispatched
        n, m = len(rows), max_job(cfg)
        genomes = pad_rows(_take(s.queue_genomes, rows), m)
        morphs = _take(s.queue_morphs, rows)
        descriptors = pad_rows(np.asarray(morphs.descriptors), m)
        fitness = np.zeros(m, np.float32)
        fitness[:n] = np.asarray(result.score)
        unstable = np.asarray(result.unstable)
        valid = np.zeros(m, bool)
        valid[:n] = True if cfg.evo.insert_unstable else ~unstable
        container, added = insert(s.container, genomes, descriptors, fitness, valid)
        grid = container.project(s.grid, (genomes, descriptors, fitness, valid))
        keep = np.ones(len(s.queue_ids), bool)
        keep[rows] = False
        new = dataclasses.replace(
            s,
            container=container,
            grid=grid,
            queue_ids=s.queue_ids[keep],
            queue_genomes=_take(s.queue_genomes, keep),
            queue_morphs=_take(s.queue_morphs, keep),
            inflight=s.inflight[~np.isin(s.inflight, ids)],
            inflight_job=s.inflight_job[~np.isin(s.inflight, ids)],
            evaluated=s.evaluated + n,
            updates=s.updates + 1,
            unstable=s.unstable + int(unstable.sum()),
            elapsed=wall_s,
        )
        metrics = jax.device_get(ops["grid_metrics"](grid))
        coverage, qd, best = metrics["coverage"], metrics["qd_score"], metrics["max_fitness"]
        self.state = self._filled(new)
        return Update(
            update=new.updates,
            evaluated=new.evaluated,
            coverage=int(coverage),
            qd_score=float(qd),
            max_fitness=float(best) if math.isfinite(best) else 0.0,
            evals_per_s=new.evaluated / max(wall_s, 1e-9),
            wall_s=wall_s,
            batch=n,
            components=int(np.asarray(self.evaluator.job_keys(morphs))[0]),
            added=int(np.asarray(added)[:n].sum()),
            unstable=int(unstable.sum()),
            build_s=job.build_seconds,
            dispatch_s=job.dispatch_seconds,
            wait_s=job.wait_seconds,
        )

    # -- the loop ----------------------------------------------------------------------------

    def run(
        self,
        on_update: Callable[[Update, EvoState], None] | None = None,
        stop: threading.Event | None = None,
        on_wait: Callable[[Waiting], None] | None = None,
    ) -> EvoState:
        """Evaluates until ``budget`` designs have been evaluated or ``stop`` is set; returns
        the state.

        ``on_update(update, state)`` is called after each applied job, with the state consistent
        (a checkpoint taken there resumes exactly). ``on_wait(waiting)`` is called about every
        ``POLL_S`` seconds while the loop waits for a job. Once ``stop`` is set the loop
        dispatches nothing more, cancels the jobs in flight (they stay marked in flight, to be
        evaluated again on resume) and returns the state of the last applied job, with
        :attr:`stopped` true; it notices within ``POLL_S`` seconds while waiting for a job.
        """
        self.stopped = False
        t0, base = time.perf_counter(), self.state.elapsed
        self.fill_queue()
        jobs: deque = deque()
        depth = 2 if self.cfg.evo.overlap else 1  # with overlap: build the next while waiting

        def stopping() -> bool:
            if stop is None or not stop.is_set():
                return False
            for _, job in jobs:
                job.cancel()
            self.stopped = True
            return True

        try:
            for rows in self._inflight_jobs():  # resumed with jobs in flight: the same designs
                if stopping():
                    break
                jobs.append(self._submit(rows))
            while not stopping():
                while len(jobs) < depth:
                    rows = self.next_job()
                    if len(rows) == 0:
                        break
                    jobs.append(self._dispatch(rows))
                    if stopping():
                        break
                if self.stopped or not jobs:
                    break
                ids, job = jobs[0]
                waited = time.perf_counter()
                while not job.wait(POLL_S):
                    if stopping():
                        break
                    if on_wait is not None:
                        progress = job.progress()
                        on_wait(
                            Waiting(
                                self.state.updates + 1,
                                progress,
                                len(jobs),
                                time.perf_counter() - waited,
                            )
                        )
                if self.stopped:
                    break
                jobs.popleft()
                update = self.apply(ids, job, base + time.perf_counter() - t0)
                if on_update is not None:
                    on_update(update, self.state)
        except BaseException:  # an exception (or a hard Ctrl-C): no job left running for nobody
            for _, job in jobs:
                job.cancel()
            raise
        self.state = dataclasses.replace(self.state, elapsed=base + time.perf_counter() - t0)
        return self.state
