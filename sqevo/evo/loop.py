"""The asynchronous evolution loop of docs/paper.md §5, shared by AME and MAP-Elites.

The loop keeps an evaluation queue of ``evo.queue_size`` designs. Designs are evaluated in
*jobs*: each job takes every waiting design with the same job key as the oldest waiting design
(the evaluator's ``job_keys``; for the simulator its bucket: the same component count, or with
``sim.component_buckets`` the same padded count), at most ``max(sim.batch_sizes)`` designs, so
results come back job by job and update the container as they arrive; then as many
offspring as came back join the queue. With ``evo.overlap`` the next job is built and dispatched
before the current one is waited for, so the host builds MuJoCo models while the C engine
simulates (MJX's rollout call on a GPU returns when the rollout is done: there they take turns).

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

from sqevo import encoders, genome
from sqevo.config import Config, EvoConfig
from sqevo.evo import algorithms
from sqevo.evo.containers import CellGrid, Container, GridArchive, insert
from sqevo.evo.evaluators import Evaluator, Pending
from sqevo.genome import DesignSpace, RobotGenome
from sqevo.sim.jobs import JobProgress
from sqevo.types import Array, PyTree, RNGKey
from sqevo.utils import concat_rows, pad_rows, take_rows

__all__ = [
    "EvoState",
    "Evolution",
    "JobShare",
    "Request",
    "SharedJob",
    "Update",
    "Waiting",
    "decode_rows",
    "init_state",
    "max_job",
    "run_evo_config",
    "run_together",
]

log = logging.getLogger(__name__)


@dataclasses.dataclass
class EvoState:
    """Everything a run needs to continue: containers, the queue, the counters.

    Queue rows (``queue_ids``, ``queue_parents``, ``queue_genomes``, ``queue_morphs``) are in
    creation order;
    ``inflight`` holds the ids of the jobs dispatched but not yet applied, and
    ``inflight_job`` beside it the job of each: the id of its oldest design (jobs are
    dispatched oldest first, so these labels sort in dispatch order).
    """

    container: Container  # the algorithm's (sqevo.evo.algorithms)
    grid: GridArchive  # the report grid: the container itself, or its projection (AME)
    # the container's twin: the same kind, fed the same inserts, holding design ids instead of
    # genomes, so a selection with the same key names the parents' ids (None when unknown: a
    # run resumed from a checkpoint written before ids were kept)
    lineage: Container | None
    queue_ids: np.ndarray  # int64 [q]
    queue_parents: np.ndarray  # int64 [q]: each queued design's parent id, -1 for random ones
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
    # the job's designs, one row each (sqevo.evo.designlog's columns); not in metrics.jsonl
    designs: dict[str, np.ndarray] = dataclasses.field(default_factory=dict, repr=False)

    def row(self) -> dict:
        """The metrics.jsonl row: every field but the designs."""
        return {k: v for k, v in dataclasses.asdict(self).items() if k != "designs"}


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
    :func:`sqevo.evo.containers.insert`, shared by every run. (Selection and the insert take
    the container as an argument, so they compile once per container shape: a grid's genome
    store has ``min(cells, budget)`` rows, so runs whose budgets differ below the cell count
    compile them once each, a few seconds on a CPU.)"""
    # one decode program for random designs and offspring alike (decoding dominates compile time)
    decode = encoders.batch_decoder(space)

    @jax.jit
    def random_designs(key: RNGKey) -> RobotGenome:
        return genome.random(key, q, space.encoding, space)

    # selection and mutation are two programs: the selection is the container's (one per
    # container type, small), the mutation the design space's, so runs of one design space
    # share it whatever their algorithm (a study of the four variants compiles two mutations,
    # not four; ~5 s each on a CPU core)
    @jax.jit
    def select_parents(container: Container, key: RNGKey) -> RobotGenome:
        return container.select(jax.random.split(key)[0], q)

    @jax.jit
    def mutate_parents(parents: RobotGenome, key: RNGKey) -> RobotGenome:
        mutate = jax.vmap(lambda k, g: genome.mutate(k, g, space))
        return mutate(jax.random.split(jax.random.split(key)[1], q), parents)

    def offspring(container: Container, key: RNGKey) -> RobotGenome:
        """``q`` parents selected from ``container`` with the first of the two keys split from
        ``key``, each mutated with its own key split from the second."""
        return mutate_parents(select_parents(container, key), key)

    @jax.jit
    def parent_ids(lineage: Container, key: RNGKey) -> Array:
        # the same selection key as offspring: the twin picks the same slots, holding ids
        return lineage.select(jax.random.split(key)[0], q)

    @jax.jit
    def grid_metrics(grid: GridArchive) -> dict[str, Array]:
        return grid.metrics()

    eval_keys = jax.jit(jax.vmap(jax.random.fold_in, in_axes=(None, 0)))
    return dict(
        decode=decode,
        random_designs=random_designs,
        offspring=offspring,
        select_parents=select_parents,
        mutate_parents=mutate_parents,
        parent_ids=parent_ids,
        grid_metrics=grid_metrics,
        eval_keys=eval_keys,
    )


@functools.cache
def _example_morph(space: DesignSpace) -> PyTree:
    return jax.eval_shape(lambda g: encoders.decode(g, space), genome.example(space))


def decode_rows(cfg: Config, genomes: RobotGenome) -> encoders.Morphology:
    """Decodes any number of genomes (leading axis the rows) to host arrays with the loop's
    own program: in chunks of ``evo.queue_size`` rows (the shape the loop decodes), the last
    padded by repeating its first row, so exporting elites or rebuilding logged designs
    compiles nothing the run has not (a decode is a few seconds of compiling on a CPU). No
    rows give a morphology of no rows."""
    n = int(jax.tree.leaves(genomes)[0].shape[0])
    if n == 0:
        return _empty_rows(_example_morph(DesignSpace.of(cfg)))
    return encoders.decode_in_chunks(genomes, cfg.evo.queue_size, cfg)


ID = jax.ShapeDtypeStruct((), jnp.int32)
"""What the lineage twin stores per entry: a design id (int32)."""


def _empty_rows(tree_shape: PyTree) -> PyTree:
    return jax.tree.map(lambda s: np.zeros((0, *s.shape), s.dtype), tree_shape)


def run_evo_config(cfg: Config, created: int = 0) -> EvoConfig:
    """The ``evo`` settings a run's containers are built with: ``evo.archive_capacity`` 0
    resolved to ``min(cells, max(budget, created))``. A run fills at most one cell per design
    it evaluates, and it evaluates the designs it created: ``created`` (a resumed run's count)
    exceeds the budget only when a run is resumed with a smaller one."""
    evo = cfg.evo
    if evo.archive_capacity == 0:
        cells = CellGrid.of(evo).cells
        evo = dataclasses.replace(evo, archive_capacity=min(cells, max(cfg.budget, created)))
    return evo


def init_state(cfg: Config, created: int = 0) -> EvoState:
    """A fresh run: empty containers, empty queue; their stores sized for ``created`` designs
    at least (:func:`run_evo_config`; a checkpoint's count when one is restored into it)."""
    space = DesignSpace.of(cfg)
    example = genome.example(space)
    algorithm = algorithms.get(cfg.algo)
    evo = run_evo_config(cfg, created)
    container = algorithm.init(example, evo)
    grid = container.project(GridArchive.init(example, evo))
    return EvoState(
        container=container,
        grid=grid,
        lineage=algorithm.init(ID, evo),
        queue_ids=np.zeros(0, np.int64),
        queue_parents=np.zeros(0, np.int64),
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
            parents = np.full(n, -1, np.int64)
        else:
            key = jax.random.fold_in(self._k_breed, s.created)
            genomes = self._ops["offspring"](s.container, key)
            if s.lineage is None:
                parents = np.full(n, -1, np.int64)
            else:
                ids = self._ops["parent_ids"](s.lineage, key)
                parents = np.asarray(ids, np.int64)[:n]  # sliced on the host, as below
        morphs = self._ops["decode"](genomes)
        # to the host first, then the first n rows: slicing device arrays compiled a program per
        # leaf and row count (an eager op each), a few seconds per queue size on a CPU
        genomes, morphs = _take(jax.device_get((genomes, morphs)), slice(0, n))
        return dataclasses.replace(
            s,
            queue_ids=np.concatenate([s.queue_ids, s.created + np.arange(n, dtype=np.int64)]),
            queue_parents=np.concatenate([s.queue_parents, parents]),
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

    def eval_keys(self, ids: np.ndarray) -> Array:
        """The evaluation (sensor-noise) key of each design id: derived from the run's seed and
        the id alone, so a design is simulated with the same noise wherever and whenever it
        runs."""
        padded = pad_rows(np.asarray(ids).astype(np.uint32), max_job(self.cfg))  # one compile
        keys = self._ops["eval_keys"](self._k_eval, jax.device_put(padded))
        return take_rows(keys, slice(len(ids)))

    def request(self, rows: np.ndarray) -> Request:
        """What the evaluator needs to simulate queue ``rows`` (marks nothing)."""
        s = self.state
        ids = s.queue_ids[rows]
        morphs = _take(s.queue_morphs, rows)
        key = np.asarray(self.evaluator.job_keys(morphs))[0]
        return Request(ids, morphs, self.eval_keys(ids), int(key))

    def dispatch(self, rows: np.ndarray) -> Request:
        """Marks queue ``rows`` as in flight (one job) and returns their request."""
        s = self.state
        ids = s.queue_ids[rows]
        self.state = dataclasses.replace(
            s,
            inflight=np.concatenate([s.inflight, ids]),
            inflight_job=np.concatenate([s.inflight_job, np.full(len(ids), ids.min())]),
        )
        return self.request(rows)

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
        ids_sorted = s.queue_ids[rows]
        lineage = s.lineage
        if lineage is not None:
            id_rows = pad_rows(ids_sorted.astype(np.int32), m)
            lineage = insert(lineage, id_rows, descriptors, fitness, valid)[0]
        designs = {
            "id": ids_sorted,
            "parent": s.queue_parents[rows],
            "update": np.full(n, s.updates + 1, np.int64),
            "fitness": fitness[:n],
            "unstable": unstable.astype(bool),
            "descriptors": descriptors[:n],
            "key": np.asarray(jax.random.key_data(self.eval_keys(ids_sorted))),
            "genome": _take(s.queue_genomes, rows),
        }
        keep = np.ones(len(s.queue_ids), bool)
        keep[rows] = False
        new = dataclasses.replace(
            s,
            container=container,
            grid=grid,
            lineage=lineage,
            queue_ids=s.queue_ids[keep],
            queue_parents=s.queue_parents[keep],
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
            designs=designs,
        )

    # -- the loop ---------------------------------------------------------------------------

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

        This is :func:`run_together` with one run.
        """
        run_together(
            [self],
            None if on_update is None else lambda _, u, s: on_update(u, s),
            stop,
            None if on_wait is None else lambda _, w: on_wait(w),
        )
        return self.state


@dataclasses.dataclass(frozen=True)
class Request:
    """One run's job, ready to simulate: its design ids, morphologies, evaluation keys and
    job key (the evaluator's grouping; requests of equal job keys may share a submission)."""

    ids: np.ndarray
    morphs: encoders.Morphology
    keys: Array
    job_key: int


class SharedJob:
    """One submission holding the requests of one or more runs, concatenated in order."""

    def __init__(self, evaluator: Evaluator, requests: list[Request]):
        self.total = sum(len(r.ids) for r in requests)
        morphs = jax.tree.map(lambda *a: np.concatenate(a), *[r.morphs for r in requests])
        keys = concat_rows([r.keys for r in requests])
        self.pending = evaluator.submit(morphs, keys)
        self._result: Any = None
        self._cancelled = False

    def result(self) -> Any:
        """The whole submission's result, on the host (fetched once; each run slices its rows)."""
        if self._result is None:
            self._result = jax.device_get(self.pending.result())
        return self._result

    def cancel(self) -> None:
        if not self._cancelled:
            self._cancelled = True
            self.pending.cancel()


class JobShare:
    """One request's rows of a :class:`SharedJob`, as a :class:`Pending` of its own.

    The host times of the submission are split between its requests by their share of its
    robots, so a study's per-run totals add up to what the host spent.
    """

    def __init__(self, shared: SharedJob, start: int, size: int):
        self.shared, self.start, self.size = shared, start, size
        self._share = size / max(shared.total, 1)

    @property
    def build_seconds(self) -> float:
        return self.shared.pending.build_seconds * self._share

    @property
    def dispatch_seconds(self) -> float:
        return self.shared.pending.dispatch_seconds * self._share

    @property
    def wait_seconds(self) -> float:
        return self.shared.pending.wait_seconds * self._share

    def wait(self, timeout: float) -> bool:
        return self.shared.pending.wait(timeout)

    def progress(self) -> JobProgress:
        return self.shared.pending.progress()

    def cancel(self) -> None:
        self.shared.cancel()

    def result(self) -> Any:
        rows = slice(self.start, self.start + self.size)
        # this run's rows, sliced on the host (an eager slice of a device array compiles a
        # program per leaf and row count; the results are small)
        return _take(self.shared.result(), rows)


def _share_key(evaluator: Evaluator) -> Any:
    """Which evaluators may simulate each other's designs in one submission: those with equal
    ``share_key`` (the same arena, physics and controller settings); any other only its own."""
    return getattr(evaluator, "share_key", None) or ("only", id(evaluator))


def run_together(
    runs: list[Evolution],
    on_update: Callable[[int, Update, EvoState], None] | None = None,
    stop: threading.Event | None = None,
    on_wait: Callable[[int, Waiting], None] | None = None,
) -> None:
    """Advances several independent runs until each has spent its budget or ``stop`` is set.

    Each run behaves exactly as it does alone: it keeps at most ``1 + evo.overlap`` jobs in
    flight, chooses each job from its own queue and applies its jobs in the order it dispatched
    them, so it evaluates the same designs with the same keys and reaches the same states. What
    changes is how jobs reach the evaluator: the jobs that runs dispatch in one round are
    grouped by evaluator (:func:`_share_key`) and job key, and each group goes out as one
    submission (one bucket of robots). A run applies its oldest job as soon as that job's
    submission is back and dispatches its next one; while none is back, the loop waits for
    the oldest submission still needed (checking the others every ``POLL_S`` seconds). A
    submission holds at most one job of each run, so a lone run's jobs go out one by one, as
    they always did. Which runs share a submission depends on when their jobs come back; on the
    C engine that changes no result, on MJX it can change float rounding (docs/study.md).

    ``on_update(i, update, state)`` follows each applied job of run ``i``;
    ``on_wait(i, waiting)`` is called about every ``POLL_S`` seconds while the loop waits, ``i``
    being the run whose job it waits for. On ``stop`` every job in flight is cancelled (they
    stay marked in flight in each run's state, to be evaluated again on resume) and each run's
    :attr:`~Evolution.stopped` is set.
    """
    t0 = time.perf_counter()
    bases = [r.state.elapsed for r in runs]
    for r in runs:
        r.stopped = False
        r.fill_queue()
    jobs: list[deque[tuple[np.ndarray, JobShare]]] = [deque() for _ in runs]
    in_flight: list[SharedJob] = []

    def stopping() -> bool:
        if stop is None or not stop.is_set():
            return False
        for shared in in_flight:
            shared.cancel()
        for r in runs:
            r.stopped = True
        return True

    def submit(requests: list[tuple[int, Request]]) -> None:
        """Groups the round's requests and submits each group as one job (in first-request
        order, so a lone run's jobs go out exactly as it dispatched them)."""
        groups: dict[Any, list[tuple[int, Request]]] = {}
        nth: dict[tuple[int, Any], int] = {}  # a run's requests so far per (share, job key)
        for i, req in requests:
            key = (_share_key(runs[i].evaluator), req.job_key)
            k = nth[(i, key)] = nth.get((i, key), -1) + 1
            # at most one job of a run per submission: a run's jobs go out as they would alone
            groups.setdefault((*key, k), []).append((i, req))
        for members in groups.values():
            shared = SharedJob(runs[members[0][0]].evaluator, [req for _, req in members])
            in_flight.append(shared)
            start = 0
            for i, req in members:
                jobs[i].append((req.ids, JobShare(shared, start, len(req.ids))))
                start += len(req.ids)

    try:
        # resumed with jobs in flight: the same designs, in their dispatch order
        submit([(i, r.request(rows)) for i, r in enumerate(runs) for rows in r._inflight_jobs()])
        while not stopping():
            requests: list[tuple[int, Request]] = []
            for i, r in enumerate(runs):
                depth = 2 if r.cfg.evo.overlap else 1  # with overlap: build the next while waiting
                while len(jobs[i]) + sum(j == i for j, _ in requests) < depth:
                    rows = r.next_job()
                    if len(rows) == 0:
                        break
                    requests.append((i, r.dispatch(rows)))
            submit(requests)
            if stopping() or not any(jobs):
                break
            ready = [i for i, q in enumerate(jobs) if q and q[0][1].wait(0)]
            if not ready:  # wait for the oldest submission some run needs next
                heads = {id(q[0][1].shared): i for i, q in enumerate(jobs) if q}
                oldest = next(sh for sh in in_flight if id(sh) in heads)
                i = heads[id(oldest)]
                head = jobs[i][0][1]
                waited = time.perf_counter()
                while not head.wait(POLL_S):
                    if stopping():
                        break
                    # another run's job may be back first: apply it now, never wait for others
                    ready = [j for j, q in enumerate(jobs) if q and q[0][1].wait(0)]
                    if ready:
                        break
                    if on_wait is not None:
                        since = time.perf_counter() - waited
                        w = Waiting(runs[i].state.updates + 1, head.progress(), len(jobs[i]), since)
                        on_wait(i, w)
                if runs[i].stopped:
                    break
                ready = ready or [i]
            for i in ready:
                ids, job = jobs[i].popleft()
                update = runs[i].apply(ids, job, bases[i] + time.perf_counter() - t0)
                if not any(share.shared is job.shared for q in jobs for _, share in q):
                    in_flight.remove(job.shared)
                if on_update is not None:
                    on_update(i, update, runs[i].state)
    except BaseException:  # an exception (or a hard Ctrl-C): no job left running for nobody
        for shared in in_flight:
            shared.cancel()
        raise
    now = time.perf_counter()
    for r, base in zip(runs, bases, strict=True):
        r.state = dataclasses.replace(r.state, elapsed=base + now - t0)
