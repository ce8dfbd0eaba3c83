"""Renders a top view of the cracks arena (and the tile grid) to docs/img/cracks_top.png.

python experiments/render_arenas.py [key=value ...]   # config overrides, e.g. arena.crack_seed=3
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sqevo import config  # noqa: E402
from sqevo.sim import crack_heights  # noqa: E402


def main(argv: list[str]) -> Path:
    cfg = config.load(argv)
    a = cfg.arena
    heights = crack_heights(a)
    half = a.size / 2
    fig, ax = plt.subplots(figsize=(6, 6))
    depth = (heights - 1.0) * a.crack_depth * 100  # cm
    im = ax.imshow(
        depth,
        origin="lower",
        extent=(-half, half, -half, half),
        cmap="gray",
        vmin=-a.crack_depth * 100,
        vmax=0,
    )
    for t in np.linspace(-half, half, a.tiles + 1):
        ax.axhline(t, color="tab:blue", lw=0.3)
        ax.axvline(t, color="tab:blue", lw=0.3)
    for name, (x, y), colour in (
        ("flat start", a.start_flat, "tab:green"),
        ("cracks start", a.start_cracks, "tab:red"),
    ):
        ax.plot(x, y, "o", color=colour, label=name)
    ax.set_title(
        f"cracks arena: {a.crack_count} cracks, {a.crack_depth * 100:.0f} cm deep, "
        f"seed {a.crack_seed}"
    )
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper right")
    fig.colorbar(im, ax=ax, label="floor height (cm)", shrink=0.8)
    out = Path(__file__).resolve().parents[1] / "docs" / "img" / "cracks_top.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100, bbox_inches="tight")
    return out


if __name__ == "__main__":
    print(main(sys.argv[1:]))
