"""CPPN genomes: DET operators keep every invariant; evaluation matches a NumPy reference."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sqevo import config
from sqevo.genome import cppn
from tests.helpers import index, trees_close, trees_equal

SMALL = config.CPPNConfig(max_nodes=9, max_conns=12, init_hidden=1)
DEFAULT = config.CPPNConfig()
OPERATORS = (
    cppn.add_node,
    cppn.remove_node,
    cppn.add_connection,
    cppn.remove_connection,
    cppn.change_connection,
    cppn.mutate_weights,
    cppn.mutate_biases,
)


@functools.cache
def _jitted(op_index: int, cfg: config.CPPNConfig):
    return jax.jit(lambda key, g: OPERATORS[op_index](key, g, cfg))


@functools.cache
def _jitted_random(cfg: config.CPPNConfig):
    return jax.jit(lambda key: cppn.random_cppn(key, cfg))


def _np_activation(name: str, x: float) -> float:
    return {
        "sin": np.sin,
        "gaussian": lambda v: np.exp(-(v**2)),
        "sigmoid": lambda v: 1.0 / (1.0 + np.exp(-v)),
        "tanh": np.tanh,
        "abs": np.abs,
        "identity": lambda v: v,
        "relu": lambda v: np.maximum(v, 0.0),
    }[name](x)


def reference_query(g: cppn.CPPNGenome, inputs: np.ndarray) -> np.ndarray:
    """Recursive float64 evaluation straight from the connection list."""
    src, dst = np.asarray(g.conn_src), np.asarray(g.conn_dst)
    w, on = np.asarray(g.conn_weight, np.float64), np.asarray(g.conn_on)
    bias, act = np.asarray(g.node_bias, np.float64), np.asarray(g.node_act)
    incoming = {}
    for c in np.flatnonzero(on):
        incoming.setdefault(int(dst[c]), []).append((int(src[c]), w[c]))

    @functools.cache
    def value(node: int, p: int) -> float:
        if node < cppn.N_INPUTS:
            return float(inputs[p, node])
        pre = bias[node] + sum(wt * value(s, p) for s, wt in incoming.get(node, []))
        return float(_np_activation(config.ACTIVATIONS[act[node]], pre))

    return np.array([value(cppn.OUTPUT, p) for p in range(inputs.shape[0])])


def _grown(seed: int, steps: int, cfg: config.CPPNConfig) -> cppn.CPPNGenome:
    key = jax.random.key(seed)
    g = _jitted_random(cfg)(key)
    for i, k in enumerate(jax.random.split(jax.random.fold_in(key, 1), steps)):
        g = _jitted((0, 2, 5)[i % 3], cfg)(k, g)  # add node, add connection, weights
    return g


def test_random_cppn_is_valid_and_wires_inputs_to_output():
    g = _jitted_random(DEFAULT)(jax.random.key(0))
    assert cppn.check_invariants(g) == []
    # init_hidden add-node steps on the 5 input->output connections
    assert int(g.node_on.sum()) == cppn.N_INPUTS + 1 + DEFAULT.init_hidden
    assert int(g.conn_on.sum()) == cppn.N_INPUTS + DEFAULT.init_hidden


MAX_CHAIN = 80


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**30),
    ops=st.lists(st.integers(0, len(OPERATORS) - 1), min_size=20, max_size=MAX_CHAIN),
    small=st.booleans(),
)
def test_det_chains_keep_acyclicity_masks_and_capacity(seed, ops, small):
    cfg = SMALL if small else DEFAULT
    g = _jitted_random(cfg)(jax.random.key(seed))
    # one split size for every chain (each distinct size would compile its own split)
    keys = list(jax.random.split(jax.random.key(seed + 1), MAX_CHAIN))
    assert len(ops) <= MAX_CHAIN
    for i, (op, key) in enumerate(zip(ops, keys[: len(ops)], strict=True)):
        g = _jitted(op, cfg)(key, g)
        problems = cppn.check_invariants(g)
        assert problems == [], f"after op {i} ({OPERATORS[op].__name__}): {problems}"
        assert g.node_on.shape == (cfg.max_nodes,) and g.conn_on.shape == (cfg.max_conns,)


def test_full_genome_leaves_add_operators_as_no_ops():
    g = _grown(3, 120, SMALL)
    assert cppn.check_invariants(g) == []
    assert bool(g.node_on.all()) or bool(g.conn_on.all()), "the chain should fill the genome"
    for op in (0, 2):  # add node, add connection
        for key in jax.random.split(jax.random.key(11), 10):
            h = _jitted(op, SMALL)(key, g)
            assert cppn.check_invariants(h) == []
            if op == 0:
                # add-node needs a free node and a free connection slot
                if bool(g.node_on.all()) or bool(g.conn_on.all()):
                    assert trees_equal(h, g)
            elif bool(g.conn_on.all()):
                assert trees_equal(h, g)


def test_add_connection_never_closes_a_cycle_even_when_only_back_edges_remain():
    # A chain 0 -> 6 -> 7 -> 5 plus inputs: the only missing pairs between hidden nodes are
    # back edges (7 -> 6), which must never be added.
    cfg = config.CPPNConfig(max_nodes=8, max_conns=40, init_hidden=0)
    g = cppn.random_cppn(jax.random.key(0), cfg)
    for k in jax.random.split(jax.random.key(1), 2):
        g = cppn.add_node(k, g, cfg)
    for k in jax.random.split(jax.random.key(2), 60):
        g = _jitted(2, cfg)(k, g)
        assert cppn.check_invariants(g) == []


def test_query_matches_recursive_numpy_reference():
    inputs = np.array(jax.random.uniform(jax.random.key(5), (17, 5), minval=-1, maxval=1))
    inputs[:, 4] = 1.0
    for seed in range(6):
        g = _grown(seed, 40, DEFAULT)
        ours = np.asarray(jax.jit(cppn.query)(g, jnp.asarray(inputs)))
        np.testing.assert_allclose(ours, reference_query(g, inputs), atol=2e-5)
        assert np.all(np.abs(ours) <= 1.0)


def test_query_is_invariant_to_connection_slot_order():
    g = _grown(7, 40, DEFAULT)
    perm = np.random.default_rng(0).permutation(DEFAULT.max_conns)
    h = g.replace(
        conn_src=g.conn_src[perm],
        conn_dst=g.conn_dst[perm],
        conn_weight=g.conn_weight[perm],
        conn_on=g.conn_on[perm],
    )
    inputs = jax.random.normal(jax.random.key(1), (9, 5))
    np.testing.assert_allclose(cppn.query(g, inputs), cppn.query(h, inputs), atol=1e-6)


def test_constant_cppn_outputs_its_value():
    g = cppn.constant_cppn(0.37)
    out = cppn.query(g, jax.random.normal(jax.random.key(0), (4, 5)))
    np.testing.assert_allclose(out, 0.37, atol=1e-6)


def test_same_key_same_result_different_keys_differ():
    g = _jitted_random(DEFAULT)(jax.random.key(0))
    mutate = jax.jit(lambda k, g: cppn.mutate_cppn(k, g, DEFAULT))
    a, b = mutate(jax.random.key(1), g), mutate(jax.random.key(1), g)
    assert trees_equal(a, b)
    outcomes = [mutate(jax.random.key(i), g) for i in range(2, 6)]
    assert any(not jnp.array_equal(o.conn_weight, a.conn_weight) for o in outcomes)


def test_operators_agree_eagerly_under_jit_vmap_and_scan():
    g = _grown(2, 20, DEFAULT)
    keys = jax.random.split(jax.random.key(4), 3)
    for op_index, op in enumerate(OPERATORS):
        one = functools.partial(op, cfg=DEFAULT)
        eager = [one(k, g) for k in keys]
        jitted = [_jitted(op_index, DEFAULT)(k, g) for k in keys]  # the other tests' programs
        # vmapped under jit: the eager list above is the reference, and an op-by-op vmap would
        # only compile each primitive once more
        batched = jax.jit(jax.vmap(one, in_axes=(0, None)))(keys, g)
        _, scanned = jax.lax.scan(lambda c, k, one=one: (c, one(k, g)), 0, keys)
        for i in range(len(keys)):
            for other in (jitted[i], index(batched, i), index(scanned, i)):
                assert trees_close(eager[i], other, atol=1e-6), op.__name__


@pytest.mark.parametrize("op_index", range(5))
def test_structural_operators_change_what_they_say(op_index):
    g = _grown(1, 30, DEFAULT)
    n_nodes, n_conns = int(g.node_on.sum()), int(g.conn_on.sum())
    h = _jitted(op_index, DEFAULT)(jax.random.key(8), g)
    dn, dc = int(h.node_on.sum()) - n_nodes, int(h.conn_on.sum()) - n_conns
    if op_index == 0:
        assert (dn, dc) == (1, 1)  # a -> b becomes a -> h -> b
    elif op_index == 1:
        assert dn == -1 and dc <= 0
    elif op_index == 2:
        assert (dn, dc) == (0, 1)
    elif op_index == 3:
        assert (dn, dc) == (0, -1)
    else:
        assert (dn, dc) == (0, 0)
        changed = np.asarray(h.conn_dst != g.conn_dst)
        assert changed.sum() == 1 and np.array_equal(h.conn_src, g.conn_src)


def test_new_hidden_nodes_draw_only_the_configured_activations():
    only = config.CPPNConfig(activations=("abs", "relu"))
    allowed = {config.ACTIVATIONS.index("abs"), config.ACTIVATIONS.index("relu")}
    seen = set()
    for seed in range(4):
        g = _grown(seed, 24, only)
        hidden = np.asarray(g.node_on) & (np.arange(only.max_nodes) > cppn.OUTPUT)
        seen |= set(np.asarray(g.node_act)[hidden].tolist())
    assert seen == allowed  # both drawn, nothing else
    with pytest.raises(config.ConfigError, match="cppn.activations"):
        config.load(["cppn.activations=[sin, cosine]"])
