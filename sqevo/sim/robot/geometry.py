"""Chassis geometry of a robot: voxel boxes, mass properties, frames (host side, NumPy)."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from sqevo.config import Config

__all__ = ["chassis_inertial", "cross", "frame", "merge_boxes", "quat", "skid_radius_of"]


def merge_boxes(chassis: np.ndarray) -> list[tuple[tuple[int, int, int], tuple[int, int, int]]]:
    """Greedy box merging of a voxel set: a short list of (lo, hi) index boxes, hi exclusive.

    Visits voxels in C order; from each voxel not yet covered it grows a box along x, then y,
    then z while every voxel added is chassis and uncovered. The boxes are disjoint and cover
    the chassis exactly.
    """
    solid = np.asarray(chassis, bool)
    free = solid.copy()  # chassis not yet covered (updated in place: one array, not one a box)
    g = solid.shape
    boxes = []
    for i, j, k in zip(*np.nonzero(solid), strict=True):
        if not free[i, j, k]:
            continue
        i1 = i + 1
        while i1 < g[0] and free[i1, j, k]:
            i1 += 1
        j1 = j + 1
        while j1 < g[1] and free[i:i1, j1, k].all():
            j1 += 1
        k1 = k + 1
        while k1 < g[2] and free[i:i1, j:j1, k1].all():
            k1 += 1
        free[i:i1, j:j1, k:k1] = False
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


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The cross product of two 3-vectors (``np.cross`` costs ~50 us a call on vectors this
    small, and a robot's slots take a dozen)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _norm(v: np.ndarray) -> float:
    """``np.linalg.norm`` of a 3-vector, the same value (it is ``sqrt(v @ v)`` for a vector) at
    a tenth of the call's cost: a robot's slots take a few dozen."""
    return math.sqrt(v @ v)


def frame(z_axis: np.ndarray, x_hint: np.ndarray) -> np.ndarray:
    """Rotation matrix [3, 3] (columns x, y, z) with the given z axis and x as close to x_hint."""
    z = z_axis / _norm(z_axis)
    x = x_hint - z * (x_hint @ z)
    if _norm(x) < 1e-6:
        x = np.array([1.0, 0.0, 0.0]) - z * z[0]
        if _norm(x) < 1e-6:
            x = np.array([0.0, 1.0, 0.0]) - z * z[1]
    x = x / _norm(x)
    # rows x, y, z transposed (np.stack costs as much as the rest of the function)
    return np.array([x, cross(z, x), z]).T.copy()


def quat(rot: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix."""
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(rot).reshape(-1))
    return q
