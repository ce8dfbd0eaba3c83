"""A Cholesky factorisation for the CPU that does not call LAPACK, installed for MJX's solver.

MJX's Newton solve factors each robot's constraint Hessian with ``jax.scipy.linalg.cho_factor``,
which on a CPU lowers to jaxlib's LAPACK kernel (``potrf``). In jaxlib 0.10 that kernel splits
a batch into chunks, queues them on XLA's intra-op thread pool and blocks its own pool thread
until they finish. When as many factorisations are in flight as the pool has threads (two on a
two-core machine, which XLA reaches by running independent parts of one program at once),
every pool thread waits for chunks that no thread is free to run, and the program never
returns: the process sits idle inside ``block_until_ready`` with every thread in a futex wait
(seen with 2,048 robots on the cracks arena in 2 s of closed loop, at 100 / 50 and at 15 / 4,
2026-12-20; a debugger shows both pool threads in ``ParallelBatchMap`` under
``lapack_spotrf_ffi``). Limiting OpenBLAS to one thread does not help: the pool is XLA's.

This module registers, for the CPU only, a lowering of JAX's ``cholesky`` primitive written in
JAX operations: a loop over the ``n`` columns, each a batched matrix-vector product. It is the
same algorithm LAPACK's unblocked ``potf2`` runs, so the factor agrees with LAPACK's to float32
rounding; on GPUs and TPUs nothing changes. Its cost on a CPU is measured in
docs/performance.md §6. A matrix that is not positive definite yields NaN from its first
failing column on (LAPACK's rule makes the whole factor NaN; MJX's Hessians are positive
definite, so the two never differ there).

Installed when :mod:`sqevo.sim` is imported, for the whole process: it changes how every later
CPU compilation lowers ``cholesky``, sqevo's or not (programs already compiled keep theirs).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.interpreters import mlir

__all__ = ["cholesky_lower", "install"]


def cholesky_lower(a: jax.Array) -> jax.Array:
    """The lower Cholesky factor of each symmetric (or Hermitian) positive definite matrix in
    ``a`` (..., n, n), column by column; only the lower triangle of ``a`` is read (the strictly
    upper part of the result is zero, as ``lax.linalg.cholesky`` returns it)."""
    n = a.shape[-1]
    rows = jnp.arange(n)

    def column(j: jax.Array, factor: jax.Array) -> jax.Array:
        # factor's columns j.. are still zero, so the full products sum over k < j only
        row_j = jax.lax.dynamic_index_in_dim(factor, j, axis=-2, keepdims=False)
        a_j = jax.lax.dynamic_index_in_dim(a, j, axis=-1, keepdims=False)
        v = a_j - jnp.einsum("...ik,...k->...i", factor, jnp.conj(row_j))  # Hermitian too
        d = jnp.sqrt(jnp.real(jax.lax.dynamic_index_in_dim(v, j, axis=-1, keepdims=False)))
        d = d.astype(a.dtype)[..., None]
        col = jnp.where(rows > j, v / d, jnp.where(rows == j, d, 0.0))
        return jax.lax.dynamic_update_index_in_dim(factor, col[..., :, None], j, axis=-1)

    return jax.lax.fori_loop(0, n, column, jnp.zeros_like(a))


_lowering = mlir.lower_fun(cholesky_lower, multiple_results=False)


def install() -> None:
    """Makes ``cholesky`` lower to :func:`cholesky_lower` on the CPU (registering the same rule
    again replaces it with itself, so calling this twice is harmless)."""
    mlir.register_lowering(jax.lax.linalg.cholesky_p, _lowering, platform="cpu")
