"""What the loop's archive bookkeeping costs at the paper's grid size (165,888 cells).

    python -m benchmarks.archive [--filled 0.05] [--batch 100] [--out DIR]

For each chassis encoding it times, on the default JAX device:

- one grid insert of a job's ``--batch`` candidates, jitted as the loop runs it (the input grid
  copied, not donated) and with the grid donated (updated in place), for the genome store of a
  paper run (``min(cells, budget)`` = 10,000 rows) and for one row per cell. The loop does not
  donate: the state it last published, the one an interrupt checkpoints, still points at the
  input grid (docs/evolution.md);
- one checkpoint write and read-back of a run whose grid has a ``--filled`` share of its cells
  filled (a checkpoint stores the filled cells only), as ``evo.checkpoint_minutes`` pays it.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.common import time_call, write_json
from sqevo import config, genome
from sqevo.evo import SyntheticEvaluator, checkpoint
from sqevo.evo.containers import CellGrid, GridArchive
from sqevo.evo.loop import Evolution, run_evo_config


def _candidates(cfg, key, n: int):
    k_g, k_d, k_f = jax.random.split(key, 3)
    genomes = genome.random(k_g, n, cfg.encoding, cfg)
    low, high = jnp.asarray(cfg.evo.archive_low), jnp.asarray(cfg.evo.archive_high)
    descriptors = low + (high - low) * jax.random.uniform(k_d, (n, len(cfg.evo.archive_bins)))
    fitness = jax.random.uniform(k_f, (n,))
    return genomes, descriptors, fitness, jnp.ones(n, bool)


def _insert_times(cfg, batch: int, repeats: int) -> dict:
    example = jax.tree.map(lambda a: a[0], genome.random(jax.random.key(0), 1, cfg.encoding, cfg))
    args = _candidates(cfg, jax.random.key(1), batch)

    def insert(grid, *cand):
        return grid.insert(*cand)[0]

    out = {}
    # the store of a run (min(cells, budget) genome rows) and one row per cell
    stores = {"run": run_evo_config(cfg).archive_capacity, "dense": CellGrid.of(cfg.evo).cells}
    for store, capacity in stores.items():
        for name, fn in (
            ("copied", jax.jit(insert)),
            ("donated", jax.jit(insert, donate_argnums=0)),
        ):
            grid = GridArchive.init(example, cfg.evo, capacity)
            grid = jax.block_until_ready(fn(grid, *args))  # compile
            times = []
            for _ in range(repeats):
                start = time.perf_counter()
                grid = jax.block_until_ready(fn(grid, *args))
                times.append(time.perf_counter() - start)
            out[f"insert_{store}_{name}_ms"] = 1e3 * sorted(times)[len(times) // 2]
        out[f"{store}_rows"] = capacity
        out[f"{store}_grid_mb"] = sum(a.nbytes for a in jax.tree.leaves(grid)) / 1e6
    return out


def _checkpoint_times(cfg, filled: float, repeats: int) -> dict:
    evolution = Evolution(cfg, SyntheticEvaluator(cfg))
    state = evolution.state
    cells = state.grid.cells
    n = int(filled * cells)
    genomes, _, fitness, valid = _candidates(cfg, jax.random.key(2), n)
    # one candidate per chosen cell: descriptors at the cells' centres
    chosen = np.random.default_rng(0).choice(cells, n, replace=False)
    coords = np.stack(np.unravel_index(chosen, cfg.evo.archive_bins), axis=1)
    low, high = np.asarray(cfg.evo.archive_low), np.asarray(cfg.evo.archive_high)
    width = (high - low) / np.asarray(cfg.evo.archive_bins)
    descriptors = jnp.asarray(low + (coords + 0.5) * width, jnp.float32)
    grid, _ = jax.jit(GridArchive.insert)(state.grid, genomes, descriptors, fitness, valid)
    state = dataclasses.replace(state, container=grid, grid=grid)  # MAP-Elites: one grid
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp)
        save_s, _ = time_call(lambda: checkpoint.save(run_dir, state, cfg), repeats)
        path = checkpoint.checkpoints(run_dir)[-1]
        load_s, _ = time_call(lambda: checkpoint.load(path, cfg).grid.fitness, repeats)
        size = path.stat().st_size
    return {
        "filled_cells": int(np.asarray(grid.filled).sum()),
        "checkpoint_save_s": save_s,
        "checkpoint_load_s": load_s,
        "checkpoint_mb": size / 1e6,
    }


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--filled", type=float, default=0.05, help="share of cells filled")
    parser.add_argument("--batch", type=int, default=100, help="candidates per insert")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    rows = []
    for variant in ("me2hk_s", "me2hk_c"):
        cfg = config.load([f"variant={variant}"])
        row = {"variant": variant, "encoding": cfg.encoding}
        row |= _insert_times(cfg, args.batch, args.repeats)
        row |= _checkpoint_times(cfg, args.filled, max(1, args.repeats // 2))
        rows.append(row)
        print(
            f"{variant:8s} grid {row['run_grid_mb']:5.0f} MB ({row['run_rows']} genome rows; "
            f"{row['dense_grid_mb']:.0f} MB with one per cell) | insert of {args.batch}: "
            f"{row['insert_run_copied_ms']:6.1f} ms copied, {row['insert_run_donated_ms']:5.1f} ms "
            f"donated (one row per cell: {row['insert_dense_copied_ms']:.1f}, "
            f"{row['insert_dense_donated_ms']:.1f}) | checkpoint of "
            f"{row['filled_cells']} cells: save {row['checkpoint_save_s']:.2f} s, "
            f"load {row['checkpoint_load_s']:.2f} s, {row['checkpoint_mb']:.0f} MB",
            flush=True,
        )
    payload = {"batch": args.batch, "filled": args.filled, "rows": rows}
    path = write_json("archive", payload, args.out)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
