"""One MJX physics step whose Newton solve a batch pays for by its robots' needs, not its worst's.

MJX's constraint solver is a ``while_loop`` that stops when a robot converges or reaches
``opt.iterations``. Under ``vmap`` the loop runs until the *slowest* robot of the batch stops,
and every iteration costs the whole batch. On our robots most steps converge in 1–3 Newton
iterations (the C engine, step by step: mean 1.6 flat, 1.8 cracks; ≤ 5 in 96–97% of steps;
docs/performance.md §6), but among thousands of robots some always need the cap, so a batch pays
the cap every step (a 100x looser tolerance bought 1–2% on an H200).

With ``sim.solver_first_pass = N`` (> 0) the batched step solves in two passes: every robot
gets N iterations; then the ``sim.solver_tail`` share of the batch whose Newton gradient is
still largest is gathered, and continues from where it stopped for the remaining
``solver_iterations - N`` iterations, and is scattered back. A robot converged within N
iterations gets exactly the plain solve's result; a selected robot gets up to the cap as before
(restarted from its pass-1 acceleration, which Newton's warm start then keeps); a robot that
needs more than N while more than the tail's share of the batch does keeps its N-iteration
answer (the share is the price, set it with the fidelity gate). Unbatched (one robot), the step
is the plain solve.

With ``sim.solver_fixed_iterations`` every Newton loop (one pass or both) has a static trip
count (:func:`solve_fixed`): the same values as MJX's vmapped loop, without a loop predicate
for the device to hand back to the host after each iteration. With both settings off this
module is plain ``mjx.step``.

The step mirrors ``mujoco.mjx.step`` of mujoco-mjx 3.17.0 (implicitfast; tested equal to it).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
from mujoco import mjx
from mujoco.mjx._src import solver as mjx_solver
from mujoco.mjx._src import support

from sqevo.sim import cpu_cholesky
from sqevo.types import PyTree

# MJX's Newton solve factors with Cholesky; jaxlib's LAPACK kernel can deadlock a CPU (there)
cpu_cholesky.install()

__all__ = ["newton_gradient", "solve", "solve_fixed", "step", "with_iterations"]

Solve = Callable[[mjx.Model, mjx.Data], mjx.Data]


def with_iterations(m: mjx.Model, n: int) -> mjx.Model:
    """The model with ``n`` Newton iterations (static metadata: a model or its vmap axes)."""
    return m.replace(opt=m.opt.replace(iterations=n))


def newton_gradient(m: mjx.Model, d: mjx.Data) -> jax.Array:
    """Scaled norm of the Gauss cost's gradient at ``d.qacc`` (MJX's convergence measure).

    After ``mjx.solve`` the constraint force ``qfrc_constraint`` belongs to ``qacc``, so the
    gradient is ``M qacc - qfrc_smooth - qfrc_constraint``; MJX scales it by the trace of M.
    """
    grad = support.mul_m(m, d, d.qacc) - d.qfrc_smooth - d.qfrc_constraint
    return mjx_solver._rescale(m, d, jnp.linalg.norm(grad))


def solve_fixed(m: mjx.Model, d: mjx.Data) -> mjx.Data:
    """``mjx.solve`` with a static trip count: ``opt.iterations`` Newton iterations, each robot
    frozen once it has converged (the same test as MJX's loop).

    Under ``vmap`` MJX's ``while_loop`` already runs until the batch's slowest robot stops and
    freezes the others, so a large batch pays the cap every step either way; the values are the
    same (tested bit for bit). What differs is the loop: a dynamic one makes the device report
    its predicate to the host after every iteration before the next is launched, a counted one
    does not. A batch that converges early (small batches, MuJoCo's 100 iterations) pays the
    full count instead, so this is a setting (``sim.solver_fixed_iterations``), not the rule.
    Mirrors ``mujoco.mjx._src.solver.solve`` of mujoco-mjx 3.17.0 (Newton and CG).
    """
    if not isinstance(m.opt._impl, mjx_solver.OptionJAX):
        raise ValueError("solve_fixed requires the JAX implementation of MJX")

    def running(ctx: mjx_solver.Context) -> jax.Array:
        improvement = mjx_solver._rescale(m, d, ctx.prev_cost - ctx.cost)
        gradient = mjx_solver._rescale(m, d, jnp.linalg.norm(ctx.grad))
        return (improvement >= m.opt.tolerance) & (gradient >= m.opt.tolerance)

    def iterate(ctx: mjx_solver.Context) -> mjx_solver.Context:  # MJX's loop body
        new = mjx_solver._linesearch(m, d, ctx)
        new = mjx_solver._update_constraint(m, d, new)
        new = mjx_solver._update_gradient(m, d, new)
        if m.opt.solver == mjx.SolverType.NEWTON:
            search = -new.Mgrad
        else:  # Polak-Ribiere, as MJX
            beta = jnp.dot(new.grad, new.Mgrad - ctx.Mgrad)
            beta = jnp.maximum(0, beta / jnp.maximum(mujoco.mjMINVAL, jnp.dot(ctx.grad, ctx.Mgrad)))
            search = -new.Mgrad + beta * ctx.search
        return new.replace(search=search, solver_niter=new.solver_niter + 1)

    def body(
        _: int, ctx: mjx_solver.Context
    ) -> mjx_solver.Context:  # a converged robot keeps its context, as in MJX's vmapped loop
        go = running(ctx)
        return jax.tree.map(lambda a, b: jnp.where(go, a, b), iterate(ctx), ctx)

    qacc = d.qacc_smooth
    if not m.opt.disableflags & mjx.DisableBit.WARMSTART:
        warm = mjx_solver.Context.create(m, d.replace(qacc=d.qacc_warmstart), grad=False)
        smooth = mjx_solver.Context.create(m, d.replace(qacc=d.qacc_smooth), grad=False)
        qacc = jnp.where(warm.cost < smooth.cost, d.qacc_warmstart, d.qacc_smooth)
    d = d.replace(qacc=qacc)
    ctx = mjx_solver.Context.create(m, d)
    if m.opt.iterations == 1:  # MJX runs its body once, unconditionally
        ctx = iterate(ctx)
    else:
        ctx = jax.lax.fori_loop(0, m.opt.iterations, body, ctx)
    return d.tree_replace(
        {
            "qfrc_constraint": ctx.qfrc_constraint,
            "qacc": ctx.qacc,
            "_impl.efc_force": ctx.efc_force,
        }
    )


def _solve_in_two_passes(first: int, share: float, inner: Solve) -> Solve:
    """``inner`` (a solve) as a custom_vmap: unbatched the plain solve, batched two passes."""

    @jax.custom_batching.custom_vmap
    def solve(m: mjx.Model, d: mjx.Data) -> mjx.Data:
        return inner(m, d)

    @solve.def_vmap
    def batched(
        axis_size: int, in_batched: tuple[Any, Any], m: mjx.Model, d: mjx.Data
    ) -> tuple[mjx.Data, Any]:
        m_flags, d_flags = (jax.tree.leaves(f) for f in in_batched)

        def axes(
            tree: PyTree, flags: list[bool]
        ) -> PyTree:  # vmap's in_axes for ``tree``, whatever its static metadata
            return jax.tree.unflatten(jax.tree.structure(tree), [0 if f else None for f in flags])

        cap = m.opt.iterations
        quick = with_iterations(m, first)
        d1 = jax.vmap(inner, in_axes=(axes(quick, m_flags), axes(d, d_flags)))(quick, d)
        # d1 is batched everywhere (vmap's outputs); the model keeps its own layout
        residual = jax.vmap(newton_gradient, in_axes=(axes(m, m_flags), 0))(m, d1)
        n_tail = min(axis_size, max(1, math.ceil(share * axis_size)))
        _, rows = jax.lax.top_k(residual, n_tail)
        leaves = [x[rows] if f else x for x, f in zip(jax.tree.leaves(m), m_flags, strict=True)]
        sub_m = with_iterations(jax.tree.unflatten(jax.tree.structure(m), leaves), cap - first)
        sub_d = jax.tree.map(lambda x: x[rows], d1)
        sub_d = sub_d.replace(qacc_warmstart=sub_d.qacc)  # continue from pass 1
        d2 = jax.vmap(inner, in_axes=(axes(sub_m, m_flags), 0))(sub_m, sub_d)
        out = d1.tree_replace(
            {
                "qacc": d1.qacc.at[rows].set(d2.qacc),
                "qfrc_constraint": d1.qfrc_constraint.at[rows].set(d2.qfrc_constraint),
                "_impl.efc_force": d1._impl.efc_force.at[rows].set(d2._impl.efc_force),
            }
        )
        return out, jax.tree.map(lambda _: True, out)

    return solve


def solve(m: mjx.Model, d: mjx.Data, first_pass: int, tail: float, fixed: bool = False) -> mjx.Data:
    """``mjx.solve`` (``fixed``: :func:`solve_fixed`), in two passes when vmapped and
    0 < ``first_pass`` < ``opt.iterations`` (the module's docstring)."""
    inner = solve_fixed if fixed else mjx.solve
    if first_pass <= 0 or first_pass >= m.opt.iterations:
        return inner(m, d)
    return _solve_in_two_passes(first_pass, tail, inner)(m, d)


def step(
    m: mjx.Model, d: mjx.Data, first_pass: int = 0, tail: float = 0.05, fixed: bool = False
) -> mjx.Data:
    """One physics step; with ``first_pass`` > 0 a vmapped batch solves in two passes, with
    ``fixed`` every Newton loop has a static trip count (:func:`solve_fixed`)."""
    two_pass = 0 < first_pass < m.opt.iterations
    if not two_pass and not fixed:
        return mjx.step(m, d)
    if m.opt.integrator != mjx.IntegratorType.IMPLICITFAST:
        raise ValueError("sqevo's solve settings mirror mjx.step for implicitfast only")
    d = mjx.fwd_position(m, d)
    d = mjx.sensor_pos(m, d)
    d = mjx.fwd_velocity(m, d)
    d = mjx.sensor_vel(m, d)
    d = mjx.fwd_actuation(m, d)
    d = mjx.fwd_acceleration(m, d)
    if d._impl.efc_J.size == 0:
        d = d.replace(qacc=d.qacc_smooth)
    else:
        d = solve(m, d, first_pass, tail, fixed)
        d = mjx.sensor_acc(m, d)
    return mjx.implicit(m, d)
