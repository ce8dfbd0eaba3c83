"""The whole evolution loop with the real simulator: evaluations/s and whether host work overlaps.

    python -m benchmarks.loop [--env flat] [--budget 96] [--queue 32] [--duration 2.0]
                              [--variant me2hk_s] [--out DIR]

Runs the same short evolution twice after a warm-up that compiles every bucket shape: with
``evo.overlap`` (the next bucket's MuJoCo models are built and dispatched before waiting for the
current one) and without. For each it reports wall time, designs/s, and the summed host time
spent building models, dispatching, and blocked waiting for results. If building overlaps
simulation, the overlapped run's wall time is shorter than the other's by up to the build time.

``--project`` turns the run without overlap into a projection of a whole run (by default the
paper's protocol: 10,000 designs x 1200 simulated seconds) at the same queue size and physics.
Without overlap every job's blocked wait is its device time, which grows with the simulated
duration (the rollout is one scan of a fixed step cost), while the rest of the wall time (host
model building, dispatch, archive updates) is paid per design whatever the duration. So

    device(T) = sum of waits x (T / duration) x (designs / evaluated)
    host      = (wall - sum of waits) x (designs / evaluated)

and the projected wall time lies between max(device, host) (host work fully hidden behind the
device, as ``evo.overlap`` aims for) and device + host. Each job's robot-steps/s (robots x
physics steps / wait) is reported too: the job sizes a queue produces, padded to
``sim.batch_sizes``, are what sets the device's pace. The warm-up's wall time minus the
measured run's is reported as the one-off compile cost.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from benchmarks.common import device_description, write_json
from sqevo import config
from sqevo.evo import Evolution, SimEvaluator


def one_run(cfg) -> dict:
    rows = []
    start = time.perf_counter()
    state = Evolution(cfg, SimEvaluator(cfg)).run(lambda u, s: rows.append(u))
    wall = time.perf_counter() - start
    return {
        "overlap": cfg.evo.overlap,
        "evaluated": state.evaluated,
        "wall_s": wall,
        "designs_per_s": state.evaluated / wall,
        "jobs": len(rows),
        "build_s": sum(u.build_s for u in rows),
        "dispatch_s": sum(u.dispatch_s for u in rows),
        "wait_s": sum(u.wait_s for u in rows),
        "coverage": rows[-1].coverage,
        # per job (real designs, its bucket, blocked wait), for the projection
        "job_sizes": [u.batch for u in rows],
        "job_components": [u.components for u in rows],
        "job_wait_s": [u.wait_s for u in rows],
    }


def project(run: dict, duration: float, dt: float, designs: int, seconds: float) -> dict:
    """A whole run's wall time from a measured run without overlap (see the module doc)."""
    if run["overlap"]:
        raise ValueError("project from the run without overlap: its waits are device time")
    per = designs / run["evaluated"]
    device = run["wait_s"] * seconds / duration * per
    host = (run["wall_s"] - run["wait_s"]) * per
    steps = round(duration / dt)
    jobs = zip(run["job_sizes"], run["job_wait_s"], strict=True)
    rates = [b * steps / w for b, w in jobs if w > 0]
    return {
        "designs": designs,
        "seconds": seconds,
        "device_s": device,
        "host_s": host,
        "overlapped_s": max(device, host),
        "serial_s": device + host,
        "robot_steps": designs * round(seconds / dt),
        "job_steps_per_s_median": float(np.median(rates)) if rates else float("nan"),
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--env", default="flat")
    parser.add_argument("--variant", default="me2hk_s")
    parser.add_argument("--budget", type=int, default=96)
    parser.add_argument("--queue", type=int, default=32)
    parser.add_argument("--duration", type=float, default=2.0)
    parser.add_argument("--batches", type=int, nargs="+", default=[4, 16, 64])
    parser.add_argument("--overrides", nargs="*", default=[], help="extra config overrides")
    parser.add_argument(
        "--project",
        nargs=2,
        type=float,
        metavar=("DESIGNS", "SECONDS"),
        default=None,
        help="project a run of DESIGNS designs of SECONDS simulated seconds (paper: 10000 1200)",
    )
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    base = [
        f"variant={args.variant}",
        f"env={args.env}",
        f"budget={args.budget}",
        f"evo.queue_size={args.queue}",
        f"sim.duration={args.duration}",
        f"sim.batch_sizes={sorted(args.batches)}",
        *args.overrides,
    ]
    print(f"device: {device_description()}; {' '.join(base)}")
    # warm-up: the same runs compile every (bucket, batch size) program they will use
    warm = [one_run(config.load([*base, f"evo.overlap={overlap}"])) for overlap in (True, False)]
    results = []
    for overlap in (True, False):
        r = one_run(config.load([*base, f"evo.overlap={overlap}"]))
        results.append(r)
        print(
            f"overlap={overlap!s:5}  wall {r['wall_s']:7.2f} s  {r['designs_per_s']:7.2f} "
            f"designs/s  jobs {r['jobs']:3d}  build {r['build_s']:6.2f} s  dispatch "
            f"{r['dispatch_s']:6.2f} s  wait {r['wait_s']:6.2f} s"
        )
    on, off = results
    saving = off["wall_s"] - on["wall_s"]
    print(
        f"overlap saves {saving:.2f} s of {off['wall_s']:.2f} s "
        f"({100 * saving / off['wall_s']:.0f}%); host build time {off['build_s']:.2f} s"
    )
    payload = {"args": vars(args), "config": base, "runs": results, "warmup": warm}
    # the warm-up compiled every program the measured runs use: the difference is compile time
    payload["compile_s"] = warm[0]["wall_s"] - on["wall_s"]
    if args.project:
        cfg = config.load(base)
        p = project(off, cfg.sim.duration, cfg.sim.dt, int(args.project[0]), args.project[1])
        payload["projection"] = p
        print(
            f"projected {p['designs']} designs x {p['seconds']:.0f} s: "
            f"device {p['device_s']:.0f} s, host {p['host_s']:.0f} s -> "
            f"{p['overlapped_s'] / 60:.1f} to "
            f"{p['serial_s'] / 60:.1f} min (+ {payload['compile_s']:.0f} s compile once); "
            f"median job {p['job_steps_per_s_median']:,.0f} robot-steps/s"
        )
    path = write_json("loop", payload, args.out)
    print(f"wrote {path}")
    return payload


if __name__ == "__main__":
    main()
