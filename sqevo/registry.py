"""Named plug-ins: the algorithms (``algo=``), arenas (``env=``) and simulation engines
(``sim.backend=``) a config may name.

A :class:`Registry` maps a config value to an entry. The built-in entries register themselves
in the module that defines them (named by ``builtins``, imported the first time the registry is
read), so the config, which every module imports, can check a name without importing the layers
above it. Code outside sqevo adds its own entries the same way::

    from sqevo.registry import ARENAS
    ARENAS.register(Arena("ramp", ...))   # then env=ramp is a valid config

An entry is any object with a ``name``.
"""

from __future__ import annotations

import importlib
import threading
from collections.abc import Iterator
from typing import Generic, Protocol, TypeVar

__all__ = ["ALGORITHMS", "ARENAS", "BACKENDS", "Named", "Registry", "UnknownEntry"]


class UnknownEntry(LookupError):
    """A name no entry of the registry has; the message lists the names that exist."""


class Named(Protocol):
    @property
    def name(self) -> str: ...


T = TypeVar("T", bound=Named)


class Registry(Generic[T]):
    """Entries by name, for the config key ``key``; built-ins come from module ``builtins``."""

    def __init__(self, key: str, what: str, builtins: str):
        self.key = key
        self.what = what
        self._builtins = builtins
        self._entries: dict[str, T] = {}
        self._loaded = False
        self._lock = threading.RLock()

    def _load(self) -> None:
        with self._lock:
            if not self._loaded:
                self._loaded = True  # first: the builtins' module may look entries up
                try:
                    importlib.import_module(self._builtins)
                except BaseException:
                    self._loaded = False  # a later lookup tries again (and says why)
                    raise

    def register(self, entry: T, replace: bool = False) -> T:
        """Adds ``entry`` under ``entry.name``; a name already taken is an error unless
        ``replace``. Returns the entry (usable as a decorator's result)."""
        name = entry.name
        if not isinstance(name, str) or not name.isidentifier():
            raise ValueError(f"{self.what} name must be an identifier, got {name!r}")
        with self._lock:
            if name in self._entries and not replace and self._entries[name] is not entry:
                raise ValueError(f"{self.what} {name!r} is already registered")
            self._entries[name] = entry
        return entry

    def unregister(self, name: str) -> None:
        """Removes an entry (tests that register a toy entry clean up with this)."""
        with self._lock:
            self._entries.pop(name, None)

    def names(self) -> tuple[str, ...]:
        """Registered names, built-ins first, in registration order."""
        self._load()
        return tuple(self._entries)

    def __contains__(self, name: object) -> bool:
        self._load()
        return name in self._entries

    def __iter__(self) -> Iterator[T]:
        self._load()
        return iter(list(self._entries.values()))

    def __getitem__(self, name: str) -> T:
        self._load()
        try:
            return self._entries[name]
        except KeyError:
            raise UnknownEntry(
                f"{self.key}: got {name!r}; allowed: {', '.join(self._entries)}"
            ) from None


ALGORITHMS: Registry = Registry("algo", "algorithm", "sqevo.evo.algorithms")
"""``algo=NAME``: :class:`sqevo.evo.algorithms.Algorithm` entries (MAP-Elites and AME built in)."""

ARENAS: Registry = Registry("env", "arena", "sqevo.sim.arena")
"""``env=NAME``: :class:`sqevo.sim.arena.Arena` entries (``flat`` and ``cracks`` built in)."""

BACKENDS: Registry = Registry("sim.backend", "backend", "sqevo.sim")
"""``sim.backend=NAME``: :class:`sqevo.sim.backends.Backend` entries (``mjx`` and ``mujoco``
built in, registered by their modules when :mod:`sqevo.sim` is imported)."""
