"""Imports ``mujoco.mjx`` without its "Failed to import warp" lines: mujoco-mjx prints them on
stdout whenever the optional MJX-Warp backend is absent, and sqevo uses MJX-JAX only. Imported
first by :mod:`sqevo.sim`, before any module that imports ``mujoco.mjx``."""

from __future__ import annotations

import contextlib
import io


def import_mjx_quietly() -> None:
    captured = io.StringIO()
    with contextlib.redirect_stdout(captured):
        import mujoco.mjx  # noqa: F401
    for line in captured.getvalue().splitlines():
        if not (line.startswith("Failed to import warp") or "import mujoco_warp" in line):
            print(line)


import_mjx_quietly()
