"""The MJX speed levers one at a time, in one run on one card, against the host's C engine.

    python -m benchmarks.levers [--env flat cracks] [--batch 8192 16384] [--c-batch 4096]
                                [--duration 1] [--repeats 3] [--variants base10 gpu ...]
                                [--c-physics "" "sim.solver_iterations=10 sim.ls_iterations=4"]

Each variant is a physics setting (config overrides) plus two code levers that can be switched
back off for the measurement: ``sense_once`` (rangefinders once per control step,
``rollout.advance``) and ``skid_window`` (the skid spheres' own height-field window,
``bucket.skid_radius_of``). Switching them off restores the code they replaced, so every
row runs in the same process on the same card. The C engine's open-loop ceiling and closed loop
(all host cores, same robots) are measured once per arena for each ``--c-physics`` setting.
Random SQ-CPPN designs with 8 components; robot-steps/s = robots x physics steps / second, and
robot-s/s = robot-steps/s x timestep (simulated robot-seconds per second: what counts when rows
differ in timestep). The table gives every row closed loop, the open-loop ceiling apart.
Writes JSON and a Markdown table (predicted and measured effects go to docs/performance.md).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import jax

from benchmarks.common import device_description, write_json
from benchmarks.throughput import designs_with, tiled_bucket, tiled_native, time_mjx, time_native
from sqevo import config, encoders, genome
from sqevo.sim import bucket as bucket_mod
from sqevo.sim import closed_loop, native, solver
from sqevo.sim import rollout as rollout_mod

ITER10_4 = ("sim.solver_iterations=10", "sim.ls_iterations=4")
ITER15_4 = ("sim.solver_iterations=15", "sim.ls_iterations=4")
GPU = (*ITER15_4, "sim.max_contacts=24")  # sqevo/presets/gpu_jax.yaml


@dataclasses.dataclass(frozen=True)
class Variant:
    name: str
    overrides: tuple[str, ...]
    sense_once: bool = True
    skid_window: bool = True
    # the arenas it is measured in: a cracks-only lever is the row before it on flat
    envs: tuple[str, ...] = ("flat", "cracks")


# a chain: each variant adds one lever to the one before it; iter4 is a side branch
VARIANTS = {
    v.name: v
    for v in (
        Variant("base10", ("sim.solver_iterations=10", "sim.ls_iterations=10"), False, False),
        Variant("iter10_4", ITER10_4, False, False),
        Variant("sense_once", ITER10_4, True, False),
        Variant("skid_window", ITER10_4, True, True, envs=("cracks",)),
        # flat robots have 16 contact slots, so a cap of 24 removes none there
        Variant("cap24", (*ITER10_4, "sim.max_contacts=24"), envs=("cracks",)),
        Variant("iter4", ("sim.solver_iterations=4", "sim.ls_iterations=6")),
        # MJX on the height field needs more than 10 Newton iterations (docs/performance.md §7)
        Variant("iter15_4", ITER15_4),
        Variant("iter15_4_cap24", (*ITER15_4, "sim.max_contacts=24"), envs=("cracks",)),
        Variant("iter20_4", ("sim.solver_iterations=20", "sim.ls_iterations=4")),
        # preset=gpu_jax on both arenas, then a looser Newton tolerance: under vmap the batch
        # iterates until its slowest robot converges (benchmarks.breakdown counts them)
        Variant("gpu", GPU),
        Variant("gpu_tol1e-6", (*GPU, "sim.solver_tolerance=1e-6")),
        Variant("gpu_tol1e-5", (*GPU, "sim.solver_tolerance=1e-5")),
        # the two-pass Newton solve (sqevo/sim/solver.py): every robot 3 or 5 iterations, the
        # 5% of the batch still furthest from converged the rest up to 15
        Variant("gpu_pass3", (*GPU, "sim.solver_first_pass=3", "sim.solver_tail=0.05")),
        Variant("gpu_pass5", (*GPU, "sim.solver_first_pass=5", "sim.solver_tail=0.05")),
        # every Newton loop with a static trip count: no predicate read back per iteration
        Variant("gpu_fixed", (*GPU, "sim.solver_fixed_iterations=true")),
        # 2.5x the timestep (two physics steps per 0.05-s control step; 0.02 would round to
        # two steps of a 0.04-s control period): about the same work a step, 2.5x the seconds
        Variant("gpu_dt025", (*GPU, "sim.dt=0.025")),
        # the two together: both pass the gate on MJX (a CPU run, 2026-12-18, RESULTS.md)
        Variant(
            "gpu_dt025_pass3",
            (*GPU, "sim.dt=0.025", "sim.solver_first_pass=3", "sim.solver_tail=0.05"),
        ),
        # cracks only (flat robots have 16 contact slots): 16 of the deepest contacts, not 24
        Variant(
            "gpu_dt025_pass3_cap16",
            (*ITER15_4, "sim.max_contacts=16", "sim.dt=0.025")
            + ("sim.solver_first_pass=3", "sim.solver_tail=0.05"),
            envs=("cracks",),
        ),
        # the two-pass solve at pass 3 lost 3-5% of robots within 1 s on an H100 (2026-12-22):
        # pass 5 is the gentler one, and 16 slots on cracks was measured only with pass 3
        Variant(
            "gpu_dt025_pass5",
            (*GPU, "sim.dt=0.025", "sim.solver_first_pass=5", "sim.solver_tail=0.05"),
        ),
        Variant(
            "gpu_dt025_cap16",
            (*ITER15_4, "sim.max_contacts=16", "sim.dt=0.025"),
            envs=("cracks",),
        ),
        # flat only: dt 0.05 (one physics step per control step) passes the 36-robot gate on
        # flat on both engines, but flags 15% of 2048 random designs unstable (RESULTS.md):
        # a speed reference, not a candidate
        Variant(
            "gpu_dt05_pass3",
            (*GPU, "sim.dt=0.05", "sim.solver_first_pass=3", "sim.solver_tail=0.05"),
            envs=("flat",),
        ),
        # MuJoCo Warp behind MJX (sim.mjx_impl=warp; needs warp-lang): the same rollout, only
        # the contacts that exist, converged robots out of the Newton loop; 5.5-6.9x MJX's own
        # engine when called directly, open loop (H100, 2026-12-22). sense_once is moot (MJX
        # reads the sensors apart only on its own engine) and max_contacts is ignored
        Variant("warp", (*ITER15_4, "sim.mjx_impl=warp")),
        Variant("warp_dt025", (*ITER15_4, "sim.mjx_impl=warp", "sim.dt=0.025")),
        # how Warp's calls replay as CUDA graphs on a GPU (sim.warp_graph; warp above)
        *(
            Variant(
                f"warp_dt025_{g}",
                (*ITER15_4, "sim.mjx_impl=warp", "sim.dt=0.025", f"sim.warp_graph=warp_{g}"),
            )
            for g in ("staged", "staged_ex")
        ),
        Variant(
            "gpu_pass3_fixed",
            (
                *GPU,
                "sim.solver_first_pass=3",
                "sim.solver_tail=0.05",
                "sim.solver_fixed_iterations=true",
            ),
        ),
    )
}


def _schedule(cfg) -> tuple[int, int]:
    """(physics steps per control step, physics steps per robot) of ``cfg``: its own, since
    ``sim.dt`` changes both."""
    substeps, n_control, _, _ = closed_loop.schedule(cfg)
    return substeps, substeps * n_control


def _sense_every_step(m, d, substeps, first_pass=0, tail=0.05, fixed=False, impl="jax"):
    step = lambda dd: solver.step(m, dd, first_pass, tail, fixed)  # noqa: E731
    return jax.lax.fori_loop(0, substeps, lambda _, dd: step(dd), d)


@contextlib.contextmanager
def levers(v: Variant, cfg):
    """Switches the code levers ``v`` turns off back to the code they replaced."""
    saved = rollout_mod.advance, bucket_mod.skid_radius_of
    if not v.sense_once:
        rollout_mod.advance = _sense_every_step
    if not v.skid_window:
        wheel = max(cfg.grid.component_radius) * cfg.grid.voxel_size
        bucket_mod.skid_radius_of = lambda _cfg: wheel
    rollout_mod._COMPILED.clear()  # a code lever changes the program but not its cache key
    try:
        yield
    finally:
        rollout_mod.advance, bucket_mod.skid_radius_of = saved
        rollout_mod._COMPILED.clear()


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--env", nargs="+", default=["flat", "cracks"])
    parser.add_argument("--batch", type=int, nargs="+", default=[16384])
    parser.add_argument("--c-batch", type=int, default=4096)
    parser.add_argument("--duration", type=float, default=1.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--unique", type=int, default=256)
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--c-physics", nargs="*", default=["", " ".join(ITER10_4)])
    parser.add_argument("--out", default=None)
    # the controller's share of the GPU step: each variant again without it (zero targets)
    parser.add_argument("--open-loop-too", action="store_true")
    args = parser.parse_args(argv)

    def cfg_with(overrides) -> config.Config:
        # buckets are built at their own size and tiled to the batch (padding is not measured)
        base = [f"sim.duration={args.duration}", f"sim.batch_sizes=[{args.unique}]"]
        return config.load([*base, *overrides])

    cfg0 = cfg_with([])
    _, steps = _schedule(cfg0)
    pool = encoders.batch_decoder()(genome.random(jax.random.key(0), 4096))
    specs = bucket_mod.specs_of(pool, cfg0)
    chosen = [specs[i] for i in designs_with(8, args.unique, pool)]
    partial = Path(args.out or ".") / "levers-partial.json"
    partial.parent.mkdir(parents=True, exist_ok=True)
    print(f"device: {device_description()}; host {os.cpu_count()} cores; {steps} steps", flush=True)
    rows = []
    for env in args.env:
        # the C baseline first, so a stage cut short by its timeout still has both sides
        for physics in args.c_physics:
            cfg = cfg_with(physics.split())
            c_substeps, c_steps = _schedule(cfg)
            nb = native.NativeBucket(chosen, env, cfg)
            row = {"env": env, "variant": f"C {physics or 'default'}", "batch": args.c_batch}
            (timed,) = time_native(
                tiled_native(nb, args.c_batch), cfg, c_steps, c_substeps, args.repeats
            )
            row |= timed
            row["c_open_robot_s_per_s"] = row["c_open_steps_per_s"] * cfg.sim.dt
            row["c_closed_robot_s_per_s"] = row["c_closed_steps_per_s"] * cfg.sim.dt
            rows.append(row)
            partial.write_text(json.dumps(rows, indent=1))
            print(
                f"{env:6s} {row['variant']:14s} open {row['c_open_steps_per_s']:>10,.0f} "
                f"closed {row['c_closed_steps_per_s']:>10,.0f} robot-steps/s "
                f"{row['c_closed_robot_s_per_s']:>9,.0f} robot-s/s (closed)",
                flush=True,
            )
        for name in args.variants:
            v = VARIANTS[name]
            if env not in v.envs:
                continue
            cfg = cfg_with(v.overrides)
            _, v_steps = _schedule(cfg)
            with levers(v, cfg):
                start = time.perf_counter()
                b = bucket_mod.build_bucket(chosen, env, cfg)
                build = time.perf_counter() - start
                for batch in args.batch:
                    row = {"env": env, "variant": name, "overrides": list(v.overrides)}
                    row |= dataclasses.asdict(v) | {"batch": batch, "build_s": build}
                    tiled = tiled_bucket(b, batch)
                    row |= time_mjx(tiled, env, cfg, v_steps, args.repeats)
                    if args.open_loop_too:
                        ol = time_mjx(tiled, env, cfg, v_steps, args.repeats, open_loop=True)
                        row |= {f"open_{key}": value for key, value in ol.items()}
                    # simulated robot-seconds per wall second: a larger timestep counts
                    row["mjx_robot_s_per_s"] = row["mjx_steps_per_s"] * cfg.sim.dt
                    rows.append(row)
                    partial.write_text(json.dumps(rows, indent=1))  # a timeout keeps the rest
                    print(
                        f"{env:6s} {name:14s} {batch:6d} {row['mjx_steps_per_s']:>12,.0f} "
                        f"robot-steps/s {row['mjx_robot_s_per_s']:>9,.0f} robot-s/s "
                        f"compile {row['mjx_compile_s']:.1f} s unstable {row['mjx_unstable']}"
                        + (
                            f" open loop {row['open_mjx_steps_per_s']:,.0f}"
                            if args.open_loop_too
                            else ""
                        ),
                        flush=True,
                    )
    payload = {"args": vars(args), "device": device_description(), "rows": rows}
    path = write_json("levers", payload, args.out)
    lines = [
        f"device: {payload['device']}; {args.duration:g} simulated s per robot "
        f"({steps} physics steps at the default timestep; each row at its own)",
        "",
        "closed loop (the controller in the loop) for every row; the open-loop ceiling apart",
        "",
        "| arena | variant | batch | robot-steps/s | robot-s/s | compile s | open loop steps/s |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        engine = "mjx" if "mjx_steps_per_s" in r else "c"
        rate = r.get("mjx_steps_per_s", r.get("c_closed_steps_per_s"))
        sim_s = r.get("mjx_robot_s_per_s", r.get("c_closed_robot_s_per_s"))
        comp = f"{r['mjx_compile_s']:.1f}" if "mjx_compile_s" in r else "-"
        open_rate = r.get("open_mjx_steps_per_s" if engine == "mjx" else "c_open_steps_per_s")
        ol = f"{open_rate:,.0f}" if open_rate is not None else "-"
        lines.append(
            f"| {r['env']} | {r['variant']} | {r['batch']} | {rate:,.0f} | {sim_s:,.0f} | {comp} "
            f"| {ol} |"
        )
    path.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {path}")
    return payload


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
