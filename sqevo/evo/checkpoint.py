"""Checkpoints of an evolution run: atomic, verified, and exact to resume from.

A checkpoint is one ``.npz`` file in ``<run dir>/checkpoints/`` named by the number of evaluated
designs. It holds the loop state (:class:`~sqevo.evo.loop.EvoState`): the report grid's filled
cells (never the empty ones), the algorithm's container unless it is that grid (the AME
population; each container's ``to_arrays``), the container's twin of design ids (which names
the parents of later offspring), the queue with its genomes, morphologies and parent ids, the
ids of the jobs in flight (and which job each belongs to), the counters, and the run's config.
A SHA-256 of every array is stored beside them and checked on load, on top of the zip format's
own CRCs.

Files are written to a temporary name in the same directory, flushed to disk and renamed, so a
kill mid-write leaves the previous checkpoint intact and no torn file under the final name.
"""

from __future__ import annotations

import fnmatch
import hashlib
import io
import json
import logging
import os
import zipfile
from pathlib import Path
from typing import Any, TypeVar

import jax
import numpy as np

from sqevo import config
from sqevo.config import Config
from sqevo.evo.containers import Container, flatten_arrays, unflatten_arrays
from sqevo.evo.loop import EvoState, init_state
from sqevo.types import PyTree

__all__ = ["CheckpointError", "checkpoints", "load", "load_latest", "save"]

log = logging.getLogger(__name__)

FORMAT = 1
_META = "meta.json"


class CheckpointError(RuntimeError):
    """No usable checkpoint (missing, truncated, damaged, or from another config)."""


def checkpoints(run_dir: Path) -> list[Path]:
    """The run's checkpoint files, oldest first."""
    return sorted((Path(run_dir) / "checkpoints").glob("ckpt-*.npz"))


def _flat(prefix: str, tree: PyTree) -> dict[str, np.ndarray]:
    return flatten_arrays(prefix, tree)


def _unflat(prefix: str, template: PyTree, arrays: dict[str, np.ndarray]) -> PyTree:
    try:
        return unflatten_arrays(prefix, template, arrays)
    except ValueError as exc:
        raise CheckpointError(str(exc)) from None


def _prefixed(prefix: str, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return {prefix + k: v for k, v in arrays.items()}


def _unprefixed(prefix: str, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return {k[len(prefix) :]: v for k, v in arrays.items() if k.startswith(prefix)}


_C = TypeVar("_C", bound=Container)


def _restore(prefix: str, empty: _C, arrays: dict[str, np.ndarray]) -> _C:
    """``empty.from_arrays`` of the arrays under ``prefix``; CheckpointError if they do not fit."""
    try:
        return empty.from_arrays(_unprefixed(prefix, arrays))
    except (ValueError, KeyError) as exc:
        raise CheckpointError(f"{prefix}: {exc}") from None


# the container's arrays; checkpoints from before the algorithm interface kept the AME
# population under its own name
_CONTAINER, _LEGACY_CONTAINER = "container/", "population/"
# the container's twin of design ids (absent from checkpoints written before ids were kept:
# such a run resumes with its designs' parents unknown, -1)
_LINEAGE = "lineage/"


def _digest(arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(name.encode())
        h.update(str((a.shape, a.dtype.str)).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory fds
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def save(run_dir: Path, state: EvoState, cfg: Config, keep: int | None = None) -> Path:
    """Writes a checkpoint atomically; keeps the newest ``keep`` (``evo.checkpoints_kept``)."""
    folder = Path(run_dir) / "checkpoints"
    folder.mkdir(parents=True, exist_ok=True)
    arrays: dict[str, np.ndarray] = _prefixed("grid/", state.grid.to_arrays())
    if state.container is not state.grid:  # a container that is its own report grid: once
        arrays.update(_prefixed(_CONTAINER, state.container.to_arrays()))
    if state.lineage is not None:
        arrays.update(_prefixed(_LINEAGE, state.lineage.to_arrays()))
    arrays["queue/ids"] = np.asarray(state.queue_ids, np.int64)
    arrays["queue/parents"] = np.asarray(state.queue_parents, np.int64)
    arrays.update(_flat("queue/genomes", state.queue_genomes))
    arrays.update(_flat("queue/morphs", state.queue_morphs))
    arrays["inflight"] = np.asarray(state.inflight, np.int64)
    arrays["inflight_job"] = np.asarray(state.inflight_job, np.int64)
    meta = {
        "format": FORMAT,
        "config": config.dump(cfg),
        "created": state.created,
        "evaluated": state.evaluated,
        "updates": state.updates,
        "unstable": state.unstable,
        "elapsed": state.elapsed,
        "sha256": _digest(arrays),
    }
    buf = io.BytesIO()
    meta_bytes = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    # numpy's stub lets a ** mapping fill savez's allow_pickle: bool, so mypy rejects arrays
    np.savez(buf, **arrays, **{_META: meta_bytes})  # type: ignore[arg-type]
    final = folder / f"ckpt-{state.evaluated:09d}.npz"
    tmp = folder / f".{final.name}.tmp"
    with open(tmp, "wb") as f:
        f.write(buf.getvalue())
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, final)
    _fsync_dir(folder)
    keep = cfg.evo.checkpoints_kept if keep is None else keep
    for old in checkpoints(run_dir)[:-keep]:
        old.unlink(missing_ok=True)
    return final


def load(path: Path, cfg: Config) -> EvoState:
    """Reads one checkpoint into a state for ``cfg``; raises CheckpointError if it is unusable."""
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {name: z[name] for name in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        raise CheckpointError(f"{path.name}: unreadable ({type(exc).__name__}: {exc})") from None
    if _META not in arrays:
        raise CheckpointError(f"{path.name}: no {_META}")
    meta = json.loads(arrays.pop(_META).tobytes())
    if meta.get("format") != FORMAT:
        raise CheckpointError(f"{path.name}: format {meta.get('format')}, expected {FORMAT}")
    if _digest(arrays) != meta["sha256"]:
        raise CheckpointError(f"{path.name}: checksum mismatch (damaged file)")
    try:
        saved = config.loads(meta["config"])
    except config.ConfigError as exc:
        raise CheckpointError(f"{path.name}: its config no longer loads ({exc})") from None
    differing = [k for k in differing_keys(saved, cfg) if not resumable_change(k)]
    if differing:
        raise CheckpointError(
            f"{path.name}: written by a different config ({', '.join(differing)})"
        )
    fresh = init_state(cfg, int(meta["created"]))  # a smaller budget still holds every design
    grid = jax.device_put(_restore("grid/", jax.device_get(fresh.grid), arrays))
    if fresh.container is fresh.grid:
        container = grid
    else:
        prefix = _CONTAINER
        legacy = any(k.startswith(_LEGACY_CONTAINER) for k in arrays)
        if legacy and not any(k.startswith(_CONTAINER) for k in arrays):
            prefix = _LEGACY_CONTAINER
        container = jax.device_put(_restore(prefix, jax.device_get(fresh.container), arrays))
    lineage = None
    if fresh.lineage is not None and any(k.startswith(_LINEAGE) for k in arrays):
        lineage = jax.device_put(_restore(_LINEAGE, jax.device_get(fresh.lineage), arrays))
    queue_ids = arrays["queue/ids"]
    try:
        queue_genomes = _unflat("queue/genomes", fresh.queue_genomes, arrays)
        queue_morphs = _unflat("queue/morphs", fresh.queue_morphs, arrays)
    except CheckpointError as exc:
        raise CheckpointError(f"{path.name}: {exc}") from None
    return EvoState(
        container=container,
        grid=grid,
        lineage=lineage,
        queue_ids=queue_ids,
        queue_parents=arrays.get("queue/parents", np.full(len(queue_ids), -1, np.int64)),
        queue_genomes=queue_genomes,
        queue_morphs=queue_morphs,
        inflight=arrays["inflight"],
        # older checkpoints, from before jobs were labelled: their periodic ones held one job
        inflight_job=arrays.get(
            "inflight_job", np.full(len(arrays["inflight"]), arrays["inflight"].min(initial=0))
        ),
        created=int(meta["created"]),
        evaluated=int(meta["evaluated"]),
        updates=int(meta["updates"]),
        unstable=int(meta["unstable"]),
        elapsed=float(meta["elapsed"]),
    )


def load_latest(run_dir: Path, cfg: Config) -> tuple[EvoState, Path]:
    """The newest usable checkpoint of a run; damaged ones are reported and skipped."""
    found = checkpoints(run_dir)
    if not found:
        raise CheckpointError(f"no checkpoint in {Path(run_dir) / 'checkpoints'}")
    problems = []
    for path in reversed(found):
        try:
            state = load(path, cfg)
        except CheckpointError as exc:
            log.warning("skipping checkpoint %s", exc)
            problems.append(str(exc))
            continue
        if problems:
            log.warning("resuming from the older checkpoint %s", path.name)
        return state, path
    raise CheckpointError("no usable checkpoint: " + "; ".join(problems))


RESUMABLE = ("budget", "sim.devices", "sim.dispatch_thread", "dist.*")
"""Config keys a resumed run may change: the budget (to extend a run), and where or how it
runs (devices, processes, the rollout's dispatch thread), which changes no result. Not
``sim.warp_graph``: MuJoCo Warp's staged graph modes copy back only the outputs MJX lists, and
that they give the same results is not shown."""


def resumable_change(key: str) -> bool:
    """Whether a resumed run may change config ``key`` (:data:`RESUMABLE`)."""
    return any(fnmatch.fnmatchcase(key, k) for k in RESUMABLE)


def differing_keys(a: Config, b: Config) -> list[str]:
    """Dotted config keys whose values differ between two configs."""

    def flat(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
        out = {}
        for k, v in d.items():
            if isinstance(v, dict):
                out.update(flat(v, f"{prefix}{k}."))
            else:
                out[f"{prefix}{k}"] = v
        return out

    fa, fb = flat(config.to_dict(a)), flat(config.to_dict(b))
    return sorted(k for k in fa if fa[k] != fb.get(k))
