"""Checkpoints of an evolution run: atomic, verified, and exact to resume from.

A checkpoint is one ``.npz`` file in ``<run dir>/checkpoints/`` named by the number of evaluated
designs. It holds the loop state (:class:`~sqevo.evo.loop.EvoState`): the filled cells of the
grid archive (never the empty ones), the AME population, the queue with its genomes and
morphologies, the ids of the jobs in flight (and which job each belongs to), the counters, and
the run's config. A SHA-256 of every array is stored beside them and checked on load, on top
of the zip format's own CRCs.

Files are written to a temporary name in the same directory, flushed to disk and renamed, so a
kill mid-write leaves the previous checkpoint intact and no torn file under the final name.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import os
import zipfile
from pathlib import Path

import jax
import numpy as np

from sqevo import config
from sqevo.config import Config
from sqevo.evo.containers import GridArchive
from sqevo.evo.loop import EvoState, init_state

__all__ = ["CheckpointError", "checkpoints", "load", "load_latest", "save"]

log = logging.getLogger(__name__)

FORMAT = 1
_META = "meta.json"


class CheckpointError(RuntimeError):
    """No usable checkpoint (missing, truncated, damaged, or from another config)."""


def checkpoints(run_dir: Path) -> list[Path]:
    """The run's checkpoint files, oldest first."""
    return sorted((Path(run_dir) / "checkpoints").glob("ckpt-*.npz"))


def _flat(prefix: str, tree) -> dict[str, np.ndarray]:
    leaves, _ = jax.tree_util.tree_flatten_with_path(tree)
    return {prefix + jax.tree_util.keystr(p): np.asarray(v) for p, v in leaves}


def _unflat(prefix: str, template, arrays: dict[str, np.ndarray]):
    paths, treedef = jax.tree_util.tree_flatten_with_path(template)
    leaves = []
    for p, t in paths:
        name = prefix + jax.tree_util.keystr(p)
        if name not in arrays:
            raise CheckpointError(f"missing array {name!r}")
        a = arrays[name]
        if a.shape[1:] != np.shape(t)[1:] or a.dtype != np.asarray(t).dtype:
            raise CheckpointError(
                f"array {name!r} has shape {a.shape} {a.dtype}, expected [*, "
                f"{', '.join(map(str, np.shape(t)[1:]))}] {np.asarray(t).dtype}"
            )
        leaves.append(a)
    return jax.tree_util.tree_unflatten(treedef, leaves)


def _grid_arrays(prefix: str, grid: GridArchive) -> dict[str, np.ndarray]:
    filled = np.asarray(grid.filled)
    cells = np.flatnonzero(filled)
    out = {f"{prefix}cells": cells.astype(np.int64)}
    out[f"{prefix}fitness"] = np.asarray(grid.fitness)[cells]
    out[f"{prefix}descriptors"] = np.asarray(grid.descriptors)[cells]
    out.update(
        _flat(f"{prefix}genomes", jax.tree.map(lambda a: np.asarray(a)[cells], grid.genomes))
    )
    return out


def _restore_grid(prefix: str, empty: GridArchive, arrays) -> GridArchive:
    cells = arrays[f"{prefix}cells"]
    if len(cells) and (cells.min() < 0 or cells.max() >= empty.cells):
        raise CheckpointError(f"{prefix}cells out of range for {empty.cells} cells")
    rows = _unflat(f"{prefix}genomes", jax.tree.map(np.asarray, empty.genomes), arrays)

    def put(dst, src):
        dst = np.array(dst)
        dst[cells] = src
        return dst

    return empty.replace(
        genomes=jax.tree.map(put, empty.genomes, rows),
        fitness=put(empty.fitness, arrays[f"{prefix}fitness"]),
        descriptors=put(empty.descriptors, arrays[f"{prefix}descriptors"]),
        filled=put(empty.filled, np.ones(len(cells), bool)),
    )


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
    arrays: dict[str, np.ndarray] = {}
    arrays.update(_grid_arrays("grid/", state.grid))
    if cfg.algo == "ame":
        arrays.update(_flat("population/", jax.device_get(state.container)))
    arrays["queue/ids"] = np.asarray(state.queue_ids, np.int64)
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
    np.savez(buf, **arrays, **{_META: np.frombuffer(json.dumps(meta).encode(), np.uint8)})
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
    differing = [
        k for k in differing_keys(config.loads(meta["config"]), cfg) if not resumable_change(k)
    ]
    if differing:
        raise CheckpointError(
            f"{path.name}: written by a different config ({', '.join(differing)})"
        )
    fresh = init_state(cfg)
    grid = _restore_grid("grid/", jax.device_get(fresh.grid), arrays)
    if cfg.algo == "ame":
        container = _unflat("population/", jax.device_get(fresh.container), arrays)
        container = jax.tree.map(np.asarray, container)
    else:
        container = grid
    try:
        queue_genomes = _unflat("queue/genomes", fresh.queue_genomes, arrays)
        queue_morphs = _unflat("queue/morphs", fresh.queue_morphs, arrays)
    except CheckpointError as exc:
        raise CheckpointError(f"{path.name}: {exc}") from None
    return EvoState(
        container=jax.device_put(container),
        grid=jax.device_put(grid) if cfg.algo == "ame" else jax.device_put(container),
        queue_ids=arrays["queue/ids"],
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


def resumable_change(key: str) -> bool:
    """Whether a resumed run may change config ``key``: the budget (to extend a run), and where
    it runs (devices, processes), which changes no result."""
    return key == "budget" or key == "sim.devices" or key.startswith("dist.")


def differing_keys(a: Config, b: Config) -> list[str]:
    """Dotted config keys whose values differ between two configs."""

    def flat(d, prefix=""):
        out = {}
        for k, v in d.items():
            if isinstance(v, dict):
                out.update(flat(v, f"{prefix}{k}."))
            else:
                out[f"{prefix}{k}"] = v
        return out

    fa, fb = flat(config.to_dict(a)), flat(config.to_dict(b))
    return sorted(k for k in fa if fa[k] != fb.get(k))
