"""A whole evolution run in a directory: what ``python -m sqevo.train`` does.

The run directory holds::

    config.yaml          the resolved config (``config=`` reads it back)
    train.log            the log
    metrics.jsonl        one JSON line per applied job: coverage, QD score, max fitness, evals/s...
    designs/             the design log: every evaluated design, one row each (evo.designlog)
    checkpoints/         ckpt-<evaluated>.npz, atomic; the newest ``evo.checkpoints_kept``
    archive.npz          the final grid archive (filled cells only; see outputs.save_archive)
    population.npz       AME only: the final population
    elites/              MJCF of the fittest elites in their arena, and index.json
    plots/               progress.png (metric curves), archive.png (the pair-plot)
    summary.json         final metrics, timings, status, the files written
"""

from __future__ import annotations

import json
import logging
import math
import os
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TextIO

import jax
import numpy as np

from sqevo import config
from sqevo.config import Config
from sqevo.evo import algorithms, checkpoint, designlog, outputs
from sqevo.evo.evaluators import Evaluator, SimEvaluator
from sqevo.evo.interrupts import stop_requests
from sqevo.evo.loop import Evolution, EvoState, Update, Waiting
from sqevo.sim.backends import backend_of
from sqevo.utils import enable_compilation_cache

__all__ = ["Progress", "RunRecord", "new_run_dir", "read_metrics", "train"]

OnUpdate = Callable[[Update, EvoState], None]
"""``train``'s ``on_update(update, state)``, called after each applied job."""

log = logging.getLogger("sqevo.train")


def new_run_dir(cfg: Config) -> Path:
    """A fresh directory ``<out>/<variant>-<env>-s<seed>-<UTC time>`` (suffixed if taken)."""
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    base = Path(cfg.out).expanduser() / f"{config.variant_of(cfg)}-{cfg.env}-s{cfg.seed}-{stamp}"
    path, i = base, 1
    while path.exists():
        path, i = Path(f"{base}-{i}"), i + 1
    path.mkdir(parents=True)
    return path


def read_metrics(run_dir: Path) -> list[dict]:
    """The rows of ``metrics.jsonl`` (a torn last line, from a kill mid-write, is dropped)."""
    path = Path(run_dir) / "metrics.jsonl"
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            break
    return rows


def _fmt_time(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    seconds = int(seconds)
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}h{m:02d}m" if h else f"{m}m{s:02d}s"


def _fmt_count(n: float) -> str:
    for unit, size in (("M", 1e6), ("k", 1e3)):
        if n >= size:
            return f"{n / size:.1f}{unit}"
    return f"{n:.0f}"


class Progress:
    """Designs done, coverage, best fitness, the job in flight, rates and ETA: a live line on a
    terminal, a log line every ``every`` seconds otherwise.

    The designs count those of applied jobs (what a checkpoint holds). While a job simulates,
    the line says how far it has got (simulated seconds reached, its share, and robot-steps/s
    on the C engine; "starting" while it compiles on first use). The ETA divides the designs
    left by the designs/s measured since this session started, the job in flight counted by
    the share of it done.
    """

    def __init__(
        self, budget: int, every: float, start_evaluated: int = 0, stream: TextIO | None = None
    ) -> None:
        self.budget = budget
        self.every = every
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self._t0 = time.perf_counter()
        self._start = start_evaluated
        self._last = -math.inf
        self._update: Update | None = None
        self._job_start: tuple[int, float, int] | None = None  # (job, time, robot-steps)

    def _head(self, evaluated: float) -> str:
        width = 24
        fill = int(width * min(evaluated, self.budget) / max(self.budget, 1))
        bar = "#" * fill + "-" * (width - fill)
        u = self._update
        head = f"[{bar}] {int(evaluated)}/{self.budget} designs"
        if u is not None:
            head += f" | coverage {u.coverage} | best {u.max_fitness:.3f} | QD {u.qd_score:.2f}"
        return head

    def _tail(self, evaluated: float) -> str:
        done = evaluated - self._start
        rate = done / max(time.perf_counter() - self._t0, 1e-9)
        eta = (self.budget - evaluated) / rate if rate > 0 else math.inf
        return f"{rate:.2f} designs/s | ETA {_fmt_time(eta)}"

    def line(self, u: Update) -> str:
        return f"{self._head(u.evaluated)} | {self._tail(u.evaluated)}"

    def job_line(self, w: Waiting) -> str:
        """The line shown while the loop waits for job ``w.job``."""
        p = w.progress
        applied = self._update.evaluated if self._update else self._start
        evaluated = applied + p.fraction * p.robots  # for the rate and the ETA only
        job = f"job {w.job}: {p.robots} robots"
        if not p.started:
            job += f", starting (compiling on first use), {w.waited_s:.0f} s"
        elif p.simulated_s is None:  # an MJX rollout: one device program, no progress inside
            job += f", simulating {p.duration_s:.0f} s on the device, {w.waited_s:.0f} s so far"
        else:
            robot_steps = p.robot_steps
            assert robot_steps is not None  # known whenever simulated_s is (both from done)
            now = time.perf_counter()
            if self._job_start is None or self._job_start[0] != w.job:
                self._job_start = (w.job, now, robot_steps)
            _, t_start, steps_start = self._job_start
            speed = (robot_steps - steps_start) / (now - t_start) if now > t_start else 0.0
            job += f", {p.simulated_s:.0f}/{p.duration_s:.0f} s simulated ({p.fraction:.0%})"
            if speed > 0:
                job += f", {_fmt_count(speed)} robot-steps/s"
        return f"{self._head(applied)} | {job} | {self._tail(evaluated)}"

    def _show(self, text: str, final: bool = False) -> None:
        now = time.perf_counter()
        if self.tty:
            self.stream.write("\r\x1b[K" + text + ("\n" if final else ""))
            self.stream.flush()
        elif final or now - self._last >= self.every:
            log.info("%s", text)
            self._last = now

    def __call__(self, u: Update) -> None:
        self._update = u
        self._show(self.line(u), final=u.evaluated >= self.budget)

    def waiting(self, w: Waiting) -> None:
        self._show(self.job_line(w))


def _truncate_metrics(run_dir: Path, updates: int) -> None:
    """Keeps the metrics rows of the first ``updates`` updates (those the checkpoint includes)."""
    rows = [r for r in read_metrics(run_dir) if r["update"] <= updates]
    _write_text(Path(run_dir) / "metrics.jsonl", "".join(json.dumps(r) + "\n" for r in rows))


def _log_to_file(run_dir: Path) -> logging.Handler:
    handler = logging.FileHandler(Path(run_dir) / "train.log")
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    logging.getLogger("sqevo").addHandler(handler)
    logging.getLogger("sqevo").setLevel(logging.INFO)
    return handler


def _device() -> str:
    dev = jax.devices()[0]
    if dev.platform == "cpu":
        return f"cpu ({os.cpu_count()} cores)"
    return f"{getattr(dev, 'device_kind', dev.platform)} x{len(jax.devices())}"


def _summary(cfg: Config, state: EvoState, run_dir: Path, status: str, files: list[str]) -> dict:
    rows = read_metrics(run_dir)
    grid = jax.device_get(state.grid)
    filled = np.asarray(grid.filled)
    best_cell = int(np.argmax(np.where(filled, np.asarray(grid.fitness), -np.inf)))
    best: dict[str, Any] | None = (
        {
            "cell": best_cell,
            "fitness": float(grid.fitness[best_cell]),
            "descriptors": [float(v) for v in grid.descriptors[best_cell]],
        }
        if filled.any()
        else None
    )
    return {
        "status": status,
        "variant": config.variant_of(cfg),
        "algo": cfg.algo,
        "encoding": cfg.encoding,
        "env": cfg.env,
        "seed": cfg.seed,
        "budget": cfg.budget,
        "evaluated": state.evaluated,
        "coverage": int(filled.sum()),
        "qd_score": float(np.where(filled, grid.fitness, 0.0).sum()),
        "max_fitness": float(best["fitness"]) if best else 0.0,
        "best": best,
        "unstable": state.unstable,
        "updates": state.updates,
        "wall_s": state.elapsed,
        "evals_per_s": state.evaluated / max(state.elapsed, 1e-9),
        "host_build_s": float(sum(r["build_s"] for r in rows)),
        "host_dispatch_s": float(sum(r["dispatch_s"] for r in rows)),
        "device_wait_s": float(sum(r["wait_s"] for r in rows)),
        "overlap": cfg.evo.overlap,
        "device": _device(),
        # what sim.backend=auto resolved to: a replay elsewhere must use the same engine
        "backend": backend_of(cfg),
        "sim_duration_s": cfg.sim.duration,
        "run_dir": str(run_dir),
        "files": files,
    }


def _write_text(path: Path, text: str) -> None:
    """Replaces ``path`` atomically: a kill mid-write leaves the old file, never a torn one."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _write_json(path: Path, obj: Any) -> None:
    _write_text(path, json.dumps(obj, indent=1) + "\n")


class _Stopped(Exception):
    """A stop request arrived while the final outputs were written."""


def _finish(cfg: Config, state: EvoState, run_dir: Path, stop: threading.Event) -> list[str]:
    """The final outputs (archive, population, elites, plots); returns their relative paths.

    Raises _Stopped between two outputs once ``stop`` is set (a resume writes them all again).
    """

    def check() -> None:
        if stop.is_set():
            raise _Stopped

    files = []
    grid = jax.device_get(state.grid)
    check()
    outputs.save_archive(run_dir / "archive.npz", grid)
    files.append("archive.npz")
    if state.container is not state.grid:  # e.g. the AME population beside its projection
        name = f"{algorithms.get(cfg.algo).output}.npz"
        np.savez_compressed(run_dir / name, **jax.device_get(state.container).summary_arrays())
        files.append(name)
    check()
    elites = outputs.export_elites(run_dir / "elites", grid, cfg, cfg.env, cfg.evo.export_elites)
    files += [str(p.relative_to(run_dir)) for p in elites] + ["elites/index.json"]
    if cfg.evo.plots:
        plots = run_dir / "plots"
        plots.mkdir(exist_ok=True)
        filled = int(grid.filled.sum())
        title = f"{config.variant_of(cfg)}, {cfg.env}, seed {cfg.seed}: {filled} elites"
        check()
        progress_png = outputs.plot_progress(read_metrics(run_dir), plots / "progress.png")
        check()
        archive_png = outputs.plot_archive(grid, plots / "archive.png", title)
        for p in (progress_png, archive_png):
            if p is not None:
                files.append(str(p.relative_to(run_dir)))
    check()
    return files


class RunRecord:
    """One run's directory while it runs: the config, metrics, design log, checkpoints and
    summary that ``train`` writes, for one run of :func:`~sqevo.evo.loop.run_together` (a
    ``train`` job has one, a study many).

    Opening it resumes from the newest usable checkpoint when ``resume`` (the metrics rows and
    design-log parts beyond it are dropped), writes ``config.yaml`` and a ``"running"``
    summary, and holds the run's :class:`~sqevo.evo.loop.Evolution`.
    """

    def __init__(
        self, cfg: Config, run_dir: Path, resume: bool, evaluator: Evaluator | None = None
    ) -> None:
        self.cfg, self.run_dir = cfg, run_dir
        enable_compilation_cache(cfg.cache_dir)  # before the first compile (decoding the queue)
        state: EvoState | None = None
        if resume:
            state, path = checkpoint.load_latest(run_dir, cfg)
            log.info(
                "resuming %s from %s: %d/%d designs evaluated",
                run_dir,
                path.name,
                state.evaluated,
                cfg.budget,
            )
            _truncate_metrics(run_dir, state.updates)
            designlog.truncate(run_dir, state.evaluated)
        _write_text(run_dir / "config.yaml", config.dump(cfg))
        log.info(
            "run %s: %s in %s, budget %d, seed %d, queue %d, device %s",
            run_dir,
            config.variant_of(cfg),
            cfg.env,
            cfg.budget,
            cfg.seed,
            cfg.evo.queue_size,
            _device(),
        )
        self.evolution = Evolution(cfg, evaluator or SimEvaluator(cfg), state)
        # what a kill -9 leaves: the run's status until it finishes, stops or fails
        self._summary("running", [])
        self.designs = designlog.DesignLog(run_dir, self.evolution.state.evaluated)
        self._last_save = (
            time.monotonic(),
            self.evolution.state.evaluated // cfg.evo.checkpoint_every,
        )
        self._metrics: TextIO | None = open(run_dir / "metrics.jsonl", "a")  # noqa: SIM115

    @property
    def state(self) -> EvoState:
        return self.evolution.state

    def _summary(self, status: str, files: list[str], error: str | None = None) -> dict:
        summary = _summary(self.cfg, self.evolution.state, self.run_dir, status, files)
        if error is not None:
            summary["error"] = error
        _write_json(self.run_dir / "summary.json", summary)
        return summary

    def save(self, s: EvoState) -> Path:
        """The design log's new rows, then a checkpoint of ``s`` (so the log never ends
        before the newest checkpoint)."""
        self.designs.flush(s.evaluated)
        path = checkpoint.save(self.run_dir, s, self.cfg)
        self._last_save = (time.monotonic(), s.evaluated // self.cfg.evo.checkpoint_every)
        return path

    def after(self, u: Update, s: EvoState) -> None:
        """Records one applied job: its metrics row, its designs, a checkpoint when due."""
        assert self._metrics is not None
        self._metrics.write(json.dumps(u.row()) + "\n")
        self._metrics.flush()
        self.designs.add(u.designs)
        cfg = self.cfg
        if (
            s.updates == 1  # the run's first job: a kill later never starts from nothing
            or s.evaluated // cfg.evo.checkpoint_every > self._last_save[1]
            or time.monotonic() - self._last_save[0] >= 60 * cfg.evo.checkpoint_minutes
        ):
            self.save(s)

    def leave(self, status: str, when: str = "", error: str | None = None) -> None:
        """Checkpoints the last applied job, writes the summary with ``status`` and logs how to
        resume."""
        s = self.evolution.state
        path = self.save(s)
        self._summary(status, [str(path.relative_to(self.run_dir))], error)
        log.warning(
            "%s%s after %d designs; checkpoint %s. Resume with: python -m sqevo.train resume=%s",
            status,
            when,
            s.evaluated,
            path.name,
            self.run_dir,
        )

    def finish(self, stop: threading.Event) -> dict:
        """The final checkpoint, outputs and summary of a run whose budget is spent (raises
        _Stopped between two outputs once ``stop`` is set)."""
        self.close()
        state = self.evolution.state
        self.save(state)
        files = _finish(self.cfg, state, self.run_dir, stop)
        files += [str(p.relative_to(self.run_dir)) for _, _, p in designlog.parts(self.run_dir)]
        summary = self._summary("finished", files)
        log.info(
            "finished %d designs in %s: coverage %d, QD score %.3f, max fitness %.3f -> %s",
            state.evaluated,
            _fmt_time(state.elapsed),
            summary["coverage"],
            summary["qd_score"],
            summary["max_fitness"],
            self.run_dir,
        )
        return summary

    def close(self) -> None:
        if self._metrics is not None:
            self._metrics.close()
            self._metrics = None


def train(
    cfg: Config,
    run_dir: Path | None = None,
    resume: bool = False,
    evaluator: Evaluator | None = None,
    on_update: OnUpdate | None = None,
    hard_exit: bool = False,
    stop: threading.Event | None = None,
) -> dict:
    """Runs (or resumes) evolution in ``run_dir`` until the budget is spent; returns the summary.

    Args:
      cfg: the run config.
      run_dir: the run directory; a new one under ``cfg.out`` when omitted.
      resume: continue from the newest usable checkpoint in ``run_dir``.
      evaluator: what scores designs; the simulator in ``cfg.env`` when omitted.
      on_update: optional ``f(update, state)`` called after each applied job (after the
        metrics row and any checkpoint are written).
      hard_exit: what a second Ctrl-C does (see :mod:`sqevo.evo.interrupts`): kill the process
        (the command-line job) or raise KeyboardInterrupt at once (the default).
      stop: an event that stops the run as the first Ctrl-C does when set (e.g. from another
        thread, where signals cannot be handled); the first Ctrl-C sets it.

    Checkpoints are written before the first job, after it, every ``evo.checkpoint_every``
    evaluations or ``evo.checkpoint_minutes`` (whichever comes first) and at the end, so a
    kill loses at most that interval plus the jobs in flight.

    Called from the main thread, the first Ctrl-C (or SIGTERM) stops the run at its next safe
    point: the jobs in flight are cancelled (the C engine within a control period; an MJX
    rollout is abandoned), a checkpoint of the last applied job is written, ``summary.json``
    says ``"interrupted"`` and KeyboardInterrupt is raised. An exception anywhere (from
    ``on_update`` too) leaves the same checkpoint and a ``"failed"`` (or ``"interrupted"``)
    summary before it propagates.
    """
    run_dir = Path(run_dir) if run_dir is not None else new_run_dir(cfg)
    if not resume and (run_dir / "metrics.jsonl").exists():
        raise FileExistsError(
            f"{run_dir} already holds a run; resume it (resume=True) or choose another directory"
        )
    run_dir.mkdir(parents=True, exist_ok=True)
    handler = _log_to_file(run_dir)
    try:
        with stop_requests(hard_exit, stop) as stop_event:
            return _train(cfg, run_dir, resume, evaluator, on_update, stop_event)
    finally:
        logging.getLogger("sqevo").removeHandler(handler)
        handler.close()


def _train(
    cfg: Config,
    run_dir: Path,
    resume: bool,
    evaluator: Evaluator | None,
    on_update: OnUpdate | None,
    stop: threading.Event,
) -> dict:
    record = RunRecord(cfg, run_dir, resume, evaluator)
    evolution = record.evolution
    progress = Progress(cfg.budget, cfg.evo.progress_every, evolution.state.evaluated)

    def stopped(when: str) -> KeyboardInterrupt:
        record.leave("interrupted", when)
        return KeyboardInterrupt()

    def after(u: Update, s: EvoState) -> None:
        record.after(u, s)
        progress(u)
        if on_update is not None:
            on_update(u, s)

    try:
        try:
            if not stop.is_set():
                log.info(
                    "preparing the first designs (XLA compiles each program on first use; "
                    "the compilation cache keeps them for later runs)"
                )
                evolution.fill_queue()
            if not resume:  # resumable from the very start
                record.save(evolution.state)
            evolution.run(after, stop=stop, on_wait=progress.waiting)
            if evolution.stopped or stop.is_set():
                raise stopped(" during the run")
            return record.finish(stop)
        except _Stopped:
            raise stopped(" while writing the final outputs") from None
        except KeyboardInterrupt as exc:
            if stop.is_set():  # raised by stopped() above, or a second Ctrl-C: nothing more
                raise
            raise stopped(" by KeyboardInterrupt") from exc
        except BaseException as exc:  # a crash (or SIGTERM's default): keep what was done
            record.leave("failed", error=f"{type(exc).__name__}: {exc}")
            raise
    finally:
        record.close()
