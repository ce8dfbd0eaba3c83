"""What a finished run leaves behind: the archive's arrays, the elites' MJCF, plots (paper §8)."""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType

import jax
import numpy as np

from sqevo import encoders, sim
from sqevo.config import Config
from sqevo.evo.containers import GridArchive, cell_coords
from sqevo.evo.loop import decode_rows

__all__ = ["export_elites", "plot_archive", "plot_progress", "save_archive", "top_elites"]

log = logging.getLogger(__name__)


def _filled(grid: GridArchive) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    filled = np.asarray(grid.filled)
    cells = np.flatnonzero(filled)
    return cells, np.asarray(grid.fitness)[cells], np.asarray(grid.descriptors)[cells]


def save_archive(path: Path, grid: GridArchive) -> Path:
    """The filled cells of a grid archive as ``.npz``.

    Arrays: ``cells`` (flat index), ``coords`` (bin per descriptor), ``fitness``,
    ``descriptors``, ``genome<path>`` (one array per genome leaf, rows aligned with ``cells``),
    and the grid's ``bins``, ``low``, ``high`` and ``descriptor_names``.
    """
    cells, fitness, desc = _filled(grid)
    genomes = jax.tree_util.tree_flatten_with_path(grid.genomes_at(cells))[0]
    np.savez_compressed(
        path,
        cells=cells,
        coords=np.asarray(cell_coords(desc, grid.tessellation)),
        fitness=fitness,
        descriptors=desc,
        bins=np.asarray(grid.tessellation.bins),
        low=np.asarray(grid.tessellation.low),
        high=np.asarray(grid.tessellation.high),
        descriptor_names=np.asarray(encoders.DESCRIPTORS),
        **{f"genome{jax.tree_util.keystr(p)}": v for p, v in genomes},
    )
    return Path(path)


def top_elites(grid: GridArchive, k: int) -> np.ndarray:
    """Cells of the ``k`` fittest elites (all when ``k`` is 0), fittest first, ties by cell."""
    cells, fitness, _ = _filled(grid)
    order = np.lexsort((cells, -fitness))
    return cells[order] if k == 0 else cells[order[:k]]


def export_elites(folder: Path, grid: GridArchive, cfg: Config, env: str, k: int) -> list[Path]:
    """Writes the MJCF (robot in its arena) of the ``k`` fittest elites and an ``index.json``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    cells = top_elites(grid, k)
    if len(cells) == 0:
        (folder / "index.json").write_text("[]\n")
        return []
    morphs = decode_rows(cfg, grid.genomes_at(cells))
    fitness = np.asarray(grid.fitness)[cells]
    desc = np.asarray(grid.descriptors)[cells]
    paths, index = [], []
    for rank, cell in enumerate(cells):
        morph = jax.tree.map(lambda a, r=rank: a[r], morphs)
        name = f"elite_{rank:04d}_cell{int(cell)}.xml"
        (folder / name).write_text(sim.to_mjcf(morph, env, cfg))
        paths.append(folder / name)
        index.append(
            {
                "rank": rank,
                "file": name,
                "cell": int(cell),
                "fitness": float(fitness[rank]),
                "descriptors": dict(zip(encoders.DESCRIPTORS, map(float, desc[rank]), strict=True)),
            }
        )
    (folder / "index.json").write_text(json.dumps(index, indent=1) + "\n")
    return paths


def _pyplot() -> ModuleType | None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        log.warning("matplotlib is not installed (pip install -e '.[viz]'): no plots written")
        return None
    return plt


def plot_progress(rows: Sequence[dict], path: Path) -> Path | None:
    """Coverage, QD score and max fitness against evaluated designs (docs/paper.md §6)."""
    plt = _pyplot()
    if plt is None or not rows:
        return None
    x = [r["evaluated"] for r in rows]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4), constrained_layout=True)
    for ax, key, label in zip(
        axes,
        ("coverage", "qd_score", "max_fitness"),
        ("archive coverage (cells)", "QD score", "max fitness"),
        strict=True,
    ):
        ax.plot(x, [r[key] for r in rows], color="C0")
        ax.set_xlabel("evaluated designs")
        ax.set_title(label)
        ax.grid(alpha=0.3)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def archive_projections(grid: GridArchive) -> dict[tuple[int, int], np.ndarray]:
    """Best fitness per (bin i, bin j) for every descriptor pair i < j; NaN where empty."""
    cells, fitness, desc = _filled(grid)
    coords = np.asarray(cell_coords(desc, grid.tessellation))
    bins = grid.tessellation.bins
    out = {}
    for i in range(len(bins)):
        for j in range(i + 1, len(bins)):
            img = np.full((bins[i], bins[j]), -np.inf)
            np.maximum.at(img, (coords[:, i], coords[:, j]), fitness)
            out[(i, j)] = np.where(np.isinf(img), np.nan, img)
    return out


def plot_archive(grid: GridArchive, path: Path, title: str = "") -> Path | None:
    """The archive pair-plot of paper §8: every 2-D projection of the 6-D grid, each bin coloured
    by the best fitness over the collapsed dimensions (blank where no elite)."""
    plt = _pyplot()
    if plt is None:
        return None
    names, cfg = encoders.DESCRIPTORS, grid.tessellation
    proj = archive_projections(grid)
    vmax = max([np.nanmax(v) for v in proj.values() if np.isfinite(v).any()], default=1.0)
    n = len(names)
    # a fixed layout and only the lower triangle's axes: constrained layout over a full grid of
    # 25 axes took 12 of the plot's 20 s on two CPU cores
    fig = plt.figure(figsize=(13, 12))
    grid_spec = fig.add_gridspec(
        n - 1, n - 1, left=0.07, right=0.88, bottom=0.06, top=0.94, wspace=0.3, hspace=0.3
    )
    image = None
    for r in range(1, n):  # row: descriptor r on the y axis
        for c in range(r):  # column: descriptor c on the x axis
            ax = fig.add_subplot(grid_spec[r - 1, c])
            img = proj[(c, r)].T  # rows = bins of descriptor r
            image = ax.imshow(
                img,
                origin="lower",
                aspect="auto",
                cmap="viridis",
                vmin=0.0,
                vmax=vmax,
                extent=(
                    cfg.low[c],
                    cfg.high[c],
                    cfg.low[r],
                    cfg.high[r],
                ),
            )
            if r == n - 1:
                ax.set_xlabel(names[c])
            if c == 0:
                ax.set_ylabel(names[r])
    if image is not None:
        cax = fig.add_axes((0.91, 0.3, 0.015, 0.4))
        fig.colorbar(image, cax=cax, label="best fitness (share of tiles visited)")
    fig.suptitle(title or f"archive: {int(np.asarray(grid.filled).sum())} elites")
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return Path(path)
