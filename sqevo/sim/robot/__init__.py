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

Modules: ``geometry`` (voxel boxes, mass properties, frames), ``slots`` (the per-kind slot
builders and :func:`robot_spec`), ``mjcf`` (MJCF text and the compiled model). How the
controller's channels map onto a robot's slots is the closed loop's
(:func:`sqevo.sim.closed_loop.controller_io`).
"""

from sqevo.sim.robot.geometry import chassis_inertial, merge_boxes, skid_radius_of
from sqevo.sim.robot.mjcf import compile_model, compile_models, robot_xml, scene_xml, to_mjcf
from sqevo.sim.robot.slots import (
    INERT,
    SLOT_BUILDERS,
    RobotSpec,
    SlotSpec,
    inert_slot,
    pad_slots,
    robot_spec,
    spec_of,
)

__all__ = [
    "INERT",
    "SLOT_BUILDERS",
    "RobotSpec",
    "SlotSpec",
    "chassis_inertial",
    "compile_model",
    "compile_models",
    "inert_slot",
    "merge_boxes",
    "pad_slots",
    "robot_spec",
    "robot_xml",
    "scene_xml",
    "skid_radius_of",
    "spec_of",
    "to_mjcf",
]
