"""Config: overrides, presets, validation messages, YAML round trip."""

from __future__ import annotations

import dataclasses

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sqevo import config


def test_defaults_follow_spec():
    cfg = config.load([])
    assert cfg.env == "flat" and cfg.encoding == "sq_cppn" and cfg.algo == "mapelites"
    assert cfg.grid.size == 11 and cfg.grid.max_components == 8
    assert cfg.sim.duration == 1200.0  # 20 simulated minutes
    assert cfg.budget == 10_000
    assert config.variant_of(cfg) == "me2hk_s"


def test_overrides_with_dotted_keys_and_types():
    cfg = config.load(["env=flat", "encoding=sq_cppn", "sim.duration=5", "seed=3", "sim.dt=0.02"])
    assert cfg.sim.duration == 5.0 and isinstance(cfg.sim.duration, float)
    assert cfg.seed == 3 and cfg.sim.dt == 0.02
    cfg = config.load(["encoding=dual_cppn", "algo=ame", "grid.head_size=[3, 3, 1]"])
    assert cfg.encoding == "dual_cppn" and cfg.algo == "ame"
    assert cfg.grid.head_size == (3, 3, 1)
    assert config.load(["control.extended_model=false"]).control.extended_model is False
    assert config.load(["sim.dt=1e-3"]).sim.dt == 1e-3  # YAML 1.1 would read this as a string


def test_later_override_wins_and_variant_sets_algo_and_encoding():
    assert config.load(["seed=1", "seed=2"]).seed == 2
    for name, (algo, encoding) in config.variants().items():
        cfg = config.load([f"variant={name}"])
        assert (cfg.algo, cfg.encoding) == (algo, encoding)
        assert config.variant_of(cfg) == name


@pytest.mark.parametrize(
    "preset, physics",
    [
        # MuJoCo Warp at dt 0.025: the fastest setting that passed the gate on a GPU (2026-12-24)
        (
            "gpu",
            {
                "sim.backend": "mjx",
                "sim.mjx_impl": "warp",
                "sim.dt": 0.025,
                "sim.solver_iterations": 15,
                "sim.ls_iterations": 4,
            },
        ),
        # MJX's own engine, for a GPU machine without warp-lang (gated 2026-12-16)
        ("gpu_jax", {"sim.solver_iterations": 15, "sim.ls_iterations": 4, "sim.max_contacts": 24}),
    ],
)
def test_gpu_presets_are_the_gated_settings_and_change_only_physics(preset, physics):
    """The GPU presets carry the physics that passed the fidelity gate on a GPU
    (RESULTS.md); they must not touch the evolution or the score."""
    gpu, default = config.load([f"preset={preset}"]), config.load([])
    for key, value in physics.items():
        section, name = key.split(".")
        assert getattr(getattr(gpu, section), name) == value, key
    assert gpu.evo == default.evo and gpu.arena == default.arena and gpu.budget == default.budget
    restored = {key: getattr(default.sim, key.split(".")[1]) for key in physics}
    assert config.replace(gpu, restored) == default
    # presets compose: the paper's protocol with the GPU physics
    both = config.load(["preset=paper", f"preset={preset}"])
    assert both.sim.solver_iterations == 15
    assert both.sim.duration == config.load(["preset=paper"]).sim.duration


def test_presets_apply_before_plain_overrides():
    assert "smoke" in config.presets() and "paper" in config.presets()
    cfg = config.load(["sim.duration=7", "preset=smoke"])
    assert cfg.sim.duration == 7.0  # the explicit override beats the preset, whatever the order
    assert cfg.budget == config.load(["preset=smoke"]).budget < config.Config().budget


@pytest.mark.parametrize(
    "override, fragment",
    [
        ("env=moon", "env: got 'moon'; allowed: flat, cracks"),
        ("encoding=voxels", "allowed: sq_cppn, dual_cppn"),
        ("sim.nope=1", "unknown config key 'sim.nope'; allowed here: sim.duration, sim.dt"),
        ("nope=1", "unknown config key 'nope'"),
        ("sim.dt=-0.01", "sim.dt: got -0.01; allowed: > 0"),
        ("seed=1.5", "seed: got 1.5; allowed: an integer"),
        ("seed=true", "seed: got True; allowed: an integer"),
        ("sim.dt=fast", "sim.dt: got 'fast'; allowed: a number"),
        ("sim.dt=.nan", "sim.dt: got nan; allowed: a finite number"),
        ("grid.head_size=[3, 3]", "grid.head_size: got 2 items; allowed: exactly 3"),
        ("sim=1", "sim: is a section"),
        ("variant=me3", "variant: got 'me3'; allowed: me2hk_s, me2hk_c, mehk_s, mehk_c"),
        ("preset=huge", "preset: got 'huge'"),
        ("sq.size_min=2.0", "sq.size_min: must be < sq.size_max"),
        ("cppn.p_add_node=1.5", "cppn.p_add_node: got 1.5; allowed: in [0, 1]"),
        ("justtext", "not of the form key=value"),
    ],
)
def test_bad_overrides_name_the_key_and_what_is_allowed(override, fragment):
    with pytest.raises(config.ConfigError) as err:
        config.load([override])
    assert fragment in str(err.value)


def test_config_file_override(tmp_path):
    path = tmp_path / "run.yaml"
    path.write_text(config.dump(config.load(["seed=9", "env=cracks"])))
    cfg = config.load([f"config={path}", "seed=4"])
    assert cfg.env == "cracks" and cfg.seed == 4
    with pytest.raises(config.ConfigError, match="no such file"):
        config.load([f"config={tmp_path / 'missing.yaml'}"])


def test_config_is_hashable_and_frozen():
    cfg = config.load([])
    hash(cfg)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.seed = 3  # type: ignore[misc]


def test_describe_documents_every_key():
    text = config.describe()
    for line in text.splitlines():
        key, _, doc = line.partition("#")
        assert doc.strip(), f"undocumented config key: {key}"
    assert "sim.dt = 0.01" in text


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    env=st.sampled_from(["flat", "cracks"]),
    variant=st.sampled_from(sorted(config.variants())),
    dt=st.floats(1e-4, 0.05, allow_nan=False),
    eps_c=st.floats(0.0, 1.0, allow_nan=False),
    radius=st.lists(st.floats(0.1, 3.0), min_size=4, max_size=4),
)
def test_dump_then_load_is_identity(seed, env, variant, dt, eps_c, radius):
    cfg = config.load(
        [
            f"seed={seed}",
            f"env={env}",
            f"variant={variant}",
            f"sim.dt={dt!r}",
            f"control.eps_c={eps_c!r}",
            f"grid.component_radius={radius!r}",
        ]
    )
    assert config.loads(config.dump(cfg)) == cfg


def test_replace_sets_dotted_keys_like_the_command_line():
    base = config.load([])
    cfg = config.replace(base, {"sim.dt": 0.005, "sim.devices": 2, "env": "cracks"})
    assert (cfg.sim.dt, cfg.sim.devices, cfg.env) == (0.005, 2, "cracks")
    assert cfg == config.load(["sim.dt=0.005", "sim.devices=2", "env=cracks"])
    assert base.sim.dt == 0.01  # the original is untouched
    with pytest.raises(config.ConfigError, match="unknown config key 'sim.dtt'"):
        config.replace(base, {"sim.dtt": 1})
    with pytest.raises(config.ConfigError, match="sim.dt: got -1.0"):
        config.replace(base, {"sim.dt": -1.0})
