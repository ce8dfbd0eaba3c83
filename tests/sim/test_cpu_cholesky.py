"""The CPU Cholesky that stands in for jaxlib's LAPACK kernel in MJX's solver (sim.cpu_cholesky)."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sqevo.sim  # noqa: F401 - installs the lowering
from sqevo.sim.cpu_cholesky import cholesky_lower


def spd(rng: np.random.Generator, batch: int, n: int) -> np.ndarray:
    x = rng.standard_normal((batch, n, n))
    return x @ x.transpose(0, 2, 1) + n * np.eye(n)


@pytest.mark.parametrize("n", [1, 2, 7, 22])
def test_the_factor_is_numpys_to_float32_rounding(n):
    a = spd(np.random.default_rng(n), 16, n)
    want = np.linalg.cholesky(a)  # float64, LAPACK through NumPy
    got = np.asarray(jax.jit(cholesky_lower)(jnp.asarray(a, jnp.float32)))
    scale = np.abs(want).max(axis=(1, 2), keepdims=True)
    assert np.abs(got - want).max() / scale.min() < 1e-5
    assert np.all(np.triu(got, 1) == 0.0)


def test_a_hermitian_matrix_gets_its_complex_factor():
    rng = np.random.default_rng(3)
    x = rng.standard_normal((4, 6, 6)) + 1j * rng.standard_normal((4, 6, 6))
    a = x @ np.conj(x.transpose(0, 2, 1)) + 6 * np.eye(6)
    got = np.asarray(cholesky_lower(jnp.asarray(a, jnp.complex64)))
    np.testing.assert_allclose(got, np.linalg.cholesky(a), atol=2e-5 * np.abs(a).max())


def test_only_the_lower_triangle_is_read_and_a_matrix_that_is_not_positive_definite_is_nan():
    a = spd(np.random.default_rng(0), 2, 5)
    junk = a + np.triu(np.full((5, 5), 1e3), 1)  # the upper triangle ignored
    np.testing.assert_array_equal(
        np.asarray(cholesky_lower(jnp.asarray(junk, jnp.float32))),
        np.asarray(cholesky_lower(jnp.asarray(a, jnp.float32))),
    )
    assert np.isnan(np.asarray(cholesky_lower(-jnp.eye(3)))).any()


def test_jaxs_cholesky_on_the_cpu_lowers_to_it_and_calls_no_lapack():
    # what MJX's Newton step calls: cho_factor then cho_solve, vmapped over robots
    def solve(a, b):
        return jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(a), b)

    a = jnp.asarray(spd(np.random.default_rng(1), 64, 9), jnp.float32)
    b = jnp.ones((64, 9), jnp.float32)
    program = jax.jit(jax.vmap(solve))
    assert "potrf" not in program.lower(a, b).compile().as_text()
    np.testing.assert_allclose(
        np.asarray(program(a, b)),
        np.linalg.solve(np.asarray(a, np.float64), np.ones((64, 9, 1)))[..., 0],
        rtol=1e-4,
        atol=1e-6,
    )


def test_many_factorisations_in_flight_on_two_threads_finish():
    # jaxlib 0.10's LAPACK kernel deadlocked when as many batched factorisations ran at once as
    # XLA's pool has threads: with LAPACK this program hung in 5 of 6 runs on two cores
    # (2026-12-20); here in a fresh process, so that a hang is a timeout, not a stuck suite
    code = textwrap.dedent(
        """
        import jax, jax.numpy as jnp, numpy as np
        import sqevo.sim
        x = np.random.default_rng(0).standard_normal((4, 2048, 16, 16)).astype(np.float32)
        a = jnp.asarray(x @ x.transpose(0, 1, 3, 2) + 16 * np.eye(16, dtype=np.float32))
        f = jax.jit(lambda a: [jax.scipy.linalg.cho_factor(a[i])[0].sum() for i in range(4)])
        for _ in range(50):
            jax.block_until_ready(f(a))
        print("done")
        """
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=90)
    assert proc.returncode == 0 and "done" in proc.stdout, proc.stderr[-2000:]
