"""Host side of the batched simulator: morphologies -> buckets -> batched ``mjx.Model``.

Robots with the same number of component slots K share one model structure (see
:mod:`sqevo.sim.robot`), so a bucket is the robots of one K: their component count, or with
``sim.component_buckets`` that count padded with inert slots (:func:`bucket_keys`). Each
robot is compiled by MuJoCo's own compiler (so derived fields such as inertias and
``*_invweight0`` are right), the first of a bucket converted with ``mjx.put_model``, and the
bucket's models are stacked: the fields listed in :data:`BATCHED_FIELDS` get a leading batch
axis, read from each robot's MuJoCo model; every other field must be identical across the
bucket (checked, with an error naming the field). The batch
is padded to a size from ``sim.batch_sizes`` with copies of its first robot, so a run compiles
at most (number of buckets) x ``len(sim.batch_sizes)`` rollout programs per arena.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import TYPE_CHECKING, Any

import jax
import jax.tree_util as jtu
import mujoco
import numpy as np
from mujoco import mjx

from sqevo.config import Config
from sqevo.sim import devices
from sqevo.sim.closed_loop import controller_io
from sqevo.sim.robot import RobotSpec, compile_models, skid_radius_of, spec_of

if TYPE_CHECKING:
    from sqevo.encoders import Morphology

__all__ = [
    "BATCHED_FIELDS",
    "Bucket",
    "bucket_keys",
    "bucket_sizes",
    "build_bucket",
    "padded_size",
    "slot_count",
]

# Model fields that depend on the morphology (measured on random robots of both arenas: every
# other field was identical within a bucket). Paths as jax.tree_util.keystr prints them.
BATCHED_FIELDS = frozenset(
    [
        ".actuator_acc0",
        ".actuator_biasprm",
        ".actuator_forcerange",
        ".actuator_gainprm",
        ".body_inertia",
        ".body_invweight0",
        ".body_ipos",
        ".body_iquat",
        ".body_mass",
        ".body_pos",
        ".body_quat",
        ".body_subtreemass",
        ".dof_M0",
        ".dof_invweight0",
        ".geom_aabb",
        ".geom_friction",
        ".geom_pos",
        ".geom_quat",
        ".geom_rbound",
        ".geom_size",
        ".light_poscom0",
        ".light_pos",
        ".light_dir",
        ".qpos0",
        ".qpos_spring",
        ".site_pos",
        ".site_quat",
        ".stat.meaninertia",
        ".stat.meanmass",
        ".stat.meansize",
        ".stat.extent",
        ".stat.center",
    ]
)


@dataclasses.dataclass
class Bucket:
    """A padded batch of robots with one model structure, ready for the rollout."""

    n_components: int
    model: mjx.Model  # batched leaves have a leading axis B
    in_axes: mjx.Model  # 0 for batched leaves, None for shared ones
    in_select: jax.Array  # int32 [B, 2 * max_components]
    out_channel: jax.Array  # int32 [B, 2K]
    out_scale: jax.Array  # float32 [B, 2K]
    n_real: int  # the first n_real rows are real robots, the rest padding
    # the first robot's MuJoCo model: MuJoCo Warp builds its data from one (sim.mjx_impl=warp)
    mj_model: mujoco.MjModel | None = None


def padded_size(n: int, cfg: Config) -> int:
    """The smallest ``sim.batch_sizes`` entry >= n (beyond them: a multiple of the largest)."""
    sizes = sorted(cfg.sim.batch_sizes)
    for s in sizes:
        if n <= s:
            return s
    return -(-n // sizes[-1]) * sizes[-1]


def bucket_sizes(comp_type: np.ndarray) -> np.ndarray:
    """int [B]: the component count of each robot of a batch."""
    return (np.asarray(comp_type) > 0).sum(axis=-1)


def bucket_keys(comp_type: np.ndarray, cfg: Config) -> np.ndarray:
    """int [B]: the slot count each robot is simulated with, its bucket: its component count
    raised to the next entry of ``sim.component_buckets`` (padding with inert slots)."""
    sizes = bucket_sizes(comp_type)
    levels = np.asarray(cfg.sim.component_buckets, int)
    if len(levels) == 0:
        return sizes
    at = np.searchsorted(levels, sizes)  # first level >= size
    return np.where(at < len(levels), levels[np.minimum(at, len(levels) - 1)], sizes)


def warp_graph_mode(platform: str, choice: str = "warp") -> str:
    """The CUDA-graph mode of MuJoCo Warp's calls (a ``warp.JaxCallableGraphMode`` name) for
    a rollout on devices of ``platform``: ``choice`` (``sim.warp_graph``) on a GPU.

    MJX picks the mode from the device a model is put on, and sqevo puts it on the host, whose
    mode is "JAX": XLA's command buffer captures the kernels. MuJoCo Warp does not support
    that (its calls allocate memory while captured): on an H200 (2026-12-24) the rollout then
    failed to build its command buffer with XLA's default flags, and without command buffers
    for custom calls each kernel was launched alone, at 0.56-0.72x MJX's own engine. On a GPU
    Warp captures its calls itself; on a CPU there is no graph, and "JAX" is the one mode
    Warp's CPU calls accept."""
    return choice.upper() if platform == "gpu" else "JAX"


def _put(
    m: mujoco.MjModel, impl: str = "jax", platform: str = "cpu", graph: str = "warp"
) -> mjx.Model:
    """``mjx.put_model`` held on the host, for a rollout on devices of ``platform``."""
    # held on the host: the stacked bucket goes to the accelerators in one transfer per field
    # when it is dispatched (sqevo.sim.devices.place)
    cpu = jax.local_devices(backend="cpu")[0]
    if impl == "jax":
        return mjx.put_model(m, device=cpu)
    from mujoco.mjx import warp as mjx_warp

    if not mjx_warp.WARP_INSTALLED:
        from sqevo.sim.backends import WARP_MISSING

        raise RuntimeError(WARP_MISSING)
    import warp

    # Warp's default INFO level prints a line for every kernel module it loads (hundreds a
    # process); a level the user lowered on purpose is theirs
    if warp.config.log_level == warp.LOG_INFO:
        warp.config.log_level = warp.LOG_WARNING
    # put_model picks the graph mode from the device it is given, here the host's; the rollout
    # runs where the mesh is
    mode = getattr(mjx_warp.types.GraphMode, warp_graph_mode(platform, graph))
    converted = mjx.put_model(m, device=cpu, impl=impl, graph_mode=mode)
    # no prints from inside the kernels (a line per step): the rollout flags a robot whose
    # arrays overflowed (sqevo.sim.rollout), and the iteration caps are as silent as on MJX's
    # own engine
    opt = converted.opt
    return converted.replace(opt=opt.replace(_impl=opt._impl.replace(warn_overflow=0)))


def _field(m: mujoco.MjModel, name: str) -> Any:
    """The MuJoCo model's value of the mjx.Model field at keystr path ``name`` (".body_mass",
    ".opt.timestep", ".stat.extent")."""
    obj: Any = m
    for part in name[1:].split("."):
        obj = getattr(obj, part)
    return obj


@functools.cache
def _compared_fields() -> tuple[str, ...]:
    """Every mjx.Model field, data or static, that MuJoCo's model holds under the same name,
    as keystr paths: the model's, its option's (with the option fields ``put_model`` copies
    into ``opt._impl``) and its statistic's. Equal across a bucket's robots, they make the
    robots' mjx models equal outside :data:`BATCHED_FIELDS`: the remaining ``_impl`` fields
    are derived from them (friction-loss flags, mesh convex hulls), constant, or set by
    :func:`_canonical_statics` (the height-field windows, and the ``_sameframe`` fields, left
    out here). Tendon wraps, whose derived field reads batched site positions, are refused."""
    names = []
    option = mujoco.MjOption()
    for prefix, cls in (
        ("", mjx.Model),
        (".opt", mjx.Option),
        # the JAX implementation's option class, which mjx does not export
        (".opt", type(mjx.put_model(mujoco.MjModel.from_xml_string("<mujoco/>")).opt._impl)),
        (".stat", mjx.Statistic),
    ):
        for f in dataclasses.fields(cls):
            if f.name in ("_impl", "opt", "stat") or f.name.endswith("_sameframe"):
                continue
            if prefix == ".opt" and not hasattr(option, f.name):
                continue  # derived (has_fluid_params: from the compared density and wind)
            names.append(f"{prefix}.{f.name}")
    return tuple(names)


def _name(m: mjx.Model, adr: int) -> str:
    return m.names[adr : m.names.index(b"\0", adr)].decode()


def _hfield_windows(m: mjx.Model, cfg: Config) -> np.ndarray:
    """``geom_rbound_hfield`` for every model of a bucket (the geoms are the same in all):
    the radius that sizes each geom's height-field window (docs/performance.md §1). A component tip
    gets the largest radius any tip can have (a wheel's), so no terrain contact is missed; the
    skids, whose radius never varies, get their own: a 2 x 2 window instead of 3 x 3 cells at
    the default sizes, i.e. fewer prisms to test and no contact lost (the window still covers
    the sphere)."""
    reach = max(cfg.grid.component_radius) * cfg.grid.voxel_size
    names = [_name(m, adr) for adr in m.name_geomadr]
    rbound = np.array([skid_radius_of(cfg) if n.startswith("skid") else reach for n in names])
    return rbound.astype(m._impl.geom_rbound_hfield.dtype)


def _canonical_statics(m: mjx.Model, windows: np.ndarray | None) -> mjx.Model:
    """Sets the static (treedef) fields that vary with the morphology to fixed values.

    Static fields are part of the pytree structure, so a robot-dependent value would make
    every bucket a new jit program. These vary: ``geom_``, ``body_`` and ``site_sameframe``,
    which MJX-JAX never reads (zeroed), and ``geom_rbound_hfield``, set to ``windows``
    (:func:`_hfield_windows`); on MuJoCo Warp (``windows`` None) ``dof_length`` instead.
    """
    sameframe = {
        f.name: np.zeros_like(getattr(m, f.name))
        for f in dataclasses.fields(m)
        if f.name.endswith("_sameframe")
    }
    m = m.replace(**sameframe)
    if windows is None:
        # MuJoCo Warp (sim.mjx_impl=warp) sizes its own height-field windows; its one static
        # field that varies with the morphology is dof_length, which only its sleeping
        # islands read (sqevo's models never sleep)
        return m.replace(_impl=m._impl.replace(dof_length=np.ones_like(m._impl.dof_length)))
    return m.replace(_impl=m._impl.replace(geom_rbound_hfield=windows))


def _stack(models: list[mujoco.MjModel], cfg: Config) -> tuple[mjx.Model, mjx.Model]:
    """Stacks MuJoCo models of one structure into one batched mjx.Model and its vmap axes.

    Only the first robot is converted with ``mjx.put_model`` (it gives the tree, the static
    fields and the dtypes); the others are read straight from MuJoCo's arrays: converting each
    robot cost 2-8x the MuJoCo compile (a device transfer and a cast per field, ≈ 300 fields;
    ``python -m benchmarks.build``) and gave the same arrays (tests/sim/test_bucket.py)."""
    # Padding repeats one model object many times (thousands of rows for a large batch size):
    # compare and read each distinct model once, then gather the rows.
    index: dict[int, int] = {}  # id(model) -> its position among the distinct models
    distinct: list[mujoco.MjModel] = []
    rows: list[int] = []
    for m in models:
        if id(m) not in index:
            index[id(m)] = len(distinct)
            distinct.append(m)
        rows.append(index[id(m)])
    gather = None if len(distinct) == len(models) else np.array(rows)
    first = distinct[0]
    if first.nwrap:  # put_model derives a static field from batched site positions
        raise ValueError("robots with tendon wraps cannot share a bucket")
    platform = devices.robot_mesh(cfg).devices.flat[0].platform
    converted = _put(first, cfg.sim.mjx_impl, platform, cfg.sim.warp_graph)
    windows = _hfield_windows(converted, cfg) if cfg.sim.mjx_impl == "jax" else None
    template = _canonical_statics(converted, windows)
    shared = [n for n in _compared_fields() if n not in BATCHED_FIELDS]
    reference = [np.asarray(_field(first, n)) for n in shared]
    for name, b in zip(shared, reference, strict=True):
        # one comparison per field for the whole bucket (a comparison per robot and field was
        # a third of a bucket's host time)
        values = [np.asarray(_field(m, name)) for m in distinct[1:]]
        differs = next((i for i, a in enumerate(values, 1) if a.shape != b.shape), 0)
        if values and not differs:
            same = (np.stack(values) == b).reshape(len(values), -1).all(axis=1)
            differs = 0 if same.all() else int(np.argmin(same)) + 1
        if differs:
            raise ValueError(
                f"model field {name} differs between robots 0 and {differs} of a bucket; "
                "add it to sqevo.sim.bucket.BATCHED_FIELDS"
            )
    flat, treedef = jtu.tree_flatten_with_path(template)
    leaves: list[Any] = []
    axes: list[int | None] = []
    cpu = jax.local_devices(backend="cpu")[0]
    for path, leaf in flat:
        name = jtu.keystr(path)
        if name in BATCHED_FIELDS:
            # numpy, not jnp.stack: XLA would compile a concatenation for every new robot
            # count of every field (minutes for a first bucket of thousands of rows)
            shape, dtype = np.shape(leaf), np.asarray(leaf).dtype
            stacked = np.stack(
                [np.asarray(_field(m, name), dtype).reshape(shape) for m in distinct]
            )
            stacked = stacked if gather is None else stacked[gather]
            leaves.append(jax.device_put(stacked, cpu))
            axes.append(0)
        else:
            leaves.append(leaf)
            axes.append(None)
    return jtu.tree_unflatten(treedef, leaves), jtu.tree_unflatten(treedef, axes)


def slot_count(specs: list[RobotSpec]) -> int:
    """The one slot count of a bucket's robots (both backends' check)."""
    k = len(specs[0].slots)
    if any(len(s.slots) != k for s in specs):
        raise ValueError("a bucket holds robots of one slot count (sim.component_buckets pads)")
    return k


def build_bucket(specs: list[RobotSpec], env: str, cfg: Config) -> Bucket:
    """Compiles and stacks the robots of one bucket (all with the same slot count)."""
    k = slot_count(specs)
    # a whole number of rows per device of the robot mesh
    n_dev = devices.robot_mesh(cfg).size
    size = -(-padded_size(len(specs), cfg) // n_dev) * n_dev
    real = compile_models(specs, env, cfg)
    # padding repeats the first robot: reuse its compiled model rather than compiling copies
    models = real + [real[0]] * (size - len(specs))
    model, in_axes = _stack(models, cfg)
    io = [controller_io(s, cfg) for s in specs]
    io += [io[0]] * (size - len(specs))
    return Bucket(
        n_components=k,
        model=model,
        in_axes=in_axes,
        in_select=jax.device_put(np.stack([i[0] for i in io])),
        out_channel=jax.device_put(np.stack([i[1] for i in io]).reshape(size, 2 * k)),
        out_scale=jax.device_put(np.stack([i[2] for i in io]).reshape(size, 2 * k)),
        n_real=len(specs),
        mj_model=real[0],
    )


def specs_of(morphs: Morphology, cfg: Config) -> list[RobotSpec]:
    """Host-side robot specs of a batched Morphology (one device-to-host copy for the batch)."""
    host = jax.device_get(morphs)
    return [
        spec_of(jax.tree.map(lambda a, i=i: a[i], host), cfg) for i in range(len(host.comp_type))
    ]
