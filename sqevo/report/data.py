"""A study directory read back for the report: each run's config, summary, metrics curve, and
(on demand) its archive and design log. Runs that are missing or did not finish are listed by
name instead of failing the report."""

from __future__ import annotations

import dataclasses
import functools
import json
from pathlib import Path
from typing import Any

import numpy as np

from sqevo import config, genome
from sqevo.config import Config
from sqevo.evo import designlog
from sqevo.evo.run import read_metrics
from sqevo.evo.study import RunEntry, Study, load_study
from sqevo.genome import DesignSpace

__all__ = ["RunData", "StudyData", "load"]


@dataclasses.dataclass
class RunData:
    """One finished run of a study."""

    entry: RunEntry
    dir: Path
    cfg: Config
    summary: dict[str, Any]
    metrics: list[dict[str, Any]]

    @functools.cached_property
    def log(self) -> dict[str, np.ndarray]:
        return designlog.read(self.dir)

    @functools.cached_property
    def archive(self) -> dict[str, np.ndarray]:
        with np.load(self.dir / "archive.npz") as z:
            return {k: z[k] for k in z.files}

    def example_genome(self) -> Any:
        return genome.example(DesignSpace.of(self.cfg))


@dataclasses.dataclass
class StudyData:
    """The finished runs of a study by arena and variant, and what is missing."""

    dir: Path
    study: Study
    runs: list[RunData]
    missing: list[tuple[str, str]]  # (run name, why)

    def group(self, env: str, variant: str) -> list[RunData]:
        return [r for r in self.runs if r.entry.env == env and r.entry.variant == variant]

    @property
    def envs(self) -> tuple[str, ...]:
        return self.study.envs

    @property
    def variants(self) -> tuple[str, ...]:
        return self.study.variants


def load(study_dir: Path) -> StudyData:
    """Reads a study directory; raises sqevo.evo.study.StudyError if it is not one. A run whose
    directory, config or summary is gone, or that has not finished, is listed in ``missing``."""
    study_dir = Path(study_dir)
    study = load_study(study_dir, require_runs=False)  # lost runs are reported below
    runs, missing = [], []
    for entry in study.runs:
        run_dir = study_dir / "runs" / entry.name
        try:
            summary = json.loads((run_dir / "summary.json").read_text())
            cfg = config.loads((run_dir / "config.yaml").read_text())
        except (OSError, json.JSONDecodeError, config.ConfigError) as exc:
            missing.append((entry.name, f"unreadable run directory ({type(exc).__name__})"))
            continue
        if summary.get("status") != "finished":
            missing.append((entry.name, f"status {summary.get('status')!r}"))
            continue
        runs.append(RunData(entry, run_dir, cfg, summary, read_metrics(run_dir)))
    return StudyData(study_dir, study, runs, missing)
