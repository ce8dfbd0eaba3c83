"""Robot genomes for both encodings (docs/paper.md §1, §3).

A :class:`RobotGenome` pairs a chassis genome with the component CPPN:

- ``sq_cppn``: ``chassis`` is an :class:`~sqevo.genome.superquadric.SQGenome`;
- ``dual_cppn``: ``chassis`` is a :class:`~sqevo.genome.cppn.CPPNGenome` (the chassis CPPN).

The encoding is the Python type of ``chassis``, known at trace time, so one ``mutate`` or
``decode`` serves both and nothing is traced twice for one encoding.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Literal, cast

import flax.struct
import jax

from sqevo.config import Config, CPPNConfig, GridConfig, SQConfig
from sqevo.genome.cppn import CPPNGenome, mutate_cppn, random_cppn
from sqevo.genome.superquadric import SQGenome, mutate_sq, random_sq
from sqevo.types import RNGKey

__all__ = [
    "DesignSpace",
    "ENCODINGS",
    "RobotGenome",
    "encoding_of",
    "example",
    "mutate",
    "random",
    "random_one",
]

Encoding = Literal["sq_cppn", "dual_cppn"]
ENCODINGS: tuple[Encoding, ...] = ("sq_cppn", "dual_cppn")


@dataclasses.dataclass(frozen=True)
class DesignSpace:
    """What shapes a run's genomes and morphologies: the encoding and the config sections the
    genome and encoder code read (``grid``, ``sq``, ``cppn``).

    The compiled genome, breeding and decoding programs are keyed on it rather than on the
    whole run config, so runs that differ in seed, budget, arena, physics or loop settings
    share them. Anything that takes a ``Config`` for those sections takes a DesignSpace too.
    """

    encoding: Encoding
    grid: GridConfig
    sq: SQConfig
    cppn: CPPNConfig

    @classmethod
    def of(cls, cfg: Config | DesignSpace) -> DesignSpace:
        if isinstance(cfg, DesignSpace):
            return cfg
        return cls(cfg.encoding, cfg.grid, cfg.sq, cfg.cppn)


@flax.struct.dataclass
class RobotGenome:
    """Chassis genome plus component CPPN; a batch adds a leading axis to every leaf."""

    chassis: SQGenome | CPPNGenome
    components: CPPNGenome


def encoding_of(g: RobotGenome) -> Encoding:
    """``"sq_cppn"`` or ``"dual_cppn"``, from the type of the chassis genome."""
    if isinstance(g.chassis, SQGenome):
        return "sq_cppn"
    if isinstance(g.chassis, CPPNGenome):
        return "dual_cppn"
    raise TypeError(f"unknown chassis genome type {type(g.chassis).__name__}")


def random_one(
    key: RNGKey, encoding: Encoding = "sq_cppn", cfg: Config | DesignSpace | None = None
) -> RobotGenome:
    """One random initial robot genome (no batch axis)."""
    cfg = cfg or Config()
    if encoding not in ENCODINGS:
        raise ValueError(f"encoding: got {encoding!r}; allowed: {', '.join(ENCODINGS)}")
    key_chassis, key_comp = jax.random.split(key)
    chassis: SQGenome | CPPNGenome
    if encoding == "sq_cppn":
        chassis = random_sq(key_chassis, cfg.sq)
    else:
        chassis = random_cppn(key_chassis, cfg.cppn)
    return RobotGenome(chassis=chassis, components=random_cppn(key_comp, cfg.cppn))


@functools.cache
def example(space: DesignSpace) -> RobotGenome:
    """The shapes and dtypes of one genome of ``space`` (``jax.ShapeDtypeStruct`` leaves, no
    batch axis): what containers, checkpoints and logs lay their arrays out by. Traced, never
    run (drawing one eagerly, op by op, took ~10 s on two CPU cores)."""
    return jax.eval_shape(lambda: random_one(jax.random.key(0), space.encoding, space))


def random(
    key: RNGKey, n: int, encoding: Encoding = "sq_cppn", cfg: Config | DesignSpace | None = None
) -> RobotGenome:
    """A batch of ``n`` random initial robot genomes (leading axis ``n``).

    Args:
      key: PRNG key.
      n: batch size.
      encoding: ``"sq_cppn"`` or ``"dual_cppn"``.
      cfg: run config (capacities, init ranges); the package defaults when omitted.
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    cfg = cfg or Config()
    if encoding not in ENCODINGS:
        raise ValueError(f"encoding: got {encoding!r}; allowed: {', '.join(ENCODINGS)}")
    keys = jax.random.split(key, n)
    return jax.vmap(lambda k: random_one(k, encoding, cfg))(keys)


def mutate(key: RNGKey, g: RobotGenome, cfg: Config | DesignSpace | None = None) -> RobotGenome:
    """Mutates one robot genome: the chassis (SQ Gaussian or DET) and the component CPPN (DET)."""
    cfg = cfg or Config()
    key_chassis, key_comp = jax.random.split(key)
    chassis: SQGenome | CPPNGenome
    if encoding_of(g) == "sq_cppn":
        chassis = mutate_sq(key_chassis, cast(SQGenome, g.chassis), cfg.sq)
    else:
        chassis = mutate_cppn(key_chassis, cast(CPPNGenome, g.chassis), cfg.cppn)
    return RobotGenome(chassis=chassis, components=mutate_cppn(key_comp, g.components, cfg.cppn))
