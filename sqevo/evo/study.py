"""Many runs as one job: the paper's study (docs/study.md), what ``python -m sqevo.study`` does.

A study is a set of independent runs: variants x arenas x seeds, every run with its own config
(one ``train`` config each, with the study's overrides), its own directory and its own
checkpoints. The runs advance together in one :func:`~sqevo.evo.loop.run_together` loop, so
the jobs of runs that simulate alike (the same arena and physics: ``simulation_key``) go out in
shared submissions, while each run evaluates exactly what it would alone.

The study directory holds::

    study.yaml       the study: variants, arenas, seeds, the overrides, one entry per run
    study.log        the log
    progress.jsonl   one JSON line every evo.progress_every seconds: runs done, designs, rates, ETA
    summary.json     per run: status, coverage, QD score, max fitness; and where the loop's
                     time went (``time``: building models, the simulator's calls, other host
                     work; written when the study ends or stops)
    runs/<name>/     one run directory per run, as ``train`` writes it (config.yaml,
                     metrics.jsonl, designs/, checkpoints/, archive.npz, elites/, summary.json)
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import sys
import threading
import time
from pathlib import Path
from typing import Any, TextIO

import yaml

from sqevo import config
from sqevo.config import Config, ConfigError
from sqevo.evo import checkpoint
from sqevo.evo.evaluators import Evaluator
from sqevo.evo.interrupts import stop_requests
from sqevo.evo.loop import EvoState, Update, Waiting, run_together
from sqevo.evo.run import RunRecord, _fmt_count, _fmt_time, _Stopped, _write_json, _write_text
from sqevo.registry import ARENAS
from sqevo.sim.closed_loop import schedule
from sqevo.utils import enable_compilation_cache

__all__ = [
    "RunEntry",
    "Study",
    "StudyError",
    "load_study",
    "new_study",
    "run_study",
    "study_time",
]

log = logging.getLogger("sqevo.study")

FORMAT = 1
STUDY_FILE = "study.yaml"


class StudyError(ConfigError):
    """A study that cannot be made or resumed (bad spec, not a study directory, a lost run)."""


@dataclasses.dataclass(frozen=True)
class RunEntry:
    """One run of a study: its name (and folder under ``runs/``), variant, arena and seed."""

    name: str
    variant: str
    env: str
    seed: int


@dataclasses.dataclass(frozen=True)
class Study:
    """What a study runs: every variant in every arena with every seed, and the ``train``
    overrides (``key=value`` strings) that every run gets."""

    variants: tuple[str, ...]
    envs: tuple[str, ...]
    seeds: tuple[int, ...]
    overrides: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        known = config.variants()
        for v in self.variants:
            if v not in known:
                raise StudyError(f"variants: got {v!r}; allowed: {', '.join(known)}")
        for e in self.envs:
            if e not in ARENAS:
                raise StudyError(f"envs: got {e!r}; allowed: {', '.join(ARENAS.names())}")
        for name, values in (("variants", self.variants), ("envs", self.envs)):
            if not values:
                raise StudyError(f"{name}: empty; name at least one")
            if len(set(values)) != len(values):
                raise StudyError(f"{name}: {list(values)} names one twice")
        if not self.seeds:
            raise StudyError("seeds: empty; a study needs at least one replicate")
        if len(set(self.seeds)) != len(self.seeds):
            raise StudyError(f"seeds: {list(self.seeds)} repeats a seed")

    @property
    def runs(self) -> list[RunEntry]:
        """Arena by arena, seed by seed, variant by variant (so a study stopped early has
        every variant of the seeds it reached)."""
        return [
            RunEntry(f"{v}-{e}-s{s}", v, e, s)
            for e in self.envs
            for s in self.seeds
            for v in self.variants
        ]

    def run_config(self, run: RunEntry, study_dir: Path) -> Config:
        """The ``train`` config of one run: the one its directory saved when the study began
        (so a later change to a preset or a default cannot change a study's runs on resume,
        projection or report), else the overrides, then its variant, arena and seed."""
        saved = Path(study_dir) / "runs" / run.name / "config.yaml"
        if saved.is_file():
            return config.load([f"config={saved}", f"out={Path(study_dir) / 'runs'}"])
        return config.load(
            [
                *self.overrides,
                f"variant={run.variant}",
                f"env={run.env}",
                f"seed={run.seed}",
                f"out={study_dir / 'runs'}",
            ]
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "variants": list(self.variants),
            "envs": list(self.envs),
            "seeds": list(self.seeds),
            "overrides": list(self.overrides),
            "runs": [dataclasses.asdict(r) | {"dir": f"runs/{r.name}"} for r in self.runs],
        }


def new_study(study: Study, study_dir: Path) -> list[Config]:
    """Creates the study directory (it must not hold a study) and checks every run's config;
    returns them (raises StudyError or ConfigError naming the problem, writing nothing)."""
    study_dir = Path(study_dir)
    if (study_dir / STUDY_FILE).exists():
        raise StudyError(f"{study_dir} already holds a study; resume it with resume={study_dir}")
    if study_dir.exists() and any(study_dir.iterdir()):
        raise StudyError(f"{study_dir} exists and is not empty; choose a new directory")
    cfgs = [study.run_config(r, study_dir) for r in study.runs]  # bad overrides fail here
    for r, cfg in zip(study.runs, cfgs, strict=True):
        # every run's directory and config before study.yaml: a resume finds them all, with the
        # configs of this day's presets and defaults (Study.run_config)
        (study_dir / "runs" / r.name).mkdir(parents=True, exist_ok=True)
        _write_text(study_dir / "runs" / r.name / "config.yaml", config.dump(cfg))
    _write_text(study_dir / STUDY_FILE, yaml.safe_dump(study.to_dict(), sort_keys=False))
    return cfgs


def load_study(study_dir: Path, require_runs: bool = True) -> Study:
    """The study of a study directory (raises StudyError if it is not one, or, with
    ``require_runs``, if it lost a run's directory)."""
    study_dir = Path(study_dir)
    path = study_dir / STUDY_FILE
    if not path.is_file():
        raise StudyError(f"resume: {study_dir} is not a study directory (no {STUDY_FILE})")
    try:
        d = yaml.safe_load(path.read_text())
        study = Study(
            tuple(d["variants"]),
            tuple(d["envs"]),
            tuple(int(s) for s in d["seeds"]),
            tuple(d.get("overrides", ())),
        )
    except (yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
        raise StudyError(f"resume: {path} is not a readable study file ({exc})") from None
    if d.get("format") != FORMAT:
        raise StudyError(f"resume: {path} has format {d.get('format')}, expected {FORMAT}")
    missing = [r.name for r in study.runs if not (study_dir / "runs" / r.name).is_dir()]
    if missing and require_runs:
        raise StudyError(
            f"resume: {study_dir} lost the run directory of {', '.join(missing)} "
            "(restore it, or start a new study)"
        )
    return study


class StudyProgress:
    """The study's progress: a live line on a terminal (a log line every ``every`` seconds
    otherwise) and a row of ``progress.jsonl`` every ``every`` seconds and at the end."""

    def __init__(
        self,
        study_dir: Path,
        cfgs: list[Config],
        records: list[RunRecord],
        every: float,
        stream: TextIO | None = None,
    ) -> None:
        self.cfgs, self.records, self.every = cfgs, records, every
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self.budget = sum(c.budget for c in cfgs)
        self._steps = []  # physics steps of one design's simulation, per run
        for c in cfgs:
            substeps, n_control, _, _ = schedule(c)
            self._steps.append(substeps * n_control)
        self._start = self.evaluated()
        self._start_steps = self.robot_steps()
        self._t0 = time.perf_counter()
        self._last = -math.inf
        self._file = open(Path(study_dir) / "progress.jsonl", "a")  # noqa: SIM115

    def evaluated(self) -> int:
        return sum(r.state.evaluated for r in self.records)

    def robot_steps(self) -> int:
        return sum(r.state.evaluated * n for r, n in zip(self.records, self._steps, strict=True))

    def row(self) -> dict[str, Any]:
        wall = time.perf_counter() - self._t0
        done = self.evaluated()
        rate = (done - self._start) / max(wall, 1e-9)
        steps = (self.robot_steps() - self._start_steps) / max(wall, 1e-9)
        return {
            "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "wall_s": round(wall, 3),
            "runs": len(self.records),
            "runs_done": sum(
                r.state.evaluated >= c.budget for r, c in zip(self.records, self.cfgs, strict=True)
            ),
            "evaluated": done,
            "budget": self.budget,
            "designs_per_s": rate,
            "robot_steps_per_s": steps,
            "robot_s_per_s": steps * self.cfgs[0].sim.dt if self.cfgs else 0.0,
            "eta_s": (self.budget - done) / rate if rate > 0 else None,
        }

    def line(self, row: dict[str, Any]) -> str:
        width = 24
        fill = int(width * min(row["evaluated"], self.budget) / max(self.budget, 1))
        eta = row["eta_s"]
        return (
            f"[{'#' * fill}{'-' * (width - fill)}] runs {row['runs_done']}/{row['runs']} done | "
            f"{row['evaluated']}/{self.budget} designs | {row['designs_per_s']:.2f} designs/s | "
            f"{_fmt_count(row['robot_steps_per_s'])} robot-steps/s | "
            f"ETA {_fmt_time(math.inf if eta is None else eta)}"
        )

    def __call__(self, final: bool = False) -> None:
        now = time.perf_counter()
        if not final and now - self._last < self.every:
            if self.tty:  # the live line, at most every half second
                self.stream.write("\r\x1b[K" + self.line(self.row()))
                self.stream.flush()
            return
        self._last = now
        row = self.row()
        self._file.write(json.dumps(row) + "\n")
        self._file.flush()
        if self.tty:
            self.stream.write("\r\x1b[K" + self.line(row) + ("\n" if final else ""))
            self.stream.flush()
        else:
            log.info("%s", self.line(row))

    def close(self) -> None:
        self._file.close()


def study_time(run_summaries: list[dict]) -> dict[str, float]:
    """Where a study's loop time went, from its runs' summaries: building models
    (``host_build_s``), blocked in the simulator's calls (``host_dispatch_s`` +
    ``device_wait_s``: on MJX on a GPU the rollout call itself returns when the rollout is
    done, on the C engine the loop waits for the result) and everything else (decoding,
    archive inserts, new designs, checkpoints, logs).

    ``loop_s`` is the runs' shared clock (their ``wall_s``: from the first job to the last
    result, across resumes), so the study's is the longest run's; opening the runs and writing
    their final outputs are outside it. A shared job's seconds are split over the runs whose
    designs it held, so the sums over runs are the study's. Work cut short by a stop and done
    again after the resume counts in ``other_s``.
    """
    rows = [s for s in run_summaries if s.get("wall_s") is not None]
    loop = max((float(s["wall_s"]) for s in rows), default=0.0)
    build = sum(float(s.get("host_build_s") or 0.0) for s in rows)
    simulator = sum(
        float(s.get("host_dispatch_s") or 0.0) + float(s.get("device_wait_s") or 0.0) for s in rows
    )
    return {
        "loop_s": loop,
        "build_s": build,
        "simulator_s": simulator,
        "other_s": loop - build - simulator,
        "simulator_share": simulator / loop if loop > 0 else 0.0,
    }


def _study_summary(study_dir: Path, study: Study) -> dict:
    runs, full = [], []
    for entry in study.runs:
        path = Path(study_dir) / "runs" / entry.name / "summary.json"
        try:
            s = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            s = {"status": "missing"}
        keep = ("status", "evaluated", "coverage", "qd_score", "max_fitness", "wall_s")
        runs.append(dataclasses.asdict(entry) | {k: s.get(k) for k in keep})
        full.append(s)
    summary = {"runs": runs, "time": study_time(full)}
    _write_json(Path(study_dir) / "summary.json", summary)
    return summary


def _open_run(cfg: Config, run_dir: Path, resume: bool, evaluator: Evaluator | None) -> RunRecord:
    """A run's record: resumed from its checkpoint, or fresh when it has none yet (a study
    stopped while its runs were being created)."""
    if resume and checkpoint.checkpoints(run_dir):
        return RunRecord(cfg, run_dir, True, evaluator)
    (run_dir / "metrics.jsonl").unlink(missing_ok=True)
    run_dir.mkdir(parents=True, exist_ok=True)
    return RunRecord(cfg, run_dir, False, evaluator)


def run_study(
    study: Study,
    study_dir: Path,
    resume: bool = False,
    evaluators: dict[str, Evaluator] | None = None,
    hard_exit: bool = False,
    stop: threading.Event | None = None,
) -> dict:
    """Runs (or resumes) every run of ``study`` in ``study_dir`` together; returns the study
    summary (``summary.json``).

    Args:
      study: the runs.
      study_dir: the study directory (new, or one to resume).
      resume: continue every unfinished run from its newest checkpoint.
      evaluators: optional evaluator per run name (the simulator in the run's arena otherwise),
        e.g. synthetic ones for tests.
      hard_exit, stop: as for :func:`sqevo.evo.run.train`.

    Ctrl-C (or SIGTERM, or ``stop``) stops every run at its next safe point, each writing a
    checkpoint and an ``"interrupted"`` summary, and raises KeyboardInterrupt; an exception
    leaves every run ``"failed"`` with a checkpoint before it propagates.
    """
    study_dir = Path(study_dir)
    if resume:
        saved = load_study(study_dir)  # a study directory, no run lost
        if saved != study:
            raise StudyError(f"resume: {study_dir} holds another study than the one given")
        cfgs = [study.run_config(r, study_dir) for r in study.runs]
    else:
        cfgs = new_study(study, study_dir)
    handler = logging.FileHandler(study_dir / "study.log")
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    logging.getLogger("sqevo").addHandler(handler)
    logging.getLogger("sqevo").setLevel(logging.INFO)
    try:
        with stop_requests(hard_exit, stop) as stop_event:
            return _run_study(study, study_dir, cfgs, resume, evaluators or {}, stop_event)
    finally:
        logging.getLogger("sqevo").removeHandler(handler)
        handler.close()


def _run_study(
    study: Study,
    study_dir: Path,
    cfgs: list[Config],
    resume: bool,
    evaluators: dict[str, Evaluator],
    stop: threading.Event,
) -> dict:
    enable_compilation_cache(cfgs[0].cache_dir)
    entries = study.runs
    log.info(
        "study %s: %d runs (%s x %s x %d seeds)",
        study_dir,
        len(entries),
        ", ".join(study.variants),
        ", ".join(study.envs),
        len(study.seeds),
    )
    records: dict[str, RunRecord] = {}
    try:
        for entry, cfg in zip(entries, cfgs, strict=True):
            run_dir = study_dir / "runs" / entry.name
            if resume and _read_status(run_dir) == "finished":
                continue  # done, outputs written: nothing to run or rewrite
            records[entry.name] = _open_run(cfg, run_dir, resume, evaluators.get(entry.name))
        order = list(records.values())
        open_cfgs = [r.cfg for r in order]
        if resume:
            log.info("resuming %d unfinished runs of %d", len(order), len(entries))
        progress = StudyProgress(study_dir, open_cfgs, order, cfgs[0].evo.progress_every)
        try:
            for record in order:
                if stop.is_set():
                    break
                record.evolution.fill_queue()
                if not checkpoint.checkpoints(record.run_dir):  # resumable from the start
                    record.save(record.state)

            def after(i: int, u: Update, s: EvoState) -> None:
                order[i].after(u, s)
                progress()

            def waiting(i: int, w: Waiting) -> None:
                progress()

            if not stop.is_set():
                run_together([r.evolution for r in order], after, stop, waiting)
            if stop.is_set() or any(r.evolution.stopped for r in order):
                raise KeyboardInterrupt
            progress(final=True)
            for record in order:
                if record.state.evaluated >= record.cfg.budget:
                    record.finish(stop)
                    _study_summary(study_dir, study)
        finally:
            progress.close()
    except (KeyboardInterrupt, _Stopped):
        for record in records.values():
            if _read_status(record.run_dir) != "finished":
                record.leave("interrupted", " (study stopped)")
        _study_summary(study_dir, study)
        log.warning("study interrupted. Resume with: python -m sqevo.study resume=%s", study_dir)
        raise KeyboardInterrupt from None
    except BaseException as exc:
        for record in records.values():
            if _read_status(record.run_dir) != "finished":
                record.leave("failed", error=f"{type(exc).__name__}: {exc}")
        _study_summary(study_dir, study)
        raise
    finally:
        for record in records.values():
            record.close()
    summary = _study_summary(study_dir, study)
    t = summary["time"]
    log.info(
        "study finished: %d runs -> %s (of its %.0f s loop: %.0f%% in the simulator's calls, "
        "%.0f%% building models, %.0f%% other host work)",
        len(entries),
        study_dir,
        t["loop_s"],
        100 * t["simulator_share"],
        100 * t["build_s"] / max(t["loop_s"], 1e-9),
        100 * t["other_s"] / max(t["loop_s"], 1e-9),
    )
    return summary


def _read_status(run_dir: Path) -> str:
    """A run directory's status (``summary.json``), ``"unknown"`` when unreadable."""
    try:
        return json.loads((Path(run_dir) / "summary.json").read_text())["status"]
    except (OSError, json.JSONDecodeError, KeyError, TypeError):
        return "unknown"
