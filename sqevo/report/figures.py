"""The report's figures (matplotlib, PNG and SVG): one colour per variant, the same in every
figure."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from sqevo import encoders
from sqevo.report.data import StudyData
from sqevo.sim.arena import Tiling, tile_index

__all__ = [
    "COLOURS",
    "LABELS",
    "METRICS",
    "coverage_vs_fitness",
    "curves",
    "pairplot",
    "save",
    "tile_time",
    "top_designs",
    "trajectories",
]

COLOURS = {"me2hk_s": "#1b9e77", "me2hk_c": "#d95f02", "mehk_s": "#7570b3", "mehk_c": "#e7298a"}
LABELS = {"me2hk_s": "ME²HK^S", "me2hk_c": "ME²HK^C", "mehk_s": "MEHK^S", "mehk_c": "MEHK^C"}
METRICS = {
    "coverage": "archive coverage (filled cells)",
    "qd_score": "QD score (sum of elite fitness)",
    "max_fitness": "max fitness (share of tiles visited)",
}


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def colour(variant: str) -> str:
    return COLOURS.get(variant, "#444444")


def label(variant: str) -> str:
    return LABELS.get(variant, variant)


def save(fig: Any, path: Path) -> list[Path]:
    """PNG and SVG of ``fig`` beside each other; returns both paths."""
    out = [path.with_suffix(".png"), path.with_suffix(".svg")]
    for p in out:
        fig.savefig(p, dpi=110)
    _plt().close(fig)
    return out


def curves(data: StudyData, metric: str, path: Path) -> list[Path]:
    """``metric`` against designs evaluated: median and interquartile band per variant, one
    panel per arena."""
    plt = _plt()
    envs = data.envs
    fig, axes = plt.subplots(1, len(envs), figsize=(6 * len(envs), 4.2), squeeze=False)
    for ax, env in zip(axes[0], envs, strict=True):
        for v in data.variants:
            runs = [r for r in data.group(env, v) if r.metrics]
            if not runs:
                continue
            top = max(r.metrics[-1]["evaluated"] for r in runs)
            x = np.linspace(0, top, 100)
            ys = np.array(
                [
                    np.interp(
                        x,
                        [0] + [m["evaluated"] for m in r.metrics],
                        [0] + [m[metric] for m in r.metrics],
                    )
                    for r in runs
                ]
            )
            lo, mid, hi = np.percentile(ys, [25, 50, 75], axis=0)
            ax.plot(x, mid, color=colour(v), label=f"{label(v)} (n={len(runs)})")
            ax.fill_between(x, lo, hi, color=colour(v), alpha=0.2, linewidth=0)
        ax.set_title(env)
        ax.set_xlabel("designs evaluated")
        ax.set_ylabel(METRICS[metric])
        ax.legend(fontsize=8)
    fig.tight_layout()
    return save(fig, path)


def coverage_vs_fitness(data: StudyData, path: Path) -> list[Path]:
    """Coverage against max fitness, one point per replicate, one panel per arena."""
    plt = _plt()
    envs = data.envs
    fig, axes = plt.subplots(1, len(envs), figsize=(5.5 * len(envs), 4.2), squeeze=False)
    for ax, env in zip(axes[0], envs, strict=True):
        for v in data.variants:
            runs = data.group(env, v)
            ax.scatter(
                [r.summary["max_fitness"] for r in runs],
                [r.summary["coverage"] for r in runs],
                color=colour(v),
                label=label(v),
                s=28,
            )
        ax.set_title(env)
        ax.set_xlabel(METRICS["max_fitness"])
        ax.set_ylabel(METRICS["coverage"])
        ax.legend(fontsize=8)
    fig.tight_layout()
    return save(fig, path)


def top_share(data: StudyData, env: str, variant: str, share: float = 0.01) -> np.ndarray:
    """Counts of the top ``share`` of all designs evaluated by a variant's runs in ``env`` (by
    fitness), by number of wheels (rows 0..8) and limbs (columns 0..8)."""
    counts = np.zeros((9, 9), int)
    for r in data.group(env, variant):
        log = r.log
        n = max(1, int(round(share * len(log["fitness"]))))
        top = np.argsort(-log["fitness"], kind="stable")[:n]
        d = log["descriptors"][top]
        wheels = d[:, 0].astype(int)
        limbs = (d[:, 1] / 2).astype(int)  # the descriptor counts two joints per limb
        np.add.at(counts, (np.clip(wheels, 0, 8), np.clip(limbs, 0, 8)), 1)
    return counts


def top_designs(data: StudyData, path: Path, share: float = 0.01) -> list[Path]:
    """The top 1% of each variant's designs by wheels x limbs: a heat map per arena and
    variant (rows: arenas)."""
    plt = _plt()
    envs, variants = data.envs, data.variants
    fig, axes = plt.subplots(
        len(envs), len(variants), figsize=(3.2 * len(variants), 3.0 * len(envs)), squeeze=False
    )
    for i, env in enumerate(envs):
        for j, v in enumerate(variants):
            ax = axes[i][j]
            counts = top_share(data, env, v, share)
            total = max(counts.sum(), 1)
            im = ax.imshow(counts / total, origin="lower", cmap="Greens", vmin=0, vmax=1)
            ax.set_title(f"{label(v)}, {env}", color=colour(v), fontsize=9)
            ax.set_xlabel("limbs")
            ax.set_ylabel("wheels")
            ax.set_xticks(range(0, 9, 2))
            ax.set_yticks(range(0, 9, 2))
    fig.colorbar(im, ax=axes, shrink=0.8, label=f"share of the top {share:.0%}")
    return save(fig, path)


def pairplot(data: StudyData, env: str, variant: str, path: Path) -> list[Path]:
    """The archive's descriptors pairwise, all replicates of a variant together: off the
    diagonal the number of filled cells per pair of bins (summed over replicates), on it the
    histogram of each descriptor."""
    plt = _plt()
    runs = data.group(env, variant)
    names = encoders.DESCRIPTORS
    n = len(names)
    fig, axes = plt.subplots(n, n, figsize=(12, 12))
    if runs:
        cfg = runs[0].cfg.evo
        desc = np.concatenate([r.archive["descriptors"] for r in runs])
        for r_ in range(n):
            for c in range(n):
                ax = axes[r_][c]
                lo = (cfg.archive_low[c], cfg.archive_low[r_])
                hi = (cfg.archive_high[c], cfg.archive_high[r_])
                if r_ == c:
                    ax.hist(
                        desc[:, c],
                        bins=cfg.archive_bins[c],
                        range=(lo[0], hi[0]),
                        color=colour(variant),
                    )
                else:
                    ax.hist2d(
                        desc[:, c],
                        desc[:, r_],
                        bins=(cfg.archive_bins[c], cfg.archive_bins[r_]),
                        range=[(lo[0], hi[0]), (lo[1], hi[1])],
                        cmap="viridis",
                        cmin=1,
                    )
                if r_ == n - 1:
                    ax.set_xlabel(names[c])
                if c == 0:
                    ax.set_ylabel(names[r_])
                # tick labels once per column (the bottom row: a column shares its x range)
                # and once per row (its first panel off the diagonal, which shares the row's y
                # range; a histogram's y is a count): readable at 6 x 6 panels, and drawing
                # every panel's tick labels was most of the report's time
                ax.tick_params(
                    labelsize=6, labelbottom=r_ == n - 1, labelleft=c == (1 if r_ == 0 else 0)
                )
    fig.suptitle(f"{label(variant)}, {env}: archive cells over {len(runs)} replicates")
    return save(fig, path)


def tile_time(xy: np.ndarray, arena: Tiling) -> np.ndarray:
    """The share of a path's samples (evenly spaced in time, so of its time) in each tile of
    the arena's grid, rows y and columns x, each sample in the tile the score counts it in
    (``sim.arena.tile_index``: a position past the edge in the edge's tile)."""
    ix, iy = np.moveaxis(np.asarray(tile_index(xy, arena)), -1, 0)
    counts = np.zeros((arena.tiles, arena.tiles))
    np.add.at(counts, (iy, ix), 1.0)
    return counts / max(len(xy), 1)


def trajectories(
    paths: dict[str, np.ndarray], env: str, arena: Any, floor: np.ndarray | None, path: Path
) -> list[Path]:
    """Trajectory heat maps: for the best design of each variant, one panel of the arena's
    tile grid shaded by the share of its replayed time the chassis spent in each tile (from
    the path's samples, evenly spaced in time; the title counts the tiles among them), its
    chassis path (xy, metres) drawn over it, and the floor's hollows (its top view,
    ``sim.arena.top_view``: the cracks) in blue. One colour scale for every panel."""
    if not paths:
        raise ValueError("trajectories: no paths to draw")
    plt = _plt()
    from matplotlib.colors import PowerNorm

    variants = list(paths)
    cols = min(len(variants), 2)
    rows = -(-len(variants) // cols)
    fig, axes = plt.subplots(
        rows,
        cols,
        figsize=(3.4 * cols + 1.2, 3.4 * rows + 0.4),
        squeeze=False,
        sharex=True,
        sharey=True,
        layout="constrained",
    )
    half, tiles = arena.size / 2, arena.tiles
    shares = {v: tile_time(paths[v], arena) for v in variants}
    top = max(float(sh.max()) for sh in shares.values()) * 100 or 1.0
    # a square-root scale: a robot that idles in one tile would otherwise wash out the rest
    norm = PowerNorm(0.5, vmin=0.0, vmax=top)
    extent = (-half, half, -half, half)
    for ax, v in zip(axes.ravel(), variants, strict=False):
        xy = paths[v]
        heat = np.ma.masked_equal(shares[v] * 100, 0.0)  # tiles never entered stay white
        image = ax.imshow(heat, origin="lower", extent=extent, cmap="Greys", norm=norm)
        if floor is not None:  # rows are y, columns x (MuJoCo's height-field layout)
            ny, nx = floor.shape
            ax.contourf(
                np.linspace(-half, half, nx),
                np.linspace(-half, half, ny),
                (floor < 0.5).astype(float),
                levels=[0.5, 1.5],
                colors=["#a6cee3"],
                alpha=0.6,
            )
        for t in np.linspace(-half, half, tiles + 1):
            ax.axhline(t, color="0.88", linewidth=0.4)
            ax.axvline(t, color="0.88", linewidth=0.4)
        ax.plot(xy[:, 0], xy[:, 1], color=colour(v), linewidth=1.0)
        ax.plot(xy[0, 0], xy[0, 1], "o", color=colour(v), markersize=4)
        # the tiles in the path's samples: the score counts them every physics step (and is 0
        # for a robot flagged unstable), so the two can differ by a tile grazed between samples
        sampled = int((shares[v] > 0).sum())
        ax.set_title(f"{label(v)}: {sampled} tiles in the path", fontsize=9, color=colour(v))
        ax.set_xlim(-half, half)
        ax.set_ylim(-half, half)
        ax.set_aspect("equal")
    for ax in axes.ravel()[len(variants) :]:
        ax.set_visible(False)
    # the lowest drawn panel of each column carries the x axis (with an odd count the last
    # row has a hidden panel, whose column's panel above would otherwise have none)
    for col in range(cols):
        drawn = [r for r in range(rows) if r * cols + col < len(variants)]
        low = axes[drawn[-1], col]
        low.set_xlabel("x (m)")
        low.tick_params(labelbottom=True)
    for ax in axes[:, 0]:
        ax.set_ylabel("y (m)")
    hollows = " (cracks in blue)" if floor is not None else ""
    fig.suptitle(f"{env}: the best design of each variant, re-simulated{hollows}", fontsize=10)
    fig.colorbar(image, ax=axes, shrink=0.7, label="share of the time in the tile (%)")
    return save(fig, path)
