"""The config's schema: every setting of sqevo as a field of a frozen dataclass, with its
default, its documentation and the check of its value (``python -m sqevo.config`` prints them
all). Values the paper leaves open are fields too, never buried constants (docs/paper.md lists
them).

A config is a tree of frozen dataclasses of Python scalars and tuples: hashable, so it can be a
static argument of ``jax.jit``. Reading configs from YAML and ``key=value`` overrides is
:mod:`sqevo.config.loading`'s job.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any, Literal

from sqevo.registry import ALGORITHMS, ARENAS, BACKENDS, Registry

__all__ = [
    "ACTIVATIONS",
    "CPPN_INPUTS",
    "ENCODING_LETTERS",
    "ArenaConfig",
    "CPPNConfig",
    "Config",
    "ConfigError",
    "ControlConfig",
    "DistConfig",
    "EvoConfig",
    "GridConfig",
    "RobotConfig",
    "SQConfig",
    "SimConfig",
    "variants",
]


class ConfigError(ValueError):
    """A bad key or value in a configuration; the message names the key and what is allowed."""


def _field(
    default: Any,
    doc: str,
    check: Callable[[Any], bool] | None = None,
    allowed: str | Callable[[], str] = "",
) -> Any:
    """A documented field; ``check(value)`` is its constraint and ``allowed`` says it in words
    (a callable for lists that grow, such as the registered arenas)."""
    return dataclasses.field(
        default=default, metadata={"doc": doc, "check": check, "allowed": allowed}
    )


def _positive(v: Any) -> bool:
    return v > 0


def _non_negative(v: Any) -> bool:
    return v >= 0


def _unit(v: Any) -> bool:
    return 0.0 <= v <= 1.0


# Every activation function a CPPN node can carry (paper §3): the id of an activation is its
# index in this tuple; ``cppn.activations`` picks those new hidden nodes draw from. The output
# node always uses tanh so that the output is in [-1, 1].
ACTIVATIONS: tuple[str, ...] = ("sin", "gaussian", "sigmoid", "tanh", "abs", "identity", "relu")

# The inputs a CPPN is queried with per voxel (paper §3): the normalised coordinates, the
# distance to the grid centre (0, 0, 0.5) and a bias of 1; ``cppn.inputs`` picks those used.
CPPN_INPUTS: tuple[str, ...] = ("x", "y", "z", "d", "bias")


def _subset_of(names: tuple[str, ...]) -> Callable[[Any], bool]:
    return lambda v: len(v) > 0 and len(set(v)) == len(v) and set(v) <= set(names)


# The letter of each chassis encoding in a variant's name (docs/paper.md §1): ``me2hk_s`` is
# MAP-Elites (stem ``me2hk``, from the algorithm registry) on the superquadric encoding.
Encoding = Literal["sq_cppn", "dual_cppn"]
ENCODING_LETTERS: dict[Encoding, str] = {"sq_cppn": "s", "dual_cppn": "c"}


def variants() -> dict[str, tuple[str, Encoding]]:
    """Variant name -> (algo, encoding), for every registered algorithm and each encoding."""
    return {
        f"{algo.variant_stem}_{letter}": (algo.name, encoding)
        for algo in ALGORITHMS
        for encoding, letter in ENCODING_LETTERS.items()
    }


def _registered(registry: Registry) -> tuple[Callable[[Any], bool], Callable[[], str]]:
    """A field check that a name is registered, and the words listing those that are."""
    return (lambda v: v in registry), (lambda: ", ".join(registry.names()))


@dataclasses.dataclass(frozen=True)
class GridConfig:
    """The voxel design space (docs/paper.md §2)."""

    size: int = _field(11, "voxels per edge of the cubic design grid", lambda v: v >= 5, ">= 5")
    voxel_size: float = _field(0.025, "voxel edge in metres (decided)", _positive, "> 0")
    head_size: tuple[int, int, int] = _field(
        (3, 3, 2),
        "head block (x, y, z voxels) of chassis at the bottom centre, always present (decided)",
        lambda v: len(v) == 3 and all(i >= 1 for i in v),
        "three ints >= 1",
    )
    max_components: int = _field(8, "most components a robot keeps (paper §2)", _positive, "> 0")
    component_radius: tuple[float, float, float, float] = _field(
        (1.5, 0.5, 1.0, 0.5),
        "manufacturability envelope radius, in voxels, of a wheel, sensor, limb, castor: a sphere "
        "sitting on the mounting face along the outward normal (decided)",
        lambda v: len(v) == 4 and all(r > 0 for r in v),
        "four floats > 0",
    )


@dataclasses.dataclass(frozen=True)
class SQConfig:
    """Superquadric chassis genome (docs/paper.md §3): bounds, initial families, Gaussian mutation.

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
    """Fixed-capacity CPPN genomes and DET mutation rates (docs/paper.md §3, all decided)."""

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
    activations: tuple[str, ...] = _field(
        ACTIVATIONS,
        "activation functions a new hidden node draws from, uniformly (decided: all seven)",
        _subset_of(ACTIVATIONS),
        "distinct names from " + ", ".join(ACTIVATIONS),
    )
    inputs: tuple[str, ...] = _field(
        CPPN_INPUTS,
        "CPPN inputs per voxel: x, y, z (normalised), d (distance to the grid centre), bias "
        "(decided: all five); an input left out reads 0, so genomes keep their shape",
        _subset_of(CPPN_INPUTS),
        "distinct names from " + ", ".join(CPPN_INPUTS),
    )


@dataclasses.dataclass(frozen=True)
class ControlConfig:
    """Homeokinetic controller (docs/paper.md §4; Der & Martius, The Playful Machine, ch. 5)."""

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
        "std of the Gaussian sensor noise added to the inputs (part of the method: "
        "docs/decisions.md)",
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
    """The two arenas (paper §4): 4 m x 4 m with walls, a 16 x 16 tile grid for the score."""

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
    """Evaluation in the arena (docs/paper.md §4)."""

    duration: float = _field(
        1200.0, "simulated seconds per evaluation (the paper: 20 minutes)", _positive, "> 0"
    )
    dt: float = _field(
        0.01,
        "physics timestep in seconds. The control period is rounded to a whole number of "
        "timesteps, so use a divisor of control.period (of 0.05: 0.01, 0.0125, 0.025; 0.02 "
        "would make it 0.04 s, a 25-Hz controller)",
        _positive,
        "> 0",
    )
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
    mjx_impl: str = _field(
        "jax",
        "the engine behind the mjx backend: jax (MJX's own, the default) or warp (MuJoCo Warp, "
        "which MJX runs as impl='warp' when warp-lang is installed: only the contacts that "
        "exist, and converged robots leave the Newton loop; docs/performance.md §6). With warp "
        "the sensors are evaluated every physics step, and the JAX-only solver settings "
        "(solver_first_pass, solver_fixed_iterations) and max_contacts do not apply",
        lambda v: v in ("jax", "warp"),
        "jax or warp",
    )
    warp_graph: str = _field(
        "warp",
        "mjx_impl=warp on a GPU: how MuJoCo Warp's calls run as CUDA graphs: warp (Warp "
        "captures each call's kernels and replays the graph while JAX hands it the same "
        "buffers; MJX's own choice on a GPU), warp_staged (through fixed staging buffers, the "
        "copies inside the graph), warp_staged_ex (the copies outside it). On an H200 warp was "
        "the fastest, 1.15x and 1.28x the staged modes (docs/performance.md §6). XLA's own "
        "capture ('JAX') is not offered: MuJoCo Warp does not support it. On a CPU there are "
        "no graphs",
        lambda v: v in ("warp", "warp_staged", "warp_staged_ex"),
        "warp, warp_staged or warp_staged_ex",
    )
    warp_contacts: int = _field(
        48,
        "mjx_impl=warp: contacts allocated per robot (pooled over the batch: one robot may "
        "hold more while others hold fewer); a step that finds more drops the rest and the "
        "batch's robots are flagged unstable (score 0)",
        _positive,
        "> 0",
    )
    warp_rows: int = _field(
        256,
        "mjx_impl=warp: constraint rows allocated per robot (a contact takes 4, a joint "
        "limit 1); a robot whose step needs more is flagged unstable (score 0)",
        _positive,
        "> 0",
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
    backend: str = _field(
        "auto",
        "physics engine: mjx (MuJoCo MJX, the GPU path), mujoco (the MuJoCo C engine threaded "
        "over robots, the CPU path), auto: mjx when JAX sees a GPU or TPU, mujoco otherwise; "
        "or any entry of sqevo.registry.BACKENDS",
        lambda v: v == "auto" or v in BACKENDS,
        lambda: ", ".join(("auto", *BACKENDS.names())),
    )
    threads: int = _field(
        0,
        "worker threads of the mujoco backend, and of compiling a bucket's MuJoCo models on "
        "either backend (0: every core)",
        _non_negative,
        ">= 0",
    )
    streams: int = _field(
        1,
        "independent closed loops a mujoco-backend bucket is split into, each in its own "
        "thread with its own pool of sim.threads, so one stream's controller step overlaps "
        "another's physics; results are identical for any count",
        _positive,
        ">= 1",
    )
    dispatch_thread: bool = _field(
        False,
        "MJX only: run each rollout call on a worker thread, so the host builds the next job "
        "(another arena's, in a study) while a GPU simulates; there MJX's call returns only "
        "when the rollout is done. Same results (tested); its speed is not measured on a GPU",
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
    """Evolution (paper §5): AME and MAP-Elites, the evaluation queue, checkpoints and outputs."""

    population_size: int = _field(
        100, "AME: parents kept by replacement (docs/paper.md §5)", _positive, "> 0"
    )
    tournament_size: int = _field(4, "AME: tournament size of parent selection", _positive, "> 0")
    queue_size: int = _field(
        100,
        "designs waiting for or under evaluation; as many offspring are added as results come "
        "back, so the queue stays at this size (docs/paper.md §5)",
        _positive,
        "> 0",
    )
    archive_bins: tuple[int, int, int, int, int, int] = _field(
        (8, 6, 8, 12, 6, 6),
        "bins of the 6-D grid archive per descriptor: wheels, joints, sensors, height, depth, "
        "width (docs/paper.md §5: 165,888 cells)",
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
    archive_capacity: int = _field(
        0,
        "genome rows a grid archive stores, one per filled cell (a cell refers to its row); "
        "0: in a run, min(cells, budget), since a run cannot fill more cells than it evaluates "
        "designs (a 10,000-design run on the paper's grid keeps 10,000 rows, not 165,888); "
        "outside a run, one per cell. A full store still lets elites be replaced",
        _non_negative,
        ">= 0",
    )
    insert_unstable: bool = _field(
        False,
        "let designs whose simulation went unstable (scored 0) enter the archive and population; "
        "off (decided): a physics failure says nothing about the design's niche",
    )
    overlap: bool = _field(
        True,
        "build the next bucket's models on the host while the C engine simulates the current "
        "one (on a GPU MJX's rollout call returns only when the rollout is done)",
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

    env: str = _field(
        "flat", "arena (paper §4; the entries of sqevo.registry.ARENAS)", *_registered(ARENAS)
    )
    encoding: Literal["sq_cppn", "dual_cppn"] = _field("sq_cppn", "chassis encoding (paper §1)")
    algo: str = _field(
        "mapelites",
        "algorithm: mapelites (AME^2) or ame, or any entry of sqevo.registry.ALGORITHMS",
        *_registered(ALGORITHMS),
    )
    seed: int = _field(0, "seed of the run's root PRNG key", _non_negative, ">= 0")
    budget: int = _field(10_000, "evaluated designs per run (docs/paper.md §5)", _positive, "> 0")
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
        lambda c: (
            c.sim.mjx_impl == "jax"
            or (c.sim.solver_first_pass == 0 and not c.sim.solver_fixed_iterations)
        ),
        "sim.mjx_impl",
        "warp has its own Newton loop: leave sim.solver_first_pass at 0 and "
        "sim.solver_fixed_iterations off",
    ),
    (
        lambda c: all(
            lo < hi for lo, hi in zip(c.evo.archive_low, c.evo.archive_high, strict=True)
        ),
        "evo.archive_low",
        "each lower end must be < the matching evo.archive_high",
    ),
    (lambda c: c.control.period <= c.sim.duration, "control.period", "must be <= sim.duration"),
    (
        lambda c: (
            c.env not in ARENAS
            or all(abs(v) < c.arena.size / 2 for v in ARENAS[c.env].start(c.arena))
        ),
        "arena.start_flat",
        "start positions must lie inside the arena",
    ),
)
