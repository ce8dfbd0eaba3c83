"""Evaluations in flight: what :func:`sqevo.sim.submit` returns while robots are simulated.

A :class:`PendingEvaluation` holds one :class:`Part` per bucket, as the bucket's engine
returned it (:mod:`sqevo.sim.backends`): a :class:`FuturePart` for a closed loop run by a
worker thread (the C engine), a :class:`DevicePart` for device arrays still being computed (an
MJX rollout). The caller can

- wait for it with a timeout (``wait``), so a waiting loop stays responsive to Ctrl-C: the
  main thread never sits in a blocking call it cannot leave;
- ask how far it has got (``progress``): the C engine counts its control steps as it goes;
  an MJX rollout is one device program and says nothing until it returns;
- cancel it (``cancel``): the C engine's loop stops before its next control step (a few
  milliseconds); an MJX rollout already on the device cannot be stopped and is abandoned: its
  result is never read.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import logging
import threading
import time
from typing import Protocol

import flax.struct
import jax
import numpy as np

from sqevo.config import Config
from sqevo.sim import devices
from sqevo.sim.closed_loop import RolloutOut, schedule
from sqevo.types import Array

__all__ = [
    "Cancelled",
    "DevicePart",
    "EvalResult",
    "FuturePart",
    "JobProgress",
    "Part",
    "PendingEvaluation",
    "StepCounter",
    "ThreadPart",
]

log = logging.getLogger(__name__)


class Cancelled(RuntimeError):
    """The evaluation was cancelled before it finished; it has no result."""


@flax.struct.dataclass
class EvalResult:
    """Results of ``evaluate`` for B robots, in input order."""

    score: Array  # float32 [B]: visited tiles / tiles**2, 0 when unstable
    visited: Array  # bool [B, T, T]
    unstable: Array  # bool [B]
    final_pos: Array  # float32 [B, 3]
    trajectory: Array | None  # float32 [B, P, 2] when asked for
    # float32 [B]: the chassis frame origin's lowest z over the run (once per control step; the
    # floor's top is z = 0, robots start with their lowest floor-touching point 1 mm above it).
    # A diagnostic: robots that sink well below their rest height met too soft a contact solve
    lowest_z: Array


@dataclasses.dataclass(frozen=True)
class JobProgress:
    """How far an evaluation has got.

    ``done`` counts robot control steps (a robot advanced by one control period), summed over
    the robots; None when the engine cannot tell (an MJX rollout until it returns).
    ``started`` is False until the first control step is through (set-up and compiles).
    """

    robots: int
    control_steps: int  # per robot, for the whole simulated duration
    period_s: float  # simulated seconds per control step
    substeps: int  # physics steps per control step
    done: int | None
    started: bool
    finished: bool

    @property
    def simulated_s(self) -> float | None:
        """Simulated seconds reached (mean over the robots); None when unknown."""
        if self.done is None:
            return None
        return self.done / max(self.robots, 1) * self.period_s

    @property
    def duration_s(self) -> float:
        return self.control_steps * self.period_s

    @property
    def robot_steps(self) -> int | None:
        """Physics robot-steps done (robots x physics steps); None when unknown."""
        return None if self.done is None else self.done * self.substeps

    @property
    def fraction(self) -> float:
        """Share of the job done, in [0, 1] (0 while unknown, 1 once finished)."""
        if self.finished:
            return 1.0
        if self.done is None:
            return 0.0
        return min(1.0, self.done / max(self.robots * self.control_steps, 1))


class StepCounter:
    """Control steps completed by a running closed loop, and a cancel flag for it.

    Written by the loop's thread (one integer store per control step, atomic in CPython) and read
    by any other; ``cancel`` is checked by the loop before each control step.
    """

    def __init__(self) -> None:
        self.done = 0  # robot control steps completed
        self.started = False
        self.cancel = threading.Event()
        self._lock = threading.Lock()  # streams of one bucket add from their own threads

    def add(self, robots: int) -> None:
        """Counts one control step of ``robots`` robots."""
        with self._lock:
            self.done += robots
            self.started = True


class Part(Protocol):
    """One bucket's simulation in flight, as an engine's ``dispatch`` returns it."""

    @property
    def started(self) -> bool:
        """Whether the first control step is through (set-up and compiles done)."""
        ...

    def done(self) -> bool:
        """Whether it has finished (never blocks)."""
        ...

    def wait(self, timeout: float) -> bool:
        """Waits at most ``timeout`` seconds; returns :meth:`done`."""
        ...

    def steps_done(self) -> int | None:
        """Robot control steps done so far; None when the engine cannot tell."""
        ...

    def cancel(self) -> None:
        """Stops it, or abandons it when it cannot be stopped; no result is read afterwards."""
        ...

    def result(self) -> RolloutOut:
        """The bucket's RolloutOut as host arrays, rows in dispatch order (blocks)."""
        ...


class FuturePart:
    """A closed loop running in a worker thread: a Future of its RolloutOut and the
    :class:`StepCounter` the loop advances (and checks for cancellation)."""

    def __init__(self, future: concurrent.futures.Future, counter: StepCounter):
        self.future, self.counter = future, counter

    @property
    def started(self) -> bool:
        return self.counter.started

    def done(self) -> bool:
        return self.future.done()

    def wait(self, timeout: float) -> bool:
        concurrent.futures.wait([self.future], timeout=max(timeout, 0.0))
        return self.done()

    def steps_done(self) -> int | None:
        return self.counter.done

    def cancel(self) -> None:
        self.counter.cancel.set()
        self.future.cancel()  # not started yet: never runs

    def result(self) -> RolloutOut:
        return self.future.result()


class DevicePart:
    """Device arrays of a dispatched program (an MJX rollout of ``robots`` robots, rows beyond
    them padding). One device program says nothing of its progress until it returns, and
    cannot be stopped: cancelling abandons it (the device finishes it, nobody reads it)."""

    def __init__(self, out: RolloutOut, robots: int, control_steps: int):
        self.out, self.robots, self.control_steps = out, robots, control_steps

    started = True  # compiled (or loaded) before dispatch returned

    def done(self) -> bool:
        leaves = [a for a in jax.tree.leaves(self.out) if isinstance(a, jax.Array)]
        # is_ready is a method of jax's array implementation that the jax.Array stub lacks
        return all(a.is_ready() for a in leaves)  # type: ignore[attr-defined]

    def wait(self, timeout: float) -> bool:
        deadline = time.perf_counter() + timeout
        while not self.done():  # poll: a blocking wait would ignore Ctrl-C
            left = deadline - time.perf_counter()
            if left <= 0:
                return False
            time.sleep(min(0.02, left))
        return True

    def steps_done(self) -> int | None:
        return self.robots * self.control_steps if self.done() else None

    def cancel(self) -> None:
        pass

    def result(self) -> RolloutOut:
        return devices.gather(self.out)


class ThreadPart:
    """A rollout called on a worker thread (``sim.dispatch_thread``): a Future of the
    program's device arrays. On a GPU the call itself lasts the rollout (MJX's while loops
    read their predicate back to the host), so the dispatching thread is free meanwhile. Like
    a :class:`DevicePart` it cannot be stopped: cancelling abandons it."""

    def __init__(self, future: concurrent.futures.Future, robots: int, control_steps: int):
        self.future, self.robots, self.control_steps = future, robots, control_steps

    @property
    def started(self) -> bool:
        return self.future.running() or self.future.done()

    def done(self) -> bool:
        if not self.future.done():
            return False
        if self.future.cancelled() or self.future.exception() is not None:
            return True  # result() raises it
        return DevicePart(self.future.result(), self.robots, self.control_steps).done()

    def wait(self, timeout: float) -> bool:
        deadline = time.perf_counter() + timeout
        concurrent.futures.wait([self.future], timeout=max(timeout, 0.0))
        while not self.done():  # the call returned before its arrays were ready (a CPU)
            left = deadline - time.perf_counter()
            if left <= 0:
                return False
            time.sleep(min(0.02, left))
        return True

    def steps_done(self) -> int | None:
        return self.robots * self.control_steps if self.done() else None

    def cancel(self) -> None:
        self.future.cancel()  # not started yet: never runs

    def result(self) -> RolloutOut:
        return devices.gather(self.future.result())


class PendingEvaluation:
    """Simulations dispatched by :func:`sqevo.sim.submit`; ``result()`` waits for them."""

    def __init__(self, n: int, trajectory: bool, cfg: Config):
        self._n = n
        self._trajectory = trajectory
        self._cfg = cfg
        self._parts: list[tuple[np.ndarray, Part]] = []  # (robot indices, the bucket's part)
        self._result: EvalResult | None = None
        self._cancelled = False
        self.build_seconds = 0.0  # host time spent building specs and models
        self.dispatch_seconds = 0.0  # host time spent dispatching (and compiling on first use)
        self.wait_seconds = 0.0  # time wait() and result() spent blocked on the simulator

    def add(self, idx: np.ndarray, part: Part) -> None:
        """Adds a bucket's part: its robots' indices (in the part's row order) and the part."""
        self._parts.append((idx, part))

    def done(self) -> bool:
        """Whether every part has finished (never blocks)."""
        return self._result is not None or all(p.done() for _, p in self._parts)

    def wait(self, timeout: float) -> bool:
        """Waits at most ``timeout`` seconds; returns whether every part has finished. The time
        it blocks counts in ``wait_seconds``: on the C engine that is where a loop waits for
        the simulation (``result()`` is called once it is done)."""
        start = time.perf_counter()
        deadline = start + timeout
        try:
            for _, part in self._parts:
                if not part.wait(deadline - time.perf_counter()):
                    return False
            return self.done()
        finally:
            self.wait_seconds += time.perf_counter() - start

    def cancel(self) -> None:
        """Stops the parts that can stop (the C engine's loops, before their next control
        step) and abandons the others (MJX rollouts). ``result()`` then raises Cancelled."""
        self._cancelled = True
        for _, part in self._parts:
            part.cancel()

    def progress(self) -> JobProgress:
        """How far the evaluation has got (see :class:`JobProgress`)."""
        substeps, n_control, _, _ = schedule(self._cfg)
        finished = self._result is not None or self.done()
        done: int | None = 0
        started = True
        for _, part in self._parts:
            started &= part.started
            steps = part.steps_done()
            done = None if done is None or steps is None else done + steps
        if finished:
            done, started = self._n * n_control, True
        return JobProgress(
            robots=self._n,
            control_steps=n_control,
            period_s=substeps * self._cfg.sim.dt,
            substeps=substeps,
            done=done,
            started=started,
            finished=finished,
        )

    def result(self) -> EvalResult:
        """Blocks until every bucket has finished; returns the EvalResult in input order.

        Raises:
          Cancelled: the evaluation was cancelled.
        """
        if self._result is not None:
            return self._result
        if self._cancelled:
            raise Cancelled("the evaluation was cancelled")
        start = time.perf_counter()
        n, cfg = self._n, self._cfg
        tiles = cfg.arena.tiles
        _, _, _, n_points = schedule(cfg)
        visited = np.zeros((n, tiles, tiles), bool)
        unstable = np.zeros(n, bool)
        final_pos = np.zeros((n, 3), np.float32)
        lowest_z = np.zeros(n, np.float32)
        traj = np.zeros((n, n_points, 2), np.float32)
        for idx, part in self._parts:
            out = part.result()
            visited[idx] = out.visited[: len(idx)]
            unstable[idx] = out.unstable[: len(idx)]
            final_pos[idx] = out.final_pos[: len(idx)]
            lowest_z[idx] = out.lowest_z[: len(idx)]
            traj[idx] = out.trajectory[: len(idx)]
        self._parts = []
        self.wait_seconds += time.perf_counter() - start
        if unstable.any():
            log.warning(
                "%d of %d robots went unstable and score 0: indices %s",
                unstable.sum(),
                n,
                np.flatnonzero(unstable).tolist(),
            )
        score = np.where(unstable, 0.0, visited.sum(axis=(1, 2)) / tiles**2).astype(np.float32)
        # device_put, not jnp.asarray: jnp.asarray of a host array runs a small program that
        # XLA compiles for every new shape, and jobs come in many sizes
        self._result = EvalResult(
            score=jax.device_put(score),
            visited=jax.device_put(visited),
            unstable=jax.device_put(unstable),
            final_pos=jax.device_put(final_pos),
            trajectory=jax.device_put(traj) if self._trajectory else None,
            lowest_z=jax.device_put(lowest_z),
        )
        return self._result
