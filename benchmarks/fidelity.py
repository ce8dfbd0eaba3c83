"""The fidelity gate for a physics setting (sqevo/sim/fidelity.py), on whatever device JAX sees.

    python -m benchmarks.fidelity [--backend mjx|mujoco] [--overrides sim.solver_iterations=10 ...]
                                  [--scale 512] [--scale-duration 20] [--max-unstable 0.01]
    python -m benchmarks.fidelity --build      # recompute the stored reference (C engine, CPU)
    python -m benchmarks.fidelity --plugin my_arenas --reference ramp.npz --envs ramp --build
    python -m benchmarks.fidelity --plugin my_arenas --reference ramp.npz --backend mjx

``--plugin MODULE`` imports a module first (one that registers an arena, say); ``--reference``
reads, or with ``--build`` writes, another reference file than the stored one
(``experiments/fidelity/reference-v1.npz``), so a new arena is gated without touching it.

Scores the gate's fixed robots in both arenas with the run config plus ``--overrides`` on the
chosen backend, compares them with the stored reference, then runs the check at scale
(``--scale`` random designs for ``--scale-duration`` s per arena, at most ``--max-unstable``
of them unstable; ``--scale 0`` skips it), and prints, per arena, pass or FAIL with the
statistics; writes JSON. Exit status 1 when an arena fails either.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import sys
import time
from pathlib import Path

from benchmarks.common import device_description, write_json
from sqevo import config
from sqevo.sim import fidelity


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--backend", default="mujoco", choices=["mjx", "mujoco"])
    parser.add_argument("--overrides", nargs="*", default=[])
    parser.add_argument("--envs", nargs="+", default=None, help="default: the reference's")
    parser.add_argument("--build", action="store_true", help="(re)write the reference file")
    parser.add_argument("--reference", type=Path, default=fidelity.REFERENCE_PATH)
    parser.add_argument("--plugin", nargs="*", default=[], help="modules to import first")
    parser.add_argument(
        "--scale", type=int, default=fidelity.SCALE_ROBOTS, help="random designs; 0: skip"
    )
    parser.add_argument("--scale-duration", type=float, default=fidelity.SCALE_DURATION)
    parser.add_argument("--max-unstable", type=float, default=fidelity.MAX_UNSTABLE_SHARE)
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    if args.scale < 0:
        parser.error(f"--scale: got {args.scale}; allowed: >= 0 (0 skips the check at scale)")
    if args.scale_duration <= 0:
        parser.error(f"--scale-duration: got {args.scale_duration}; allowed: > 0")
    if not 0 <= args.max_unstable <= 1:
        parser.error(f"--max-unstable: got {args.max_unstable}; allowed: 0 to 1")
    for module in args.plugin:
        importlib.import_module(module)
    cfg = config.load(args.overrides)
    if args.build:
        start = time.perf_counter()
        envs = None if args.envs is None else tuple(args.envs)
        path = fidelity.build_reference(cfg, args.reference, envs)
        print(f"wrote {path} in {time.perf_counter() - start:.0f} s")
        return 0
    ref = fidelity.load_reference(args.reference)
    ref_envs = list(fidelity.reference_envs(ref))
    args.envs = ref_envs if args.envs is None else args.envs
    if missing := [e for e in args.envs if e not in ref_envs]:
        parser.error(f"--envs: {args.reference} has no {', '.join(missing)}; it has {ref_envs}")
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
    scale: list[fidelity.ScaleResult] = []
    scale_wall = 0.0
    if args.scale:
        start = time.perf_counter()
        scale = fidelity.stability_at_scale(
            cand_cfg, args.envs, args.scale, args.scale_duration, args.max_unstable
        )
        scale_wall = time.perf_counter() - start
        for r in scale:
            print(r.line())
        print(f"{args.scale} designs x {len(args.envs)} arenas in {scale_wall:.1f} s")
    payload = {
        "args": {**vars(args), "reference": str(args.reference)},
        "wall_s": wall,
        "results": [dataclasses.asdict(r) for r in results],
        "scale_wall_s": scale_wall,
        "scale": [dataclasses.asdict(r) | {"passed": r.passed} for r in scale],
    }
    print(f"wrote {write_json('fidelity', payload, args.out)}")
    return 0 if all(r.passed for r in [*results, *scale]) else 1


if __name__ == "__main__":
    sys.exit(main())
