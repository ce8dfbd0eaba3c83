"""Evolution (paper §5): containers, the asynchronous loop, evaluators, checkpoints, outputs.

- ``containers``: the :class:`Container` interface; :class:`GridArchive` (MAP-Elites) and
  :class:`Population` (AME) implement it.
- ``algorithms``: the ``algo=`` registry (:class:`Algorithm` entries, variants derived from it).
- ``loop``: :class:`Evolution`, the queue-driven loop shared by both algorithms, and
  :func:`run_together`, which advances many runs at once with shared simulation batches.
- ``evaluators``: the MJX simulator, and a synthetic fitness for testing algorithms.
- ``checkpoint``: atomic, verified checkpoints that resume exactly.
- ``run``: a whole run in a directory (metrics, checkpoints, outputs), as ``sqevo.train`` does.
- ``designlog``: every evaluated design of a run, one row each (lineage, genome, key, score).
- ``study``: many runs in one study directory, as ``sqevo.study`` does.
"""

from sqevo.evo.algorithms import ALGORITHMS, Algorithm
from sqevo.evo.containers import (
    CellGrid,
    Container,
    GridArchive,
    Population,
    cell_coords,
    cell_index,
)
from sqevo.evo.evaluators import SimEvaluator, SyntheticEvaluator, chassis_fill
from sqevo.evo.loop import Evolution, EvoState, Update, init_state, run_together

__all__ = [
    "ALGORITHMS",
    "Algorithm",
    "CellGrid",
    "Container",
    "EvoState",
    "Evolution",
    "GridArchive",
    "Population",
    "SimEvaluator",
    "SyntheticEvaluator",
    "Update",
    "cell_coords",
    "cell_index",
    "chassis_fill",
    "init_state",
    "run_together",
]
