"""The containers of the evolution loop, behind one interface (:class:`Container`).

- :class:`GridArchive` — MAP-Elites (AME²): a grid over the morphological descriptors, one
  elite per cell, the elites' genomes in a store sized to what a run can fill; its
  tessellation (:class:`CellGrid`) is a static field, so a grid over other descriptors or bins
  is the same class.
- :class:`Population` — AME: the ``population_size`` fittest designs seen so far.

Both are flax.struct dataclasses of fixed-shape arrays (genomes stored as a pytree with a leading
capacity axis); every method is pure and jit-able. Which container a run uses is its
algorithm's (:mod:`sqevo.evo.algorithms`); the loop, checkpoints and outputs use only the
protocol's methods.

Ties are deterministic everywhere: an incumbent is only replaced by a strictly fitter candidate,
and among equally fit candidates for one cell (or one population slot) the earliest in the batch
wins.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Any, Protocol, Self, TypeVar, runtime_checkable

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from sqevo.config import EvoConfig
from sqevo.types import Array, ArrayLike, PyTree, RNGKey

__all__ = [
    "Batch",
    "CellGrid",
    "Container",
    "GridArchive",
    "Population",
    "flatten_arrays",
    "insert",
    "unflatten_arrays",
    "cell_coords",
    "cell_index",
    "empty_like",
]

NEG_INF = -jnp.inf

C = TypeVar("C", bound="Container")

Batch = tuple[PyTree, Array, Array, Array]
"""One job's candidates as ``insert`` takes them: (genomes, descriptors, fitness, valid)."""


@runtime_checkable
class Container(Protocol):
    """What the evolution loop needs of an algorithm's container.

    - ``insert(genomes, descriptors, fitness, valid) -> (container, added)``: a new container
      and a bool per candidate saying whether it entered;
    - ``select(key, n) -> genomes``: ``n`` parents;
    - ``count``: how many entries are filled;
    - ``metrics() -> {name: scalar}``: the container's own figures;
    - ``project(grid, batch)``: the run's report grid (where coverage and QD score are
      measured) after ``batch`` was inserted into this container; called on the host, after
      ``insert``, on the new container (it may dispatch jitted work, :func:`insert`). A
      container that is its own report grid returns itself, so a run keeps (and checkpoints)
      one copy;
    - ``to_arrays()`` / ``from_arrays(arrays)``: the container as named NumPy arrays and back
      (``from_arrays`` is called on an empty container of the same settings);
    - ``summary_arrays()``: what a finished run writes of it when it is not the report grid.
    """

    @property
    def count(self) -> Array: ...

    def insert(
        self: C, genomes: PyTree, descriptors: Array, fitness: Array, valid: Array | None = None
    ) -> tuple[C, Array]: ...

    def select(self, key: RNGKey, n: int) -> PyTree: ...

    def metrics(self) -> dict[str, Array]: ...

    def project(self, grid: GridArchive, batch: Batch | None = None) -> GridArchive: ...

    def to_arrays(self) -> dict[str, np.ndarray]: ...

    def from_arrays(self: C, arrays: dict[str, np.ndarray]) -> C: ...

    def summary_arrays(self) -> dict[str, np.ndarray]: ...


@jax.jit
def insert(
    container: C, genomes: PyTree, descriptors: Array, fitness: Array, valid: Array
) -> tuple[C, Array]:
    """``container.insert`` compiled (one program per container type, settings and shapes).

    Not donated: a caller's state (the one an interrupt saves) keeps pointing at the old
    container until it assigns the new one. The copy costs 3-7 ms a job on two CPU cores for a
    paper run's grid (10,000 genome rows; ``python -m benchmarks.archive``).
    """
    return container.insert(genomes, descriptors, fitness, valid)


def flatten_arrays(prefix: str, tree: PyTree) -> dict[str, np.ndarray]:
    """The leaves of a pytree as NumPy arrays named ``prefix`` + their key path."""
    leaves, _ = jax.tree_util.tree_flatten_with_path(tree)
    return {prefix + jax.tree_util.keystr(p): np.asarray(v) for p, v in leaves}


def unflatten_arrays(prefix: str, template: PyTree, arrays: dict[str, np.ndarray]) -> PyTree:
    """The inverse of :func:`flatten_arrays`: a pytree shaped like ``template`` (any leading
    length) from ``arrays``; raises ValueError naming a missing or misshapen array."""
    paths, treedef = jax.tree_util.tree_flatten_with_path(template)
    leaves = []
    for p, t in paths:
        name = prefix + jax.tree_util.keystr(p)
        if name not in arrays:
            raise ValueError(f"missing array {name!r}")
        a = arrays[name]
        if a.shape[1:] != np.shape(t)[1:] or a.dtype != np.asarray(t).dtype:
            raise ValueError(
                f"array {name!r} has shape {a.shape} {a.dtype}, expected [*, "
                f"{', '.join(map(str, np.shape(t)[1:]))}] {np.asarray(t).dtype}"
            )
        leaves.append(a)
    return jax.tree_util.tree_unflatten(treedef, leaves)


def empty_like(example: PyTree, capacity: int) -> PyTree:
    """A pytree shaped like ``example`` (one genome, as arrays or ``jax.ShapeDtypeStruct``s)
    with a leading axis ``capacity``, all zeros."""

    def zeros(a: Any) -> Array:
        if not (hasattr(a, "shape") and hasattr(a, "dtype")):
            a = jnp.asarray(a)
        return jnp.zeros((capacity, *a.shape), a.dtype)

    return jax.tree.map(zeros, example)


@dataclasses.dataclass(frozen=True)
class CellGrid:
    """The archive's tessellation: ``bins[i]`` equal bins over ``[low[i], high[i]]`` for each
    descriptor ``i`` (static; a container's compiled code depends on it and on nothing else of
    the run config)."""

    bins: tuple[int, ...]
    low: tuple[float, ...]
    high: tuple[float, ...]

    @classmethod
    def of(cls, cfg: EvoConfig | CellGrid) -> CellGrid:
        """The grid of ``evo.archive_bins``, ``archive_low``, ``archive_high``."""
        if isinstance(cfg, CellGrid):
            return cfg
        return cls(tuple(cfg.archive_bins), tuple(cfg.archive_low), tuple(cfg.archive_high))

    @property
    def cells(self) -> int:
        return math.prod(self.bins)

    def coords(self, descriptors: ArrayLike) -> Array:
        """Per-descriptor bin indices, int32 [..., D].

        Bin ``i`` of a range [low, high] split into ``b`` bins holds
        ``low + i (high - low) / b <= v < low + (i + 1)(high - low) / b``; values outside the
        range fall in the end bins, and ``v == high`` falls in the last bin.
        """
        low = jnp.asarray(self.low, jnp.float32)
        high = jnp.asarray(self.high, jnp.float32)
        bins = jnp.asarray(self.bins, jnp.int32)
        d = jnp.asarray(descriptors, jnp.float32)
        raw = jnp.floor((d - low) / (high - low) * bins.astype(jnp.float32))
        raw = jnp.nan_to_num(raw, nan=0.0)
        return jnp.clip(raw, 0, bins - 1).astype(jnp.int32)

    def index(self, descriptors: ArrayLike) -> Array:
        """Flat cell index (C order over ``bins``) of each descriptor vector, int32 [...]."""
        strides = np.cumprod((self.bins[1:] + (1,))[::-1])[::-1]
        return (self.coords(descriptors) * jnp.asarray(strides, jnp.int32)).sum(-1)


def cell_coords(descriptors: ArrayLike, cfg: EvoConfig | CellGrid) -> Array:
    """Per-descriptor bin indices of the archive grid, int32 [..., 6] (see :class:`CellGrid`)."""
    return CellGrid.of(cfg).coords(descriptors)


def cell_index(descriptors: ArrayLike, cfg: EvoConfig | CellGrid) -> Array:
    """Flat cell index (C order over ``archive_bins``) of each descriptor vector, int32 [...]."""
    return CellGrid.of(cfg).index(descriptors)


def _gather(tree: PyTree, idx: Array) -> PyTree:
    return jax.tree.map(lambda a: a[idx], tree)


@flax.struct.dataclass
class GridArchive:
    """MAP-Elites grid archive over the six descriptors: one elite per cell.

    Fitness, descriptors and the row of each cell's elite are dense over the cells; the elites'
    genomes live in a store of ``capacity`` rows, filled in the order cells are first filled
    (a replaced elite keeps its cell's row). A run cannot fill more cells than it evaluates
    designs, so a run's store is ``min(cells, budget)`` rows (``evo.archive_capacity``): 10,000
    genomes instead of 165,888 at the paper's protocol. Where a genome sits in the store is
    bookkeeping only: every method answers by cell.
    """

    genomes: PyTree  # pytree, leading axis = capacity (store rows)
    fitness: Array  # float32 [cells], -inf where empty
    descriptors: Array  # float32 [cells, D]
    slots: Array  # int32 [cells]: the store row of the cell's elite, -1 where empty
    tessellation: CellGrid = flax.struct.field(pytree_node=False)

    if TYPE_CHECKING:  # flax.struct.dataclass adds replace(), which mypy does not see

        def replace(self, **updates: Any) -> Self: ...

    @classmethod
    def init(
        cls, example_genome: PyTree, cfg: EvoConfig | CellGrid, capacity: int | None = None
    ) -> GridArchive:
        """An empty archive; genomes shaped like ``example_genome`` (one genome, no batch axis).

        ``capacity`` (store rows): ``evo.archive_capacity`` when that is set (> 0), else one
        row per cell; never more rows than cells.
        """
        grid = CellGrid.of(cfg)
        n = grid.cells
        if capacity is None:
            capacity = getattr(cfg, "archive_capacity", 0) or n
        if capacity < 1:
            raise ValueError(f"archive capacity must be >= 1, got {capacity}")
        return cls(
            genomes=empty_like(example_genome, min(capacity, n)),
            fitness=jnp.full(n, NEG_INF, jnp.float32),
            descriptors=jnp.zeros((n, len(grid.bins)), jnp.float32),
            slots=jnp.full(n, -1, jnp.int32),
            tessellation=grid,
        )

    @property
    def cells(self) -> int:
        return self.fitness.shape[0]

    @property
    def capacity(self) -> int:
        """Rows of the genome store: at most this many cells can be filled."""
        return int(jax.tree.leaves(self.genomes)[0].shape[0])

    @property
    def filled(self) -> Array:
        """bool [cells]: whether the cell holds an elite."""
        return self.slots >= 0

    @property
    def count(self) -> Array:
        return self.filled.sum()

    def genomes_at(self, cells: ArrayLike) -> PyTree:
        """The elites' genomes of filled ``cells`` (NumPy, rows aligned with ``cells``)."""
        cells = np.asarray(cells)
        indices = np.issubdtype(cells.dtype, np.integer) or cells.size == 0  # [] is float
        if cells.dtype == bool or not indices:
            raise TypeError(f"genomes_at takes cell indices, not {cells.dtype} values")
        cells = cells.astype(np.int64)
        if cells.size and (cells.min() < 0 or cells.max() >= self.cells):
            raise ValueError(f"cells out of range for {self.cells} cells")
        slots = np.asarray(self.slots)[cells]
        if np.any(slots < 0):
            raise ValueError(f"cells {cells[slots < 0].tolist()[:5]} hold no elite")
        return jax.tree.map(lambda a: np.asarray(a)[slots], self.genomes)

    def insert(
        self, genomes: PyTree, descriptors: Array, fitness: Array, valid: Array | None = None
    ) -> tuple[GridArchive, Array]:
        """Adds a batch of candidates; returns the new archive and a bool [n] of those that entered.

        A candidate enters its cell when it is valid, the fittest of the batch's candidates for
        that cell (the earliest on a tie), and the cell is empty or holds a strictly less fit
        elite. An empty cell takes the next free store row; once the store is full only
        replacements enter.
        """
        fitness = jnp.asarray(fitness, jnp.float32)
        n = fitness.shape[0]
        valid = jnp.ones(n, bool) if valid is None else jnp.asarray(valid, bool)
        cells = self.tessellation.index(descriptors)
        f = jnp.where(valid & jnp.isfinite(fitness), fitness, NEG_INF)
        best = jax.ops.segment_max(f, cells, num_segments=self.cells)
        order = jnp.arange(n)
        is_best = (f > NEG_INF) & (f == best[cells])
        first = jax.ops.segment_min(jnp.where(is_best, order, n), cells, num_segments=self.cells)
        winner = is_best & (order == first[cells])  # at most one per cell
        held = self.slots[cells]
        better = winner & (held >= 0) & (f > self.fitness[cells])
        # new cells take rows in batch order after the used ones (every filled cell holds one)
        fresh = winner & (held < 0)
        row = self.count.astype(jnp.int32) + jnp.cumsum(fresh, dtype=jnp.int32) - 1
        fresh &= row < self.capacity
        added = better | fresh
        row = jnp.where(fresh, row, held)
        target_cell = jnp.where(added, cells, self.cells)  # out of range: dropped by the scatter
        target_row = jnp.where(added, row, self.capacity)

        def put(dst: Array, target: Array, src: Array) -> Array:
            return dst.at[target].set(src.astype(dst.dtype), mode="drop")

        return (
            self.replace(
                genomes=jax.tree.map(lambda d, g: put(d, target_row, g), self.genomes, genomes),
                fitness=put(self.fitness, target_cell, f),
                descriptors=put(self.descriptors, target_cell, jnp.asarray(descriptors)),
                slots=put(self.slots, target_cell, row),
            ),
            added,
        )

    def select(self, key: RNGKey, n: int) -> PyTree:
        """``n`` parents drawn uniformly, with replacement, from the filled cells."""
        p = self.filled.astype(jnp.float32)
        idx = jax.random.choice(key, self.cells, (n,), p=p / jnp.maximum(p.sum(), 1.0))
        # an empty archive gives store row 0 (zeros); the loop never selects from one
        return _gather(self.genomes, jnp.maximum(self.slots[idx], 0))

    def coverage(self) -> Array:
        """Number of filled cells (docs/paper.md §6)."""
        return self.count

    def qd_score(self) -> Array:
        """Sum of the elites' fitness (docs/paper.md §6)."""
        return jnp.where(self.filled, self.fitness, 0.0).sum()

    def max_fitness(self) -> Array:
        """Best elite fitness; -inf when empty."""
        return self.fitness.max()

    def metrics(self) -> dict[str, Array]:
        return {
            "coverage": self.coverage(),
            "qd_score": self.qd_score(),
            "max_fitness": self.max_fitness(),
        }

    def project(self, grid: GridArchive, batch: Batch | None = None) -> GridArchive:
        """Itself when ``grid`` has its tessellation (both saw the same candidates, so they are
        equal), else ``grid`` with ``batch`` inserted."""
        if grid.tessellation == self.tessellation:
            return self
        return grid if batch is None else insert(grid, *batch)[0]

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The filled cells only: ``cells``, ``fitness``, ``descriptors``, ``genomes<path>``."""
        cells = np.flatnonzero(np.asarray(self.filled))
        out = {
            "cells": cells.astype(np.int64),
            "fitness": np.asarray(self.fitness)[cells],
            "descriptors": np.asarray(self.descriptors)[cells],
        }
        out.update(flatten_arrays("genomes", self.genomes_at(cells)))
        return out

    def from_arrays(self, arrays: dict[str, np.ndarray]) -> GridArchive:
        """This (empty) archive with the cells of ``to_arrays`` filled in; NumPy arrays. The
        store rows follow the cells' order (rows are bookkeeping: no result depends on them)."""
        cells = arrays["cells"]
        if len(cells) and (cells.min() < 0 or cells.max() >= self.cells):
            raise ValueError(f"cells out of range for {self.cells} cells")
        if len(cells) > self.capacity:
            raise ValueError(
                f"{len(cells)} filled cells do not fit a store of {self.capacity} rows "
                "(evo.archive_capacity, or the budget when that is 0)"
            )
        rows = unflatten_arrays("genomes", jax.tree.map(np.asarray, self.genomes), arrays)

        def put(dst: ArrayLike, at: np.ndarray, src: np.ndarray) -> np.ndarray:
            dst = np.array(dst)
            dst[at] = src
            return dst

        stored = np.arange(len(cells))
        return self.replace(
            genomes=jax.tree.map(lambda d, r: put(d, stored, r), self.genomes, rows),
            fitness=put(self.fitness, cells, arrays["fitness"]),
            descriptors=put(self.descriptors, cells, arrays["descriptors"]),
            slots=put(self.slots, cells, stored),
        )

    def summary_arrays(self) -> dict[str, np.ndarray]:
        cells = np.flatnonzero(np.asarray(self.filled))
        return {
            "cells": cells,
            "fitness": np.asarray(self.fitness)[cells],
            "descriptors": np.asarray(self.descriptors)[cells],
        }


@flax.struct.dataclass
class Population:
    """AME population: the ``population_size`` fittest designs, sorted fittest first."""

    genomes: PyTree  # pytree, leading axis = population_size
    fitness: Array  # float32 [P], -inf where empty
    descriptors: Array  # float32 [P, 6]
    filled: Array  # bool [P]; filled entries come first
    tournament_size: int = flax.struct.field(pytree_node=False)

    if TYPE_CHECKING:  # flax.struct.dataclass adds replace(), which mypy does not see

        def replace(self, **updates: Any) -> Self: ...

    @classmethod
    def init(cls, example_genome: PyTree, cfg: EvoConfig) -> Population:
        """An empty population of ``evo.population_size`` (``evo.tournament_size`` for
        selection, one descriptor per ``evo.archive_bins`` entry)."""
        n = cfg.population_size
        return cls(
            genomes=empty_like(example_genome, n),
            fitness=jnp.full(n, NEG_INF, jnp.float32),
            descriptors=jnp.zeros((n, len(cfg.archive_bins)), jnp.float32),
            filled=jnp.zeros(n, bool),
            tournament_size=cfg.tournament_size,
        )

    @property
    def count(self) -> Array:
        return self.filled.sum()

    def insert(
        self, genomes: PyTree, descriptors: Array, fitness: Array, valid: Array | None = None
    ) -> tuple[Population, Array]:
        """Replacement: pools the population with the candidates and keeps the fittest P.

        Incumbents win ties against candidates, earlier candidates against later ones.
        Returns the new population and a bool [n] of the candidates that were kept.
        """
        fitness = jnp.asarray(fitness, jnp.float32)
        n, p = fitness.shape[0], self.fitness.shape[0]
        valid = jnp.ones(n, bool) if valid is None else jnp.asarray(valid, bool)
        f = jnp.where(valid & jnp.isfinite(fitness), fitness, NEG_INF)
        pool_f = jnp.concatenate([self.fitness, f])
        keep = jnp.argsort(-pool_f, stable=True)[:p]
        pool = jax.tree.map(
            lambda a, b: jnp.concatenate([a, b.astype(a.dtype)]), self.genomes, genomes
        )
        pool_d = jnp.concatenate([self.descriptors, jnp.asarray(descriptors, jnp.float32)])
        new_f = pool_f[keep]
        kept = jnp.zeros(p + n, bool).at[keep].set(new_f > NEG_INF)[p:]
        return (
            self.replace(
                genomes=_gather(pool, keep),
                fitness=new_f,
                descriptors=pool_d[keep],
                filled=new_f > NEG_INF,
            ),
            kept,
        )

    def select(self, key: RNGKey, n: int) -> PyTree:
        """``n`` parents, each the fittest of ``tournament_size`` entries drawn uniformly (with
        replacement) from the filled ones."""
        t = self.tournament_size
        count = jnp.maximum(self.count, 1)
        entrants = jax.random.randint(key, (n, t), 0, count)
        # the population is sorted fittest first, so the lowest index is the tournament's winner;
        # argmax over fitness says the same without relying on it
        winners = jnp.take_along_axis(
            entrants, jnp.argmax(self.fitness[entrants], axis=1)[:, None], axis=1
        )[:, 0]
        return _gather(self.genomes, winners)

    def max_fitness(self) -> Array:
        return self.fitness.max()

    def metrics(self) -> dict[str, Array]:
        return {"size": self.count, "max_fitness": self.max_fitness()}

    def project(self, grid: GridArchive, batch: Batch | None = None) -> GridArchive:
        """The grid of every evaluated design (AME is measured on its projection, paper §6)."""
        return grid if batch is None else insert(grid, *batch)[0]

    def to_arrays(self) -> dict[str, np.ndarray]:
        return flatten_arrays("", jax.device_get(self))

    def from_arrays(self, arrays: dict[str, np.ndarray]) -> Population:
        template = jax.tree.map(np.asarray, jax.device_get(self))
        restored = unflatten_arrays("", template, arrays)
        if np.shape(restored.fitness) != np.shape(template.fitness):
            raise ValueError(
                f"population of {len(restored.fitness)}, expected {len(template.fitness)}"
            )
        return restored

    def summary_arrays(self) -> dict[str, np.ndarray]:
        return {
            "fitness": np.asarray(self.fitness),
            "descriptors": np.asarray(self.descriptors),
            "filled": np.asarray(self.filled),
        }
