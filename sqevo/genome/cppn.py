"""Fixed-capacity CPPN genomes, their jit-able evaluation, and the DET mutation operators.

A CPPN (paper §3) maps a point's inputs (x, y, z, distance to the grid centre, bias = 1) to one
output in [-1, 1]. Its genome is a pytree of padded arrays so that a batch of CPPNs is one pytree
with a leading axis and every operator works under ``jit``/``vmap``:

- nodes ``[N]`` (N = ``cfg.cppn.max_nodes``): slots ``0..4`` are the inputs, slot ``5`` the
  output, the rest hidden; ``node_on`` marks used slots, ``node_act`` holds an index into
  :data:`sqevo.config.ACTIVATIONS`, ``node_bias`` the bias.
- connections ``[C]`` (C = ``cfg.cppn.max_conns``): ``conn_src``/``conn_dst`` node ids, or
  :data:`NO_NODE` in an unused slot; ``conn_on`` marks used slots; ``conn_weight``.

Invariants every operator keeps (and ``check_invariants`` verifies on the host): inputs and the
output are always on; a used connection joins two used nodes, never ends at an input and never
starts at the output; no two used connections join the same pair; the network is acyclic; unused
slots are zeroed (ids NO_NODE, weight/bias 0) so equal networks have equal arrays.

Evaluation sorts the nodes topologically by longest-path depth (a fixed number of relaxation
sweeps, no recursion) and computes them one by one in that order.

The seven DET operators (add/remove node, add/remove/change connection, Gaussian weights,
Gaussian biases) return a valid genome; an operation that is impossible (no free slot, nothing
to remove, no acyclic connection left to add) returns its input unchanged.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Self

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import DTypeLike

from sqevo.config import ACTIVATIONS, CPPNConfig
from sqevo.types import Array, RNGKey

__all__ = [
    "NO_NODE",
    "N_INPUTS",
    "OUTPUT",
    "CPPNGenome",
    "ACT_ID",
    "random_cppn",
    "constant_cppn",
    "query",
    "mutate_cppn",
    "add_node",
    "remove_node",
    "add_connection",
    "remove_connection",
    "change_connection",
    "mutate_weights",
    "mutate_biases",
    "adjacency",
    "reachability",
    "check_invariants",
]

NO_NODE = -1
"""Sentinel node id of an unused connection slot."""
N_INPUTS = 5
"""Inputs: x, y, z, distance to the grid centre, bias (constant 1)."""
OUTPUT = N_INPUTS
"""Node id of the single output node."""
FIRST_HIDDEN = N_INPUTS + 1
ACT_ID = {name: i for i, name in enumerate(ACTIVATIONS)}
_OUTPUT_ACT = ACT_ID["tanh"]  # keeps the output in [-1, 1] (docs/paper.md §3)
_INPUT_ACT = ACT_ID["identity"]


@flax.struct.dataclass
class CPPNGenome:
    """A padded CPPN. Shapes are for one genome; a batch adds a leading axis."""

    node_on: Array  # bool [N]
    node_act: Array  # int32 [N], index into ACTIVATIONS
    node_bias: Array  # float32 [N]
    conn_src: Array  # int32 [C], NO_NODE when unused
    conn_dst: Array  # int32 [C], NO_NODE when unused
    conn_weight: Array  # float32 [C]
    conn_on: Array  # bool [C]

    @property
    def max_nodes(self) -> int:
        return self.node_on.shape[-1]

    @property
    def max_conns(self) -> int:
        return self.conn_on.shape[-1]

    if TYPE_CHECKING:  # flax.struct.dataclass adds replace(), which mypy does not see

        def replace(self, **updates: Any) -> Self: ...


def _node_kinds(n: int) -> tuple[Array, Array]:
    ids = jnp.arange(n)
    return ids < N_INPUTS, ids == OUTPUT


def _empty(cfg: CPPNConfig) -> CPPNGenome:
    n, c = cfg.max_nodes, cfg.max_conns
    ids = np.arange(n)
    node_on = ids <= OUTPUT
    node_act = np.where(ids < N_INPUTS, _INPUT_ACT, np.where(ids == OUTPUT, _OUTPUT_ACT, 0))
    return CPPNGenome(
        node_on=jnp.asarray(node_on),
        node_act=jnp.asarray(node_act, jnp.int32),
        node_bias=jnp.zeros(n, jnp.float32),
        conn_src=jnp.full(c, NO_NODE, jnp.int32),
        conn_dst=jnp.full(c, NO_NODE, jnp.int32),
        conn_weight=jnp.zeros(c, jnp.float32),
        conn_on=jnp.zeros(c, bool),
    )


def constant_cppn(value: float, cfg: CPPNConfig | None = None) -> CPPNGenome:
    """A CPPN with no connections whose output is ``value`` everywhere (|value| < 1)."""
    cfg = cfg or CPPNConfig()
    g = _empty(cfg)
    return g.replace(node_bias=g.node_bias.at[OUTPUT].set(math.atanh(value)))


def random_cppn(key: RNGKey, cfg: CPPNConfig) -> CPPNGenome:
    """A random initial CPPN: inputs wired to the output, then ``cfg.init_hidden`` add-node steps.

    Weights are N(0, init_weight_std); biases start at 0 (the bias input already carries a
    random weight, and a second random offset makes all-or-nothing chassis far more common).

    Args:
      key: PRNG key.
      cfg: capacities and rates.

    Returns:
      One genome (no batch axis).
    """
    if cfg.max_conns < N_INPUTS:
        raise ValueError(
            f"cppn.max_conns={cfg.max_conns} cannot hold the {N_INPUTS} initial connections"
        )
    key_w, key_hidden = jax.random.split(key)
    g = _empty(cfg)
    slots = jnp.arange(cfg.max_conns)
    init = slots < N_INPUTS
    weights = cfg.init_weight_std * jax.random.normal(key_w, (cfg.max_conns,))
    g = g.replace(
        conn_src=jnp.where(init, slots, NO_NODE).astype(jnp.int32),
        conn_dst=jnp.where(init, OUTPUT, NO_NODE).astype(jnp.int32),
        conn_weight=jnp.where(init, jnp.clip(weights, -cfg.weight_max, cfg.weight_max), 0.0),
        conn_on=init,
    )
    for k in jax.random.split(key_hidden, cfg.init_hidden):
        g = add_node(k, g, cfg)
    return g


# --------------------------------------------------------------------------------------------
# Graph helpers


def _connection_matrix(g: CPPNGenome, values: Array, dtype: DTypeLike) -> Array:
    """[N, N] with ``values[c]`` at (src, dst) of each used connection c, 0 elsewhere."""
    n = g.max_nodes
    src = jnp.where(g.conn_on, g.conn_src, n)  # unused slots get an out-of-range index: dropped
    dst = jnp.where(g.conn_on, g.conn_dst, n)
    return jnp.zeros((n, n), dtype).at[src, dst].add(values.astype(dtype), mode="drop")


def adjacency(g: CPPNGenome) -> Array:
    """bool [N, N]: ``adj[a, b]`` iff a used connection goes from a to b."""
    return _connection_matrix(g, g.conn_on, jnp.int32) > 0


def reachability(adj: Array) -> Array:
    """bool [N, N]: ``reach[a, b]`` iff a directed path of length >= 1 leads from a to b."""
    n = adj.shape[-1]
    reach = adj.astype(jnp.float32)
    for _ in range(max(1, math.ceil(math.log2(n)))):  # repeated squaring: paths up to 2^k
        reach = jnp.minimum(reach + reach @ reach, 1.0)
    return reach > 0


def _valid_new_connections(g: CPPNGenome) -> Array:
    """bool [N, N]: pairs (a, b) that a new connection may join without breaking an invariant."""
    n = g.max_nodes
    is_input, is_output = _node_kinds(n)
    adj = adjacency(g)
    reach = reachability(adj)
    both_on = g.node_on[:, None] & g.node_on[None, :]
    return (
        both_on
        & ~is_output[:, None]
        & ~is_input[None, :]
        & ~jnp.eye(n, dtype=bool)
        & ~adj
        & ~reach.T  # b must not already reach a, or a -> b closes a cycle
    )


def _pick(key: RNGKey, mask: Array) -> tuple[Array, Array]:
    """A uniformly random index among ``mask`` (flattened) and whether there was any."""
    flat = mask.reshape(-1)
    scores = jnp.where(flat, jax.random.uniform(key, flat.shape), -1.0)
    return jnp.argmax(scores), jnp.any(flat)


def _first(mask: Array) -> tuple[Array, Array]:
    return jnp.argmax(mask), jnp.any(mask)


def _select(pred: Array, new: CPPNGenome, old: CPPNGenome) -> CPPNGenome:
    return jax.tree.map(lambda a, b: jnp.where(pred, a, b), new, old)


def _canonical(g: CPPNGenome) -> CPPNGenome:
    """Zeroes unused slots and drops connections that touch unused nodes."""
    n = g.max_nodes
    src_ok = g.node_on[jnp.clip(g.conn_src, 0, n - 1)] & (g.conn_src >= 0)
    dst_ok = g.node_on[jnp.clip(g.conn_dst, 0, n - 1)] & (g.conn_dst >= 0)
    conn_on = g.conn_on & src_ok & dst_ok
    return g.replace(
        conn_on=conn_on,
        conn_src=jnp.where(conn_on, g.conn_src, NO_NODE),
        conn_dst=jnp.where(conn_on, g.conn_dst, NO_NODE),
        conn_weight=jnp.where(conn_on, g.conn_weight, 0.0),
        node_bias=jnp.where(g.node_on, g.node_bias, 0.0),
        node_act=jnp.where(g.node_on, g.node_act, 0),
    )


# --------------------------------------------------------------------------------------------
# DET operators: (key, genome, cfg) -> genome


def add_node(key: RNGKey, g: CPPNGenome, cfg: CPPNConfig) -> CPPNGenome:
    """Splits a random connection a->b into a->h (weight 1) and h->b (old weight), h new."""
    key_conn, key_act = jax.random.split(key)
    c, has_conn = _pick(key_conn, g.conn_on)
    hidden_free = ~g.node_on & (jnp.arange(g.max_nodes) >= FIRST_HIDDEN)
    h, has_node = _first(hidden_free)
    c2, has_slot = _first(~g.conn_on)  # slot c stays a -> h, slot c2 becomes h -> b
    b, w = g.conn_dst[c], g.conn_weight[c]
    allowed = jnp.asarray([ACT_ID[a] for a in cfg.activations], jnp.int32)  # cppn.activations
    act = allowed[jax.random.randint(key_act, (), 0, len(allowed))]
    new = g.replace(
        node_on=g.node_on.at[h].set(True),
        node_act=g.node_act.at[h].set(act),
        node_bias=g.node_bias.at[h].set(0.0),
        conn_dst=g.conn_dst.at[c].set(h).at[c2].set(b),
        conn_src=g.conn_src.at[c2].set(h),
        conn_weight=g.conn_weight.at[c].set(1.0).at[c2].set(w),
        conn_on=g.conn_on.at[c2].set(True),
    )
    return _select(has_conn & has_node & has_slot, new, g)


def remove_node(key: RNGKey, g: CPPNGenome, cfg: CPPNConfig) -> CPPNGenome:
    """Removes a random hidden node and every connection that touches it."""
    hidden_on = g.node_on & (jnp.arange(g.max_nodes) >= FIRST_HIDDEN)
    h, has_node = _pick(key, hidden_on)
    new = _canonical(g.replace(node_on=g.node_on.at[h].set(False)))
    return _select(has_node, new, g)


def add_connection(key: RNGKey, g: CPPNGenome, cfg: CPPNConfig) -> CPPNGenome:
    """Adds a connection between a random valid pair (keeps acyclicity), weight ~ N(0, std)."""
    key_pair, key_w = jax.random.split(key)
    valid = _valid_new_connections(g)
    flat, has_pair = _pick(key_pair, valid)
    a, b = flat // g.max_nodes, flat % g.max_nodes
    slot, has_slot = _first(~g.conn_on)
    w = jnp.clip(cfg.init_weight_std * jax.random.normal(key_w), -cfg.weight_max, cfg.weight_max)
    new = g.replace(
        conn_src=g.conn_src.at[slot].set(a.astype(jnp.int32)),
        conn_dst=g.conn_dst.at[slot].set(b.astype(jnp.int32)),
        conn_weight=g.conn_weight.at[slot].set(w),
        conn_on=g.conn_on.at[slot].set(True),
    )
    return _select(has_pair & has_slot, new, g)


def remove_connection(key: RNGKey, g: CPPNGenome, cfg: CPPNConfig) -> CPPNGenome:
    """Removes a random connection."""
    c, has_conn = _pick(key, g.conn_on)
    new = _canonical(g.replace(conn_on=g.conn_on.at[c].set(False)))
    return _select(has_conn, new, g)


def change_connection(key: RNGKey, g: CPPNGenome, cfg: CPPNConfig) -> CPPNGenome:
    """Moves the target of a random connection a->b to another valid node b' (weight kept)."""
    key_conn, key_dst = jax.random.split(key)
    c, has_conn = _pick(key_conn, g.conn_on)
    a, b = g.conn_src[c], g.conn_dst[c]
    without = g.replace(conn_on=g.conn_on.at[c].set(False))
    row = _valid_new_connections(without)[jnp.clip(a, 0, g.max_nodes - 1)]
    row = row & (jnp.arange(g.max_nodes) != b)
    b_new, has_dst = _pick(key_dst, row)
    new = g.replace(conn_dst=g.conn_dst.at[c].set(b_new.astype(jnp.int32)))
    return _select(has_conn & has_dst, new, g)


def mutate_weights(key: RNGKey, g: CPPNGenome, cfg: CPPNConfig) -> CPPNGenome:
    """Adds N(0, weight_sigma) to each used weight with probability weight_rate; clips."""
    key_mask, key_noise = jax.random.split(key)
    hit = g.conn_on & (jax.random.uniform(key_mask, g.conn_on.shape) < cfg.weight_rate)
    noise = cfg.weight_sigma * jax.random.normal(key_noise, g.conn_weight.shape)
    w = jnp.clip(g.conn_weight + jnp.where(hit, noise, 0.0), -cfg.weight_max, cfg.weight_max)
    return g.replace(conn_weight=jnp.where(g.conn_on, w, 0.0))


def mutate_biases(key: RNGKey, g: CPPNGenome, cfg: CPPNConfig) -> CPPNGenome:
    """Adds N(0, bias_sigma) to each used non-input bias with probability bias_rate; clips."""
    key_mask, key_noise = jax.random.split(key)
    is_input, _ = _node_kinds(g.max_nodes)
    hit = g.node_on & ~is_input & (jax.random.uniform(key_mask, g.node_on.shape) < cfg.bias_rate)
    noise = cfg.bias_sigma * jax.random.normal(key_noise, g.node_bias.shape)
    b = jnp.clip(g.node_bias + jnp.where(hit, noise, 0.0), -cfg.bias_max, cfg.bias_max)
    return g.replace(node_bias=jnp.where(g.node_on & ~is_input, b, 0.0))


_STRUCTURAL = (
    ("p_add_node", add_node),
    ("p_remove_node", remove_node),
    ("p_add_conn", add_connection),
    ("p_remove_conn", remove_connection),
    ("p_change_conn", change_connection),
)


def mutate_cppn(key: RNGKey, g: CPPNGenome, cfg: CPPNConfig) -> CPPNGenome:
    """One DET mutation: each structural operator fires with its probability; weights; biases."""
    keys = jax.random.split(key, 2 * len(_STRUCTURAL) + 2)
    for i, (rate_name, op) in enumerate(_STRUCTURAL):
        fire = jax.random.uniform(keys[2 * i]) < getattr(cfg, rate_name)
        g = _select(fire, op(keys[2 * i + 1], g, cfg), g)
    g = mutate_weights(keys[-2], g, cfg)
    return mutate_biases(keys[-1], g, cfg)


# --------------------------------------------------------------------------------------------
# Evaluation


def _activate(act_id: Array, x: Array) -> Array:
    """Applies activation ``act_id`` (scalar int) to ``x``; the order matches ACTIVATIONS."""
    branches = (
        jnp.sin(x),
        jnp.exp(-(x**2)),
        jax.nn.sigmoid(x),
        jnp.tanh(x),
        jnp.abs(x),
        x,
        jax.nn.relu(x),
    )
    assert len(branches) == len(ACTIVATIONS)
    return jnp.select([act_id == i for i in range(len(branches))], branches, x)


def topological_order(g: CPPNGenome) -> Array:
    """int32 [N]: node ids sorted by longest-path depth from the inputs (sources first)."""
    adj = adjacency(g)
    n = g.max_nodes

    def relax(_: int, depth: Array) -> Array:
        return jnp.max(jnp.where(adj, depth[:, None] + 1, 0), axis=0)

    depth = jax.lax.fori_loop(0, n, relax, jnp.zeros(n, jnp.int32))
    return jnp.argsort(depth, stable=True).astype(jnp.int32)


def query(g: CPPNGenome, inputs: Array) -> Array:
    """Evaluates the CPPN at P points.

    Nodes are permuted into topological order first (the inputs keep positions 0..4: they have
    depth 0 and the sort is stable), so the evaluation is one sweep over positions in which
    position k reads only positions < k.

    Args:
      g: one genome.
      inputs: float [P, 5], columns (x, y, z, distance, bias).

    Returns:
      float32 [P] in [-1, 1].
    """
    n = g.max_nodes
    weights = _connection_matrix(g, g.conn_weight, jnp.float32)
    order = topological_order(g)
    weights = weights[order][:, order]
    bias, act, on = g.node_bias[order], g.node_act[order], g.node_on[order]
    values = jnp.zeros((n, inputs.shape[0]), jnp.float32).at[:N_INPUTS].set(inputs.T)

    def compute(k: int, values: Array) -> Array:
        # k is the loop counter, shared by a whole vmapped batch: slices, not gathers.
        pre = bias[k] + weights[:, k] @ values  # positions >= k are still 0 or have weight 0
        out = jnp.where(on[k], _activate(act[k], pre), 0.0)
        return jax.lax.dynamic_update_index_in_dim(values, out, k, 0)

    values = jax.lax.fori_loop(N_INPUTS, n, compute, values)
    output_position = jnp.argmax(order == OUTPUT)
    return values[output_position]


# --------------------------------------------------------------------------------------------
# Host-side checks (tests and debugging)


def check_invariants(g: CPPNGenome) -> list[str]:
    """Host-side check of every genome invariant; returns a list of violations (empty if valid)."""
    node_on = np.asarray(g.node_on)
    conn_on = np.asarray(g.conn_on)
    src = np.asarray(g.conn_src)
    dst = np.asarray(g.conn_dst)
    n = node_on.shape[0]
    problems = []
    if not node_on[: OUTPUT + 1].all():
        problems.append("an input or the output node is off")
    act = np.asarray(g.node_act)
    if ((act < 0) | (act >= len(ACTIVATIONS))).any():
        problems.append("activation id out of range")
    if act[OUTPUT] != _OUTPUT_ACT:
        problems.append("output activation is not tanh")
    pairs = set()
    edges: dict[int, list[int]] = {i: [] for i in range(n)}
    for c in np.flatnonzero(conn_on):
        a, b = int(src[c]), int(dst[c])
        if not (0 <= a < n and 0 <= b < n):
            problems.append(f"connection {c} has an out-of-range end ({a}, {b})")
            continue
        if not (node_on[a] and node_on[b]):
            problems.append(f"connection {c} touches an unused node")
        if b < N_INPUTS:
            problems.append(f"connection {c} ends at input {b}")
        if a == OUTPUT:
            problems.append(f"connection {c} starts at the output")
        if (a, b) in pairs:
            problems.append(f"duplicate connection {a}->{b}")
        pairs.add((a, b))
        edges[a].append(b)
    unused = ~conn_on
    if (src[unused] != NO_NODE).any() or (dst[unused] != NO_NODE).any():
        problems.append("unused connection slot holds node ids")
    if (np.asarray(g.conn_weight)[unused] != 0).any():
        problems.append("unused connection slot holds a weight")
    # Kahn's algorithm: acyclic iff every node gets removed.
    indegree = {i: 0 for i in range(n)}
    for a in edges:
        for b in edges[a]:
            indegree[b] += 1
    ready = [i for i in range(n) if indegree[i] == 0]
    seen = 0
    while ready:
        a = ready.pop()
        seen += 1
        for b in edges[a]:
            indegree[b] -= 1
            if indegree[b] == 0:
                ready.append(b)
    if seen != n:
        problems.append("the network has a cycle")
    return problems
