"""The algorithms a run may use (``algo=``): each one a container behind the loop's interface.

An :class:`Algorithm` says how to make its empty container (:class:`~sqevo.evo.containers.
Container`) from one example genome and the ``evo`` config; the loop, checkpoints and outputs
need nothing else. The paper's two are registered here; another (say CVT-MAP-Elites, or a
grid over other descriptors) is one ``ALGORITHMS.register(Algorithm(...))`` away, from any
module, without editing sqevo.

The run variants of the paper (docs/paper.md §1) are derived from this registry: each algorithm
gives a stem (``me2hk`` for MAP-Elites) and each encoding a letter (``s``, ``c``), so
``me2hk_s`` is MAP-Elites on the superquadric encoding.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

from sqevo.config import EvoConfig
from sqevo.evo.containers import Container, GridArchive, Population
from sqevo.registry import ALGORITHMS
from sqevo.types import PyTree

__all__ = ["ALGORITHMS", "Algorithm", "get"]


@dataclasses.dataclass(frozen=True)
class Algorithm:
    """One ``algo=`` value.

    Attributes:
      name: the config value (``algo=NAME``).
      variant_stem: the variant names' stem, e.g. ``"me2hk"`` gives ``me2hk_s`` and ``me2hk_c``.
      init: ``init(example_genome, evo_cfg) -> Container``, the empty container; the example is
        one genome (arrays or ``jax.ShapeDtypeStruct``s, no batch axis).
      output: the file stem (``<run>/<output>.npz``) of the container's arrays at the end of a
        run, when the container is not the report grid itself.
      doc: one line for help texts.
    """

    name: str
    variant_stem: str
    init: Callable[[PyTree, EvoConfig], Container]
    output: str = "container"
    doc: str = ""


MAP_ELITES = ALGORITHMS.register(
    Algorithm(
        name="mapelites",
        variant_stem="me2hk",
        init=GridArchive.init,
        output="archive",
        doc="MAP-Elites (AME^2): one elite per cell of the descriptor grid",
    )
)

AME = ALGORITHMS.register(
    Algorithm(
        name="ame",
        variant_stem="mehk",
        init=Population.init,
        output="population",
        doc="AME: the evo.population_size fittest designs, tournament selection",
    )
)


def get(name: str) -> Algorithm:
    """The registered algorithm ``name`` (a one-line error listing the others when unknown)."""
    return ALGORITHMS[name]
