"""One robot as MJCF: its bodies, joints, geoms, actuators and sensors, standing in an arena,
and the compiled MuJoCo model both engines simulate."""

from __future__ import annotations

import concurrent.futures
import functools
import os
from collections.abc import Sequence
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from sqevo.config import Config
from sqevo.sim.arena import FLOOR, WALL, arena_xml, start_xy
from sqevo.sim.robot.slots import INERT, RobotSpec, spec_of
from sqevo.types import ArrayLike

if TYPE_CHECKING:
    from sqevo.encoders import Morphology

__all__ = ["compile_model", "compile_models", "robot_xml", "scene_xml", "to_mjcf"]


def _v(a: ArrayLike | tuple[float, ...]) -> str:
    return " ".join(f"{float(x):.9g}" for x in np.asarray(a).reshape(-1))


def robot_xml(
    spec: RobotSpec, cfg: Config, pos: tuple[float, float, float], visual_boxes: bool = True
) -> tuple[str, str, str]:
    """MJCF fragments (worldbody, actuator, sensor) of one robot placed with its frame at ``pos``.

    ``visual_boxes=False`` leaves out the chassis boxes. They touch nothing, carry no mass (the
    chassis has an explicit inertial) and are invisible to the robot's own rangefinders (a
    ray ignores the body of its site), so the physics is the same without them; the batched
    simulator leaves them out because their number differs from robot to robot.
    """
    vs = cfg.grid.voxel_size
    g = cfg.grid.size
    rc = cfg.robot
    inertia = spec.inertia
    lines = [
        f'<body name="chassis" pos="{_v(pos)}">',
        '<freejoint name="root"/>',
        f'<inertial pos="{_v(spec.com)}" mass="{spec.mass:.9g}" '
        f'fullinertia="{_v(inertia[[0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]])}"/>',
    ]
    for b, (lo, hi) in enumerate(spec.boxes if visual_boxes else []):
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        centre = ((lo + hi) / 2 - np.array([g / 2, g / 2, 0])) * vs
        half = (hi - lo) / 2 * vs
        lines.append(
            f'<geom name="box{b}" type="box" pos="{_v(centre)}" size="{_v(half)}" '
            'contype="0" conaffinity="0" mass="0" rgba="0.9 0.6 0.2 1" group="1"/>'
        )
    for k, centre in enumerate(spec.skids):
        lines.append(
            f'<geom name="skid{k}" type="sphere" pos="{_v(centre)}" size="{spec.skid_radius:.9g}" '
            f'contype="0" conaffinity="{FLOOR}" mass="0" friction="{rc.friction:g} 0.005 0.0001" '
            'rgba="0.3 0.3 0.3 1" group="2"/>'
        )
    lines.append(
        f'<geom name="bumper" type="sphere" pos="{_v(spec.bumper_pos)}" '
        f'size="{spec.bumper_radius:.9g}" '
        f'contype="0" conaffinity="{WALL}" mass="0" rgba="0 0 0 0" group="3"/>'
    )
    actuators, sensors = [], []
    for i, s in enumerate(spec.slots):
        lines.append(
            f'<site name="c{i}_site" pos="{_v(s.site_pos)}" quat="{_v(s.site_quat)}" size="0.004"/>'
        )
        sensors.append(
            f'<rangefinder name="c{i}_range" site="c{i}_site" cutoff="{rc.sensor_range:g}"/>'
        )
    for i, s in enumerate(spec.slots):
        joint = f'armature="{rc.armature:g}" damping="{rc.damping:g}"'
        # every slot has a capsule so all slots share one structure; non-limbs get a stub
        leg_to = s.leg_to if np.linalg.norm(s.leg_to) > 1e-3 else np.array([0.0, 0.0, 1e-3])
        lines += [
            f'<body name="c{i}a" pos="{_v(s.body_pos)}" quat="{_v(s.body_quat)}">',
            f'<joint name="c{i}_j1" type="hinge" axis="0 0 1" {joint}/>',
            f'<inertial pos="0 0 0" mass="{s.mass_a:.9g}" diaginertia="1e-6 1e-6 1e-6"/>',
            f'<body name="c{i}b">',
            f'<joint name="c{i}_j2" type="hinge" axis="1 0 0" {joint}/>',
            f'<inertial pos="{_v(s.tip_pos / 2)}" mass="{s.mass_b:.9g}" '
            'diaginertia="1e-6 1e-6 1e-6"/>',
            f'<geom name="c{i}_leg" type="capsule" fromto="0 0 0 {_v(leg_to)}" '
            f'size="{max(s.leg_radius, 1e-3):.9g}" '
            'contype="0" conaffinity="0" mass="0" group="1"/>',
            f'<geom name="c{i}_tip" type="sphere" pos="{_v(s.tip_pos)}" size="{s.tip_radius:.9g}" '
            f'contype="0" conaffinity="{FLOOR}" priority="1" condim="3" mass="0" '
            f'friction="{s.tip_friction:g} 0.005 0.0001" rgba="0.2 0.2 0.8 1"/>',
            "</body>",
            "</body>",
        ]
        for j, (kind, gain, limit) in enumerate((s.act1, s.act2), start=1):
            bias = f"0 0 {-gain:.9g}" if kind == "velocity" else f"0 {-gain:.9g} {-rc.limb_kv:.9g}"
            actuators.append(
                f'<general name="c{i}_m{j}" joint="c{i}_j{j}" gainprm="{gain:.9g}" '
                f'biastype="affine" biasprm="{bias}" ctrlrange="-1000 1000" '
                f'forcerange="{-limit:.9g} {limit:.9g}" forcelimited="true"/>'
            )
    lines.append("</body>")
    return "\n".join(lines), "\n".join(actuators), "\n".join(sensors)


def scene_xml(spec: RobotSpec, env: str, cfg: Config, visual_boxes: bool = True) -> str:
    """The MJCF text of one robot standing at the start of an arena."""
    x, y = start_xy(env, cfg.arena)
    # rest the lowest floor-touching point 1 mm above z = 0 (the floor's top in both arenas)
    body, actuators, sensors = robot_xml(spec, cfg, (x, y, -spec.lowest + 1e-3), visual_boxes)
    asset, world = arena_xml(env, cfg.arena)
    cap = cfg.sim.max_contacts
    custom = f'<custom><numeric name="max_contact_points" data="{cap}"/></custom>' if cap else ""
    return "\n".join(
        [
            '<mujoco model="sqevo_robot">',
            '<compiler angle="radian" autolimits="true"/>',
            f'<option timestep="{cfg.sim.dt:g}" integrator="implicitfast"/>',
            custom,
            f"<asset>{asset}</asset>",
            f"<worldbody>{world}\n{body}</worldbody>",
            f"<actuator>{actuators}</actuator>",
            f"<sensor>{sensors}</sensor>",
            "</mujoco>",
        ]
    )


def compile_model(spec: RobotSpec, env: str, cfg: Config) -> mujoco.MjModel:
    """One robot in its arena as a MuJoCo C model with the run's solver settings (both
    backends simulate this model: MJX after ``mjx.put_model``)."""
    model = mujoco.MjModel.from_xml_string(scene_xml(spec, env, cfg, visual_boxes=False))
    inert = [i for i, s in enumerate(spec.slots) if s.kind == INERT]
    if inert:
        # padding slots weigh nothing: their hinges keep only their armature, nothing couples
        # them to the chassis, and the derived constants (subtree masses, invweights, acc0)
        # are recomputed as the compiler would have
        for i in inert:
            for part in ("a", "b"):
                b = model.body(f"c{i}{part}").id
                model.body_mass[b] = 0.0
                model.body_inertia[b] = 0.0
        mujoco.mj_setConst(model, mujoco.MjData(model))
    model.opt.iterations = cfg.sim.solver_iterations
    model.opt.ls_iterations = cfg.sim.ls_iterations
    model.opt.tolerance = cfg.sim.solver_tolerance
    return model


def compile_models(specs: Sequence[RobotSpec], env: str, cfg: Config) -> list[mujoco.MjModel]:
    """:func:`compile_model` of each spec, in order, on ``sim.threads`` threads (0: every core).

    MuJoCo's XML compiler releases the GIL, so a bucket's robots compile side by side: a run
    builds every design's model on the host, between (on the C engine, during) simulations.
    Each model depends on its spec alone, so the thread count changes no model (tested).
    """
    threads = cfg.sim.threads or os.cpu_count() or 1
    if threads <= 1 or len(specs) <= 1:
        return [compile_model(s, env, cfg) for s in specs]
    return list(_build_pool(threads).map(lambda s: compile_model(s, env, cfg), specs))


@functools.cache
def _build_pool(threads: int) -> concurrent.futures.ThreadPoolExecutor:
    return concurrent.futures.ThreadPoolExecutor(threads, thread_name_prefix="sqevo-build")


# a forked child inherits the pool object but not its threads: it must start its own
os.register_at_fork(after_in_child=_build_pool.cache_clear)


def to_mjcf(morph: Morphology, env: str = "flat", cfg: Config | None = None) -> str:
    """The MJCF of one robot standing at the start of an arena, for plain MuJoCo.

    Args:
      morph: one Morphology (no batch axis; jax or numpy arrays).
      env: a registered arena (``"flat"``, ``"cracks"``).
      cfg: run config; the package defaults when omitted.

    Returns:
      MJCF text that ``mujoco.MjModel.from_xml_string`` loads. Actuator controls are in joint
      units: target angular velocity (rad/s) for a wheel's first motor, target angle (rad) for
      the others; :func:`sqevo.sim.closed_loop.controller_io` says how controller outputs map
      onto them.
    """
    cfg = cfg or Config()
    return scene_xml(spec_of(morph, cfg), env, cfg)
