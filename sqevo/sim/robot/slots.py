"""The numbers of a robot: one :class:`SlotSpec` per component, built by its kind's builder,
and the :class:`RobotSpec` they make with the chassis (host side, NumPy).

Each component kind has one builder, ``SLOT_BUILDERS[kind](pos, normal, cfg)``, returning the
slot, the lowest point it puts on the floor and the points the wall bumper must cover; a
padding slot (kind 0, :func:`inert_slot`) moves nothing.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from sqevo.config import Config
from sqevo.encoders.grid import CASTOR, LIMB, SENSOR, WHEEL
from sqevo.sim.robot.geometry import (
    chassis_inertial,
    cross,
    frame,
    merge_boxes,
    quat,
    skid_radius_of,
)

if TYPE_CHECKING:
    from sqevo.encoders import Morphology

__all__ = [
    "INERT",
    "SLOT_BUILDERS",
    "BuiltSlot",
    "RobotSpec",
    "SlotSpec",
    "inert_slot",
    "pad_slots",
    "robot_spec",
    "spec_of",
]

_UP = np.array([0.0, 0.0, 1.0])
_ZERO = np.zeros(3)
_CROSS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]], float)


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


class BuiltSlot(NamedTuple):
    """What a slot builder returns."""

    slot: SlotSpec
    lowest: float  # lowest floor-touching z it adds (robot frame; 0 for none)
    reach: np.ndarray  # [r, 3] points the wall bumper must cover (r may be 0)


def _hold(cfg: Config) -> tuple[str, float, float]:
    """A hinge held at 0 by a stiff position servo."""
    return ("position", cfg.robot.lock_kp, cfg.robot.wheel_torque)


def _site_quat(n: np.ndarray) -> np.ndarray:
    """The rangefinder site's orientation: z along the mounting normal."""
    return quat(frame(n, _UP))


def wheel_slot(p: np.ndarray, n: np.ndarray, cfg: Config) -> BuiltSlot:
    """j1 (local z) spins about the normal (velocity servo), j2 held; the tip is the wheel."""
    rc, vs = cfg.robot, cfg.grid.voxel_size
    r = cfg.grid.component_radius[0] * vs
    centre = p + n * r
    q = _site_quat(n)  # the body's z axis is the normal too
    slot = SlotSpec(
        WHEEL,
        centre,
        q,
        _ZERO,
        r,
        rc.friction,
        _ZERO,
        0.0,
        0.5 * rc.wheel_mass,
        0.5 * rc.wheel_mass,
        p,
        q,
        ("velocity", rc.wheel_kv, rc.wheel_torque),
        _hold(cfg),
    )
    return BuiltSlot(slot, centre[2] - r, centre + r * _CROSS)


def limb_slot(p: np.ndarray, n: np.ndarray, cfg: Config) -> BuiltSlot:
    """j1 about the vertical, j2 about the horizontal perpendicular to the normal (position
    servos); the capsule is the leg along the normal and the tip its foot."""
    rc, vs = cfg.robot, cfg.grid.voxel_size
    side = cross(_UP, n)
    rot = frame(_UP, side if np.linalg.norm(side) > 1e-6 else np.array([1.0, 0.0, 0.0]))
    length, radius = rc.limb_length * vs, rc.limb_radius * vs
    foot_r = cfg.grid.component_radius[3] * vs
    leg = rot.T @ n * length  # along the normal, in the slot frame
    servo = ("position", rc.limb_kp, rc.limb_torque)
    slot = SlotSpec(
        LIMB,
        p,
        quat(rot),
        leg,
        foot_r,
        rc.friction,
        leg,
        radius,
        rc.limb_mass,
        rc.limb_mass,
        p,
        _site_quat(n),
        servo,
        servo,
    )
    tip = p + n * length
    return BuiltSlot(slot, tip[2] - foot_r, p + length * _CROSS)


def castor_slot(p: np.ndarray, n: np.ndarray, cfg: Config) -> BuiltSlot:
    """Both hinges held; the tip is a low-friction ball."""
    rc, vs = cfg.robot, cfg.grid.voxel_size
    r = cfg.grid.component_radius[3] * vs
    centre = p + n * r
    q = _site_quat(n)  # the body's z axis is the normal too
    slot = SlotSpec(
        CASTOR,
        centre,
        q,
        _ZERO,
        r,
        rc.castor_friction,
        _ZERO,
        0.0,
        0.5 * rc.castor_mass,
        0.5 * rc.castor_mass,
        p,
        q,
        _hold(cfg),
        _hold(cfg),
    )
    return BuiltSlot(slot, centre[2] - r, centre[None])


def sensor_slot(p: np.ndarray, n: np.ndarray, cfg: Config) -> BuiltSlot:
    """Both hinges held; a light body with a tiny tip inside the mounting voxel."""
    rc, vs = cfg.robot, cfg.grid.voxel_size
    q = _site_quat(n)  # the body's z axis is the normal too
    slot = SlotSpec(
        SENSOR,
        p - n * 0.5 * vs,
        q,
        _ZERO,
        1e-3,
        rc.friction,
        _ZERO,
        0.0,
        0.5 * rc.sensor_mass,
        0.5 * rc.sensor_mass,
        p,
        q,
        _hold(cfg),
        _hold(cfg),
    )
    return BuiltSlot(slot, 0.0, np.zeros((0, 3)))


SLOT_BUILDERS: dict[int, Callable[[np.ndarray, np.ndarray, Config], BuiltSlot]] = {
    WHEEL: wheel_slot,
    LIMB: limb_slot,
    CASTOR: castor_slot,
    SENSOR: sensor_slot,
}
"""The builder of each component kind (the codes of :mod:`sqevo.encoders.grid`)."""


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

    built = [
        SLOT_BUILDERS[int(kind)](np.asarray(pos, float), np.asarray(normal, float), cfg)
        for kind, pos, normal in zip(
            np.asarray(comp_type), np.asarray(comp_pos), np.asarray(comp_normal), strict=True
        )
        if int(kind) != 0
    ]
    lowest = min([0.0] + [float(b.lowest) for b in built])
    reach = np.concatenate([occupied] + [b.reach for b in built])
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
        [b.slot for b in built],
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


def spec_of(morph: Morphology, cfg: Config) -> RobotSpec:
    """:func:`robot_spec` of one Morphology (jax or numpy arrays)."""
    return robot_spec(
        np.asarray(morph.voxels),
        np.asarray(morph.comp_type),
        np.asarray(morph.comp_pos),
        np.asarray(morph.comp_normal),
        cfg,
    )
