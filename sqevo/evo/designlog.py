"""The design log of a run: every evaluated design, one row each, in evaluation order.

A run writes ``<run dir>/designs/part-<start>-<end>.npz`` at every checkpoint, holding rows
``start .. end - 1`` of its evaluation order (the designs of the jobs applied since the last
part), so the log always ends where the newest checkpoint does; a resumed run first drops the
parts beyond the checkpoint it resumes from. Columns (one row per design):

==============  ===============  ==============================================================
``id``          int64            the design's id: its creation counter (0 for the first design)
``parent``      int64            the id of the design it was mutated from; -1 for random ones
``update``      int64            the update (applied job, 1 first) that evaluated it
``fitness``     float32          its score (docs/paper.md §4); 0 when unstable
``unstable``    bool             whether its simulation went unstable
``descriptors`` float32 [6]      the six morphological descriptors (docs/paper.md §5)
``key``         uint32 [2]       its evaluation key's data (sensor noise): ``fold_in`` of the
                                 run's evaluation key and ``id`` (:func:`eval_key`)
``genome...``   (the genome's)   the genome's leaves, named ``genome`` + their path
==============  ===============  ==============================================================

:func:`read` joins the parts; :func:`genomes` rebuilds the genome pytree of some rows, which
decodes (``sqevo.encoders.decode``) and simulates (``sqevo.sim.evaluate`` with
:func:`eval_key`) to the logged score; :func:`project` inserts the logged designs into a grid
archive job by job, which gives an AME run's report grid.
"""

from __future__ import annotations

import logging
import os
import re
from pathlib import Path

import jax
import numpy as np

from sqevo.config import Config
from sqevo.evo.containers import GridArchive, flatten_arrays, insert, unflatten_arrays
from sqevo.types import PyTree, RNGKey
from sqevo.utils import pad_rows

__all__ = ["DesignLog", "LogError", "eval_key", "genomes", "parts", "project", "read", "truncate"]

log = logging.getLogger(__name__)

FOLDER = "designs"
_PART = re.compile(r"part-(\d{9})-(\d{9})\.npz$")


class LogError(RuntimeError):
    """A design log that is missing, has a gap, or does not match its run."""


def parts(run_dir: Path) -> list[tuple[int, int, Path]]:
    """The log's parts as ``(start, end, path)``, in order."""
    found = []
    for path in (Path(run_dir) / FOLDER).glob("part-*.npz"):
        m = _PART.match(path.name)
        if m:
            found.append((int(m[1]), int(m[2]), path))
    return sorted(found)


def truncate(run_dir: Path, evaluated: int) -> None:
    """Drops the parts beyond the first ``evaluated`` rows (a resume from a checkpoint taken
    there); raises LogError, deleting nothing, if the parts kept do not end exactly there.

    A run begun before runs kept a log has none for its first rows: its log starts where the
    resume does (with a warning), and :func:`read` returns the rows from there on."""
    found = parts(run_dir)
    kept = [(a, b) for a, b, _ in found if b <= evaluated]
    if not kept and evaluated > 0:
        log.warning(
            "%s: no design log for the %d designs evaluated so far; it starts at row %d",
            Path(run_dir) / FOLDER,
            evaluated,
            evaluated,
        )
    elif kept:
        for (_, end), (start, _) in zip(kept, kept[1:], strict=False):
            if start != end:
                raise LogError(f"{Path(run_dir) / FOLDER}: a gap between rows {end} and {start}")
        if kept[-1][1] != evaluated:
            raise LogError(
                f"{Path(run_dir) / FOLDER} ends at row {kept[-1][1]}, the checkpoint at {evaluated}"
            )
    for _, stop, path in found:
        if stop > evaluated:
            path.unlink()


class DesignLog:
    """Collects a run's rows and writes them as one part per checkpoint (:meth:`flush`)."""

    def __init__(self, run_dir: Path, start: int):
        self.folder = Path(run_dir) / FOLDER
        self.start = start
        self._rows: list[dict[str, np.ndarray]] = []

    def add(self, designs: dict) -> None:
        """One applied job's rows (:attr:`sqevo.evo.loop.Update.designs`)."""
        row = {k: np.asarray(v) for k, v in designs.items() if k != "genome"}
        row.update(flatten_arrays("genome", designs["genome"]))
        self._rows.append(row)

    def flush(self, evaluated: int) -> Path | None:
        """Writes the rows collected since the last part (they must end at ``evaluated``)
        atomically; returns the part's path, None when there was nothing to write."""
        n = sum(len(r["id"]) for r in self._rows)
        if self.start + n != evaluated:
            raise LogError(f"{n} rows after row {self.start} do not end at {evaluated}")
        if n == 0:
            return None
        columns = {k: np.concatenate([r[k] for r in self._rows]) for k in self._rows[0]}
        self.folder.mkdir(parents=True, exist_ok=True)
        final = self.folder / f"part-{self.start:09d}-{evaluated:09d}.npz"
        tmp = self.folder / f".{final.name}.tmp"
        with open(tmp, "wb") as f:
            # numpy's stub lets a ** mapping fill savez's allow_pickle, so mypy rejects it
            np.savez_compressed(f, **columns)  # type: ignore[arg-type]
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, final)
        self.start, self._rows = evaluated, []
        return final


def read(run_dir: Path) -> dict[str, np.ndarray]:
    """Every logged row of a run, the parts joined (raises LogError on a gap or no log)."""
    found = parts(run_dir)
    if not found:
        raise LogError(f"no design log in {Path(run_dir) / FOLDER}")
    end, chunks = found[0][0], []  # 0, unless the run began before runs kept a log
    for start, stop, path in found:
        if start != end:
            raise LogError(f"{path.name}: starts at row {start}, expected {end}")
        with np.load(path, allow_pickle=False) as z:
            chunks.append({k: z[k] for k in z.files})
        end = stop
    return {k: np.concatenate([c[k] for c in chunks]) for k in chunks[0]}


def genomes(log: dict[str, np.ndarray], example: PyTree, rows: np.ndarray | None = None) -> PyTree:
    """The genomes of ``rows`` (all when omitted) as a batched pytree shaped like ``example``
    (one genome's shapes: ``sqevo.genome.example(space)``)."""
    picked = log if rows is None else {k: v[rows] for k, v in log.items()}
    template = jax.tree.map(lambda s: np.zeros((1, *s.shape), s.dtype), example)
    try:
        return unflatten_arrays("genome", template, picked)
    except ValueError as exc:
        raise LogError(f"the log's genomes do not fit this design space: {exc}") from None


def eval_key(cfg: Config, design_id: int) -> RNGKey:
    """The evaluation key of design ``design_id`` of a run with ``cfg.seed``: the key a run
    simulates it with (:meth:`sqevo.evo.loop.Evolution.eval_keys`)."""
    k_eval = jax.random.split(jax.random.key(cfg.seed), 3)[2]
    return jax.random.fold_in(k_eval, np.uint32(design_id))


def project(
    log: dict[str, np.ndarray], grid: GridArchive, insert_unstable: bool = False
) -> GridArchive:
    """``grid`` with the logged designs inserted update by update, in evaluation order: the
    report grid of the run (MAP-Elites or AME) when ``grid`` is empty and of its settings."""
    updates = log["update"]
    jobs = np.split(np.arange(len(updates)), np.flatnonzero(np.diff(updates)) + 1)
    size = max((len(rows) for rows in jobs), default=0)  # one padded shape: one compile
    example = jax.tree.map(lambda a: a[0], grid.genomes)
    for rows in jobs:
        if len(rows) == 0:
            continue
        valid = np.zeros(size, bool)  # padded rows never enter
        valid[: len(rows)] = True if insert_unstable else ~log["unstable"][rows]
        padded = pad_rows(
            (genomes(log, example, rows), log["descriptors"][rows], log["fitness"][rows]), size
        )
        grid = insert(grid, *padded, valid)[0]
    return grid
