"""The arenas (docs/paper.md §4) and the tile grid that defines the exploration score.

Every arena is ``arena.size`` metres square, centred on the origin, with four wall planes; what
differs is the floor and the start position, which an :class:`Arena` entry of
``sqevo.registry.ARENAS`` gives. Two are built in: ``flat`` has a ground plane; ``cracks`` has a
height field whose top is at z = 0 with a fixed, seeded pattern of straight V-shaped cracks
``arena.crack_depth`` deep. Contact bits: the floor has contype FLOOR, the walls contype WALL;
robot geoms have contype 0 and pick what they touch with their conaffinity, so MJX's collision
pass considers only robot-floor and robot-wall pairs (docs/performance.md).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Protocol

import jax.numpy as jnp
import numpy as np

from sqevo.config import ArenaConfig
from sqevo.registry import ARENAS
from sqevo.types import Array, ArrayLike

__all__ = [
    "ARENAS",
    "FLOOR",
    "WALL",
    "Arena",
    "arena_xml",
    "crack_heights",
    "envs",
    "start_xy",
    "tile_index",
    "top_view",
]

FLOOR, WALL = 1, 2
"""Contact bits: a robot geom with conaffinity FLOOR touches the floor, WALL the walls."""


@dataclasses.dataclass(frozen=True)
class Arena:
    """One ``env=`` value.

    Attributes:
      name: the config value.
      floor: ``floor(cfg, attrs) -> (assets, bodies)``: MJCF lines of the floor's assets and
        of its geom(s) in the worldbody. ``attrs`` holds the contact and material attributes
        every floor geom must carry (the contact bits above); its top should be at z = 0.
      start: ``start(cfg) -> (x, y)``: where the chassis starts.
      doc: one line for help texts.
      heights: ``heights(cfg) -> float [rows, cols]`` in [0, 1] (rows y, columns x, spanning
        the arena; below 0.5 is drawn as a hollow) for top views such as the report's path
        figures, or None for a floor with nothing to draw.
    """

    name: str
    floor: Callable[[ArenaConfig, str], tuple[list[str], list[str]]]
    start: Callable[[ArenaConfig], tuple[float, float]]
    doc: str = ""
    heights: Callable[[ArenaConfig], np.ndarray] | None = None


def envs() -> tuple[str, ...]:
    """The registered arena names (``flat`` and ``cracks``, then any added)."""
    return ARENAS.names()


def _arena(env: str) -> Arena:
    if env not in ARENAS:
        raise ValueError(f"env: got {env!r}; allowed: {', '.join(envs())}")
    return ARENAS[env]


class Tiling(Protocol):
    """What :func:`tile_index` reads: an ``ArenaConfig`` or the rollout's ``TileGrid``."""

    @property
    def size(self) -> float: ...
    @property
    def tiles(self) -> int: ...


def tile_index(xy: ArrayLike, cfg: Tiling) -> Array:
    """int32 [..., 2]: the (ix, iy) tile of positions ``xy`` [..., 2], clamped to the grid."""
    tile = cfg.size / cfg.tiles
    idx = jnp.floor((jnp.asarray(xy) + cfg.size / 2) / tile).astype(jnp.int32)
    return jnp.clip(idx, 0, cfg.tiles - 1)


def start_xy(env: str, cfg: ArenaConfig) -> tuple[float, float]:
    """Start position of the robot's chassis origin in an arena."""
    return tuple(_arena(env).start(cfg))  # type: ignore[return-value]


def top_view(env: str, cfg: ArenaConfig) -> np.ndarray | None:
    """The arena's height field for drawing from above (``Arena.heights``), or None."""
    heights = _arena(env).heights
    return None if heights is None else heights(cfg)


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
    model without one (docs/performance.md).
    """
    return _arena_xml(_arena(env), cfg)


@functools.lru_cache(maxsize=32)
def _arena_xml(arena: Arena, cfg: ArenaConfig) -> tuple[str, str]:
    # every design of a run stands in the same arena: writing the cracks' height field as text
    # was 2.5 ms of a design's 4 ms model build. Keyed on the registered entry itself, so an
    # arena registered again under its name is written anew
    half = cfg.size / 2
    asset = [
        '<material name="floor_mat" rgba="0.8 0.8 0.75 1"/>',
        '<material name="wall_mat" rgba="0.6 0.6 0.7 1"/>',
    ]
    body = ['<light pos="0 0 4" dir="0 0 -1" directional="true"/>']
    floor = f'contype="{FLOOR}" conaffinity="0" condim="3" material="floor_mat"'
    floor_assets, floor_bodies = arena.floor(cfg, floor)
    asset += floor_assets
    body += floor_bodies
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


def _flat_floor(cfg: ArenaConfig, attrs: str) -> tuple[list[str], list[str]]:
    half = cfg.size / 2
    return [], [f'<geom name="floor" type="plane" size="{half} {half} 0.1" {attrs}/>']


def _cracks_floor(cfg: ArenaConfig, attrs: str) -> tuple[list[str], list[str]]:
    half, n = cfg.size / 2, cfg.hfield_cells
    # MJCF's elevation attribute lists the top row (largest y) first, like an image
    data = " ".join(f"{v:g}" for v in crack_heights(cfg)[::-1].reshape(-1))
    asset = (
        f'<hfield name="cracks" nrow="{n}" ncol="{n}" '
        f'size="{half} {half} {cfg.crack_depth} 0.1" elevation="{data}"/>'
    )
    geom = (
        f'<geom name="floor" type="hfield" hfield="cracks" pos="0 0 {-cfg.crack_depth}" {attrs}/>'
    )
    return [asset], [geom]


ARENAS.register(
    Arena(
        "flat",
        _flat_floor,
        lambda cfg: cfg.start_flat,
        "a ground plane (arena.start_flat)",
    )
)
ARENAS.register(
    Arena(
        "cracks",
        _cracks_floor,
        lambda cfg: cfg.start_cracks,
        "a height field with arena.crack_count seeded V cracks (arena.start_cracks)",
        crack_heights,
    )
)
