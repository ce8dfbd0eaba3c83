"""Controllers of the closed loop, behind one interface (:class:`Controller`).

``homeokinesis``: the linear homeokinetic controller of docs/paper.md §4, the paper's and the
only one built in (:class:`~sqevo.control.homeokinesis.Homeokinesis`). Both simulation engines
drive a robot only through the protocol, so another controller (a CPG, an open-loop pattern,
a learned policy) is a class with these three methods.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

from sqevo.config import ControlConfig
from sqevo.control import homeokinesis
from sqevo.control.homeokinesis import (
    HKParams,
    HKState,
    Homeokinesis,
    init,
    params_from_config,
    step,
)
from sqevo.types import Array, PyTree, RNGKey

__all__ = [
    "Controller",
    "HKParams",
    "HKState",
    "Homeokinesis",
    "controller_of",
    "homeokinesis",
    "init",
    "params_from_config",
    "step",
]


class Controller(Protocol):
    """One robot's controller, written for one robot and vmapped by the engines.

    Implementations are frozen dataclasses (hashable: a compiled rollout is specialised on the
    controller, while its ``params`` are data, so a sweep of rates compiles nothing new).
    Channels are padded: ``in_mask`` [n] and ``out_mask`` [m] mark the robot's real inputs and
    outputs, and outputs on padded channels must be 0.
    """

    def params(self, cfg: ControlConfig, batch: int) -> PyTree:
        """The traced hyperparameters of ``cfg`` as a pytree of ``batch`` rows (host arrays)."""
        ...

    def init(self, in_mask: Array, out_mask: Array, params: PyTree) -> PyTree:
        """The initial state of one robot (``params``: its row)."""
        ...

    def step(self, state: PyTree, x: Array, key: RNGKey) -> tuple[PyTree, Array]:
        """One control step: inputs ``x`` float32 [n] (and a noise key) -> new state, outputs
        float32 [m] in [-1, 1]."""
        ...

    if TYPE_CHECKING:  # hashable, as said above (declared for the checker only)

        def __hash__(self) -> int: ...


def controller_of(cfg: ControlConfig) -> Controller:
    """The controller a config runs (the homeokinetic one, ``control.*``)."""
    return Homeokinesis.of(cfg)
