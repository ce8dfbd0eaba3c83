"""Genomes as padded, fixed-shape pytrees (docs/paper.md §3).

``random(key, n, encoding)`` makes a batch; ``mutate(key, genome)`` takes and returns one genome
(vmap it for a batch).
"""

from sqevo.genome.cppn import CPPNGenome, constant_cppn, mutate_cppn, query, random_cppn
from sqevo.genome.robot import (
    ENCODINGS,
    DesignSpace,
    RobotGenome,
    encoding_of,
    example,
    mutate,
    random,
    random_one,
)
from sqevo.genome.superquadric import PARAMS, SQGenome, mutate_sq, random_sq, tie_quarters

__all__ = [
    "CPPNGenome",
    "DesignSpace",
    "ENCODINGS",
    "PARAMS",
    "RobotGenome",
    "SQGenome",
    "constant_cppn",
    "encoding_of",
    "example",
    "mutate",
    "mutate_cppn",
    "mutate_sq",
    "query",
    "random",
    "random_cppn",
    "random_one",
    "random_sq",
    "tie_quarters",
]
