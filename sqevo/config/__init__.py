"""Typed, frozen run configuration with YAML presets and ``key=value`` overrides.

- :mod:`sqevo.config.schema`: every setting, its default, documentation and check;
- :mod:`sqevo.config.loading`: overrides, presets, YAML files, dump and load.

``python -m sqevo.config`` prints every key with its default and documentation.
"""

from sqevo.config.loading import (
    describe,
    describe_all,
    dump,
    load,
    loads,
    preset_study_keys,
    presets,
    replace,
    to_dict,
    variant_list,
    variant_of,
)
from sqevo.config.schema import (
    ACTIVATIONS,
    CPPN_INPUTS,
    ENCODING_LETTERS,
    ArenaConfig,
    Config,
    ConfigError,
    ControlConfig,
    CPPNConfig,
    DistConfig,
    EvoConfig,
    GridConfig,
    RobotConfig,
    SimConfig,
    SQConfig,
    variants,
)

__all__ = [
    "ACTIVATIONS",
    "CPPN_INPUTS",
    "ENCODING_LETTERS",
    "ArenaConfig",
    "CPPNConfig",
    "Config",
    "ConfigError",
    "ControlConfig",
    "DistConfig",
    "EvoConfig",
    "GridConfig",
    "RobotConfig",
    "SQConfig",
    "SimConfig",
    "describe",
    "describe_all",
    "dump",
    "load",
    "loads",
    "preset_study_keys",
    "presets",
    "replace",
    "to_dict",
    "variant_list",
    "variant_of",
    "variants",
]
