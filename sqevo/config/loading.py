"""Reading configs: ``key=value`` overrides, YAML presets and files, and writing them back.

Overrides use the CLI syntax::

    cfg = load(["env=cracks", "encoding=dual_cppn", "sim.dt=0.025", "seed=3"])

Resolution order: dataclass defaults, then ``preset=NAME`` (a YAML file shipped in
``sqevo/presets``), then ``config=PATH`` (a YAML file such as a dumped run config), then the
remaining overrides in the order given. ``variant=me2hk_s`` is shorthand for ``algo=`` plus
``encoding=`` (paper §1). ``dump(cfg)`` writes YAML that ``loads`` reads back to an equal config.
Every bad key or value is one :class:`ConfigError` naming the key and what is allowed.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Iterable, Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import yaml

from sqevo.config.schema import _CROSS_CHECKS, Config, ConfigError, variants

__all__ = [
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
]


# --------------------------------------------------------------------------------------------
# Coercion and validation


def _is_section(tp: Any) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _type_hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _coerce(value: Any, tp: Any, key: str) -> Any:
    """Coerces a YAML-parsed value to the annotated type ``tp`` or raises ConfigError."""
    origin = typing.get_origin(tp)
    if origin is Literal:
        choices = typing.get_args(tp)
        if value not in choices:
            raise ConfigError(f"{key}: got {value!r}; allowed: {', '.join(map(str, choices))}")
        return value
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{key}: got {value!r}; allowed: true or false")
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise ConfigError(f"{key}: got {value!r}; allowed: an integer")
    if tp is float:
        if isinstance(value, str):  # YAML 1.1 reads "1e-3" as a string
            try:
                value = float(value)
            except ValueError:
                raise ConfigError(f"{key}: got {value!r}; allowed: a number") from None
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            value = float(value)
            if not math.isfinite(value):
                raise ConfigError(f"{key}: got {value}; allowed: a finite number")
            return value
        raise ConfigError(f"{key}: got {value!r}; allowed: a number")
    if tp is str:
        if isinstance(value, str):
            return value
        raise ConfigError(f"{key}: got {value!r}; allowed: a string")
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: got {value!r}; allowed: a list")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{key}: got {len(value)} items; allowed: exactly {len(args)}")
        pairs = enumerate(zip(value, args, strict=True))
        return tuple(_coerce(v, a, f"{key}[{i}]") for i, (v, a) in pairs)
    if isinstance(tp, types.UnionType) or origin is typing.Union:
        allowed = []
        for option in typing.get_args(tp):  # the first type the value fits, in declared order
            try:
                return _coerce(value, option, key)
            except ConfigError as err:
                allowed.append(str(err).split("allowed: ", 1)[-1])
        raise ConfigError(f"{key}: got {value!r}; allowed: {' or '.join(allowed)}")
    raise ConfigError(f"{key}: unsupported field type {tp!r}")  # pragma: no cover


def _check_section(section: Any, prefix: str) -> None:
    for f in dataclasses.fields(section):
        value = getattr(section, f.name)
        key = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(value):
            _check_section(value, key + ".")
            continue
        check = f.metadata.get("check")
        if check is not None and not check(value):
            allowed = f.metadata["allowed"]
            allowed = allowed() if callable(allowed) else allowed
            raise ConfigError(f"{key}: got {value!r}; allowed: {allowed}")


def _validate(cfg: Config) -> Config:
    _check_section(cfg, "")
    for predicate, key, message in _CROSS_CHECKS:
        if not predicate(cfg):
            raise ConfigError(f"{key}: {message}")
    return cfg


# --------------------------------------------------------------------------------------------
# Nested updates


def _known_keys(cls: type, prefix: str = "") -> list[str]:
    keys = []
    for name, tp in _type_hints(cls).items():
        if _is_section(tp):
            keys.extend(_known_keys(tp, f"{prefix}{name}."))
        else:
            keys.append(f"{prefix}{name}")
    return keys


def _unknown_key(key: str) -> ConfigError:
    parts = key.split(".")
    cls: Any = Config
    for depth, part in enumerate(parts[:-1]):  # noqa: B007 - read after a break
        hints = _type_hints(cls)
        if part not in hints or not _is_section(hints[part]):
            break
        cls = hints[part]
    else:
        depth = len(parts) - 1
    prefix = ".".join(parts[:depth])
    prefix = prefix + "." if prefix else ""
    allowed = [k for k in _known_keys(cls, prefix) if k.count(".") == prefix.count(".")]
    sections = [f"{prefix}{n}.*" for n, tp in _type_hints(cls).items() if _is_section(tp)]
    extra = ["preset", "config", "variant"] if not prefix else []
    return ConfigError(
        f"unknown config key {key!r}; allowed here: {', '.join(allowed + sections + extra)}"
    )


def _set(section: Any, parts: Sequence[str], value: Any, key: str) -> Any:
    hints = _type_hints(type(section))
    name = parts[0]
    if name not in hints:
        raise _unknown_key(key)
    tp = hints[name]
    if _is_section(tp):
        if len(parts) == 1:
            if not isinstance(value, Mapping):
                raise ConfigError(f"{key}: is a section; set its keys ({key}.NAME=VALUE)")
            new = getattr(section, name)
            for sub, v in value.items():
                new = _set(new, [str(sub)], v, f"{key}.{sub}")
            return dataclasses.replace(section, **{name: new})
        return dataclasses.replace(
            section, **{name: _set(getattr(section, name), parts[1:], value, key)}
        )
    if len(parts) > 1:
        raise _unknown_key(key)
    return dataclasses.replace(section, **{name: _coerce(value, tp, key)})


def _apply_mapping(cfg: Config, mapping: Mapping[str, Any], source: str) -> Config:
    if not isinstance(mapping, Mapping):
        raise ConfigError(
            f"{source}: expected a mapping of config keys, got {type(mapping).__name__}"
        )
    for key, value in mapping.items():
        key = str(key)
        if key == "variant":
            cfg = _apply_variant(cfg, value)
        else:
            cfg = _set(cfg, key.split("."), value, key)
    return cfg


def _apply_variant(cfg: Config, value: Any) -> Config:
    known = variants()
    if value not in known:
        raise ConfigError(f"variant: got {value!r}; allowed: {', '.join(known)}")
    algo, encoding = known[value]
    return dataclasses.replace(cfg, algo=algo, encoding=encoding)


# --------------------------------------------------------------------------------------------
# Public API


def presets() -> list[str]:
    """Names of the YAML presets shipped in ``sqevo/presets``."""
    root = resources.files("sqevo") / "presets"
    return sorted(p.name[: -len(".yaml")] for p in root.iterdir() if p.name.endswith(".yaml"))


def _parse_yaml(text: str, source: str) -> Any:
    """YAML text parsed; a syntax error is one ConfigError naming the source, line and column."""
    try:
        return yaml.safe_load(text) or {}
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
        where = f"{source}:{mark.line + 1}:{mark.column + 1}" if mark is not None else source
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{where}: not valid YAML ({problem})") from None


STUDY_SECTION = "study"
"""A preset's section of study keys (``python -m sqevo.study``), which a run's config skips."""


def _read_preset_file(name: str) -> Mapping[str, Any]:
    if name not in presets():
        raise ConfigError(f"preset: got {name!r}; allowed: {', '.join(presets())}")
    path = resources.files("sqevo") / "presets" / f"{name}.yaml"
    return _parse_yaml(path.read_text(), f"preset {name}")


def _read_preset(name: str) -> Mapping[str, Any]:
    return {k: v for k, v in _read_preset_file(name).items() if k != STUDY_SECTION}


def preset_study_keys(name: str) -> dict[str, Any]:
    """The study keys of preset ``name`` (its ``study:`` section; empty when it has none)."""
    section = _read_preset_file(name).get(STUDY_SECTION) or {}
    if not isinstance(section, Mapping):
        raise ConfigError(f"preset {name}: its study section must be a mapping")
    return dict(section)


def _parse_override(item: str) -> tuple[str, Any]:
    if "=" not in item:
        raise ConfigError(f"override {item!r} is not of the form key=value")
    key, raw = item.split("=", 1)
    key = key.strip()
    if not key:
        raise ConfigError(f"override {item!r} has an empty key")
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError as exc:
        raise ConfigError(f"{key}: cannot parse value {raw!r}: {exc}") from None
    if value is None:
        value = raw
    return key, value


def load(overrides: Iterable[str] = ()) -> Config:
    """Builds a validated Config from ``key=value`` overrides (the CLI syntax).

    Args:
      overrides: strings such as ``"env=cracks"``, ``"sim.dt=0.025"``, ``"preset=smoke"``,
        ``"config=runs/x/config.yaml"``, ``"variant=mehk_c"``.

    Returns:
      The resolved, validated config.

    Raises:
      ConfigError: for an unknown key or a bad value; the message names the key and the
        allowed values.
    """
    parsed = [_parse_override(o) for o in overrides]
    cfg = Config()
    for key, value in parsed:
        if key == "preset":
            cfg = _apply_mapping(cfg, _read_preset(str(value)), f"preset {value}")
    for key, value in parsed:
        if key == "config":
            path = Path(str(value))
            if not path.is_file():
                raise ConfigError(f"config: no such file {str(path)!r}")
            cfg = _apply_mapping(cfg, _parse_yaml(path.read_text(), str(path)), str(path))
    for key, value in parsed:
        if key in ("preset", "config"):
            continue
        if key == "variant":
            cfg = _apply_variant(cfg, value)
        else:
            cfg = _set(cfg, key.split("."), value, key)
    return _validate(cfg)


def replace(cfg: Config, changes: Mapping[str, Any]) -> Config:
    """``cfg`` with dotted keys set (``{"sim.dt": 0.005}``), coerced and validated as ``load``
    does for command-line overrides."""
    for key, value in changes.items():
        cfg = _set(cfg, key.split("."), value, key)
    return _validate(cfg)


def _to_plain(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj):
        return {f.name: _to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple):
        return [_to_plain(v) for v in obj]
    return obj


def to_dict(cfg: Config) -> dict[str, Any]:
    """The config as nested plain Python (dicts, lists, scalars)."""
    return _to_plain(cfg)


def dump(cfg: Config) -> str:
    """The config as YAML text; ``loads(dump(cfg)) == cfg``."""
    return yaml.safe_dump(to_dict(cfg), sort_keys=False)


def loads(text: str, source: str = "YAML text") -> Config:
    """Reads YAML text written by ``dump`` (or any partial mapping) into a validated Config;
    ``source`` names it in error messages."""
    return _validate(_apply_mapping(Config(), _parse_yaml(text, source), source))


def variant_of(cfg: Config) -> str:
    """The docs/paper.md §1 variant name of a config's (algo, encoding) pair, e.g. ``"me2hk_s"``."""
    for name, pair in variants().items():
        if pair == (cfg.algo, cfg.encoding):
            return name
    raise ConfigError(f"algo: {cfg.algo!r} is not a registered algorithm")


def describe(cls: type = Config, prefix: str = "") -> str:
    """One line per config key: ``key = default  # doc``."""
    lines = []
    default = cls()
    for f in dataclasses.fields(cls):
        value = getattr(default, f.name)
        if dataclasses.is_dataclass(value):
            lines.append(describe(type(value), f"{prefix}{f.name}."))
        else:
            lines.append(f"{prefix}{f.name} = {_to_plain(value)!r}  # {f.metadata.get('doc', '')}")
    return "\n".join(lines)


META_KEYS = """\
# Keys that are not settings (command line and YAML files):
# variant = NAME    sets algo and encoding together: {variants}
# preset = NAME     applies sqevo/presets/NAME.yaml first: {presets} (several compose, in order)
# config = PATH     applies a YAML file of keys (e.g. a run's config.yaml) after the presets
# resume = RUN_DIR  continues the run in RUN_DIR from its newest checkpoint (sqevo.study:
#                   resume = STUDY_DIR continues every run of the study)
#
# Settings, with their defaults:"""


def variant_list(sep: str = ", ") -> str:
    """The variants with their algorithm and encoding, for help texts."""
    return ", ".join(f"{v} ({a}{sep}{e})" for v, (a, e) in variants().items())


def describe_all() -> str:
    """What ``python -m sqevo.config`` prints: the keys that are not settings, then every
    setting with its default and documentation."""
    return (
        META_KEYS.format(variants=variant_list(" + "), presets=", ".join(presets()))
        + "\n"
        + describe()
    )
