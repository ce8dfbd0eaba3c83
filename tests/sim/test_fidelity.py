"""The fidelity gate (sqevo/sim/fidelity.py): its reference, its statistics, its failures."""

from __future__ import annotations

import numpy as np
import pytest

from sqevo import config, genome
from sqevo.sim import fidelity

CFG = config.load([])


def test_ks_statistic_matches_hand_computed_values():
    assert fidelity.ks_statistic([1, 2, 3], [1, 2, 3]) == 0.0
    assert fidelity.ks_statistic([0, 0], [1, 1]) == 1.0
    # CDFs of {1,2,3,4} and {3,4,5,6}: the largest gap is at 2 (0.5 against 0)
    assert fidelity.ks_statistic([1, 2, 3, 4], [3, 4, 5, 6]) == 0.5


@pytest.fixture(scope="module")
def reference():
    return fidelity.load_reference()


@pytest.fixture(scope="module")
def robots():
    return fidelity.designs(CFG)


def test_the_stored_set_is_the_one_the_code_draws(reference, robots):
    """The reference file and the selection rule agree: same robots, every encoding and
    component count, ``PER_COUNT`` of each."""
    _, rows = robots
    assert [r[0] for r in rows] == list(reference["encoding"])
    assert [r[1] for r in rows] == list(reference["components"])
    assert [r[2] for r in rows] == list(reference["pool_index"])
    for encoding in genome.ENCODINGS:
        counts = [r[1] for r in rows if r[0] == encoding]
        assert sorted(set(counts)) == list(range(CFG.grid.max_components + 1))
        assert all(counts.count(k) == fidelity.PER_COUNT for k in set(counts))
    ref_cfg = config.loads(str(reference["config"]))
    assert ref_cfg.sim.backend == "mujoco" and ref_cfg.sim.dt == CFG.sim.dt / 2
    assert ref_cfg.sim.duration == fidelity.DURATION


def test_reference_robots_do_explore_and_the_noise_seed_matters(reference):
    tiles = CFG.arena.tiles**2
    for env in fidelity.reference_envs(reference):
        s0, s1 = reference[f"seed0_{env}_score"], reference[f"seed1_{env}_score"]
        assert (s0 * tiles).max() >= 4  # some robots leave their start tiles
        assert not reference[f"seed0_{env}_unstable"].any()
        # the scores are tile counts, and the two noise seeds give different ones for some
        np.testing.assert_allclose(s0 * tiles, np.round(s0 * tiles), atol=1e-4)
        assert (s0 != s1).any()
        path = reference[f"seed0_{env}_path"]
        assert path.max() > 1.0 and (path > 0.1).sum() >= 8  # metres: many robots move


@pytest.fixture(scope="module")
def default_c(robots):
    cfg = config.replace(CFG, {"sim.backend": "mujoco", "sim.duration": fidelity.DURATION})
    return fidelity.evaluate_set(robots[0], cfg, seed=0)


def test_the_run_timestep_on_the_c_engine_passes_the_gate(default_c, reference):
    results = fidelity.compare(default_c, reference, CFG.arena.tiles)
    assert all(r.passed for r in results), [r.line() for r in results]


def test_the_gate_fails_a_setting_that_changes_what_robots_do(robots, reference):
    """Negative control: servos with a fifth of their gain make a different robot; the gate must
    say so. (A fifth of the torque limit does not: the limits rarely bind, and that setting
    passed the gate.)"""
    cfg = config.replace(
        CFG,
        {
            "sim.backend": "mujoco",
            "sim.duration": fidelity.DURATION,
            "robot.wheel_kv": CFG.robot.wheel_kv / 5,
            "robot.limb_kp": CFG.robot.limb_kp / 5,
        },
    )
    wrong = fidelity.evaluate_set(robots[0], cfg, seed=0, envs=("flat",))
    results = fidelity.compare(wrong, reference, CFG.arena.tiles, envs=("flat",))
    assert not any(r.passed for r in results), [r.line() for r in results]


def test_a_reference_compared_with_itself_passes_and_a_shift_fails(reference):
    tiles = CFG.arena.tiles
    fields = ("score", "unstable", "path")
    envs = fidelity.reference_envs(reference)
    same = {f"{e}_{f}": reference[f"seed0_{e}_{f}"] for e in envs for f in fields}
    results = fidelity.compare(same, reference, tiles)
    assert all(r.passed and all(c.ks == 0 for c in r.checks) for r in results)
    shifted = dict(same)
    for e in envs:
        shifted[f"{e}_score"] = same[f"{e}_score"] + 6 / tiles**2  # six more tiles for all
    assert not any(r.passed for r in fidelity.compare(shifted, reference, tiles))
    unstable = dict(same)
    unstable["flat_unstable"] = same["flat_unstable"].copy()
    unstable["flat_unstable"][0] = True
    assert not fidelity.compare(unstable, reference, tiles)[0].passed


def test_the_check_at_scale_counts_blow_ups_and_fails_a_setting_that_makes_them():
    # the C engine, 16 random designs for 1 s: the run's physics keeps them all; hinges with a
    # 5000th of their armature let light limbs blow up (22 of 64 random cracks designs in 2 s)
    designs = fidelity.scale_designs(CFG, 16)
    assert len(designs.comp_type) == 16
    np.testing.assert_array_equal(designs.comp_type, fidelity.scale_designs(CFG, 16).comp_type)
    cfg = config.replace(CFG, {"sim.backend": "mujoco"})
    (ok,) = fidelity.stability_at_scale(cfg, ("cracks",), robots=16, duration=1.0)
    assert ok.unstable == 0 and ok.passed, ok.line()
    weak = config.replace(cfg, {"robot.armature": 1e-6})
    (bad,) = fidelity.stability_at_scale(weak, ("cracks",), robots=16, duration=1.0)
    assert bad.unstable >= 2 and not bad.passed, bad.line()  # 2 of 16 is over 1%
    # the bound is a share: 5 of 512 pass at 1%, 6 do not
    assert fidelity.ScaleResult("flat", 512, 20.0, 5, 0.01).passed
    assert not fidelity.ScaleResult("flat", 512, 20.0, 6, 0.01).passed
    with pytest.raises(ValueError, match="robots"):
        fidelity.scale_designs(CFG, 0)
    with pytest.raises(ValueError, match="max_share"):
        fidelity.stability_at_scale(cfg, ("cracks",), robots=16, max_share=5.0)
    with pytest.raises(ValueError, match="env"):
        fidelity.stability_at_scale(cfg, ("moon",), robots=16)
    with pytest.raises(ValueError, match="robots"):
        fidelity.ScaleResult("flat", 0, 20.0, 0, 0.01)


def test_the_check_at_scale_draws_the_set_of_its_version():
    # the 512 designs are versioned like the 36: a change in the draw (JAX's PRNG, the genome
    # or the decoder) must bump fidelity.VERSION, not pass silently; their component counts
    from sqevo.sim.bucket import bucket_sizes

    counts = bucket_sizes(np.asarray(fidelity.scale_designs(CFG).comp_type))
    assert fidelity.VERSION == 1
    assert np.bincount(counts, minlength=9).tolist() == [49, 3, 6, 3, 4, 6, 2, 1, 438]
