"""MJX on a CPU with sqevo's Cholesky (sqevo/sim/cpu_cholesky.py) against jaxlib's LAPACK kernel.

    python -m benchmarks.cholesky [--env flat cracks] [--robots 64] [--duration 1]
                                  [--overrides preset=gpu_jax] [--timeout 300] [--out DIR]

Per arena, the same closed-loop MJX rollout (``--robots`` random 8-component designs, the run's
config plus ``--overrides``) runs once with each lowering of ``cholesky``, each in its own
process so that a deadlock is a timeout (jaxlib 0.10's kernel blocks XLA's pool threads on its
own chunks: docs/performance.md §6). Reports per side the first call (compile included), the
fastest of two more, and whether it finished; and how far the two sides' lowest chassis heights
are apart (float32 rounding, or chaos). Writes JSON.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

import numpy as np

from benchmarks.common import device_description, write_json

SIDES = ("sqevo", "lapack")


def run_side(side: str, env: str, robots: int, duration: float, overrides: list[str]) -> dict:
    """One side in this process: the rollout timed; the lowest heights for the comparison."""
    import jax
    from jax._src.lax import linalg as lax_linalg  # jaxlib's own CPU rule, to put it back
    from jax.interpreters import mlir

    from benchmarks.stability import run_setting
    from benchmarks.throughput import designs_with
    from sqevo import config, encoders, genome
    from sqevo.sim import bucket as bucket_mod

    if side == "lapack":
        mlir.register_lowering(
            jax.lax.linalg.cholesky_p, lax_linalg._cholesky_cpu_lowering, platform="cpu"
        )
    cfg = config.load([f"sim.duration={duration}", f"sim.batch_sizes=[{robots}]", *overrides])
    pool = encoders.batch_decoder()(genome.random(jax.random.key(0), 4096))
    specs = bucket_mod.specs_of(pool, cfg)
    b = bucket_mod.build_bucket([specs[i] for i in designs_with(8, robots, pool)], env, cfg)
    keys = jax.random.split(jax.random.key(1), robots)
    first = run_setting(b, env, cfg, keys, False)
    again = [run_setting(b, env, cfg, keys, False)["seconds"] for _ in range(2)]
    return {
        "first_s": first["seconds"],
        "s": min(again),
        "unstable": int(first["unstable"].sum()),
        "lowest_z": first["lowest_z"].tolist(),
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--env", nargs="+", default=["flat", "cracks"])
    parser.add_argument("--robots", type=int, default=64)
    parser.add_argument("--duration", type=float, default=1.0)
    parser.add_argument("--overrides", nargs="*", default=["preset=gpu_jax"])
    parser.add_argument("--timeout", type=float, default=300.0)
    parser.add_argument("--out", default=None)
    parser.add_argument("--side", choices=SIDES, help=argparse.SUPPRESS)  # the child's part
    args = parser.parse_args(argv)
    if args.side:
        (env,) = args.env
        side = run_side(args.side, env, args.robots, args.duration, args.overrides)
        print("RESULT " + json.dumps(side))
        return side

    rows = []
    for env in args.env:
        row: dict = {"env": env, "robots": args.robots}
        for side in SIDES:
            cmd = [sys.executable, "-m", "benchmarks.cholesky", "--side", side, "--env", env]
            cmd += ["--robots", str(args.robots), "--duration", str(args.duration)]
            cmd += ["--overrides", *args.overrides]
            start = time.perf_counter()
            try:
                proc = subprocess.run(cmd, capture_output=True, text=True, timeout=args.timeout)
                lines = [x for x in proc.stdout.splitlines() if x.startswith("RESULT ")]
                if proc.returncode or not lines:  # kept as a row: the other side still counts
                    row[side] = {"failed": proc.stderr[-2000:]}
                else:
                    row[side] = json.loads(lines[-1][len("RESULT ") :])
            except subprocess.TimeoutExpired:
                row[side] = {"hung_after_s": time.perf_counter() - start}
        done = [s for s in SIDES if "s" in row[s]]
        if len(done) == 2:
            row["sqevo_over_lapack_time"] = row["sqevo"]["s"] / row["lapack"]["s"]
            gap = np.abs(np.subtract(row["sqevo"]["lowest_z"], row["lapack"]["lowest_z"]))
            row["lowest_z_gap_median_m"] = float(np.median(gap))
            row["lowest_z_gap_max_m"] = float(gap.max())
        for side in done:
            del row[side]["lowest_z"]  # compared above; 2 x robots numbers are not a summary
        rows.append(row)
        print(json.dumps(row), flush=True)
    payload = {"args": vars(args), "device": device_description(), "rows": rows}
    print(f"wrote {write_json('cholesky', payload, args.out)}")
    return payload


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
