"""Linear homeokinetic controller (docs/paper.md §4; Der & Martius, "The Playful Machine", ch. 5).

Pure functions over a state pytree, written for one robot and vmapped by the caller; the
simulation runs :func:`step` inside its ``lax.scan`` at the control period.

Shapes: inputs ``x`` float32 [n], outputs ``y`` float32 [m], where n and m are the *padded*
sizes (static). ``in_mask`` [n] and ``out_mask`` [m] mark the robot's real channels. Padded
channels are exactly inert: every matrix keeps zeros outside the active block, and the matrices
that are inverted get an identity on the padded diagonal, so the active values evolve as those
of an unpadded controller of the true size.

Controller ``y = tanh(C x + h)``; forward model ``x' ~ A y + S x + b``. Each step takes the new
input x' and, from the previous input x and output y, performs (all updates element-clipped):

    xi  = x' - (A y + S x + b)
    z   = C x + h,  g' = 1 - tanh(z)^2
    L   = A diag(g') C + S
    eta = A+ xi,    y_hat = tanh(z) + causeaware * eta
    v   = L+ xi,    chi = (L+)^T v,  mu = diag(g') A^T chi,  eps = 2 sense (mu * C v)
    A  += eps_A xi y_hat^T    b += eps_A xi    S += eps_A xi x^T   (S: extended model only)
    C  += eps_C (mu (v + harmony x)^T - (eps * tanh z) x^T)
    h  += eps_C (harmony mu - eps * tanh z)
    A  -= damping (A - A0),   C -= damping (C - C0)
    act: y' = tanh(C (x' + creativity <v>) + h)

``+`` is a Tikhonov-regularised pseudo-inverse (``pinv_reg`` relative to the Gram matrix's
scale): it equals the Moore-Penrose inverse to within that term and stays finite for singular
matrices. ``<v>`` is a running mean of v (rate 0.1), as in lpzrobots' Sox; creativity 0 (the
default) is docs/paper.md §4 exactly.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Self, cast

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from sqevo.config import ControlConfig
from sqevo.types import Array, RNGKey

__all__ = [
    "HKParams",
    "HKState",
    "Homeokinesis",
    "identity_pairs",
    "init",
    "params_from_config",
    "step",
]

_V_AVG_RATE = 0.1  # Sox's running-mean rate of v (used by creativity only)


@flax.struct.dataclass
class HKParams:
    """Traced hyperparameters (scalars; vmap or sweep them like any array)."""

    eps_c: Array
    eps_a: Array
    c0: Array
    creativity: Array
    harmony: Array
    causeaware: Array
    sense: Array
    damping: Array
    clip_model: Array
    clip_controller: Array
    clip_bias: Array
    extended_model: Array  # float 1.0 or 0.0
    pinv_reg: Array
    param_bound: Array
    input_bound: Array
    noise: Array


@flax.struct.dataclass
class HKState:
    """Controller state of one robot. n, m: padded input and output sizes."""

    C: Array  # [m, n]
    h: Array  # [m]
    A: Array  # [n, m]
    S: Array  # [n, n]
    b: Array  # [n]
    x_prev: Array  # [n] input of the previous step
    y_prev: Array  # [m] output emitted at the previous step
    v_avg: Array  # [n] running mean of v (creativity)
    in_mask: Array  # bool [n]
    out_mask: Array  # bool [m]
    t: Array  # int32 []: steps taken
    params: HKParams

    if TYPE_CHECKING:  # flax.struct.dataclass adds replace(), which mypy does not see

        def replace(self, **updates: Any) -> Self: ...


def params_from_config(cfg: ControlConfig, batch: int | None = None) -> HKParams:
    """The traced hyperparameters of a ControlConfig, as float32 scalars (or, with ``batch``,
    float32 [batch] rows, one per robot)."""
    f: Callable[[float], Array]
    if batch is None:
        f = lambda v: jnp.asarray(v, jnp.float32)  # noqa: E731
    else:  # host rows, to be placed on the robots' devices with the rest of a batch (typed as
        # the jax arrays they become there)
        f = lambda v: cast(Array, np.full(batch, v, np.float32))  # noqa: E731
    return HKParams(
        eps_c=f(cfg.eps_c),
        eps_a=f(cfg.eps_a),
        c0=f(cfg.c0),
        creativity=f(cfg.creativity),
        harmony=f(cfg.harmony),
        causeaware=f(cfg.causeaware),
        sense=f(cfg.sense),
        damping=f(cfg.damping),
        clip_model=f(cfg.clip_model),
        clip_controller=f(cfg.clip_controller),
        clip_bias=f(cfg.clip_bias),
        extended_model=f(1.0 if cfg.extended_model else 0.0),
        pinv_reg=f(cfg.pinv_reg),
        param_bound=f(cfg.param_bound),
        input_bound=f(cfg.input_bound),
        noise=f(cfg.noise),
    )


def identity_pairs(rows_mask: Array, cols_mask: Array) -> Array:
    """float32 [r, c]: the identity of the active block (k-th active row with k-th active column).

    With prefix masks this is ``eye(r, c)`` cut to the active block; it also works when the
    active channels are scattered.
    """
    rank_r = jnp.cumsum(rows_mask) - 1
    rank_c = jnp.cumsum(cols_mask) - 1
    same = rank_r[:, None] == rank_c[None, :]
    return (same & rows_mask[:, None] & cols_mask[None, :]).astype(jnp.float32)


def init(
    n_in: int,
    n_out: int,
    in_mask: Array | None = None,
    out_mask: Array | None = None,
    cfg: ControlConfig | None = None,
    params: HKParams | None = None,
) -> HKState:
    """Initial state: C = c0 I, A = I, S = 0.05 I, b = h = 0 on the active block (docs/paper.md §4).

    Args:
      n_in, n_out: padded sizes n and m (static).
      in_mask: bool [n], the real input channels (all when omitted).
      out_mask: bool [m], the real output channels (all when omitted).
      cfg: controller config; the package defaults when omitted.
      params: the hyperparameters as traced values (e.g. one robot's row of a batch with a
        different ``eps_c`` per robot); overrides ``cfg``.
    """
    cfg = cfg or ControlConfig()
    in_mask = jnp.ones(n_in, bool) if in_mask is None else jnp.asarray(in_mask, bool)
    out_mask = jnp.ones(n_out, bool) if out_mask is None else jnp.asarray(out_mask, bool)
    if in_mask.shape != (n_in,) or out_mask.shape != (n_out,):
        raise ValueError(
            f"mask shapes {in_mask.shape}, {out_mask.shape} do not match n_in={n_in}, n_out={n_out}"
        )
    params = params_from_config(cfg) if params is None else params
    return HKState(
        C=params.c0 * identity_pairs(out_mask, in_mask),
        h=jnp.zeros(n_out, jnp.float32),
        A=identity_pairs(in_mask, out_mask),
        S=0.05 * identity_pairs(in_mask, in_mask),
        b=jnp.zeros(n_in, jnp.float32),
        x_prev=jnp.zeros(n_in, jnp.float32),
        y_prev=jnp.zeros(n_out, jnp.float32),
        v_avg=jnp.zeros(n_in, jnp.float32),
        in_mask=in_mask,
        out_mask=out_mask,
        t=jnp.int32(0),
        params=params,
    )


def _finite(a: Array) -> Array:
    return jnp.where(jnp.isfinite(a), a, 0.0)


def _spd_solve(system: Array, rhs: Array, floor: Array) -> Array:
    """Solves ``system u = rhs`` for a symmetric positive definite ``system`` [k, k], rhs [k].

    Gauss-Jordan elimination without pivoting (stable for SPD matrices), unrolled over the
    static size k: plain vector arithmetic that vmaps and fuses well on CPU and GPU, with no
    per-matrix LAPACK call. Pivots are Schur complements, which are >= the smallest eigenvalue,
    so clamping them at ``floor`` (the regularisation) changes nothing in exact arithmetic and
    keeps float32 rounding from dividing by ~0.
    """
    aug = jnp.concatenate([system, rhs[:, None]], axis=1)  # [k, k + 1]
    for k in range(system.shape[0]):
        pivot = jnp.maximum(aug[k, k], floor)
        row = aug[k] / pivot
        aug = aug - jnp.outer(aug[:, k], row)
        aug = aug.at[k].set(row)
    return aug[:, -1]


def _regularised_solve(gram: Array, rhs: Array, pad_mask: Array, reg: Array) -> Array:
    """Solves (gram + lambda I + diag(pad)) u = rhs; lambda = reg * (1 + mean active diagonal)."""
    active = 1.0 - pad_mask
    n_active = jnp.maximum(jnp.sum(active), 1.0)
    lam = reg * (1.0 + jnp.sum(jnp.diag(gram) * active) / n_active)
    system = gram + jnp.diag(lam * active + pad_mask)
    return _finite(_spd_solve(system, rhs, lam))


def _learn(s: HKState, x_new: Array, cause_aware: bool) -> HKState:
    p = s.params
    fin = s.in_mask.astype(jnp.float32)
    fout = s.out_mask.astype(jnp.float32)
    pad_in, pad_out = 1.0 - fin, 1.0 - fout
    x, y = s.x_prev, s.y_prev

    xi = (x_new - (s.A @ y + s.S @ x + s.b)) * fin
    z = s.C @ x + s.h
    g = jnp.tanh(z) * fout
    g_prime = (1.0 - g**2) * fout
    L = (s.A * g_prime[None, :]) @ s.C + s.S  # [n, n]

    # v = L+ xi and chi = (L+)^T v with L+ = (L^T L + lam)^-1 L^T, so chi = L (L^T L + lam)^-1 v.
    gram_l = L.T @ L
    v = _regularised_solve(gram_l, L.T @ xi, pad_in, p.pinv_reg) * fin
    chi = (L @ _regularised_solve(gram_l, v, pad_in, p.pinv_reg)) * fin
    mu = g_prime * (s.A.T @ chi)
    eps = 2.0 * p.sense * mu * (s.C @ v)

    def eta_of(_: None) -> Array:
        # A+ xi; the Gram matrix of the smaller active side keeps the inverse well posed.
        tall = jnp.sum(fin) >= jnp.sum(fout)
        via_cols = _regularised_solve(s.A.T @ s.A, s.A.T @ xi, pad_out, p.pinv_reg)
        via_rows = s.A.T @ _regularised_solve(s.A @ s.A.T, xi, pad_in, p.pinv_reg)
        return jnp.where(tall, via_cols, via_rows) * fout

    # Under vmap the cond becomes a select that computes both branches, so a run whose
    # causeaware is 0 says so statically and the two extra solves are not even traced.
    if cause_aware:
        eta = jax.lax.cond(p.causeaware != 0, eta_of, lambda _: jnp.zeros_like(g), None)
    else:
        eta = jnp.zeros_like(g)
    y_hat = g + p.causeaware * eta

    def clip(update: Array, bound: Array) -> Array:
        return jnp.clip(update, -bound, bound)

    out_in = fout[:, None] * fin[None, :]
    in_out = fin[:, None] * fout[None, :]
    in_in = fin[:, None] * fin[None, :]
    c_init = p.c0 * identity_pairs(s.out_mask, s.in_mask)
    a_init = identity_pairs(s.in_mask, s.out_mask)

    A = s.A + clip(p.eps_a * jnp.outer(xi, y_hat), p.clip_model) * in_out
    A = A - p.damping * (s.A - a_init)
    b = s.b + clip(p.eps_a * xi, p.clip_model) * fin
    S = s.S + p.extended_model * clip(p.eps_a * jnp.outer(xi, x), p.clip_model) * in_in
    c_update = jnp.outer(mu, v + p.harmony * x) - jnp.outer(eps * g, x)
    C = s.C + clip(p.eps_c * c_update, p.clip_controller) * out_in
    C = C - p.damping * (s.C - c_init)
    h = s.h + clip(p.eps_c * (p.harmony * mu - eps * g), p.clip_bias) * fout

    bound = p.param_bound
    return s.replace(
        A=jnp.clip(_finite(A), -bound, bound),
        b=jnp.clip(_finite(b), -bound, bound),
        S=jnp.clip(_finite(S), -bound, bound),
        C=jnp.clip(_finite(C), -bound, bound),
        h=jnp.clip(_finite(h), -bound, bound),
        v_avg=s.v_avg + _V_AVG_RATE * (v - s.v_avg),
    )


def step(
    state: HKState, x: Array, key: RNGKey | None = None, *, cause_aware: bool = True
) -> tuple[HKState, Array]:
    """One control step: learn from (previous x, previous y, new x), then act.

    Args:
      state: controller state.
      x: float [n], the new (normalised) inputs; padded entries are ignored.
      key: optional PRNG key; when given, Gaussian sensor noise of std ``params.noise`` is added
        to the active inputs before anything else (the noise is part of the method:
        docs/decisions.md).
      cause_aware: static; False drops the eta = A+ xi term (as ``params.causeaware == 0``
        does) without tracing it, which a vmapped step cannot skip at run time. Callers pass
        ``cfg.causeaware != 0``; sweeping ``params.causeaware`` needs True.

    Returns:
      The new state and the output y float32 [m] in [-1, 1] (0 on padded channels).
    """
    p = state.params
    fin = state.in_mask.astype(jnp.float32)
    x = jnp.asarray(x, jnp.float32)
    if key is not None:
        x = x + p.noise * jax.random.normal(key, x.shape)
    x = jnp.clip(_finite(x), -p.input_bound, p.input_bound) * fin
    learned = _learn(state, x, cause_aware)
    # No previous (x, y) at the first step: act without learning.
    state = jax.tree.map(lambda new, old: jnp.where(state.t > 0, new, old), learned, state)
    y = jnp.tanh(state.C @ (x + p.creativity * state.v_avg) + state.h)
    y = y * state.out_mask.astype(jnp.float32)
    return state.replace(x_prev=x, y_prev=y, t=state.t + 1), y


@dataclasses.dataclass(frozen=True)
class Homeokinesis:
    """The homeokinetic controller behind :class:`sqevo.control.Controller` (what the closed
    loops of both engines call). Static and hashable: compiled rollouts are keyed on it.

    ``cause_aware`` is ``control.causeaware != 0`` (see :func:`step`).
    """

    cause_aware: bool = True

    @classmethod
    def of(cls, cfg: ControlConfig) -> Homeokinesis:
        return cls(cause_aware=cfg.causeaware != 0)

    def params(self, cfg: ControlConfig, batch: int) -> HKParams:
        return params_from_config(cfg, batch)

    def init(self, in_mask: Array, out_mask: Array, params: HKParams) -> HKState:
        return init(in_mask.shape[0], out_mask.shape[0], in_mask, out_mask, params=params)

    def step(self, state: HKState, x: Array, key: RNGKey) -> tuple[HKState, Array]:
        return step(state, x, key, cause_aware=self.cause_aware)
