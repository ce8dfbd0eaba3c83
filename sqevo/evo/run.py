"""A whole evolution run in a directory: what ``python -m sqevo.train`` does.

The run directory holds::

    config.yaml          the resolved config (``config=`` reads it back)
    train.log            the log
    metrics.jsonl        one JSON line per applied job: coverage, QD score, max fitness, evals/s...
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
import time
from pathlib import Path

import jax
import numpy as np

from sqevo import config
from sqevo.config import Config
from sqevo.evo import checkpoint, outputs
from sqevo.evo.evaluators import Evaluator, SimEvaluator
from sqevo.evo.loop import Evolution, EvoState, Update

__all__ = ["Progress", "new_run_dir", "read_metrics", "train"]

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


class Progress:
    """Evaluations done, coverage, best fitness, rate and ETA: a live bar on a terminal, a log
    line every ``every`` seconds otherwise."""

    def __init__(self, budget: int, every: float, start_evaluated: int = 0, stream=None):
        self.budget = budget
        self.every = every
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self._t0 = time.perf_counter()
        self._start = start_evaluated
        self._last = -math.inf

    def line(self, u: Update) -> str:
        done = u.evaluated - self._start
        rate = done / max(time.perf_counter() - self._t0, 1e-9)
        eta = (self.budget - u.evaluated) / rate if rate > 0 else math.inf
        width = 24
        fill = int(width * u.evaluated / max(self.budget, 1))
        bar = "#" * fill + "-" * (width - fill)
        return (
            f"[{bar}] {u.evaluated}/{self.budget} designs | coverage {u.coverage} | "
            f"best {u.max_fitness:.3f} | QD {u.qd_score:.2f} | {rate:.2f} designs/s | "
            f"ETA {_fmt_time(eta)}"
        )

    def __call__(self, u: Update) -> None:
        now = time.perf_counter()
        final = u.evaluated >= self.budget
        if self.tty:
            self.stream.write("\r" + self.line(u) + ("\n" if final else ""))
            self.stream.flush()
        elif final or now - self._last >= self.every:
            log.info("%s", self.line(u))
            self._last = now


def _truncate_metrics(run_dir: Path, updates: int) -> None:
    """Keeps the metrics rows of the first ``updates`` updates (those the checkpoint includes)."""
    rows = [r for r in read_metrics(run_dir) if r["update"] <= updates]
    path = Path(run_dir) / "metrics.jsonl"
    tmp = path.with_suffix(".jsonl.tmp")
    tmp.write_text("".join(json.dumps(r) + "\n" for r in rows))
    os.replace(tmp, path)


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
    best = (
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
        "sim_duration_s": cfg.sim.duration,
        "run_dir": str(run_dir),
        "files": files,
    }


def _write_json(path: Path, obj) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(obj, indent=1) + "\n")
    os.replace(tmp, path)


def _finish(cfg: Config, state: EvoState, run_dir: Path) -> list[str]:
    """The final outputs (archive, population, elites, plots); returns their relative paths."""
    files = []
    grid = jax.device_get(state.grid)
    outputs.save_archive(run_dir / "archive.npz", grid)
    files.append("archive.npz")
    if cfg.algo == "ame":
        pop = jax.device_get(state.container)
        np.savez_compressed(
            run_dir / "population.npz",
            fitness=np.asarray(pop.fitness),
            descriptors=np.asarray(pop.descriptors),
            filled=np.asarray(pop.filled),
        )
        files.append("population.npz")
    elites = outputs.export_elites(run_dir / "elites", grid, cfg, cfg.env, cfg.evo.export_elites)
    files += [str(p.relative_to(run_dir)) for p in elites] + ["elites/index.json"]
    plots = run_dir / "plots"
    plots.mkdir(exist_ok=True)
    title = f"{config.variant_of(cfg)}, {cfg.env}, seed {cfg.seed}: {int(grid.filled.sum())} elites"
    for p in (
        outputs.plot_progress(read_metrics(run_dir), plots / "progress.png"),
        outputs.plot_archive(grid, plots / "archive.png", title),
    ):
        if p is not None:
            files.append(str(p.relative_to(run_dir)))
    return files


def train(
    cfg: Config,
    run_dir: Path | None = None,
    resume: bool = False,
    evaluator: Evaluator | None = None,
    on_update=None,
) -> dict:
    """Runs (or resumes) evolution in ``run_dir`` until the budget is spent; returns the summary.

    Args:
      cfg: the run config.
      run_dir: the run directory; a new one under ``cfg.out`` when omitted.
      resume: continue from the newest usable checkpoint in ``run_dir``.
      evaluator: what scores designs; the MJX simulator in ``cfg.env`` when omitted.
      on_update: optional ``f(update, state)`` called after each applied job (after the
        metrics row and any checkpoint are written).

    On KeyboardInterrupt a checkpoint of the last applied job is written, ``summary.json`` says
    ``"interrupted"``, and the exception propagates.
    """
    run_dir = Path(run_dir) if run_dir is not None else new_run_dir(cfg)
    if not resume and (run_dir / "metrics.jsonl").exists():
        raise FileExistsError(
            f"{run_dir} already holds a run; resume it (resume=True) or choose another directory"
        )
    run_dir.mkdir(parents=True, exist_ok=True)
    handler = _log_to_file(run_dir)
    try:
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
        else:
            state = None
        (run_dir / "config.yaml").write_text(config.dump(cfg))
        evolution = Evolution(cfg, evaluator or SimEvaluator(cfg), state)
        state = evolution.state
        progress = Progress(cfg.budget, cfg.evo.progress_every, state.evaluated)
        metrics = open(run_dir / "metrics.jsonl", "a")  # noqa: SIM115 - closed in finally
        last_ckpt = [state.evaluated // cfg.evo.checkpoint_every]

        def after(u: Update, s: EvoState) -> None:
            metrics.write(json.dumps(u.row()) + "\n")
            metrics.flush()
            due = s.evaluated // cfg.evo.checkpoint_every
            if due > last_ckpt[0]:
                checkpoint.save(run_dir, s, cfg)
                last_ckpt[0] = due
            progress(u)
            if on_update is not None:
                on_update(u, s)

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
        try:
            state = evolution.run(after)
        except BaseException as exc:  # Ctrl-C, SIGTERM, or a crash: keep what was done
            metrics.close()
            path = checkpoint.save(run_dir, evolution.state, cfg)
            status = "interrupted" if isinstance(exc, KeyboardInterrupt) else "failed"
            summary = _summary(
                cfg, evolution.state, run_dir, status, [str(path.relative_to(run_dir))]
            )
            if status == "failed":
                summary["error"] = f"{type(exc).__name__}: {exc}"
            _write_json(run_dir / "summary.json", summary)
            log.warning(
                "%s after %d designs; checkpoint %s. Resume with: python -m sqevo.train resume=%s",
                status,
                evolution.state.evaluated,
                path.name,
                run_dir,
            )
            raise
        metrics.close()
        checkpoint.save(run_dir, state, cfg)
        files = _finish(cfg, state, run_dir)
        summary = _summary(cfg, state, run_dir, "finished", files)
        _write_json(run_dir / "summary.json", summary)
        log.info(
            "finished %d designs in %s: coverage %d, QD score %.3f, max fitness %.3f -> %s",
            state.evaluated,
            _fmt_time(state.elapsed),
            summary["coverage"],
            summary["qd_score"],
            summary["max_fitness"],
            run_dir,
        )
        return summary
    finally:
        logging.getLogger("sqevo").removeHandler(handler)
        handler.close()
