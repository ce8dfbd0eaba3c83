"""Pictures of robots with MuJoCo's own offscreen renderer (``mujoco.Renderer``).

Rendering needs OpenGL. On a machine without a GPU use software OpenGL: install the Debian
package ``libosmesa6`` and set ``MUJOCO_GL=osmesa`` and ``PYOPENGL_PLATFORM=osmesa`` before
Python starts (docs/report.md); on a GPU machine ``MUJOCO_GL=egl``. Where no OpenGL works,
:func:`gl_problem` says why and the report skips its pictures.
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import jax
import mujoco
import numpy as np

from sqevo import encoders
from sqevo.config import Config
from sqevo.encoders import Morphology
from sqevo.sim.robot import scene_xml, spec_of

__all__ = ["KIND_COLOURS", "gl_problem", "movie", "picture", "save_png"]

# chassis, then the component kinds by type code (encoders.WHEEL, SENSOR, LIMB, CASTOR)
KIND_COLOURS = {
    "chassis": (0.95, 0.65, 0.25, 1.0),
    encoders.WHEEL: (0.85, 0.15, 0.15, 1.0),
    encoders.SENSOR: (0.15, 0.7, 0.2, 1.0),
    encoders.LIMB: (0.15, 0.35, 0.9, 1.0),
    encoders.CASTOR: (0.45, 0.45, 0.45, 1.0),
}


@functools.cache
def gl_problem() -> str | None:
    """None when an offscreen render works here, else why not (one line)."""
    try:
        m = mujoco.MjModel.from_xml_string(
            '<mujoco><worldbody><geom type="sphere" size="0.1"/></worldbody></mujoco>'
        )
        r = mujoco.Renderer(m, 16, 16)
        try:
            r.update_scene(mujoco.MjData(m))
            r.render()
        finally:
            r.close()
    except Exception as exc:  # no display, no OSMesa/EGL: any of several errors
        return f"no OpenGL for mujoco.Renderer ({type(exc).__name__}: {str(exc)[:120]})"
    return None


def _coloured(morph: Morphology, env: str, cfg: Config) -> tuple[mujoco.MjModel, int]:
    spec = spec_of(morph, cfg)
    # the simulated model plus the chassis' visual boxes (massless, no contacts: the same
    # dynamics, and the same state vector as the simulated model)
    model = mujoco.MjModel.from_xml_string(scene_xml(spec, env, cfg, visual_boxes=True))
    model.opt.iterations = cfg.sim.solver_iterations
    model.opt.ls_iterations = cfg.sim.ls_iterations
    model.opt.tolerance = cfg.sim.solver_tolerance
    for g in range(model.ngeom):
        name = model.geom(g).name
        if name.startswith("box"):
            model.geom_rgba[g] = KIND_COLOURS["chassis"]
        elif name.startswith("c") and "_" in name and name[1:].split("_")[0].isdigit():
            slot = int(name[1:].split("_")[0])
            kind = int(spec.slots[slot].kind)
            if kind in KIND_COLOURS:
                model.geom_rgba[g] = KIND_COLOURS[kind]
    return model, model.body("chassis").id


def picture(
    morph: Morphology,
    env: str,
    cfg: Config,
    qpos: np.ndarray | None = None,
    size: tuple[int, int] = (480, 640),
) -> np.ndarray:
    """uint8 [H, W, 3]: one robot (an unbatched Morphology) standing in its arena, chassis,
    wheels, limbs, sensors and castors in distinct colours (:data:`KIND_COLOURS`)."""
    model, chassis = _coloured(morph, env, cfg)
    data = mujoco.MjData(model)
    if qpos is not None:
        data.qpos[:] = qpos
    mujoco.mj_forward(model, data)
    renderer = mujoco.Renderer(model, *size)
    try:
        cam = mujoco.MjvCamera()
        cam.lookat[:] = data.xpos[chassis]
        cam.distance, cam.azimuth, cam.elevation = 0.9, 135.0, -25.0
        renderer.update_scene(data, camera=cam)
        return renderer.render().copy()
    finally:
        renderer.close()


def save_png(image: np.ndarray, path: Path) -> Path:
    import matplotlib.image

    matplotlib.image.imsave(path, image)
    return path


def movie(
    morph: Morphology,
    env: str,
    key: jax.Array,
    cfg: Config,
    path: Path,
    seconds: float = 10.0,
    fps: int = 10,
    size: tuple[int, int] = (240, 320),
) -> Path:
    """A GIF of one robot moving: its closed loop on the C engine (with evaluation key ``key``)
    records the actuator targets of every control step, which are then replayed on the same
    MuJoCo model and rendered ``fps`` times per simulated second, the camera following it."""
    from PIL import Image

    from sqevo.sim import native
    from sqevo.sim.closed_loop import schedule

    seconds = min(seconds, cfg.sim.duration)
    cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, duration=seconds))
    spec = spec_of(morph, cfg)
    bucket = native.NativeBucket([spec], env, cfg)
    substeps, n_control, _, _ = schedule(cfg)
    model, chassis = _coloured(morph, env, cfg)
    controls = np.zeros((1, n_control, model.nu))
    commands = np.zeros((1, 2 * bucket.k), np.float32)
    native.rollout_native(bucket, key[None], commands, cfg, controls_out=controls)
    data = mujoco.MjData(model)
    mujoco.mj_setState(model, data, bucket.state[0], mujoco.mjtState.mjSTATE_FULLPHYSICS)
    mujoco.mj_forward(model, data)
    every = max(1, round(1.0 / (fps * substeps * cfg.sim.dt)))
    renderer = mujoco.Renderer(model, *size)
    frames = []
    try:
        cam = mujoco.MjvCamera()
        cam.distance, cam.azimuth, cam.elevation = 1.4, 135.0, -35.0
        for t in range(n_control):
            data.ctrl[:] = controls[0, t]
            for _ in range(substeps):
                mujoco.mj_step(model, data)
            if t % every == 0:
                cam.lookat[:] = data.xpos[chassis]
                renderer.update_scene(data, camera=cam)
                frames.append(Image.fromarray(renderer.render()))
    finally:
        renderer.close()
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=int(1000 / fps), loop=0)
    return path
