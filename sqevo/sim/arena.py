"""The two arenas (SPEC §4) and the tile grid that defines the exploration score.

Both arenas are ``arena.size`` metres square, centred on the origin, with four wall planes.
``flat`` has a ground plane; ``cracks`` has a height field whose top is at z = 0 with a fixed,
seeded pattern of straight V-shaped cracks ``arena.crack_depth`` deep (docs/arenas.md shows a
top view). Contact bits (MJX_LEVERS.md §1): the floor has contype FLOOR, the walls contype WALL;
robot geoms have contype 0 and pick what they touch with their conaffinity.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from sqevo.config import ArenaConfig
from sqevo.types import Array

__all__ = ["FLOOR", "WALL", "ENVS", "crack_heights", "arena_xml", "start_xy", "tile_index"]

FLOOR, WALL = 1, 2
"""Contact bits: a robot geom with conaffinity FLOOR touches the floor, WALL the walls."""
ENVS = ("flat", "cracks")


def tile_index(xy: Array, cfg: ArenaConfig) -> Array:
    """int32 [..., 2]: the (ix, iy) tile of positions ``xy`` [..., 2], clamped to the grid."""
    tile = cfg.size / cfg.tiles
    idx = jnp.floor((jnp.asarray(xy) + cfg.size / 2) / tile).astype(jnp.int32)
    return jnp.clip(idx, 0, cfg.tiles - 1)


def start_xy(env: str, cfg: ArenaConfig) -> tuple[float, float]:
    """Start position of the robot's chassis origin in an arena."""
    if env not in ENVS:
        raise ValueError(f"env: got {env!r}; allowed: {', '.join(ENVS)}")
    return cfg.start_flat if env == "flat" else cfg.start_cracks


def crack_heights(cfg: ArenaConfig) -> np.ndarray:
    """float64 [cells, cells] in [0, 1]: the cracks height field (1 floor, 0 crack bottom).

    Row index is y, column index x (MuJoCo's height-field layout). Each crack is a straight
    line of lowered samples across the whole arena, along x or y, at a seeded position; the
    row or column under the start tile is kept whole, so the robot never starts in a crack.
    """
    n = cfg.hfield_cells
    rng = np.random.default_rng(cfg.crack_seed)
    heights = np.ones((n, n))
    coords = np.linspace(-cfg.size / 2, cfg.size / 2, n)
    sx, sy = cfg.start_cracks
    keep_col = int(np.argmin(np.abs(coords - sx)))
    keep_row = int(np.argmin(np.abs(coords - sy)))
    for _ in range(cfg.crack_count):
        along_x = bool(rng.integers(2))
        forbidden = keep_row if along_x else keep_col
        choices = [
            i for i in range(2, n - 2 - cfg.crack_width) if abs(i - forbidden) > cfg.crack_width + 1
        ]
        start = int(rng.choice(choices))
        rows = slice(start, start + cfg.crack_width)
        if along_x:
            heights[rows, :] = 0.0
        else:
            heights[:, rows] = 0.0
    return heights


def arena_xml(env: str, cfg: ArenaConfig) -> tuple[str, str]:
    """MJCF fragments (asset, worldbody) of an arena: floor, four wall planes, a light.

    A material is always declared: MJX's rangefinder gathers from ``mat_rgba`` and crashes on a
    model without one (DESIGN.md).
    """
    if env not in ENVS:
        raise ValueError(f"env: got {env!r}; allowed: {', '.join(ENVS)}")
    half = cfg.size / 2
    asset = [
        '<material name="floor_mat" rgba="0.8 0.8 0.75 1"/>',
        '<material name="wall_mat" rgba="0.6 0.6 0.7 1"/>',
    ]
    body = ['<light pos="0 0 4" dir="0 0 -1" directional="true"/>']
    floor = f'contype="{FLOOR}" conaffinity="0" condim="3" material="floor_mat"'
    if env == "flat":
        body.append(f'<geom name="floor" type="plane" size="{half} {half} 0.1" {floor}/>')
    else:
        n = cfg.hfield_cells
        # MJCF's elevation attribute lists the top row (largest y) first, like an image
        data = " ".join(f"{v:g}" for v in crack_heights(cfg)[::-1].reshape(-1))
        asset.append(
            f'<hfield name="cracks" nrow="{n}" ncol="{n}" '
            f'size="{half} {half} {cfg.crack_depth} 0.1" '
            f'elevation="{data}"/>'
        )
        body.append(
            f'<geom name="floor" type="hfield" hfield="cracks" '
            f'pos="0 0 {-cfg.crack_depth}" {floor}/>'
        )
    wall = (
        f'type="plane" size="{half} 0.3 0.1" contype="{WALL}" conaffinity="0" material="wall_mat"'
    )
    # plane normals point into the arena (a plane's normal is its local +z)
    for name, pos, euler in (
        ("wall_px", f"{half} 0 0.3", "0 -90 0"),
        ("wall_nx", f"{-half} 0 0.3", "0 90 0"),
        ("wall_py", f"0 {half} 0.3", "90 0 0"),
        ("wall_ny", f"0 {-half} 0.3", "-90 0 0"),
    ):
        body.append(f'<geom name="{name}" pos="{pos}" euler="{euler}" {wall}/>')
    return "\n".join(asset), "\n".join(body)
