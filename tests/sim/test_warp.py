"""``sim.mjx_impl=warp``: sqevo's MJX rollout on MuJoCo Warp.

warp-lang is optional for running sqevo (a 149 MB wheel) and part of the test extra: the
rollout tests run on Warp's CPU backend (and skip on a machine where it is missing); the config
and install checks always run.
"""

from __future__ import annotations

import types

import jax
import numpy as np
import pytest

from sqevo import config, encoders, sim
from sqevo.config import ConfigError
from sqevo.sim import bucket as bucket_mod
from tests.helpers import index, random_genomes
from tests.sim.conftest import stack, two_wheeler

# short closed-loop runs of 4 rows
WARP = ["sim.backend=mjx", "sim.duration=0.5", "sim.batch_sizes=[4]"]
ITER15_4 = ["sim.solver_iterations=15", "sim.ls_iterations=4"]  # preset=gpu's solver


@pytest.mark.parametrize(
    "override",
    ["sim.solver_first_pass=3", "sim.solver_fixed_iterations=true"],
)
def test_mjx_impl_warp_refuses_the_jax_engines_own_solver_settings(override):
    with pytest.raises(ConfigError, match="sim.mjx_impl: warp has its own Newton loop"):
        config.load(["sim.mjx_impl=warp", override])
    with pytest.raises(ConfigError, match="sim.mjx_impl: got 'cuda'; allowed: jax or warp"):
        config.load(["sim.mjx_impl=cuda"])


def test_mjx_impl_warp_without_warp_lang_says_what_to_install(monkeypatch):
    from mujoco.mjx import warp as mjx_warp

    monkeypatch.setattr(mjx_warp, "WARP_INSTALLED", False)
    cfg = config.load([*WARP, "sim.mjx_impl=warp"])
    spec = bucket_mod.specs_of(stack(two_wheeler()), cfg)
    with pytest.raises(
        RuntimeError, match=r"needs NVIDIA's warp-lang: pip install 'mujoco-mjx\[warp\]"
    ):
        bucket_mod.build_bucket(spec, "flat", cfg)


@pytest.mark.parametrize("entry", ["train", "study"])
def test_preset_gpu_without_warp_lang_stops_before_writing_anything(
    monkeypatch, tmp_path, caplog, entry
):
    """preset=gpu runs MuJoCo Warp, an optional dependency: without it a run or a study is
    refused on its command line, in one line that says what to install, and writes nothing."""
    from mujoco.mjx import warp as mjx_warp

    from sqevo import study, train

    monkeypatch.setattr(mjx_warp, "WARP_INSTALLED", False)
    out = tmp_path / "out"
    argv = ["preset=gpu", "budget=4", f"out={out}"]
    assert (train if entry == "train" else study).main(argv) == 2
    (line,) = [r.getMessage() for r in caplog.records if r.levelname == "ERROR"]
    assert "needs NVIDIA's warp-lang: pip install 'mujoco-mjx[warp]==3.17.0'" in line
    assert "preset=gpu_jax" in line and "\n" not in line
    assert not out.exists()


@pytest.fixture(scope="module")
def designs(decode_batch):
    """Three random SQ-CPPN designs (the third has eight castors) and the two-wheeler."""
    morphs = decode_batch(random_genomes(jax.random.key(5), 3))
    return jax.tree.map(lambda a, b: np.concatenate([a, b[None]]), morphs, two_wheeler())


# flat costs two more compiled rollouts (≈ 40 s cold); the eight-castor test below compares
# MuJoCo Warp with the C engine on flat at preset=gpu's solver
@pytest.mark.parametrize("env", [pytest.param("flat", marks=pytest.mark.slow), "cracks"])
def test_the_rollout_on_mujoco_warp_follows_the_c_engine(designs, env):
    """Same designs, same keys, the controller in the loop, MuJoCo's default solver: MuJoCo
    Warp's trajectories follow the C engine's (the fidelity gate's reference engine) over 0.5 s,
    to float32 solver differences on flat (seen: <= 0.08 mm) and to millimetres on cracks, where
    each engine makes its own height-field contacts (seen: <= 1.8 mm)."""
    pytest.importorskip("warp")
    keys = jax.random.split(jax.random.key(2), 4)
    cfg = config.load([*WARP, "sim.component_buckets=[8]", "sim.mjx_impl=warp"])
    warp = sim.evaluate(designs, env, keys, cfg)
    c = sim.evaluate(designs, env, keys, config.load([*WARP, "sim.backend=mujoco"]))
    np.testing.assert_array_equal(np.asarray(warp.unstable), np.asarray(c.unstable))
    np.testing.assert_array_equal(np.asarray(warp.visited), np.asarray(c.visited))
    atol = 1e-3 if env == "flat" else 5e-3
    np.testing.assert_allclose(np.asarray(warp.final_pos), np.asarray(c.final_pos), atol=atol)


# MJX's own engine costs a compiled rollout per arena (≈ 13 s cold each): with the slow tests
@pytest.mark.slow
@pytest.mark.parametrize("env", ["flat", "cracks"])
def test_the_rollout_on_mujoco_warp_follows_mjx_own_engine(designs, env):
    """The same comparison against MJX's own engine: the two agree over 0.5 s to float32
    solver differences on flat (seen: <= 0.3 mm) and to a centimetre on cracks (seen: 4.6 mm
    apart, each within 3 mm of the C engine)."""
    pytest.importorskip("warp")
    keys = jax.random.split(jax.random.key(2), 4)
    own = sim.evaluate(designs, env, keys, config.load([*WARP, "sim.component_buckets=[8]"]))
    cfg = config.load([*WARP, "sim.component_buckets=[8]", "sim.mjx_impl=warp"])
    warp = sim.evaluate(designs, env, keys, cfg)
    np.testing.assert_array_equal(np.asarray(warp.unstable), np.asarray(own.unstable))
    atol = 1e-3 if env == "flat" else 1e-2
    np.testing.assert_allclose(np.asarray(warp.final_pos), np.asarray(own.final_pos), atol=atol)
    np.testing.assert_array_equal(np.asarray(warp.score), np.asarray(own.score))


def _eight_castors(designs):
    eight = index(designs, slice(2, 3))
    assert (np.asarray(eight.comp_type) == encoders.CASTOR).all()
    key = jax.random.split(jax.random.key(2), 4)[2:3]
    reference = sim.evaluate(eight, "flat", key, config.load([*WARP, "sim.backend=mujoco"]))
    return eight, key, reference


def test_at_the_gpu_solver_settings_mujoco_warp_keeps_an_eight_castor_robot_up(designs):
    """At Newton 15 / line search 4 (preset=gpu's) the eight-castor design ends where the C
    engine puts it, at the same settings and at MuJoCo's default 100 / 50 (0.038 m high)."""
    pytest.importorskip("warp")
    eight, key, reference = _eight_castors(designs)
    for backend in ("mujoco", "mjx"):  # the C engine at 15 / 4, and MuJoCo Warp
        impl = ["sim.mjx_impl=warp"] if backend == "mjx" else []
        cfg = config.load([*WARP, *ITER15_4, f"sim.backend={backend}", *impl])
        res = sim.evaluate(eight, "flat", key, cfg)
        np.testing.assert_allclose(
            np.asarray(res.final_pos), np.asarray(reference.final_pos), atol=1e-3
        )


@pytest.mark.slow  # MJX's own engine at 15 / 4: a compiled rollout of its own (≈ 12 s cold)
def test_at_the_gpu_solver_settings_mjx_own_engine_lets_the_eight_castor_robot_sink(designs):
    """Why preset=gpu runs MuJoCo Warp: at the same 15 / 4, MJX's own engine lets the
    eight-castor design sink 1.6 cm below where the C engine holds it in 0.5 s (seen on flat)."""
    eight, key, reference = _eight_castors(designs)
    own = sim.evaluate(eight, "flat", key, config.load([*WARP, *ITER15_4]))
    assert (
        float(np.asarray(own.final_pos)[0, 2]) < float(np.asarray(reference.final_pos)[0, 2]) - 0.01
    )


def test_a_robot_on_mujoco_warp_moves_the_same_alone_and_in_a_batch(designs):
    """MuJoCo Warp pools contacts over the batch: while the pool holds them all, a robot's
    motion must not depend on which robots share its batch (robot 1 with three copies of
    itself, against its row among three other designs; an overflowing pool is flagged, the
    next test)."""
    pytest.importorskip("warp")
    cfg = config.load([*WARP, *ITER15_4, "sim.component_buckets=[8]", "sim.mjx_impl=warp"])
    keys = jax.random.split(jax.random.key(2), 4)
    batch = sim.evaluate(designs, "flat", keys, cfg)
    alone = sim.evaluate(index(designs, slice(1, 2)), "flat", keys[1:2], cfg)
    np.testing.assert_allclose(
        np.asarray(alone.final_pos)[0], np.asarray(batch.final_pos)[1], atol=1e-6
    )
    np.testing.assert_array_equal(np.asarray(alone.visited)[0], np.asarray(batch.visited)[1])


def test_buckets_of_other_designs_share_one_program_on_mujoco_warp(decode_batch):
    """A compiled rollout is keyed on the model's static fields: on MuJoCo Warp one of them
    (dof_length) varied with the morphology, so every job compiled anew until it was
    canonicalised (as MJX's own engine's height-field windows are)."""
    pytest.importorskip("warp")
    cfg = config.load([*WARP, "sim.mjx_impl=warp"])
    morphs = decode_batch(random_genomes(jax.random.key(9), 16))
    specs = [s for s in bucket_mod.specs_of(morphs, cfg) if len(s.slots) == 8][:4]
    assert len(specs) == 4
    a = bucket_mod.build_bucket(specs[:2], "cracks", cfg)
    b = bucket_mod.build_bucket(specs[2:], "cracks", cfg)
    assert not np.array_equal(np.asarray(a.model.body_mass), np.asarray(b.model.body_mass))
    assert jax.tree.structure(a.model) == jax.tree.structure(b.model)
    # and one data template, built on the host once (a study's every job would rebuild it)
    from sqevo.sim import rollout
    from sqevo.sim.closed_loop import rollout_shape

    shape = rollout_shape(8, cfg)
    assert rollout.data_template(a, "cracks", shape, 2) is rollout.data_template(
        b, "cracks", shape, 2
    )


def test_mujoco_warp_captures_its_own_graphs_on_a_gpu_and_none_on_a_cpu(monkeypatch):
    """MJX picks MuJoCo Warp's graph mode from the device a model is put on; sqevo puts it on
    the host, so it names the mode of the rollout's devices. On a GPU "JAX" hands Warp's
    kernels to XLA's command buffer, which MuJoCo Warp does not support (seen on an H200: the
    rollout failed, or ran its kernels one launch at a time)."""
    assert bucket_mod.warp_graph_mode("gpu") == "WARP"
    assert bucket_mod.warp_graph_mode("gpu", "warp_staged") == "WARP_STAGED"
    assert bucket_mod.warp_graph_mode("cpu", "warp_staged") == "JAX"
    with pytest.raises(ConfigError, match="sim.warp_graph: got 'jax'"):
        config.load(["sim.warp_graph=jax"])
    pytest.importorskip("warp")
    from mujoco.mjx import warp as mjx_warp

    cfg = config.load([*WARP, "sim.mjx_impl=warp"])
    b = bucket_mod.build_bucket([sim.spec_of(two_wheeler(), cfg)], "flat", cfg)
    assert b.model.opt._impl.graph_mode == mjx_warp.types.GraphMode.JAX  # this CPU
    # the platform is read from the rollout's devices: a mesh of one (pretend) GPU
    gpu = types.SimpleNamespace(size=1, devices=np.array([types.SimpleNamespace(platform="gpu")]))
    monkeypatch.setattr(bucket_mod.devices, "robot_mesh", lambda cfg: gpu)
    b = bucket_mod.build_bucket([sim.spec_of(two_wheeler(), cfg)], "flat", cfg)
    assert b.model.opt._impl.graph_mode == mjx_warp.types.GraphMode.WARP
    staged = bucket_mod._put(b.mj_model, "warp", "gpu", "warp_staged_ex")
    assert staged.opt._impl.graph_mode == mjx_warp.types.GraphMode.WARP_STAGED_EX


def test_the_graph_mode_setting_reaches_warps_compiled_calls(monkeypatch):
    """sim.warp_graph is read by the FFI call inside the compiled rollout: run as if this CPU
    were a GPU, Warp's CPU call refuses the staged mode by name."""
    pytest.importorskip("warp")
    from jax.errors import JaxRuntimeError

    monkeypatch.setattr(bucket_mod, "warp_graph_mode", lambda platform, choice: choice.upper())
    cfg = config.load([*WARP, "sim.mjx_impl=warp", "sim.warp_graph=warp_staged"])
    keys = jax.random.split(jax.random.key(0), 1)
    with pytest.raises(JaxRuntimeError, match="WARP_STAGED is not supported for JAX CPU FFI"):
        jax.block_until_ready(sim.evaluate(stack(two_wheeler()), "flat", keys, cfg).score)


def test_a_robot_whose_contacts_overflow_on_mujoco_warp_is_flagged(designs):
    """With one contact a robot MuJoCo Warp drops the rest and robots sink through the floor
    (seen: to z = -0.95 m in 0.5 s); the rollout flags them like unstable ones (score 0)."""
    pytest.importorskip("warp")
    keys = jax.random.split(jax.random.key(2), 4)
    base = [*WARP, *ITER15_4, "sim.component_buckets=[8]", "sim.mjx_impl=warp"]
    full = sim.evaluate(designs, "flat", keys, config.load(base))
    starved = sim.evaluate(designs, "flat", keys, config.load([*base, "sim.warp_contacts=1"]))
    assert not np.asarray(full.unstable).any()
    assert np.asarray(starved.unstable).all()
    np.testing.assert_array_equal(np.asarray(starved.score), 0.0)


def test_the_overflow_bits_are_mujoco_warps():
    pytest.importorskip("warp")
    from mujoco.mjx.third_party.mujoco_warp._src.types import OverflowType as O

    from sqevo.sim import rollout

    arrays = O.NEFC | O.NJMAX_NNZ | O.BROADPHASE | O.NARROWPHASE | O.CCD | O.HFIELD
    assert rollout._WARP_OVERFLOW == int(arrays)
    assert not rollout._WARP_OVERFLOW & (O.ITERATIONS | O.LS_ITERATIONS)


def test_warp_array_sizes_do_not_split_mjx_own_engines_programs():
    from sqevo.sim.closed_loop import rollout_shape

    jax_a = rollout_shape(8, config.load(["sim.warp_contacts=8"]))
    jax_b = rollout_shape(8, config.load(["sim.warp_rows=64"]))
    assert jax_a == jax_b
    warp_a = rollout_shape(8, config.load(["sim.mjx_impl=warp", "sim.warp_contacts=8"]))
    warp_b = rollout_shape(8, config.load(["sim.mjx_impl=warp"]))
    assert warp_a != warp_b and warp_a.warp_contacts == 8
