"""Chassis geometry on the host: voxel boxes and frames, against what they must be."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from sqevo.sim.robot.geometry import frame, merge_boxes


def _cover(boxes, shape) -> np.ndarray:
    """How many boxes cover each voxel."""
    count = np.zeros(shape, int)
    for lo, hi in boxes:
        count[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]] += 1
    return count


@settings(max_examples=60, deadline=None)
@given(hnp.arrays(bool, st.tuples(*[st.integers(1, 6)] * 3)))
def test_boxes_are_disjoint_and_cover_exactly_the_chassis(chassis):
    boxes = merge_boxes(chassis)
    np.testing.assert_array_equal(_cover(boxes, chassis.shape), chassis.astype(int))
    assert all(all(a < b for a, b in zip(lo, hi, strict=True)) for lo, hi in boxes)


def test_boxes_of_simple_shapes():
    cube = np.ones((3, 3, 2), bool)
    assert merge_boxes(cube) == [((0, 0, 0), (3, 3, 2))]
    ell = np.zeros((3, 3, 1), bool)
    ell[:, 0, 0] = True  # a bar along x, then one voxel up y from its start
    ell[0, 1, 0] = True
    # grown along x first from (0, 0, 0): the bar, then the lone voxel
    assert merge_boxes(ell) == [((0, 0, 0), (3, 1, 1)), ((0, 1, 0), (1, 2, 1))]
    assert merge_boxes(np.zeros((2, 2, 2), bool)) == []


@settings(max_examples=80, deadline=None)
@given(
    hnp.arrays(float, 3, elements=st.floats(-3, 3)),
    hnp.arrays(float, 3, elements=st.floats(-3, 3)),
)
def test_frame_is_a_rotation_with_the_given_z_and_x_towards_the_hint(z_axis, hint):
    if np.linalg.norm(z_axis) < 1e-3:
        return
    rot = frame(z_axis, hint)
    np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-9)
    assert np.linalg.det(rot) > 0
    z = z_axis / np.linalg.norm(z_axis)
    np.testing.assert_allclose(rot[:, 2], z, atol=1e-12)
    along = hint - z * (hint @ z)  # the hint's part perpendicular to z
    if np.linalg.norm(along) > 1e-3:
        np.testing.assert_allclose(rot[:, 0], along / np.linalg.norm(along), atol=1e-9)
