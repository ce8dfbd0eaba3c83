"""Superquadric chassis genome (docs/paper.md §3, "SQ").

Four superquadrics, one per quarter of the xy-plane, each with 8 parameters in the order
:data:`PARAMS` = (A, B, C, R, S, T, u, v), stored as ``params`` float32 [4, 8]; quarters are
ordered Q1 (x >= 0, y >= 0), Q2 (x >= 0, y < 0), Q3 (x < 0, y >= 0), Q4 (x < 0, y < 0).

Two flags, drawn at initialisation and never mutated, tie quarters:
``sym_x`` => Q1 = Q2 and Q3 = Q4 (mirror symmetry about the plane y = 0);
``sym_y`` => Q1 = Q3 and Q2 = Q4 (mirror symmetry about x = 0).
Tied quarters always hold identical values: every operator ends with :func:`tie_quarters`,
which copies each quarter's source quarter onto it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Self

import flax.struct
import jax
import jax.numpy as jnp

from sqevo.config import SQConfig
from sqevo.types import Array, RNGKey

__all__ = ["PARAMS", "SQGenome", "random_sq", "mutate_sq", "tie_quarters", "param_bounds"]

PARAMS = ("A", "B", "C", "R", "S", "T", "u", "v")


@flax.struct.dataclass
class SQGenome:
    """Superquadric chassis genome; a batch adds a leading axis to every field."""

    params: Array  # float32 [4, 8]: quarter x (A, B, C, R, S, T, u, v)
    sym_x: Array  # bool []: Q1 = Q2 and Q3 = Q4
    sym_y: Array  # bool []: Q1 = Q3 and Q2 = Q4

    if TYPE_CHECKING:  # flax.struct.dataclass adds replace(), which mypy does not see

        def replace(self, **updates: Any) -> Self: ...


def source_quarters(sym_x: Array, sym_y: Array) -> Array:
    """int32 [4]: the quarter whose values each quarter copies under the symmetry flags."""
    q2 = jnp.where(sym_x, 0, 1)
    q3 = jnp.where(sym_y, 0, 2)
    q4 = jnp.where(sym_x, jnp.where(sym_y, 0, 2), jnp.where(sym_y, 1, 3))
    return jnp.stack([jnp.zeros_like(q2), q2, q3, q4]).astype(jnp.int32)


def tie_quarters(g: SQGenome) -> SQGenome:
    """Makes tied quarters identical (copies from the lowest-numbered quarter of each tie)."""
    return g.replace(params=g.params[source_quarters(g.sym_x, g.sym_y)])


def param_bounds(cfg: SQConfig) -> tuple[Array, Array]:
    """float32 [8] lower and upper bounds of (A, B, C, R, S, T, u, v)."""
    lo = jnp.array([cfg.size_min] * 3 + [cfg.rst_min] * 3 + [cfg.uv_min] * 2, jnp.float32)
    hi = jnp.array([cfg.size_max] * 3 + [cfg.rst_max] * 3 + [cfg.uv_max] * 2, jnp.float32)
    return lo, hi


def random_sq(key: RNGKey, cfg: SQConfig) -> SQGenome:
    """A random SQ chassis from the 9 shape families (docs/paper.md §3, decided).

    Each quarter draws u and v independently from ``cfg.init_uv`` (box-like, ellipsoid-like,
    diamond-like: 3 x 3 families) plus small noise, A and B uniformly in
    [init_size_min, init_size_max], C in [init_height_min, init_height_max], and
    R = S = T = 1 + N(0, init_rst_noise). The flags are fair coin flips.
    """
    key_fam, key_uv, key_ab, key_c, key_rst, key_sym = jax.random.split(key, 6)
    families = jnp.asarray(cfg.init_uv, jnp.float32)
    uv = families[jax.random.randint(key_fam, (4, 2), 0, 3)]
    uv = uv + cfg.init_uv_noise * jax.random.normal(key_uv, (4, 2))
    ab = jax.random.uniform(key_ab, (4, 2), minval=cfg.init_size_min, maxval=cfg.init_size_max)
    c = jax.random.uniform(key_c, (4, 1), minval=cfg.init_height_min, maxval=cfg.init_height_max)
    rst = 1.0 + cfg.init_rst_noise * jax.random.normal(key_rst, (4, 3))
    lo, hi = param_bounds(cfg)
    params = jnp.clip(jnp.concatenate([ab, c, rst, uv], axis=1), lo, hi)
    sym = jax.random.bernoulli(key_sym, 0.5, (2,))
    return tie_quarters(SQGenome(params=params, sym_x=sym[0], sym_y=sym[1]))


def mutate_sq(key: RNGKey, g: SQGenome, cfg: SQConfig) -> SQGenome:
    """Gaussian mutation of the 32 parameters (each with probability ``mutation_rate``).

    Noise std is ``sigma_size`` for A, B, C, ``sigma_rst`` for R, S, T, ``sigma_uv`` for u, v;
    values are clipped to the bounds; the flags are unchanged; tied quarters stay tied (they take
    their source quarter's mutated values).
    """
    key_mask, key_noise = jax.random.split(key)
    sigma = jnp.array([cfg.sigma_size] * 3 + [cfg.sigma_rst] * 3 + [cfg.sigma_uv] * 2, jnp.float32)
    hit = jax.random.uniform(key_mask, g.params.shape) < cfg.mutation_rate
    noise = sigma * jax.random.normal(key_noise, g.params.shape)
    lo, hi = param_bounds(cfg)
    params = jnp.clip(g.params + jnp.where(hit, noise, 0.0), lo, hi)
    return tie_quarters(g.replace(params=params))
