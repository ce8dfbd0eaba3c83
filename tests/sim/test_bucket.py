"""Buckets: random designs of every component count stack into one batched model (host only)."""

from __future__ import annotations

import dataclasses
import os

import jax
import mujoco
import numpy as np
import pytest

from sqevo import config, encoders, sim
from sqevo.sim import bucket as bucket_mod
from sqevo.sim import robot
from sqevo.sim.closed_loop import controller_io
from tests.helpers import random_genomes
from tests.sim.conftest import SIM_CFG, two_wheeler


@pytest.fixture(scope="module")
def pool(decode_batch):
    # 256 of each encoding, drawn and decoded in the 1024-design programs other files compile
    # too (a program per batch size: a 256 draw and decode of its own cost ~20 s on two cores)
    sq = decode_batch(random_genomes(jax.random.key(0), 1024, encoding="sq_cppn"))
    dual = decode_batch(random_genomes(jax.random.key(1), 1024, encoding="dual_cppn"))
    return jax.tree.map(lambda a, b: np.concatenate([a[:256], b[:256]]), sq, dual)


@pytest.mark.parametrize("env", ["flat", "cracks"])
def test_random_designs_of_each_component_count_share_one_structure(pool, env):
    specs = bucket_mod.specs_of(pool, SIM_CFG)
    counts = bucket_mod.bucket_sizes(pool.comp_type)
    treedefs = {}
    for k in range(SIM_CFG.grid.max_components + 1):
        idx = np.flatnonzero(counts == k)
        # both encodings in one bucket where the pool has them
        idx = np.concatenate([idx[idx < 256][:3], idx[idx >= 256][:3]])
        if len(idx) == 0:
            continue
        b = bucket_mod.build_bucket([specs[i] for i in idx], env, SIM_CFG)
        size = bucket_mod.padded_size(len(idx), SIM_CFG)
        assert b.n_real == len(idx) and b.in_select.shape == (size, 16)
        assert b.model.body_mass.shape[0] == size
        assert b.out_channel.shape == (size, 2 * k)
        if size > len(idx):  # the padded rows repeat the first robot, in every batched field
            batched = jax.tree.map(
                lambda x, a: x if a is not None else None,
                b.model,
                b.in_axes,
                is_leaf=lambda x: x is None,
            )
            for leaf in jax.device_get(jax.tree.leaves(batched)):
                for row in range(len(idx), size):
                    np.testing.assert_array_equal(leaf[row], leaf[0])
        # the height-field window of each geom: the skids' own radius, a wheel's for the rest
        names = [bucket_mod._name(b.model, a) for a in b.model.name_geomadr]
        window = dict(zip(names, b.model._impl.geom_rbound_hfield, strict=True))
        assert window["skid0"] == 0.5 * SIM_CFG.grid.voxel_size
        assert (
            k == 0
            or window["c0_tip"] == max(SIM_CFG.grid.component_radius) * SIM_CFG.grid.voxel_size
        )
        treedefs[k] = jax.tree.structure(b.in_axes)
    assert len(treedefs) >= 6


@pytest.mark.parametrize("env", ["flat", "cracks"])
def test_the_bucket_holds_what_mjx_put_model_gives_for_each_robot(pool, env):
    # build_bucket converts only its first robot with mjx.put_model and reads the others from
    # MuJoCo's arrays: every leaf must equal the stack of each robot's own conversion, in value,
    # dtype and weak type (a cast that differs would change the compiled program or the physics)
    specs = bucket_mod.specs_of(pool, SIM_CFG)
    idx = np.flatnonzero(bucket_mod.bucket_sizes(pool.comp_type) == 5)
    idx = np.concatenate([idx[idx < 256][:3], idx[idx >= 256][:3]])  # both encodings
    b = bucket_mod.build_bucket([specs[i] for i in idx], env, SIM_CFG)
    each = [bucket_mod._put(robot.compile_model(specs[i], env, SIM_CFG)) for i in idx]
    windows = bucket_mod._hfield_windows(each[0], SIM_CFG)
    each = [bucket_mod._canonical_statics(m, windows) for m in each]
    assert len(idx) >= 4
    for m in each:  # every robot's own conversion has the bucket's static fields
        assert jax.tree.structure(m) == jax.tree.structure(b.model)
    flat = [jax.tree_util.tree_flatten_with_path(m)[0] for m in each]
    n_batched = 0
    for j, (path, leaf) in enumerate(jax.tree_util.tree_flatten_with_path(b.model)[0]):
        name = jax.tree_util.keystr(path)
        ref = flat[0][j][1]
        if name in bucket_mod.BATCHED_FIELDS:
            n_batched += 1
            want = np.stack([np.asarray(f[j][1]) for f in flat])
            got = np.asarray(leaf)[: len(idx)]
        else:  # shared: every robot's own conversion holds the bucket's value
            want, got = np.asarray(ref), np.asarray(leaf)
            for f in flat[1:]:
                np.testing.assert_array_equal(np.asarray(f[j][1]), got, err_msg=name)
        assert got.dtype == want.dtype, name
        np.testing.assert_array_equal(got, want, err_msg=name)
        assert getattr(leaf, "weak_type", False) == getattr(ref, "weak_type", False), name
    assert n_batched == len(bucket_mod.BATCHED_FIELDS)
    # a field outside BATCHED_FIELDS that differs is named, not silently taken from robot 0
    odd = robot.compile_model(specs[idx[1]], env, SIM_CFG)
    odd.geom_margin[0] += 1e-3
    first = robot.compile_model(specs[idx[0]], env, SIM_CFG)
    with pytest.raises(ValueError, match="geom_margin differs between robots 0 and 1"):
        bucket_mod._stack([first, odd], SIM_CFG)
    odd = robot.compile_model(specs[idx[1]], env, SIM_CFG)
    odd.opt.o_margin += 1e-3  # an option field put_model copies into its own option class
    with pytest.raises(ValueError, match="opt.o_margin differs"):
        bucket_mod._stack([first, odd], SIM_CFG)


def test_models_compiled_on_several_threads_are_the_models_compiled_one_by_one(pool):
    specs = bucket_mod.specs_of(jax.tree.map(lambda a: a[:12], pool), SIM_CFG)

    def mjb(model):  # the whole compiled model as MuJoCo's binary format
        buf = np.zeros(mujoco.mj_sizeModel(model), np.uint8)
        mujoco.mj_saveModel(model, None, buf)
        return buf.tobytes()

    for env in ("flat", "cracks"):
        one = robot.compile_models(specs, env, config.replace(SIM_CFG, {"sim.threads": 1}))
        four = robot.compile_models(specs, env, config.replace(SIM_CFG, {"sim.threads": 4}))
        assert [mjb(m) for m in four] == [mjb(m) for m in one]
        assert [mjb(m) for m in one] == [mjb(robot.compile_model(s, env, SIM_CFG)) for s in specs]


# JAX warns on any fork of a process with its threads; the child here only reads a cache
# count and exits, touching neither JAX nor a lock
@pytest.mark.filterwarnings("ignore:os.fork\\(\\) was called:RuntimeWarning")
def test_a_forked_child_starts_its_own_build_pool():
    # a child inherits the parent's pool object without its threads: work sent to it would
    # never run, so the child must start afresh
    from sqevo.sim.robot import mjcf

    mjcf._build_pool(2)
    pid = os.fork()
    if pid == 0:  # the child: report and leave at once
        os._exit(0 if mjcf._build_pool.cache_info().currsize == 0 else 1)
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0


def test_padded_sizes():
    assert [bucket_mod.padded_size(n, SIM_CFG) for n in (1, 4, 5, 16, 17, 4096, 4097)] == [
        4,
        4,
        16,
        16,
        64,
        4096,
        8192,
    ]


def test_bucket_keys_raise_counts_to_the_next_configured_level():
    comp_type = np.zeros((6, 8), np.int8)
    for row, k in enumerate((0, 3, 4, 5, 7, 8)):
        comp_type[row, :k] = encoders.WHEEL

    def keys(levels):
        cfg = config.replace(SIM_CFG, {"sim.component_buckets": levels})
        return bucket_mod.bucket_keys(comp_type, cfg)

    np.testing.assert_array_equal(keys(()), [0, 3, 4, 5, 7, 8])  # one bucket per count
    np.testing.assert_array_equal(keys((8,)), [8] * 6)
    np.testing.assert_array_equal(keys((4, 8)), [4, 4, 4, 8, 8, 8])
    np.testing.assert_array_equal(keys((4,)), [4, 4, 4, 5, 7, 8])  # above every level: own
    with pytest.raises(config.ConfigError, match="component_buckets"):
        config.load(["sim.component_buckets=[8, 4]"])


def _drive(model, steps=200):
    data = mujoco.MjData(model)
    data.ctrl[[2, 4]] = (8.0, -3.0)  # the two wheels' speed targets, unequal: the robot turns
    for _ in range(steps):
        mujoco.mj_step(model, data)
    return data


def test_inert_slots_weigh_nothing_and_leave_the_physics_unchanged():
    # a two-wheeler (4 components) padded to 8 slots: the same mass, the padding's hinges stay
    # exactly at rest, and the robot moves as unpadded (C engine, float64) over 2 s of driving
    spec = sim.spec_of(two_wheeler(), SIM_CFG)
    padded = robot.pad_slots(spec, 8, SIM_CFG)
    assert len(padded.slots) == 8 and len(spec.slots) == 4
    plain_m = robot.compile_model(spec, "flat", SIM_CFG)
    pad_m = robot.compile_model(padded, "flat", SIM_CFG)
    assert pad_m.nv == plain_m.nv + 8 and pad_m.nu == plain_m.nu + 8
    assert pad_m.body_subtreemass[1] == pytest.approx(plain_m.body_subtreemass[1], rel=1e-12)
    plain, pad = _drive(plain_m), _drive(pad_m)
    moved = np.linalg.norm(plain.qpos[:2] - mujoco.MjData(plain_m).qpos[:2])
    assert moved > 0.05  # it drove somewhere
    nq = plain_m.nq
    np.testing.assert_allclose(pad.qpos[:nq], plain.qpos, atol=1e-9, rtol=0)
    assert np.all(pad.qpos[nq:] == 0) and np.all(pad.qvel[plain_m.nv :] == 0)
    # the controller never sees or drives a padding slot
    sel, out, _ = controller_io(padded, SIM_CFG)
    sel0, out0, _ = controller_io(spec, SIM_CFG)
    np.testing.assert_array_equal(sel, sel0)
    np.testing.assert_array_equal(out[:8], out0)
    assert np.all(out[8:] == -1)
    # a check that can fail: the same slots with their 1 kg placeholder masses kept
    massive = [dataclasses.replace(s, kind=encoders.SENSOR) for s in padded.slots[4:]]
    heavy = dataclasses.replace(padded, slots=spec.slots + massive)
    other = _drive(robot.compile_model(heavy, "flat", SIM_CFG))
    assert np.abs(other.qpos[:3] - plain.qpos[:3]).max() > 1e-4
