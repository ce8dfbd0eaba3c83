"""The two-pass Newton solve (sim.solver_first_pass): who gets which iterations (CPU, short)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from mujoco import mjx
from mujoco.mjx._src import forward as fwd

from sqevo import config
from sqevo.sim import bucket as bucket_mod
from sqevo.sim import rollout as rollout_mod
from sqevo.sim import solver
from tests.helpers import random_genomes
from tests.sim.conftest import SIM_CFG

CFG = config.replace(SIM_CFG, {"sim.solver_iterations": 15, "sim.ls_iterations": 4})
N = 16
ITERATIONS = CFG.sim.solver_iterations  # the plain solve's Newton iterations


@pytest.fixture(scope="module")
def batch(decode_batch):
    """16 random 8-component robots on the flat arena, 5 mm lower than their start (skids and
    tips pressed into the floor), with random velocities and actuator targets, through the
    forward pass up to the constraint solve (MJX's own stages: positions and contacts,
    velocities, actuation, smooth accelerations): a solver input with live contacts. (Stepping
    them there first compiled a 40-s program; MJX's whole forward, solve and sensors
    included, compiled in 12.7-13.8 s against 8.8-9.3 s for these stages, alone on two
    cores.)"""
    # 128 random designs hold ~100 of 8 components; the session's shared decode (one compile)
    pool = decode_batch(random_genomes(jax.random.key(0), 128))
    specs = bucket_mod.specs_of(pool, CFG)
    idx = np.flatnonzero(bucket_mod.bucket_sizes(pool.comp_type) == 8)[:N]
    assert len(idx) == N
    b = bucket_mod.build_bucket([specs[i] for i in idx], "flat", CFG)

    def pressed(m, scale, key):
        k_ctrl, k_vel = jax.random.split(key)
        d = mjx.make_data(m)
        d = d.replace(
            qpos=d.qpos.at[2].add(-5e-3),
            qvel=jax.random.normal(k_vel, (m.nv,)) * 0.3,
            ctrl=jax.random.uniform(k_ctrl, (m.nu,), minval=-1, maxval=1) * scale,
        )
        for stage in (fwd.fwd_position, fwd.fwd_velocity, fwd.fwd_actuation, fwd.fwd_acceleration):
            d = stage(m, d)
        return d

    keys = jax.random.split(jax.random.key(1), N)
    d = jax.jit(jax.vmap(pressed, in_axes=(b.in_axes, 0, 0)))(b.model, b.out_scale, keys)
    assert int((np.asarray(d._impl.contact.dist) < 0).sum()) > 2 * N  # live contacts
    return b, d


@pytest.fixture(scope="module")
def solves(batch):
    """Every batched solve the tests below compare, from one compiled program (one program per
    solve compiled ~15 s more on two cores): ``mjx.solve`` at the config's ``ITERATIONS`` and
    at 1 Newton iteration, the two-pass solve (one iteration, then the 25% tail), the same with
    counted loops, the plain solve with a counted loop, and each robot's residual after the
    one-iteration solve."""
    b, d = batch
    fields = ("qacc", "qfrc_constraint")

    def plain(n, inner=mjx.solve):  # the iteration count is static metadata of model and axes
        axes = solver.with_iterations(b.in_axes, n)
        return lambda m, dd: jax.vmap(inner, in_axes=(axes, 0))(solver.with_iterations(m, n), dd)

    def two_pass(fixed):
        return jax.vmap(lambda m, dd: solver.solve(m, dd, 1, 0.25, fixed), in_axes=(b.in_axes, 0))

    @jax.jit
    def every(m, dd):
        out = {
            "full": plain(ITERATIONS)(m, dd),
            "first": plain(1)(m, dd),
            "two": two_pass(False)(m, dd),
            "counted": two_pass(True)(m, dd),
            "fixed": plain(ITERATIONS, solver.solve_fixed)(m, dd),
        }
        residual = jax.vmap(solver.newton_gradient, in_axes=(b.in_axes, 0))(m, out["first"])
        kept = {k: {f: getattr(v, f) for f in fields} for k, v in out.items()}
        for k in ("full", "fixed"):
            kept[k]["efc_force"] = out[k]._impl.efc_force
        return kept, residual

    kept, residual = every(b.model, d)
    return jax.tree.map(np.asarray, kept), np.asarray(residual)


def test_the_tail_gets_the_full_solve_and_the_rest_keeps_the_first_pass(solves):
    s, residual = solves
    full, first, two = s["full"], s["first"], s["two"]
    # the served rows are the 4 (25% of 16) furthest from converged after one iteration
    served = np.sort(np.argsort(-residual, kind="stable")[:4])
    rest = np.setdiff1d(np.arange(N), served)
    np.testing.assert_array_equal(two["qacc"][rest], first["qacc"][rest])
    np.testing.assert_array_equal(two["qfrc_constraint"][rest], first["qfrc_constraint"][rest])
    # served robots continue from their first-pass answer to the plain solve's (Newton
    # restarted there converges to the same optimum: 9e-8 of the scale seen on one CPU)
    scale = np.abs(full["qacc"][served]).max()
    np.testing.assert_allclose(two["qacc"][served], full["qacc"][served], atol=1e-5 * scale)
    # and one iteration was not enough for them: the test can tell served from not
    gap = np.abs(first["qacc"][served] - full["qacc"][served]).max()
    assert gap > 1e-2 * scale, gap
    # both passes as counted loops (sim.solver_fixed_iterations) change no value
    np.testing.assert_array_equal(s["counted"]["qacc"], two["qacc"])


def test_one_robot_steps_exactly_as_mjx_step(batch):
    # unbatched there is no batch to wait for: the step is mjx.step's own sequence with the
    # plain solve, bit for bit (which also catches an MJX release that changes its step; the
    # batched rule is the test above)
    b, d = batch
    one = lambda x, a: x if a is None else x[0]  # noqa: E731
    m0 = jax.tree.map(one, b.model, b.in_axes, is_leaf=lambda x: x is None)
    d0 = jax.tree.map(lambda x: x[0], d)
    # one program for both (XLA merges what they share: ~15 s of compiling less on two cores
    # than a program each); a step that differs from mjx.step's sequence differs in its values
    both = jax.jit(lambda m, dd: (solver.step(m, dd, 3, 0.25), mjx.step(m, dd)))
    a, r = both(m0, d0)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(r), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_the_rollout_solves_as_configured(batch, monkeypatch):
    # traced only (no compile): the solve settings reach the physics step inside the rollout
    b, _ = batch
    seen = []
    original = solver.solve

    def spy(m, d, first_pass, tail, fixed=False):
        seen.append((first_pass, tail, fixed))
        return original(m, d, first_pass, tail, fixed)

    monkeypatch.setattr(solver, "solve", spy)
    keys = jax.random.split(jax.random.key(2), N)
    cmd = jnp.zeros((N, 2 * CFG.grid.max_components))
    # two traces (≈ 5 s each on two cores), each setting changed in one of them alone
    cases = ((0, True, [(0, 0.125, True)]), (4, False, [(4, 0.125, False)]))
    for first, fixed, expect in cases:
        cfg = config.replace(
            CFG,
            {
                "sim.duration": 0.1,
                "sim.solver_first_pass": first,
                "sim.solver_tail": 0.125,
                "sim.solver_fixed_iterations": fixed,
            },
        )
        seen.clear()
        run, args = rollout_mod.rollout_program(b, keys, cmd, "flat", cfg)
        run.trace(*args)
        assert sorted(set(seen)) == expect


def _primitives(jaxpr, found=None):
    """Every primitive name in a closed jaxpr, sub-jaxprs (loop bodies, branches) included."""
    found = set() if found is None else found
    for eqn in jaxpr.eqns:
        found.add(eqn.primitive.name)
        for sub in jax.extend.core.jaxprs_in_params(eqn.params):
            _primitives(sub, found)
    return found


def test_the_counted_solve_equals_mjx_vmapped_loop_and_has_no_dynamic_loop(batch, solves):
    # under vmap MJX's while_loop runs until the slowest robot stops and freezes the others;
    # the counted loop does the same arithmetic, so the values agree bit for bit
    b, d = batch
    s, _ = solves
    for name in ("qacc", "qfrc_constraint", "efc_force"):
        np.testing.assert_array_equal(s["fixed"][name], s["full"][name], err_msg=name)
    # the robots did not all converge at once, or the freezing would be untested
    assert np.abs(s["first"]["qacc"] - s["full"]["qacc"]).max() > 1e-3
    # MJX's Newton loop is a while_loop; the counted one is a scan with a static length
    assert "while" in _primitives(
        jax.make_jaxpr(jax.vmap(mjx.solve, in_axes=(b.in_axes, 0)))(b.model, d).jaxpr
    )
    fixed_solve = jax.vmap(solver.solve_fixed, in_axes=(b.in_axes, 0))
    assert "while" not in _primitives(jax.make_jaxpr(fixed_solve)(b.model, d).jaxpr)
