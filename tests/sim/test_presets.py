"""Every physics setting a preset makes reaches the models both engines step (CPU, no rollout)."""

from __future__ import annotations

from importlib import resources

import numpy as np
import pytest
import yaml
from mujoco import mjx

from sqevo import config, sim
from sqevo.sim import bucket as bucket_mod
from sqevo.sim.robot import compile_model
from tests.sim.conftest import two_wheeler

# what each physics key sets in a MuJoCo model (C, and the MJX model put from it)
PHYSICS = {
    "dt": lambda m: float(np.asarray(m.opt.timestep).ravel()[0]),
    "solver_iterations": lambda m: int(m.opt.iterations),
    "ls_iterations": lambda m: int(m.opt.ls_iterations),
    "solver_tolerance": lambda m: float(np.asarray(m.opt.tolerance).ravel()[0]),
}
# sim keys that are not model fields: what is simulated, not how
NOT_PHYSICS = {"duration", "trajectory_every", "batch_sizes", "backend", "component_buckets"}


def _contacts(model) -> int:
    return int(mjx.make_data(model).contact.dist.shape[0])


@pytest.mark.parametrize("name", config.presets())
def test_every_physics_setting_of_a_preset_reaches_the_simulated_models(name):
    raw = yaml.safe_load((resources.files("sqevo") / "presets" / f"{name}.yaml").read_text())
    keys = set((raw or {}).get("sim", {}))
    unknown = keys - set(PHYSICS) - NOT_PHYSICS - {"max_contacts", "mjx_impl"}
    assert not unknown, f"preset {name} sets sim.{unknown} with no check here: add one"
    cfg = config.load([f"preset={name}", "sim.backend=mjx"])
    from mujoco.mjx import warp as mjx_warp

    if cfg.sim.mjx_impl == "warp" and not mjx_warp.WARP_INSTALLED:
        # MuJoCo Warp is optional: the other settings are checked on MJX's own models (the
        # engine itself in tests/sim/test_warp.py; the test extra installs warp-lang)
        cfg = config.replace(cfg, {"sim.mjx_impl": "jax"})
        keys -= {"mjx_impl"}
    spec = sim.spec_of(two_wheeler(), cfg)
    c_model = compile_model(spec, "flat", cfg)
    mjx_model = bucket_mod.build_bucket([spec], "flat", cfg).model
    if "mjx_impl" in keys:  # the bucket's model is the engine's: MuJoCo Warp's or MJX's own
        assert mjx_model.impl.name == cfg.sim.mjx_impl.upper()
    for key in keys & set(PHYSICS):
        want = getattr(cfg.sim, key)
        assert PHYSICS[key](c_model) == pytest.approx(want), key
        assert PHYSICS[key](mjx_model) == pytest.approx(want), key
    if "max_contacts" in keys:
        cap = cfg.sim.max_contacts
        assert c_model.numeric("max_contact_points").data[0] == cap
        # MJX sizes its contact arrays by the cap (on the cracks height field, where a robot
        # has more candidate contacts than that): the compiled step handles fewer contacts
        capped = compile_model(spec, "cracks", cfg)
        uncapped = compile_model(spec, "cracks", config.replace(cfg, {"sim.max_contacts": 0}))
        assert _contacts(capped) < _contacts(uncapped), (_contacts(capped), _contacts(uncapped))
