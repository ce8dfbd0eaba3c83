"""Simulation: morphology -> MuJoCo robot -> bucketed, batched rollouts -> exploration score.

``evaluate(morphs, env, key, cfg)`` is the whole evaluation of docs/paper.md §4 for a batch of
robots (``submit`` is its non-blocking half); ``sim.backend`` picks MJX (GPU path) or the MuJoCo
C engine (CPU path). ``to_mjcf(morph, env)`` exports one robot and its arena for plain MuJoCo.

Modules:

- ``evaluation``: ``evaluate`` and ``submit`` (buckets in, a pending result out);
- ``backends``: the engine interface and registry; ``rollout`` (MJX) and ``native`` (the C
  engine) implement it;
- ``closed_loop``: what both engines share (schedule, readings, control step, result type);
- ``jobs``: evaluations in flight (wait, progress, cancel, result);
- ``arena``: the arena registry (``flat``, ``cracks``) and the tile grid;
- ``robot``: morphology -> MJCF robot; ``bucket``: robots stacked into one batched model;
- ``solver``, ``devices``, ``fidelity``: the Newton step, the device mesh, the fidelity gate.
"""

from sqevo.sim import _quiet_mjx  # noqa: F401, I001 - first: the modules below import mujoco.mjx
from sqevo.sim import native, rollout  # noqa: F401 - they register the two engines
from sqevo.sim.arena import ARENAS, Arena, arena_xml, crack_heights, envs, start_xy, tile_index
from sqevo.sim.backends import BACKENDS, Backend, backend_of
from sqevo.sim.bucket import bucket_keys, bucket_sizes
from sqevo.sim.evaluation import evaluate, submit
from sqevo.sim.jobs import Cancelled, EvalResult, JobProgress, PendingEvaluation
from sqevo.sim.closed_loop import controller_io
from sqevo.sim.robot import robot_spec, scene_xml, spec_of, to_mjcf

__all__ = [
    "ARENAS",
    "Arena",
    "BACKENDS",
    "Backend",
    "Cancelled",
    "EvalResult",
    "JobProgress",
    "PendingEvaluation",
    "arena_xml",
    "backend_of",
    "bucket_keys",
    "bucket_sizes",
    "controller_io",
    "crack_heights",
    "envs",
    "evaluate",
    "robot_spec",
    "scene_xml",
    "spec_of",
    "start_xy",
    "submit",
    "tile_index",
    "to_mjcf",
]
