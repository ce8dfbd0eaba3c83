"""Homeokinetic controller: NumPy float64 transcription of paper §4, padding, behaviour, safety."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sqevo import config
from sqevo.control import homeokinesis as hk
from tests.helpers import index, trees_close

DEFAULT = config.ControlConfig()


class NumpyHomeokinesis:
    """docs/paper.md §4 written out step by step in float64 with np.linalg.pinv (the oracle)."""

    def __init__(self, n: int, m: int, cfg: config.ControlConfig):
        self.cfg = cfg
        self.C = cfg.c0 * np.eye(m, n)
        self.A = np.eye(n, m)
        self.S = 0.05 * np.eye(n)
        self.b = np.zeros(n)
        self.h = np.zeros(m)
        self.x = np.zeros(n)
        self.y = np.zeros(m)
        self.t = 0

    def step(self, x_new: np.ndarray) -> np.ndarray:
        c = self.cfg
        x_new = np.clip(x_new, -c.input_bound, c.input_bound)
        if self.t > 0:
            x, y = self.x, self.y
            xi = x_new - (self.A @ y + self.S @ x + self.b)
            z = self.C @ x + self.h
            g = np.tanh(z)
            gp = 1 - g**2
            L = self.A @ np.diag(gp) @ self.C + self.S
            eta = np.linalg.pinv(self.A) @ xi
            y_hat = g + c.causeaware * eta
            Lp = np.linalg.pinv(L)
            v = Lp @ xi
            chi = Lp.T @ v
            mu = np.diag(gp) @ self.A.T @ chi
            eps = 2 * c.sense * (mu * (self.C @ v))
            A0, C0 = np.eye(*self.A.shape), c.c0 * np.eye(*self.C.shape)
            A_old, C_old = self.A, self.C
            self.A = self.A + np.clip(c.eps_a * np.outer(xi, y_hat), -c.clip_model, c.clip_model)
            self.A = self.A - c.damping * (A_old - A0)
            self.b = self.b + np.clip(c.eps_a * xi, -c.clip_model, c.clip_model)
            if c.extended_model:
                self.S = self.S + np.clip(c.eps_a * np.outer(xi, x), -c.clip_model, c.clip_model)
            dC = np.outer(mu, v + c.harmony * x) - np.outer(eps * g, x)
            self.C = self.C + np.clip(c.eps_c * dC, -c.clip_controller, c.clip_controller)
            self.C = self.C - c.damping * (C_old - C0)
            dh = c.harmony * mu - eps * g
            self.h = self.h + np.clip(c.eps_c * dh, -c.clip_bias, c.clip_bias)
        self.y = np.tanh(self.C @ x_new + self.h)
        self.x = x_new
        self.t += 1
        return self.y


@functools.cache
def _rollout(n: int, m: int, cfg: config.ControlConfig):
    """jit: (in_mask, out_mask, xs [T, n]) -> (final state, ys [T, m]); compiled once per shape."""

    def run(in_mask, out_mask, xs):
        state = hk.init(n, m, in_mask, out_mask, cfg)
        return jax.lax.scan(lambda s, x: hk.step(s, x), state, xs)

    return jax.jit(run)


def _rel(a, b) -> float:
    return float(np.linalg.norm(np.asarray(a) - b) / max(np.linalg.norm(b), 1e-12))


@pytest.mark.parametrize("n, m", [(2, 2), (4, 3), (3, 5), (8, 6)])
def test_matches_float64_numpy_transcription(n, m):
    cfg = config.ControlConfig(damping=1e-3, harmony=0.05, causeaware=0.05)  # every term active
    rng = np.random.default_rng(n * 10 + m)
    # a smooth random input sequence (a random walk kept in [-1, 1]) in the regime a robot gives
    xs = np.clip(np.cumsum(rng.normal(0, 0.1, (200, n)), axis=0), -1, 1)
    ref = NumpyHomeokinesis(n, m, cfg)
    ys_ref = np.array([ref.step(x) for x in xs])
    state, ys = _rollout(n, m, cfg)(
        jnp.ones(n, bool), jnp.ones(m, bool), jnp.asarray(xs, jnp.float32)
    )
    assert _rel(ys, ys_ref) < 1e-4
    for name in ("C", "h", "A", "S", "b"):
        assert _rel(getattr(state, name), getattr(ref, name)) < 1e-4, name


def test_padding_is_invisible():
    n, m, n_pad, m_pad = 3, 2, 16, 12
    rng = np.random.default_rng(0)
    xs = np.clip(np.cumsum(rng.normal(0, 0.1, (500, n)), axis=0), -1, 1)
    small_state, small_ys = _rollout(n, m, DEFAULT)(
        jnp.ones(n, bool), jnp.ones(m, bool), jnp.asarray(xs, jnp.float32)
    )
    # the real channels scattered among padded ones, which carry garbage inputs
    in_idx, out_idx = np.array([1, 6, 13]), np.array([4, 9])
    in_mask = np.zeros(n_pad, bool)
    in_mask[in_idx] = True
    out_mask = np.zeros(m_pad, bool)
    out_mask[out_idx] = True
    xs_pad = rng.normal(0, 5.0, (500, n_pad))
    xs_pad[:, in_idx] = xs
    big_state, big_ys = _rollout(n_pad, m_pad, DEFAULT)(
        jnp.asarray(in_mask), jnp.asarray(out_mask), jnp.asarray(xs_pad, jnp.float32)
    )
    big_ys = np.asarray(big_ys)
    np.testing.assert_allclose(big_ys[:, out_idx], small_ys, atol=1e-5)
    assert np.all(big_ys[:, ~out_mask] == 0)
    np.testing.assert_allclose(
        np.asarray(big_state.C)[np.ix_(out_idx, in_idx)], small_state.C, atol=1e-5
    )
    np.testing.assert_allclose(
        np.asarray(big_state.A)[np.ix_(in_idx, out_idx)], small_state.A, atol=1e-5
    )
    np.testing.assert_allclose(
        np.asarray(big_state.S)[np.ix_(in_idx, in_idx)], small_state.S, atol=1e-5
    )
    np.testing.assert_allclose(np.asarray(big_state.h)[out_idx], small_state.h, atol=1e-5)
    np.testing.assert_allclose(np.asarray(big_state.b)[in_idx], small_state.b, atol=1e-5)
    # and nothing outside the active block moved
    outside_c = np.ones((m_pad, n_pad), bool)
    outside_c[np.ix_(out_idx, in_idx)] = False
    assert np.all(np.asarray(big_state.C)[outside_c] == 0)
    assert np.all(np.asarray(big_state.h)[~out_mask] == 0)


def _lagged_wheels(eps_c: tuple[float, ...], seeds: int, steps: int):
    """Two 'wheels' whose speed sensors follow the motor commands through a lag and a tanh.

    x' = 0.7 x + 0.25 tanh(y). With the initial C = I the loop gain at rest is 0.7 + 0.25 = 0.95
    < 1, so without learning the rest state is stable and the sensor noise only jitters it.
    The controller rate ``eps_c`` is data (one compiled program for every rate): ``seeds``
    robots for each rate, float [len(eps_c), seeds, steps, 2].
    """
    cfg = config.load(["control.noise=0.05"]).control

    def one(key, rate):
        state = hk.init(2, 2, cfg=cfg)
        state = state.replace(params=state.params.replace(eps_c=rate))

        def body(carry, k):
            state, x = carry
            state, y = hk.step(state, x, k)
            return (state, 0.7 * x + 0.25 * jnp.tanh(y)), y

        (_, _), ys = jax.lax.scan(body, (state, jnp.zeros(2)), jax.random.split(key, steps))
        return ys

    @jax.jit
    def run(rates):  # every rate on the same seeds
        keys = jax.random.split(jax.random.key(0), seeds)
        return jax.vmap(lambda rate: jax.vmap(one, in_axes=(0, None))(keys, rate))(rates)

    return run(np.asarray(eps_c, np.float32))


def test_controller_leaves_rest_in_a_closed_loop_and_a_frozen_one_does_not():
    steps = 4000  # 200 s at the default 20 Hz
    ys = np.abs(np.asarray(_lagged_wheels((0.1, 0.0), 8, steps)))[:, :, steps // 2 :]
    learning, frozen = ys.mean(axis=(2, 3))
    # Frozen: a stable linear filter of noise 0.05, so mean |y| stays at the noise level (~0.05).
    assert np.all(frozen < 0.1), frozen
    # Learning: homeokinesis drives the loop past criticality into sustained motion; 0.25 is five
    # times the frozen level and half of what a float64 transcription reaches (~0.5).
    assert np.all(learning > 0.25), learning


def _long_run(batch: int, steps: int):
    """``batch`` controllers, each on its own random 4-sensor / 3-motor plant, for ``steps`` steps.

    Plant: x' = 0.6 x + tanh(M y) with M = 0.5 I + 0.15 N(0, 1) per robot (well-conditioned, so
    a critical loop needs no extreme C), with the default sensor noise.
    """
    n, m = 4, 3

    def one(key):
        key_plant, key_run = jax.random.split(key)
        state = hk.init(n, m, cfg=DEFAULT)
        mix = 0.5 * jnp.eye(n, m) + 0.15 * jax.random.normal(key_plant, (n, m))

        def body(carry, k):
            state, x = carry
            state, y = hk.step(state, x, k)
            return (state, 0.6 * x + jnp.tanh(mix @ y)), jnp.abs(y).mean()

        (state, _), activity = jax.lax.scan(
            body, (state, jnp.zeros(n)), jax.random.split(key_run, steps)
        )
        return state, activity[-1000:].mean()

    return jax.jit(jax.vmap(one))(jax.random.split(jax.random.key(1), batch))


def _assert_finite_and_bounded(states, activity):
    bound = DEFAULT.param_bound
    for name in ("C", "h", "A", "S", "b"):
        value = np.asarray(getattr(states, name))
        assert np.all(np.isfinite(value)), name
        per_robot = np.abs(value).reshape(value.shape[0], -1).max(axis=1)
        # bounded by the dynamics, not by the safety rail: no element ever reached the rail ...
        assert per_robot.max() < 0.999 * bound, (name, per_robot.max())
        # ... and 99% of the controllers stay well inside it. Observed with this plant family
        # and seed: after 2k steps the largest |C| was 4.4; after 100k steps (83 simulated
        # minutes at 20 Hz) the 99th percentile of per-controller max |C| was 5.5 and the largest
        # 8.5, from controllers whose plant needs a strong feedback in a weak direction.
        assert np.percentile(per_robot, 99) < 0.7 * bound, (name, np.percentile(per_robot, 99))
    # and still alive: no controller froze (the loop gain at rest is 0.6 + 0.5 > 1)
    activity = np.asarray(activity)
    assert np.all(np.isfinite(activity)) and np.all(activity > 0.02)


@pytest.mark.slow
def test_4096_controllers_stay_finite_and_bounded_over_100k_steps():
    # 4.1e8 controller steps: 8–9 minutes on a 2-core CPU, so it is marked slow
    # (`python -m pytest -m slow`); the next test runs the same check at CI size.
    _assert_finite_and_bounded(*_long_run(4096, 100_000))


def test_1024_controllers_stay_finite_and_bounded_over_2k_steps():
    # CI size: a quarter of the slow test's controllers (4,096 took ≈ 16 s of two cores here)
    _assert_finite_and_bounded(*_long_run(1024, 2_000))


def test_singular_matrices_do_not_produce_nan():
    state = hk.init(3, 3)
    state = state.replace(A=jnp.zeros((3, 3)), S=jnp.zeros((3, 3)), C=jnp.zeros((3, 3)))
    state = state.replace(params=state.params.replace(causeaware=jnp.float32(0.5)))
    for x in (jnp.ones(3), jnp.array([1e30, -jnp.inf, jnp.nan]), jnp.zeros(3)):
        state, y = hk.step(state, x)
        assert bool(jnp.all(jnp.isfinite(y)))
        for leaf in jax.tree.leaves(state):
            assert bool(jnp.all(jnp.isfinite(leaf)))


def test_step_agrees_eagerly_jitted_batched_and_in_scan():
    xs = jax.random.uniform(jax.random.key(0), (5, 6), minval=-1, maxval=1)
    keys = jax.random.split(jax.random.key(1), 5)
    state = hk.init(6, 4)
    eager = state
    for x, k in zip(xs, keys, strict=True):
        eager, y_eager = hk.step(eager, x, k)
    scanned, ys = jax.jit(lambda s: jax.lax.scan(lambda s, xk: hk.step(s, *xk), s, (xs, keys)))(
        state
    )
    assert trees_close(eager, scanned, atol=1e-4)  # eager vs fused float32: rounding only
    np.testing.assert_allclose(ys[-1], y_eager, atol=1e-4)
    batched = jax.vmap(lambda s, x, k: hk.step(s, x, k))(
        jax.tree.map(lambda a: jnp.stack([a, a]), state), jnp.stack([xs[0], xs[1]]), keys[:2]
    )
    single = hk.step(state, xs[1], keys[1])
    assert trees_close(index(batched, 1), single, atol=1e-6)


def test_noise_key_changes_the_inputs_reproducibly():
    state = hk.init(3, 2)
    a = hk.step(state, jnp.zeros(3), jax.random.key(3))[0]
    b = hk.step(state, jnp.zeros(3), jax.random.key(3))[0]
    c = hk.step(state, jnp.zeros(3), jax.random.key(4))[0]
    np.testing.assert_array_equal(a.x_prev, b.x_prev)
    assert not np.array_equal(a.x_prev, c.x_prev)
    np.testing.assert_array_equal(hk.step(state, jnp.zeros(3))[0].x_prev, 0.0)


def test_masks_must_match_the_padded_sizes():
    with pytest.raises(ValueError, match="do not match"):
        hk.init(4, 2, in_mask=jnp.ones(3, bool))


def test_static_cause_aware_off_equals_the_traced_zero_weight():
    """cause_aware=False (static) computes what causeaware == 0 computes at run time, vmapped
    too; and with a non-zero weight the eta term does change the trajectory."""
    xs = jax.random.uniform(jax.random.key(5), (6, 2, 5), minval=-1, maxval=1)
    states = jax.tree.map(lambda a: jnp.stack([a, a]), hk.init(5, 4))

    def run(states, cause_aware):
        step = jax.jit(jax.vmap(lambda s, x: hk.step(s, x, cause_aware=cause_aware)))
        for x in xs:
            states, y = step(states, x)
        return states, y

    traced, y_traced = run(states, True)
    static, y_static = run(states, False)
    assert trees_close(traced, static, atol=1e-6)
    np.testing.assert_allclose(y_traced, y_static, atol=1e-6)
    weighted = states.replace(params=states.params.replace(causeaware=jnp.full(2, 0.5)))
    _, y_weighted = run(weighted, True)
    assert np.abs(np.asarray(y_weighted) - np.asarray(y_traced)).max() > 1e-3
