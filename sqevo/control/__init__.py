"""Controllers. ``homeokinesis``: the linear homeokinetic controller of docs/paper.md §4."""

from sqevo.control import homeokinesis
from sqevo.control.homeokinesis import HKParams, HKState, init, params_from_config, step

__all__ = ["HKParams", "HKState", "homeokinesis", "init", "params_from_config", "step"]
