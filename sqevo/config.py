"""Typed, frozen run configuration with YAML presets and ``key=value`` overrides.

Every tunable of sqevo lives here, documented where it is declared (the ``doc`` of each field;
``python -m sqevo.config`` prints them all). Values that SPEC.md marks "(decided)" are fields
too, never buried constants.

A config is a tree of frozen dataclasses of Python scalars and tuples: hashable, so it can be a
static argument of ``jax.jit``. Overrides use the CLI syntax::

    cfg = load(["env=cracks", "encoding=dual_cppn", "sim.dt=0.02", "seed=3"])

Resolution order: dataclass defaults, then ``preset=NAME`` (a YAML file shipped in
``sqevo/presets``), then ``config=PATH`` (a YAML file such as a dumped run config), then the
remaining overrides in the order given. ``variant=me2hk_s`` is shorthand for ``algo=`` plus
``encoding=`` (SPEC §1). ``dump(cfg)`` writes YAML that ``loads`` reads back to an equal config.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Callable, Iterable, Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import yaml

__all__ = [
    "Config",
    "ConfigError",
    "ArenaConfig",
    "ControlConfig",
    "CPPNConfig",
    "EvoConfig",
    "GridConfig",
    "RobotConfig",
    "SimConfig",
    "SQConfig",
    "VARIANTS",
    "ACTIVATIONS",
    "describe",
    "dump",
    "load",
    "loads",
    "presets",
    "variant_of",
]


class ConfigError(ValueError):
    """A bad key or value in a configuration; the message names the key and what is allowed."""


def _field(default: Any, doc: str, check: Callable[[Any], bool] | None = None, allowed: str = ""):
    return dataclasses.field(
        default=default, metadata={"doc": doc, "check": check, "allowed": allowed}
    )


def _positive(v) -> bool:
    return v > 0


def _non_negative(v) -> bool:
    return v >= 0


def _unit(v) -> bool:
    return 0.0 <= v <= 1.0


# Activation functions a CPPN node may carry (SPEC §3, "decided"): the id of an activation is its
# index in this tuple. The CPPN output node always uses tanh so that the output is in [-1, 1].
ACTIVATIONS: tuple[str, ...] = ("sin", "gaussian", "sigmoid", "tanh", "abs", "identity", "relu")

# SPEC §1: variant name -> (algo, encoding).
VARIANTS: dict[str, tuple[str, str]] = {
    "mehk_c": ("ame", "dual_cppn"),
    "me2hk_c": ("mapelites", "dual_cppn"),
    "mehk_s": ("ame", "sq_cppn"),
    "me2hk_s": ("mapelites", "sq_cppn"),
}


@dataclasses.dataclass(frozen=True)
class GridConfig:
    """The voxel design space (SPEC §2)."""

    size: int = _field(11, "voxels per edge of the cubic design grid", lambda v: v >= 5, ">= 5")
    voxel_size: float = _field(0.025, "voxel edge in metres (decided)", _positive, "> 0")
    head_size: tuple[int, int, int] = _field(
        (3, 3, 2),
        "head block (x, y, z voxels) of chassis at the bottom centre, always present (decided)",
        lambda v: len(v) == 3 and all(i >= 1 for i in v),
        "three ints >= 1",
    )
    max_components: int = _field(8, "most components a robot keeps (SPEC §2)", _positive, "> 0")
    component_radius: tuple[float, float, float, float] = _field(
        (1.5, 0.5, 1.0, 0.5),
        "manufacturability envelope radius, in voxels, of a wheel, sensor, limb, castor: a sphere "
        "sitting on the mounting face along the outward normal (decided)",
        lambda v: len(v) == 4 and all(r > 0 for r in v),
        "four floats > 0",
    )


@dataclasses.dataclass(frozen=True)
class SQConfig:
    """Superquadric chassis genome (SPEC §3): bounds, initial families, Gaussian mutation.

    Sizes are in normalised grid units (x, y in [-1, 1], z in [0, 1]).
    """

    size_min: float = _field(0.05, "lower bound of A, B, C", _positive, "> 0")
    size_max: float = _field(1.5, "upper bound of A, B, C", _positive, "> 0")
    rst_min: float = _field(-2.0, "lower bound of R, S, T (negative -> hyperbolic shapes)")
    rst_max: float = _field(2.0, "upper bound of R, S, T")
    uv_min: float = _field(0.1, "lower bound of u, v (near 0: box-like)", _positive, "> 0")
    uv_max: float = _field(4.0, "upper bound of u, v", _positive, "> 0")
    init_uv: tuple[float, float, float] = _field(
        (0.2, 1.0, 2.0),
        "u, v values of the 3x3 initial shape families: box-like, ellipsoid-like, diamond-like",
        lambda v: len(v) == 3 and all(x > 0 for x in v),
        "three floats > 0",
    )
    init_uv_noise: float = _field(
        0.05, "std of the noise added to the family's u, v", _non_negative, ">= 0"
    )
    init_size_min: float = _field(
        0.5, "initial A, B drawn uniformly from [min, max]", _positive, "> 0"
    )
    init_size_max: float = _field(1.0, "initial A, B upper end", _positive, "> 0")
    init_height_min: float = _field(
        0.3, "initial C drawn uniformly from [min, max]", _positive, "> 0"
    )
    init_height_max: float = _field(1.0, "initial C upper end", _positive, "> 0")
    init_rst_noise: float = _field(0.05, "initial R, S, T = 1 + N(0, this)", _non_negative, ">= 0")
    mutation_rate: float = _field(
        0.25, "probability that each parameter is mutated", _unit, "in [0, 1]"
    )
    sigma_size: float = _field(0.1, "Gaussian mutation std of A, B, C", _non_negative, ">= 0")
    sigma_rst: float = _field(0.1, "Gaussian mutation std of R, S, T", _non_negative, ">= 0")
    sigma_uv: float = _field(0.2, "Gaussian mutation std of u, v", _non_negative, ">= 0")


@dataclasses.dataclass(frozen=True)
class CPPNConfig:
    """Fixed-capacity CPPN genomes and DET mutation rates (SPEC §3, all decided)."""

    max_nodes: int = _field(
        24, "node capacity including the 5 inputs and the output", lambda v: v >= 7, ">= 7"
    )
    max_conns: int = _field(64, "connection capacity", lambda v: v >= 6, ">= 6")
    init_hidden: int = _field(
        2,
        "add-node operations applied to the fully connected input->output net at init",
        _non_negative,
        ">= 0",
    )
    init_weight_std: float = _field(1.0, "std of initial connection weights", _non_negative, ">= 0")
    weight_max: float = _field(3.0, "weights are clipped to [-max, max]", _positive, "> 0")
    bias_max: float = _field(3.0, "biases are clipped to [-max, max]", _positive, "> 0")
    p_add_node: float = _field(
        0.1, "probability of the add-node operator per mutation", _unit, "in [0, 1]"
    )
    p_remove_node: float = _field(
        0.05, "probability of the remove-node operator", _unit, "in [0, 1]"
    )
    p_add_conn: float = _field(
        0.2, "probability of the add-connection operator", _unit, "in [0, 1]"
    )
    p_remove_conn: float = _field(
        0.1, "probability of the remove-connection operator", _unit, "in [0, 1]"
    )
    p_change_conn: float = _field(
        0.1, "probability of the change-connection operator (moves the target)", _unit, "in [0, 1]"
    )
    weight_rate: float = _field(
        0.3, "probability that each weight gets Gaussian noise", _unit, "in [0, 1]"
    )
    weight_sigma: float = _field(0.3, "std of the weight noise", _non_negative, ">= 0")
    bias_rate: float = _field(
        0.3, "probability that each non-input bias gets Gaussian noise", _unit, "in [0, 1]"
    )
    bias_sigma: float = _field(0.3, "std of the bias noise", _non_negative, ">= 0")


@dataclasses.dataclass(frozen=True)
class ControlConfig:
    """Homeokinetic controller (SPEC §4; Der & Martius, The Playful Machine, ch. 5)."""

    eps_c: float = _field(0.1, "controller learning rate epsilon_C", _non_negative, ">= 0")
    eps_a: float = _field(0.1, "model learning rate epsilon_A", _non_negative, ">= 0")
    c0: float = _field(
        1.0, "initial feedback strength: C = c0 * I", lambda v: math.isfinite(v), "finite"
    )
    creativity: float = _field(
        0.0,
        "act on x + creativity * <v> (running mean of the reconstructed shift v), as Sox does",
        _non_negative,
        ">= 0",
    )
    harmony: float = _field(
        0.0, "harmony term in the C and h updates", lambda v: math.isfinite(v), "finite"
    )
    causeaware: float = _field(
        0.0, "weight of eta = A+ xi in y_hat", lambda v: math.isfinite(v), "finite"
    )
    sense: float = _field(
        1.0,
        "sensitivity factor in epsilon = 2 sense (mu * C v)",
        lambda v: math.isfinite(v),
        "finite",
    )
    damping: float = _field(
        1e-5, "per-step relaxation of A and C toward their initial values", _non_negative, ">= 0"
    )
    clip_model: float = _field(0.1, "element bound of each A, b, S update", _positive, "> 0")
    clip_controller: float = _field(0.1, "element bound of each C update", _positive, "> 0")
    clip_bias: float = _field(0.05, "element bound of each h update", _positive, "> 0")
    extended_model: bool = _field(True, "learn S (x' ~ A y + S x + b); False keeps S at its init")
    pinv_reg: float = _field(
        1e-7,
        "Tikhonov term of the pseudo-inverses, relative to the Gram matrix scale (keeps "
        "near-singular L, A finite; 1e-6 already costs 1e-4 relative error against an exact "
        "pinv over 200 steps)",
        _positive,
        "> 0",
    )
    param_bound: float = _field(
        10.0,
        "safety rail: every element of C, h, A, S, b is kept in [-bound, bound]",
        _positive,
        "> 0",
    )
    input_bound: float = _field(1.0, "inputs are clipped to [-bound, bound]", _positive, "> 0")
    noise: float = _field(
        0.05,
        "std of the Gaussian sensor noise added to the inputs (part of the method, DESIGN.md)",
        _non_negative,
        ">= 0",
    )
    period: float = _field(
        0.05,
        "controller period in seconds (20 Hz); the simulator rounds it to a whole number of sim.dt",
        _positive,
        "> 0",
    )


@dataclasses.dataclass(frozen=True)
class RobotConfig:
    """Physical parameters of the robots built from morphologies (all decided; SI units)."""

    voxel_mass: float = _field(
        0.004, "mass of one chassis voxel (kg): 300 voxels weigh 1.2 kg", _positive, "> 0"
    )
    wheel_mass: float = _field(0.05, "mass of a wheel (kg)", _positive, "> 0")
    wheel_max_speed: float = _field(
        12.0,
        "wheel speed (rad/s) for an output of 1; 12 rad/s x 3.75 cm = 0.45 m/s",
        _positive,
        "> 0",
    )
    wheel_kv: float = _field(0.05, "velocity-servo gain of a wheel (N m s/rad)", _positive, "> 0")
    wheel_torque: float = _field(0.3, "torque limit of a wheel motor (N m)", _positive, "> 0")
    limb_length: float = _field(3.0, "leg segment length in voxels (7.5 cm)", _positive, "> 0")
    limb_radius: float = _field(0.3, "leg segment radius in voxels", _positive, "> 0")
    limb_mass: float = _field(0.03, "mass of each of a limb's two links (kg)", _positive, "> 0")
    limb_range: float = _field(1.2, "limb joint target (rad) for an output of 1", _positive, "> 0")
    limb_kp: float = _field(1.0, "position-servo gain of a limb joint (N m/rad)", _positive, "> 0")
    limb_kv: float = _field(
        0.05, "position-servo damping of a limb joint (N m s/rad)", _non_negative, ">= 0"
    )
    limb_torque: float = _field(0.5, "torque limit of a limb motor (N m)", _positive, "> 0")
    castor_mass: float = _field(0.01, "mass of a castor (kg)", _positive, "> 0")
    castor_friction: float = _field(
        0.02,
        "sliding friction of a castor ball (exactly 0 with condim 3 made MuJoCo unstable)",
        _non_negative,
        ">= 0",
    )
    sensor_mass: float = _field(0.005, "mass of a proximity sensor (kg)", _positive, "> 0")
    sensor_range: float = _field(
        1.0,
        "proximity sensor range (m): reading 1 at contact, 0 at or beyond range",
        _positive,
        "> 0",
    )
    armature: float = _field(
        0.005, "armature of every hinge (kg m^2), needed for stable light limbs", _positive, "> 0"
    )
    damping: float = _field(
        0.001,
        "passive damping of every hinge (N m s/rad); it lowers the wheel loop's gain at rest "
        "(kv / (kv + damping)): with 0.01 a two-wheeler under homeokinesis stayed at rest for "
        "20-30 s, with 0.001 it moved within seconds",
        _non_negative,
        ">= 0",
    )
    lock_kp: float = _field(
        2.0,
        "gain of the servo that holds a component's unused hinge at 0 (N m/rad)",
        _positive,
        "> 0",
    )
    friction: float = _field(
        1.0, "sliding friction of wheels, limb tips and chassis skids", _non_negative, ">= 0"
    )


@dataclasses.dataclass(frozen=True)
class ArenaConfig:
    """The two arenas (SPEC §4): 4 m x 4 m with walls, a 16 x 16 tile grid for the score."""

    size: float = _field(4.0, "edge of the square arena (m)", _positive, "> 0")
    tiles: int = _field(16, "tiles per edge of the exploration grid", _positive, "> 0")
    start_flat: tuple[float, float] = _field(
        (0.125, 0.125),
        "start (x, y) in the flat arena: the centre of a central tile (the arena's centre is a "
        "tile corner, where a robot at rest would jitter across four tiles)",
    )
    start_cracks: tuple[float, float] = _field(
        (-1.625, -1.625),
        "start (x, y) in the cracks arena: the centre of tile (1, 1), near a corner",
    )
    hfield_cells: int = _field(
        64, "height-field samples per edge in the cracks arena", lambda v: v >= 8, ">= 8"
    )
    crack_count: int = _field(10, "number of straight cracks (seeded)", _non_negative, ">= 0")
    crack_depth: float = _field(0.03, "depth of a crack (m)", _positive, "> 0")
    crack_width: int = _field(
        1,
        "width of a crack in height-field rows (a V groove two cells wide at the top)",
        _positive,
        "> 0",
    )
    crack_seed: int = _field(2026, "seed of the fixed crack pattern", _non_negative, ">= 0")


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """Evaluation in the arena (SPEC §4)."""

    duration: float = _field(
        1200.0, "simulated seconds per evaluation (SPEC: 20 minutes)", _positive, "> 0"
    )
    dt: float = _field(0.01, "physics timestep in seconds", _positive, "> 0")
    batch_sizes: tuple[int, ...] = _field(
        (4, 16, 64, 256, 1024, 4096),
        "batch sizes a bucket is padded to (bounds the number of compiled rollouts)",
        lambda v: len(v) > 0 and all(s > 0 for s in v),
        "positive ints",
    )
    solver_iterations: int = _field(
        100,
        "MuJoCo solver iterations (Newton); MuJoCo's default. 4 (with 6 line-search iterations) "
        "blew up 5 of 24 random robots in plain MuJoCo (low-friction castors), 100 none",
        _positive,
        "> 0",
    )
    ls_iterations: int = _field(
        50, "MuJoCo line-search iterations (MuJoCo's default)", _positive, "> 0"
    )
    solver_tolerance: float = _field(
        1e-8,
        "MuJoCo solver tolerance (MuJoCo's default): Newton stops when the relative cost "
        "improvement or gradient falls below it. Under MJX's vmap the whole batch iterates "
        "until its slowest robot stops, so this sets how many of solver_iterations are paid",
        _positive,
        "> 0",
    )
    solver_first_pass: int = _field(
        0,
        "MJX only: Newton iterations every robot of a batch gets before the solver_tail share "
        "still furthest from converged continues to solver_iterations (sqevo/sim/solver.py); "
        "0: one pass, the whole batch iterating until its slowest robot stops. The C engine "
        "solves each robot on its own regardless",
        _non_negative,
        ">= 0",
    )
    solver_tail: float = _field(
        0.05,
        "MJX only, with solver_first_pass > 0: share of each device's batch that continues "
        "past the first pass (a robot that needs more while the share is full keeps its "
        "first-pass answer)",
        lambda v: 0.0 < v <= 1.0,
        "in (0, 1]",
    )
    solver_fixed_iterations: bool = _field(
        False,
        "MJX only: run every Newton loop for its full count (solver_iterations, or the "
        "first pass), converged robots frozen as in MJX's vmapped loop, so the device never "
        "reports the loop's predicate to the host between iterations; same values (tested). "
        "A batch that would converge early pays the full count instead",
    )
    component_buckets: tuple[int, ...] = _field(
        (),
        "component counts robots are padded up to with inert slots (no mass, contact or "
        "channel; physics unchanged to rounding), e.g. [8]: every robot in one bucket, so a job "
        "mixes component counts and one rollout serves it; a count above every entry keeps its "
        "own bucket; empty: one bucket per component count",
        lambda v: all(k >= 0 for k in v) and list(v) == sorted(set(v)),
        "ascending distinct ints >= 0",
    )
    max_contacts: int = _field(
        0,
        "MJX only: contacts kept per physics step, the deepest (MJX's max_contact_points; "
        "every candidate pair costs solver rows whether it touches or not); 0 keeps all. The C "
        "engine keeps all regardless",
        _non_negative,
        ">= 0",
    )
    unstable_speed: float = _field(
        100.0,
        "a robot whose |qvel| exceeds this (m/s, rad/s) or turns non-finite is frozen, scored 0",
        _positive,
        "> 0",
    )
    trajectory_every: float = _field(
        1.0, "seconds between the xy points of a recorded trajectory", _positive, "> 0"
    )
    backend: Literal["auto", "mjx", "mujoco"] = _field(
        "auto",
        "physics engine: mjx (MuJoCo MJX, the GPU path), mujoco (the MuJoCo C engine threaded "
        "over robots, the CPU path), or auto: mjx when JAX sees a GPU or TPU, mujoco otherwise",
    )
    threads: int = _field(
        0, "worker threads of the mujoco backend (0: every core)", _non_negative, ">= 0"
    )
    streams: int = _field(
        1,
        "independent closed loops a mujoco-backend bucket is split into, each in its own "
        "thread with its own pool of sim.threads, so one stream's controller step overlaps "
        "another's physics; results are identical for any count",
        _positive,
        ">= 1",
    )
    devices: Literal["all"] | int = _field(
        "all",
        "accelerators an MJX bucket is split over (all: every device of every process; N: the "
        "first N); results are identical for any count. The mujoco backend uses threads instead",
        lambda v: v == "all" or v >= 1,
        "all or an integer >= 1",
    )


@dataclasses.dataclass(frozen=True)
class EvoConfig:
    """Evolution (SPEC §5): AME and MAP-Elites, the evaluation queue, checkpoints and outputs."""

    population_size: int = _field(
        100, "AME: parents kept by replacement (SPEC §5)", _positive, "> 0"
    )
    tournament_size: int = _field(4, "AME: tournament size of parent selection", _positive, "> 0")
    queue_size: int = _field(
        100,
        "designs waiting for or under evaluation; as many offspring are added as results come "
        "back, so the queue stays at this size (SPEC §5)",
        _positive,
        "> 0",
    )
    archive_bins: tuple[int, int, int, int, int, int] = _field(
        (8, 6, 8, 12, 6, 6),
        "bins of the 6-D grid archive per descriptor: wheels, joints, sensors, height, depth, "
        "width (SPEC §5: 165,888 cells)",
        lambda v: all(b >= 1 for b in v),
        "six ints >= 1",
    )
    archive_low: tuple[float, float, float, float, float, float] = _field(
        (0.0, 0.0, 0.0, 0.0, 0.5, 0.5),
        "lower end of each descriptor's range; values below fall in the first bin",
    )
    archive_high: tuple[float, float, float, float, float, float] = _field(
        (8.0, 12.0, 8.0, 1.0, 1.0, 1.0),
        "upper end of each descriptor's range; values above fall in the last bin",
    )
    insert_unstable: bool = _field(
        False,
        "let designs whose simulation went unstable (scored 0) enter the archive and population; "
        "off (decided): a physics failure says nothing about the design's niche",
    )
    overlap: bool = _field(
        True,
        "build the next bucket's models on the host while the device simulates the current one",
    )
    checkpoint_every: int = _field(
        500,
        "evaluations between checkpoints (one is also written before the first job, after it, "
        "and at exit)",
        _positive,
        "> 0",
    )
    checkpoint_minutes: float = _field(
        5.0,
        "wall minutes after which the next applied job is checkpointed even if "
        "evo.checkpoint_every has not come round (a kill loses at most this plus one job)",
        _positive,
        "> 0",
    )
    checkpoints_kept: int = _field(
        2, "newest checkpoints kept; older ones are deleted", lambda v: v >= 2, ">= 2"
    )
    export_elites: int = _field(
        100,
        "MJCF files written at the end for the K fittest elites (0: every elite)",
        _non_negative,
        ">= 0",
    )
    plots: bool = _field(
        True,
        "write plots/progress.png and plots/archive.png at the end (needs the viz extra; "
        "about 5 s on two cores)",
    )
    progress_every: float = _field(
        10.0,
        "seconds between progress lines when stderr is not a terminal (a terminal gets a live bar)",
        _positive,
        "> 0",
    )


@dataclasses.dataclass(frozen=True)
class DistConfig:
    """Several processes (hosts) running one run together through ``jax.distributed``."""

    coordinator: str = _field(
        "",
        "host:port of process 0, which every process connects to ('' runs one process alone)",
    )
    num_processes: int = _field(1, "processes taking part (one per host)", _positive, "> 0")
    process_id: int = _field(
        0, "this process's rank, 0 .. num_processes - 1", _non_negative, ">= 0"
    )


@dataclasses.dataclass(frozen=True)
class Config:
    """A whole run."""

    env: Literal["flat", "cracks"] = _field("flat", "arena (SPEC §4)")
    encoding: Literal["sq_cppn", "dual_cppn"] = _field("sq_cppn", "chassis encoding (SPEC §1)")
    algo: Literal["mapelites", "ame"] = _field("mapelites", "algorithm: AME^2 (MAP-Elites) or AME")
    seed: int = _field(0, "seed of the run's root PRNG key", _non_negative, ">= 0")
    budget: int = _field(10_000, "evaluated designs per run (SPEC §5)", _positive, "> 0")
    out: str = _field("runs", "directory under which run directories are created")
    cache_dir: str = _field(
        "~/.cache/sqevo/jax",
        "JAX persistent compilation cache used by the simulator ('' leaves it off)",
    )
    grid: GridConfig = dataclasses.field(default_factory=GridConfig)
    sq: SQConfig = dataclasses.field(default_factory=SQConfig)
    cppn: CPPNConfig = dataclasses.field(default_factory=CPPNConfig)
    control: ControlConfig = dataclasses.field(default_factory=ControlConfig)
    sim: SimConfig = dataclasses.field(default_factory=SimConfig)
    robot: RobotConfig = dataclasses.field(default_factory=RobotConfig)
    arena: ArenaConfig = dataclasses.field(default_factory=ArenaConfig)
    evo: EvoConfig = dataclasses.field(default_factory=EvoConfig)
    dist: DistConfig = dataclasses.field(default_factory=DistConfig)


# Cross-field constraints, checked after every load: (predicate, key, message).
_CROSS_CHECKS: tuple[tuple[Callable[[Config], bool], str, str], ...] = (
    (lambda c: c.sq.size_min < c.sq.size_max, "sq.size_min", "must be < sq.size_max"),
    (
        lambda c: c.dist.process_id < c.dist.num_processes,
        "dist.process_id",
        "must be < dist.num_processes",
    ),
    (lambda c: c.sq.rst_min < c.sq.rst_max, "sq.rst_min", "must be < sq.rst_max"),
    (lambda c: c.sq.uv_min < c.sq.uv_max, "sq.uv_min", "must be < sq.uv_max"),
    (
        lambda c: c.sq.init_size_min <= c.sq.init_size_max,
        "sq.init_size_min",
        "must be <= sq.init_size_max",
    ),
    (
        lambda c: c.sq.init_height_min <= c.sq.init_height_max,
        "sq.init_height_min",
        "must be <= sq.init_height_max",
    ),
    (
        lambda c: all(s <= c.grid.size for s in c.grid.head_size),
        "grid.head_size",
        "must fit in the grid",
    ),
    (lambda c: c.sim.dt <= c.control.period, "sim.dt", "must be <= control.period"),
    (
        lambda c: all(
            lo < hi for lo, hi in zip(c.evo.archive_low, c.evo.archive_high, strict=True)
        ),
        "evo.archive_low",
        "each lower end must be < the matching evo.archive_high",
    ),
    (lambda c: c.control.period <= c.sim.duration, "control.period", "must be <= sim.duration"),
    (
        lambda c: all(abs(v) < c.arena.size / 2 for v in c.arena.start_flat + c.arena.start_cracks),
        "arena.start_flat",
        "start positions must lie inside the arena",
    ),
)


# --------------------------------------------------------------------------------------------
# Coercion and validation


def _is_section(tp) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _type_hints(cls) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _coerce(value: Any, tp: Any, key: str) -> Any:
    """Coerces a YAML-parsed value to the annotated type ``tp`` or raises ConfigError."""
    origin = typing.get_origin(tp)
    if origin is Literal:
        choices = typing.get_args(tp)
        if value not in choices:
            raise ConfigError(f"{key}: got {value!r}; allowed: {', '.join(map(str, choices))}")
        return value
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{key}: got {value!r}; allowed: true or false")
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise ConfigError(f"{key}: got {value!r}; allowed: an integer")
    if tp is float:
        if isinstance(value, str):  # YAML 1.1 reads "1e-3" as a string
            try:
                value = float(value)
            except ValueError:
                raise ConfigError(f"{key}: got {value!r}; allowed: a number") from None
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            value = float(value)
            if not math.isfinite(value):
                raise ConfigError(f"{key}: got {value}; allowed: a finite number")
            return value
        raise ConfigError(f"{key}: got {value!r}; allowed: a number")
    if tp is str:
        if isinstance(value, str):
            return value
        raise ConfigError(f"{key}: got {value!r}; allowed: a string")
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: got {value!r}; allowed: a list")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{key}: got {len(value)} items; allowed: exactly {len(args)}")
        pairs = enumerate(zip(value, args, strict=True))
        return tuple(_coerce(v, a, f"{key}[{i}]") for i, (v, a) in pairs)
    if isinstance(tp, types.UnionType) or origin is typing.Union:
        allowed = []
        for option in typing.get_args(tp):  # the first type the value fits, in declared order
            try:
                return _coerce(value, option, key)
            except ConfigError as err:
                allowed.append(str(err).split("allowed: ", 1)[-1])
        raise ConfigError(f"{key}: got {value!r}; allowed: {' or '.join(allowed)}")
    raise ConfigError(f"{key}: unsupported field type {tp!r}")  # pragma: no cover


def _check_section(section: Any, prefix: str) -> None:
    for f in dataclasses.fields(section):
        value = getattr(section, f.name)
        key = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(value):
            _check_section(value, key + ".")
            continue
        check = f.metadata.get("check")
        if check is not None and not check(value):
            raise ConfigError(f"{key}: got {value!r}; allowed: {f.metadata['allowed']}")


def _validate(cfg: Config) -> Config:
    _check_section(cfg, "")
    for predicate, key, message in _CROSS_CHECKS:
        if not predicate(cfg):
            raise ConfigError(f"{key}: {message}")
    return cfg


# --------------------------------------------------------------------------------------------
# Nested updates


def _known_keys(cls, prefix: str = "") -> list[str]:
    keys = []
    for name, tp in _type_hints(cls).items():
        if _is_section(tp):
            keys.extend(_known_keys(tp, f"{prefix}{name}."))
        else:
            keys.append(f"{prefix}{name}")
    return keys


def _unknown_key(key: str) -> ConfigError:
    parts = key.split(".")
    cls: Any = Config
    for depth, part in enumerate(parts[:-1]):  # noqa: B007 - read after a break
        hints = _type_hints(cls)
        if part not in hints or not _is_section(hints[part]):
            break
        cls = hints[part]
    else:
        depth = len(parts) - 1
    prefix = ".".join(parts[:depth])
    prefix = prefix + "." if prefix else ""
    allowed = [k for k in _known_keys(cls, prefix) if k.count(".") == prefix.count(".")]
    sections = [f"{prefix}{n}.*" for n, tp in _type_hints(cls).items() if _is_section(tp)]
    extra = ["preset", "config", "variant"] if not prefix else []
    return ConfigError(
        f"unknown config key {key!r}; allowed here: {', '.join(allowed + sections + extra)}"
    )


def _set(section: Any, parts: Sequence[str], value: Any, key: str) -> Any:
    hints = _type_hints(type(section))
    name = parts[0]
    if name not in hints:
        raise _unknown_key(key)
    tp = hints[name]
    if _is_section(tp):
        if len(parts) == 1:
            if not isinstance(value, Mapping):
                raise ConfigError(f"{key}: is a section; set its keys ({key}.NAME=VALUE)")
            new = getattr(section, name)
            for sub, v in value.items():
                new = _set(new, [str(sub)], v, f"{key}.{sub}")
            return dataclasses.replace(section, **{name: new})
        return dataclasses.replace(
            section, **{name: _set(getattr(section, name), parts[1:], value, key)}
        )
    if len(parts) > 1:
        raise _unknown_key(key)
    return dataclasses.replace(section, **{name: _coerce(value, tp, key)})


def _apply_mapping(cfg: Config, mapping: Mapping[str, Any], source: str) -> Config:
    if not isinstance(mapping, Mapping):
        raise ConfigError(
            f"{source}: expected a mapping of config keys, got {type(mapping).__name__}"
        )
    for key, value in mapping.items():
        key = str(key)
        if key == "variant":
            cfg = _apply_variant(cfg, value)
        else:
            cfg = _set(cfg, key.split("."), value, key)
    return cfg


def _apply_variant(cfg: Config, value: Any) -> Config:
    if value not in VARIANTS:
        raise ConfigError(f"variant: got {value!r}; allowed: {', '.join(VARIANTS)}")
    algo, encoding = VARIANTS[value]
    return dataclasses.replace(cfg, algo=algo, encoding=encoding)


# --------------------------------------------------------------------------------------------
# Public API


def presets() -> list[str]:
    """Names of the YAML presets shipped in ``sqevo/presets``."""
    root = resources.files("sqevo") / "presets"
    return sorted(p.name[: -len(".yaml")] for p in root.iterdir() if p.name.endswith(".yaml"))


def _parse_yaml(text: str, source: str) -> Any:
    """YAML text parsed; a syntax error is one ConfigError naming the source, line and column."""
    try:
        return yaml.safe_load(text) or {}
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
        where = f"{source}:{mark.line + 1}:{mark.column + 1}" if mark is not None else source
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{where}: not valid YAML ({problem})") from None


def _read_preset(name: str) -> Mapping[str, Any]:
    if name not in presets():
        raise ConfigError(f"preset: got {name!r}; allowed: {', '.join(presets())}")
    path = resources.files("sqevo") / "presets" / f"{name}.yaml"
    return _parse_yaml(path.read_text(), f"preset {name}")


def _parse_override(item: str) -> tuple[str, Any]:
    if "=" not in item:
        raise ConfigError(f"override {item!r} is not of the form key=value")
    key, raw = item.split("=", 1)
    key = key.strip()
    if not key:
        raise ConfigError(f"override {item!r} has an empty key")
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError as exc:
        raise ConfigError(f"{key}: cannot parse value {raw!r}: {exc}") from None
    if value is None:
        value = raw
    return key, value


def load(overrides: Iterable[str] = ()) -> Config:
    """Builds a validated Config from ``key=value`` overrides (the CLI syntax).

    Args:
      overrides: strings such as ``"env=cracks"``, ``"sim.dt=0.02"``, ``"preset=smoke"``,
        ``"config=runs/x/config.yaml"``, ``"variant=mehk_c"``.

    Returns:
      The resolved, validated config.

    Raises:
      ConfigError: for an unknown key or a bad value; the message names the key and the
        allowed values.
    """
    parsed = [_parse_override(o) for o in overrides]
    cfg = Config()
    for key, value in parsed:
        if key == "preset":
            cfg = _apply_mapping(cfg, _read_preset(str(value)), f"preset {value}")
    for key, value in parsed:
        if key == "config":
            path = Path(str(value))
            if not path.is_file():
                raise ConfigError(f"config: no such file {str(path)!r}")
            cfg = _apply_mapping(cfg, _parse_yaml(path.read_text(), str(path)), str(path))
    for key, value in parsed:
        if key in ("preset", "config"):
            continue
        if key == "variant":
            cfg = _apply_variant(cfg, value)
        else:
            cfg = _set(cfg, key.split("."), value, key)
    return _validate(cfg)


def replace(cfg: Config, changes: Mapping[str, Any]) -> Config:
    """``cfg`` with dotted keys set (``{"sim.dt": 0.005}``), coerced and validated as ``load``
    does for command-line overrides."""
    for key, value in changes.items():
        cfg = _set(cfg, key.split("."), value, key)
    return _validate(cfg)


def _to_plain(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj):
        return {f.name: _to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple):
        return [_to_plain(v) for v in obj]
    return obj


def to_dict(cfg: Config) -> dict[str, Any]:
    """The config as nested plain Python (dicts, lists, scalars)."""
    return _to_plain(cfg)


def dump(cfg: Config) -> str:
    """The config as YAML text; ``loads(dump(cfg)) == cfg``."""
    return yaml.safe_dump(to_dict(cfg), sort_keys=False)


def loads(text: str, source: str = "YAML text") -> Config:
    """Reads YAML text written by ``dump`` (or any partial mapping) into a validated Config;
    ``source`` names it in error messages."""
    return _validate(_apply_mapping(Config(), _parse_yaml(text, source), source))


def variant_of(cfg: Config) -> str:
    """The SPEC §1 variant name of a config's (algo, encoding) pair, e.g. ``"me2hk_s"``."""
    for name, pair in VARIANTS.items():
        if pair == (cfg.algo, cfg.encoding):
            return name
    raise AssertionError(
        "unreachable: every (algo, encoding) pair is a variant"
    )  # pragma: no cover


def describe(cls: type = Config, prefix: str = "") -> str:
    """One line per config key: ``key = default  # doc``."""
    lines = []
    default = cls()
    for f in dataclasses.fields(cls):
        value = getattr(default, f.name)
        if dataclasses.is_dataclass(value):
            lines.append(describe(type(value), f"{prefix}{f.name}."))
        else:
            lines.append(f"{prefix}{f.name} = {_to_plain(value)!r}  # {f.metadata.get('doc', '')}")
    return "\n".join(lines)


META_KEYS = """\
# Keys that are not settings (command line and YAML files):
# variant = NAME    sets algo and encoding together: {variants}
# preset = NAME     applies sqevo/presets/NAME.yaml first: {presets} (several compose, in order)
# config = PATH     applies a YAML file of keys (e.g. a run's config.yaml) after the presets
# resume = RUN_DIR  (sqevo.train only) continues the run in RUN_DIR from its newest checkpoint
#
# Settings, with their defaults:"""


def variant_list(sep: str = ", ") -> str:
    """The variants with their algorithm and encoding, for help texts."""
    return ", ".join(f"{v} ({a}{sep}{e})" for v, (a, e) in VARIANTS.items())


def describe_all() -> str:
    """What ``python -m sqevo.config`` prints: the keys that are not settings, then every
    setting with its default and documentation."""
    return (
        META_KEYS.format(variants=variant_list(" + "), presets=", ".join(presets()))
        + "\n"
        + describe()
    )


if __name__ == "__main__":
    print(describe_all())
