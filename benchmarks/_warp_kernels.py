"""Warp kernels of benchmarks.mjwarp (a module of their own: it imports ``warp`` at the top,
which Warp's kernel annotations need, and only the probe imports it)."""

import warp as wp


@wp.kernel
def set_ctrl(
    table: wp.array3d(dtype=float),
    counter: wp.array(dtype=int),
    unique: int,
    rows: int,
    ctrl: wp.array2d(dtype=float),
):
    """ctrl[w] = table[control step, design of world w] (world w is design w % unique)."""
    w, a = wp.tid()
    ctrl[w, a] = table[counter[0] % rows, w % unique, a]


@wp.kernel
def tick(counter: wp.array(dtype=int)):
    """The control step counter, advanced on the device (so a CUDA graph can replay it)."""
    counter[0] = counter[0] + 1
