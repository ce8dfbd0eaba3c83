"""Morphology -> MuJoCo robot (MJCF), on the host, one robot at a time.

Every robot with K components has the same body tree, joints, geoms and actuators (the
structure of its bucket); the component types differ only in numbers (positions, sizes,
masses, gains, friction), which is what lets MJX batch a bucket (docs/performance.md §1).

- ``chassis``: the root body, with a free joint. Its frame is the robot frame of
  :mod:`sqevo.encoders.grid` (origin at the bottom centre of the voxel grid). Its mass and
  inertia are those of the chassis voxels (explicit ``<inertial>``). Its geoms: the voxels
  merged into a few boxes (visual only: contype = conaffinity = 0), four skid spheres under the
  base corners that touch the floor, and an invisible, massless bumper sphere that touches only
  the walls (docs/performance.md §1).
- per component ``c{i}``: body ``c{i}a`` on the chassis with hinge ``c{i}_j1``, child ``c{i}b``
  with hinge ``c{i}_j2``, a capsule (visual) and a tip sphere (touches the floor), a rangefinder
  site on the chassis at the mounting point, and two actuators, one per hinge. By type:
  wheel: j1 spins about the normal (velocity servo), j2 held at 0, the tip is the wheel;
  limb: j1 about the vertical, j2 about the horizontal perpendicular to the normal (position
  servos), the capsule is the leg and the tip its foot; castor: both hinges held, the tip is a
  low-friction ball; sensor: both hinges held, a tiny tip inside the chassis; inert (kind 0,
  padding, :func:`pad_slots`): like a sensor slot in the head voxel, but without mass or inertia
  (zeroed after compiling, :func:`compile_model`) and without a controller channel, so that it
  moves nothing: a robot padded to more slots runs in a bucket of more components with its own
  physics unchanged (to the rounding of the larger model).

All tip spheres have ``priority=1``, so their own friction (low for a castor) is the contact's.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from sqevo.config import Config
from sqevo.encoders.grid import CASTOR, LIMB, SENSOR, WHEEL
from sqevo.sim.arena import FLOOR, WALL, arena_xml, start_xy

__all__ = [
    "RobotSpec",
    "chassis_inertial",
    "controller_io",
    "merge_boxes",
    "pad_slots",
    "robot_spec",
    "robot_xml",
    "scene_xml",
    "skid_radius_of",
    "spec_of",
    "to_mjcf",
]


def merge_boxes(chassis: np.ndarray) -> list[tuple[tuple[int, int, int], tuple[int, int, int]]]:
    """Greedy box merging of a voxel set: a short list of (lo, hi) index boxes, hi exclusive.

    Visits voxels in C order; from each voxel not yet covered it grows a box along x, then y,
    then z while every voxel added is chassis and uncovered. The boxes are disjoint and cover
    the chassis exactly.
    """
    solid = np.asarray(chassis, bool)
    covered = np.zeros_like(solid)
    g = solid.shape
    boxes = []
    for i, j, k in zip(*np.nonzero(solid), strict=True):
        if covered[i, j, k]:
            continue
        free = solid & ~covered
        i1 = i + 1
        while i1 < g[0] and free[i1, j, k]:
            i1 += 1
        j1 = j + 1
        while j1 < g[1] and free[i:i1, j1, k].all():
            j1 += 1
        k1 = k + 1
        while k1 < g[2] and free[i:i1, j:j1, k1].all():
            k1 += 1
        covered[i:i1, j:j1, k:k1] = True
        boxes.append(((int(i), int(j), int(k)), (int(i1), int(j1), int(k1))))
    return boxes


def skid_radius_of(cfg: Config) -> float:
    """Radius (m) of the four skid spheres under the chassis corners: half a voxel."""
    return 0.5 * cfg.grid.voxel_size


def chassis_inertial(
    chassis: np.ndarray, voxel: float, voxel_mass: float
) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass (kg), centre of mass [3] (robot frame, m) and inertia [3, 3] about it of the voxels."""
    idx = np.argwhere(chassis).astype(float)
    g = chassis.shape[0]
    centres = (idx + 0.5 - np.array([g / 2, g / 2, 0.0])) * voxel
    mass = voxel_mass * len(centres)
    com = centres.mean(axis=0)
    r = centres - com
    inertia = voxel_mass * (np.sum(r**2) * np.eye(3) - r.T @ r)
    inertia += mass * voxel**2 / 6.0 * np.eye(3)  # each voxel is a solid cube
    return mass, com, inertia


def _frame(z_axis: np.ndarray, x_hint: np.ndarray) -> np.ndarray:
    """Rotation matrix [3, 3] (columns x, y, z) with the given z axis and x as close to x_hint."""
    z = z_axis / np.linalg.norm(z_axis)
    x = x_hint - z * (x_hint @ z)
    if np.linalg.norm(x) < 1e-6:
        x = np.array([1.0, 0.0, 0.0]) - z * z[0]
        if np.linalg.norm(x) < 1e-6:
            x = np.array([0.0, 1.0, 0.0]) - z * z[1]
    x = x / np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def _quat(rot: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix."""
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(rot).reshape(-1))
    return q


@dataclasses.dataclass
class SlotSpec:
    """The numbers of one component slot (robot frame, SI units)."""

    kind: int
    body_pos: np.ndarray  # [3] c{i}a origin
    body_quat: np.ndarray  # [4]
    tip_pos: np.ndarray  # [3] tip centre in c{i}b's frame
    tip_radius: float
    tip_friction: float
    leg_to: np.ndarray  # [3] capsule end in c{i}b's frame (from the origin)
    leg_radius: float
    mass_a: float
    mass_b: float
    site_pos: np.ndarray  # [3] on the chassis
    site_quat: np.ndarray  # [4], z along the normal
    act1: tuple[str, float, float]  # (kind 'velocity'|'position', gain, force limit)
    act2: tuple[str, float, float]


@dataclasses.dataclass
class RobotSpec:
    """Everything needed to write one robot's MJCF (numbers only, host side)."""

    boxes: list
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    skids: np.ndarray  # [4, 3] skid sphere centres
    skid_radius: float
    bumper_pos: np.ndarray
    bumper_radius: float
    lowest: float  # lowest point of anything that touches the floor (z, robot frame)
    slots: list[SlotSpec]


def robot_spec(
    voxels: np.ndarray,
    comp_type: np.ndarray,
    comp_pos: np.ndarray,
    comp_normal: np.ndarray,
    cfg: Config,
) -> RobotSpec:
    """The numbers of one robot from one (unbatched, host) morphology."""
    rc, vs = cfg.robot, cfg.grid.voxel_size
    chassis = np.asarray(voxels) > 0
    mass, com, inertia = chassis_inertial(chassis, vs, rc.voxel_mass)
    g = chassis.shape[0]
    base = np.argwhere(chassis[:, :, 0])
    centres = (base + 0.5 - g / 2) * vs
    corners = []
    for sx, sy in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
        corners.append(centres[np.argmax(sx * centres[:, 0] + sy * centres[:, 1])])
    skid_radius = skid_radius_of(cfg)
    skids = np.array([[x, y, skid_radius] for x, y in corners])
    occupied = (np.argwhere(chassis) + 0.5 - np.array([g / 2, g / 2, 0])) * vs

    slots = []
    lowest = 0.0
    reach = [occupied]
    wheel_r = cfg.grid.component_radius[0] * vs
    for kind, pos, normal in zip(
        np.asarray(comp_type), np.asarray(comp_pos), np.asarray(comp_normal), strict=True
    ):
        kind = int(kind)
        if kind == 0:
            continue
        n = np.asarray(normal, float)
        p = np.asarray(pos, float)
        site_quat = _quat(_frame(n, np.array([0.0, 0.0, 1.0])))
        zero = np.zeros(3)
        hold = ("position", rc.lock_kp, rc.wheel_torque)
        if kind == WHEEL:
            rot = _frame(n, np.array([0.0, 0.0, 1.0]))  # j1 (local z) spins about the normal
            centre = p + n * wheel_r
            slot = SlotSpec(
                kind,
                centre,
                _quat(rot),
                zero,
                wheel_r,
                rc.friction,
                zero,
                0.0,
                0.5 * rc.wheel_mass,
                0.5 * rc.wheel_mass,
                p,
                site_quat,
                ("velocity", rc.wheel_kv, rc.wheel_torque),
                hold,
            )
            lowest = min(lowest, centre[2] - wheel_r)
            reach.append(
                centre + wheel_r * np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]])
            )
        elif kind == LIMB:
            up = np.array([0.0, 0.0, 1.0])
            side = np.cross(up, n)
            rot = _frame(up, side if np.linalg.norm(side) > 1e-6 else np.array([1.0, 0.0, 0.0]))
            length, radius = rc.limb_length * vs, rc.limb_radius * vs
            foot_r = cfg.grid.component_radius[3] * vs
            leg = rot.T @ n * length  # along the normal, in the slot frame
            slot = SlotSpec(
                kind,
                p,
                _quat(rot),
                leg,
                foot_r,
                rc.friction,
                leg,
                radius,
                rc.limb_mass,
                rc.limb_mass,
                p,
                site_quat,
                ("position", rc.limb_kp, rc.limb_torque),
                ("position", rc.limb_kp, rc.limb_torque),
            )
            tip = p + n * length
            lowest = min(lowest, tip[2] - foot_r)
            reach.append(p + length * np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]]))
        elif kind == CASTOR:
            r = cfg.grid.component_radius[3] * vs
            rot = _frame(n, np.array([0.0, 0.0, 1.0]))
            centre = p + n * r
            slot = SlotSpec(
                kind,
                centre,
                _quat(rot),
                zero,
                r,
                rc.castor_friction,
                zero,
                0.0,
                0.5 * rc.castor_mass,
                0.5 * rc.castor_mass,
                p,
                site_quat,
                hold,
                hold,
            )
            lowest = min(lowest, centre[2] - r)
            reach.append(centre[None])
        else:  # SENSOR: a light body with a tiny tip inside the mounting voxel
            rot = _frame(n, np.array([0.0, 0.0, 1.0]))
            inside = p - n * 0.5 * vs
            slot = SlotSpec(
                kind,
                inside,
                _quat(rot),
                zero,
                1e-3,
                rc.friction,
                zero,
                0.0,
                0.5 * rc.sensor_mass,
                0.5 * rc.sensor_mass,
                p,
                site_quat,
                hold,
                hold,
            )
        slots.append(slot)
    reach = np.concatenate(reach)
    bumper_pos = np.array([0.0, 0.0, 0.5 * vs])
    bumper_radius = float(np.max(np.linalg.norm(reach[:, :2], axis=1)) + 0.5 * vs)
    return RobotSpec(
        merge_boxes(chassis),
        mass,
        com,
        inertia,
        skids,
        skid_radius,
        bumper_pos,
        bumper_radius,
        lowest,
        slots,
    )


INERT = 0
"""Slot kind of a padding slot (the component code of an empty voxel)."""


def inert_slot(cfg: Config) -> SlotSpec:
    """A slot that exists only for the model structure: in the head voxel (always chassis,
    bottom centre), a 1 mm tip that touches nothing, both hinges held at 0."""
    rc, vs = cfg.robot, cfg.grid.voxel_size
    centre = np.array([0.0, 0.0, 0.5 * vs])
    hold = ("position", rc.lock_kp, rc.wheel_torque)
    zero = np.zeros(3)
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    # masses are written as 1 kg (MuJoCo's compiler rejects massless moving bodies) and
    # zeroed, with the inertias, by compile_model
    return SlotSpec(
        kind=INERT,
        body_pos=centre,
        body_quat=identity,
        tip_pos=zero,
        tip_radius=1e-3,
        tip_friction=rc.friction,
        leg_to=zero,
        leg_radius=0.0,
        mass_a=1.0,
        mass_b=1.0,
        site_pos=centre,
        site_quat=identity,
        act1=hold,
        act2=hold,
    )


def pad_slots(spec: RobotSpec, k: int, cfg: Config) -> RobotSpec:
    """``spec`` with inert slots appended up to ``k`` slots (``sim.component_buckets``)."""
    if k < len(spec.slots):
        raise ValueError(f"cannot pad a robot of {len(spec.slots)} components to {k} slots")
    return dataclasses.replace(spec, slots=spec.slots + [inert_slot(cfg)] * (k - len(spec.slots)))


def _v(a) -> str:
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
    for s, centre in enumerate(spec.skids):
        lines.append(
            f'<geom name="skid{s}" type="sphere" pos="{_v(centre)}" size="{spec.skid_radius:.9g}" '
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


def to_mjcf(morph, env: str = "flat", cfg: Config | None = None) -> str:
    """The MJCF of one robot standing at the start of an arena, for plain MuJoCo.

    Args:
      morph: one Morphology (no batch axis; jax or numpy arrays).
      env: ``"flat"`` or ``"cracks"``.
      cfg: run config; the package defaults when omitted.

    Returns:
      MJCF text that ``mujoco.MjModel.from_xml_string`` loads. Actuator controls are in joint
      units: target angular velocity (rad/s) for a wheel's first motor, target angle (rad) for
      the others; :func:`controller_io` says how controller outputs map onto them.
    """
    cfg = cfg or Config()
    return scene_xml(spec_of(morph, cfg), env, cfg)


def spec_of(morph, cfg: Config) -> RobotSpec:
    """:func:`robot_spec` of one Morphology (jax or numpy arrays)."""
    return robot_spec(
        np.asarray(morph.voxels),
        np.asarray(morph.comp_type),
        np.asarray(morph.comp_pos),
        np.asarray(morph.comp_normal),
        cfg,
    )


def controller_io(spec: RobotSpec, cfg: Config) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """How the homeokinetic controller's padded channels map onto one robot.

    The controller has ``2 * grid.max_components`` inputs and outputs. Readings are gathered
    per slot i as ``[q1 / limb_range, q2 / limb_range, qdot1 / wheel_max_speed, proximity]``
    (``4 K`` values); inputs take limb angles (2 per limb), wheel speeds (1 per wheel) and
    proximities (1 per sensor), in slot order.

    Returns:
      in_select: int32 [2 * max_components], index into the readings or -1 (padded channel);
      out_channel: int32 [2 K], the output channel driving each actuator, or -1 (held at 0);
      out_scale: float32 [2 K], output-to-target scale (rad/s for wheels, rad for limbs).
    """
    n_io = 2 * cfg.grid.max_components
    rc = cfg.robot
    in_select = np.full(n_io, -1, np.int32)
    out_channel = np.full(2 * len(spec.slots), -1, np.int32)
    out_scale = np.zeros(2 * len(spec.slots), np.float32)
    n_in = n_out = 0
    for i, s in enumerate(spec.slots):
        if s.kind == LIMB:
            in_select[n_in : n_in + 2] = (4 * i, 4 * i + 1)
            n_in += 2
            out_channel[2 * i : 2 * i + 2] = (n_out, n_out + 1)
            out_scale[2 * i : 2 * i + 2] = rc.limb_range
            n_out += 2
        elif s.kind == WHEEL:
            in_select[n_in] = 4 * i + 2
            n_in += 1
            out_channel[2 * i] = n_out
            out_scale[2 * i] = rc.wheel_max_speed
            n_out += 1
        elif s.kind == SENSOR:
            in_select[n_in] = 4 * i + 3
            n_in += 1
    return in_select, out_channel, out_scale
