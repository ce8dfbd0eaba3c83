"""The fidelity gate for a physics setting (sqevo/sim/fidelity.py), on whatever device JAX sees.

    python -m benchmarks.fidelity [--backend mjx|mujoco] [--overrides sim.solver_iterations=10 ...]
    python -m benchmarks.fidelity --build      # recompute the stored reference (C engine, CPU)

Scores the gate's fixed robots in both arenas with the run config plus ``--overrides`` on the
chosen backend, compares them with the stored reference and prints, per arena, pass or FAIL
with the statistics; writes JSON. Exit status 1 when an arena fails.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

from benchmarks.common import device_description, write_json
from sqevo import config
from sqevo.sim import fidelity


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--backend", default="mujoco", choices=["mjx", "mujoco"])
    parser.add_argument("--overrides", nargs="*", default=[])
    ref_envs = list(fidelity.reference_envs(fidelity.load_reference()))
    parser.add_argument("--envs", nargs="+", default=ref_envs, choices=ref_envs)
    parser.add_argument("--build", action="store_true", help="rewrite the reference file")
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    cfg = config.load(args.overrides)
    if args.build:
        start = time.perf_counter()
        path = fidelity.build_reference(cfg)
        print(f"wrote {path} in {time.perf_counter() - start:.0f} s")
        return 0
    ref = fidelity.load_reference()
    morphs, _ = fidelity.designs(cfg)
    cand_cfg = config.replace(cfg, {"sim.backend": args.backend, "sim.duration": fidelity.DURATION})
    start = time.perf_counter()
    cand = fidelity.evaluate_set(morphs, cand_cfg, seed=0, envs=args.envs)
    wall = time.perf_counter() - start
    results = fidelity.compare(cand, ref, cfg.arena.tiles, envs=args.envs)
    print(f"device: {device_description()}; backend {args.backend}; overrides {args.overrides}")
    for r in results:
        print(r.line())
    print(f"{len(morphs.comp_type)} robots x {len(args.envs)} arenas in {wall:.1f} s")
    payload = {
        "args": vars(args),
        "wall_s": wall,
        "results": [dataclasses.asdict(r) for r in results],
    }
    print(f"wrote {write_json('fidelity', payload, args.out)}")
    return 0 if all(r.passed for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
