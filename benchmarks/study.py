"""A study against the same runs one after another: what shared simulation batches buy.

    python -m benchmarks.study [--env flat] [--variants me2hk_s me2hk_c mehk_s mehk_c]
                               [--budget 200] [--duration 5] [--backend mujoco] [--out DIR]
                               [--project]

Runs every variant once with ``train`` (one after another), then the same runs as one study
(``sqevo.evo.study``), each after a warm-up that compiles every program, and reports for both:
wall time, designs/s and robot-steps/s (robots x physics steps per simulated second). The study's
runs evaluate exactly what they evaluate alone (tests/evo/test_study.py), so the two do the
same work and the ratio of their rates is what sharing batches buys.

The study's own time split (its ``summary.json``'s ``time``: building models, the simulator's
calls, other host work) gives the host work a design costs besides its simulation
(``host_s_per_design``: everything outside the simulator's calls, over the designs).

``--project`` turns the measured study rate into wall times of the paper's 160-run study
(10,000 designs x 1,200 simulated seconds each) on this machine and, from the per-core rate, on
a 16-core host; the C engine's cost per robot-step does not depend on the simulated duration or
the batch, so robot-steps/s carries over. MJX's does depend on the batch (a GPU is faster per
robot with more robots), so on MJX the projection holds only for studies whose waves are as
large as this benchmark's; project a GPU study from a real study's waves instead
(benchmarks/RESULTS.md, *Study scale on one GPU*).
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

from benchmarks.common import device_description, write_json
from sqevo import config
from sqevo.evo import run
from sqevo.evo.study import Study, run_study
from sqevo.sim.closed_loop import schedule

PAPER_DESIGNS = 160 * 10_000
PAPER_DURATION = 1200.0


def _overrides(args: argparse.Namespace) -> tuple[str, ...]:
    return (
        f"budget={args.budget}",
        f"sim.duration={args.duration}",
        f"sim.backend={args.backend}",
        f"evo.queue_size={args.queue}",
        "evo.plots=false",
        "evo.export_elites=0",
        *args.set,
    )


def steps_per_design(cfg: config.Config) -> int:
    substeps, n_control, _, _ = schedule(cfg)
    return substeps * n_control


def rates(wall: float, designs: int, steps: int, dt: float) -> dict:
    """What a timed piece of work did: designs and robot-steps, each per wall second, and
    simulated robot-seconds per wall second (robot-steps/s x dt)."""
    return {
        "wall_s": wall,
        "designs": designs,
        "robot_steps": steps,
        "designs_per_s": designs / wall,
        "robot_steps_per_s": steps / wall,
        "robot_s_per_s": steps / wall * dt,
    }


def sequential(study: Study, root: Path) -> dict:
    """The study's runs with ``train``, one after another."""
    start = time.perf_counter()
    steps = designs = 0
    walls = []
    for entry in study.runs:
        cfg = study.run_config(entry, root)
        t = time.perf_counter()
        summary = run.train(cfg, run_dir=root / entry.name)
        walls.append(time.perf_counter() - t)
        designs += summary["evaluated"]
        steps += summary["evaluated"] * steps_per_design(cfg)
    wall = time.perf_counter() - start
    dt = study.run_config(study.runs[0], root).sim.dt
    return rates(wall, designs, steps, dt) | {"run_wall_s": walls}


def together(study: Study, root: Path) -> dict:
    """The same runs as one study, with its time split (``time``, see ``study_time``)."""
    start = time.perf_counter()
    summary = run_study(study, root)
    wall = time.perf_counter() - start
    designs = sum(r["evaluated"] for r in summary["runs"])
    cfg = study.run_config(study.runs[0], root)
    return rates(wall, designs, designs * steps_per_design(cfg), cfg.sim.dt) | {
        "time": summary["time"]
    }


def project(rate_steps: float, dt: float, cores: int, host_cores: int = 16) -> dict:
    """Wall hours of the paper's study at a measured robot-steps/s (the C engine's work per
    robot-step is the same at any duration), on this machine and scaled per core to a host."""
    steps = PAPER_DESIGNS * round(PAPER_DURATION / dt)
    here = steps / rate_steps
    return {
        "paper_robot_steps": steps,
        "this_machine_h": here / 3600,
        f"host_{host_cores}_cores_h": here * cores / host_cores / 3600,
    }


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--env", default="flat")
    p.add_argument("--variants", nargs="+", default=list(config.variants()))
    p.add_argument("--budget", type=int, default=200)
    p.add_argument("--duration", type=float, default=5.0)
    p.add_argument("--queue", type=int, default=100)
    p.add_argument("--backend", default="mujoco")
    p.add_argument("--set", nargs="*", default=[], help="more train overrides")
    p.add_argument("--no-warmup", action="store_true", help="skip the compile warm-up")
    p.add_argument("--project", action="store_true")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    study = Study(tuple(args.variants), (args.env,), (0,), _overrides(args))
    root = Path(tempfile.mkdtemp(prefix="sqevo-bench-study-"))
    try:
        if not args.no_warmup:  # every program compiled (and cached) before anything is timed
            warm = Study(
                study.variants,
                study.envs,
                (99,),
                (*study.overrides, "budget=" + str(2 * args.queue)),
            )
            run_study(warm, root / "warm")
        seq = sequential(study, root / "sequential")
        tog = together(study, root / "study")
    finally:
        shutil.rmtree(root, ignore_errors=True)
    cfg = study.run_config(study.runs[0], root)
    result = {
        "env": args.env,
        "variants": list(args.variants),
        "budget": args.budget,
        "duration_s": args.duration,
        "queue": args.queue,
        "backend": args.backend,
        "dt": cfg.sim.dt,
        "cores": os.cpu_count(),
        "sequential": seq,
        "study": tog,
        "speedup": tog["robot_steps_per_s"] / seq["robot_steps_per_s"],
    }
    # what a design costs besides its simulation (decode, models, inserts, logs): the study's
    # time outside the simulator's calls
    t = tog["time"]
    result["host_s_per_design"] = (t["build_s"] + t["other_s"]) / max(tog["designs"], 1)
    if args.project:
        result["projection"] = project(tog["robot_steps_per_s"], cfg.sim.dt, os.cpu_count() or 1)
        host_h = PAPER_DESIGNS * result["host_s_per_design"] / 3600
        # the simulator's seconds per robot-step, as measured inside the study's loop
        sim_h = result["projection"]["paper_robot_steps"] / tog["robot_steps"] * t["simulator_s"]
        sim_h /= 3600
        # a wave's next designs exist only once its results are in, so a study's host work
        # and simulation add up (the loop overlaps them only across several jobs in flight)
        result["projection"] |= {"host_h": host_h, "simulator_h": sim_h, "serial_h": host_h + sim_h}
    path = write_json("study", result, args.out)
    print(
        f"{device_description()}: {len(args.variants)} runs x {args.budget} designs x "
        f"{args.duration} s, {args.env}"
    )
    for name, r in (("one after another", seq), ("as one study", tog)):
        print(
            f"  {name:18s} {r['wall_s']:8.1f} s  {r['designs_per_s']:7.2f} designs/s  "
            f"{r['robot_steps_per_s'] / 1e3:8.1f}k robot-steps/s  "
            f"{r['robot_s_per_s']:8.1f} simulated robot-s/s"
        )
    print(f"  study / sequential: {result['speedup']:.2f}x")
    print(
        f"  host work: {result['host_s_per_design'] * 1e3:.1f} ms a design; "
        f"{100 * tog['time']['simulator_share']:.0f}% of the study in the simulator's calls"
    )
    if args.project:
        print(f"  projection: {result['projection']}")
    print(f"-> {path}")
    return result


if __name__ == "__main__":
    main()
