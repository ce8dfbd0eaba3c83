"""The whole evolution loop with the real simulator: evaluations/s and whether host work overlaps.

    python -m benchmarks.loop [--env flat] [--budget 96] [--queue 32] [--duration 2.0]
                              [--variant me2hk_s] [--out DIR]

Runs the same short evolution twice after a warm-up that compiles every bucket shape: with
``evo.overlap`` (the next bucket's MuJoCo models are built and dispatched before waiting for the
current one) and without. For each it reports wall time, designs/s, and the summed host time
spent building models, dispatching, and blocked waiting for results. If building overlaps
simulation, the overlapped run's wall time is shorter than the other's by up to the build time.
"""

from __future__ import annotations

import argparse
import time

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
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--env", default="flat")
    parser.add_argument("--variant", default="me2hk_s")
    parser.add_argument("--budget", type=int, default=96)
    parser.add_argument("--queue", type=int, default=32)
    parser.add_argument("--duration", type=float, default=2.0)
    parser.add_argument("--batches", type=int, nargs="+", default=[4, 16, 64])
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    base = [
        f"variant={args.variant}",
        f"env={args.env}",
        f"budget={args.budget}",
        f"evo.queue_size={args.queue}",
        f"sim.duration={args.duration}",
        f"sim.batch_sizes={sorted(args.batches)}",
    ]
    print(f"device: {device_description()}; {' '.join(base)}")
    # warm-up: the same runs compile every (bucket, batch size) program they will use
    for overlap in (True, False):
        one_run(config.load([*base, f"evo.overlap={overlap}"]))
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
    payload = {"args": vars(args), "runs": results}
    path = write_json("loop", payload, args.out)
    print(f"wrote {path}")
    return payload


if __name__ == "__main__":
    main()
