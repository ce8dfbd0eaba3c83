"""Closed-loop simulation throughput per bucket and batch size, on whatever device JAX sees.

    python -m benchmarks.throughput [--env flat cracks] [--components 2 4 8] [--batches 4 16 64]
                                    [--duration 1.0] [--repeats 3] [--out DIR]

For each arena, component count K and batch size: host time to build the bucket (MuJoCo
compile + put_model + stacking), first call (XLA compile + run), then the median of
``--repeats`` blocked runs, as robot-steps/s (robots x physics steps / second). Robots are
random designs from the SQ encoder with exactly K components (the batch repeats them if too few).
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.common import device_description, time_call, write_json
from sqevo import config, encoders, genome
from sqevo.sim import bucket as bucket_mod
from sqevo.sim import rollout as rollout_mod


def designs_with(k: int, n: int, pool) -> list[int]:
    idx = np.flatnonzero((np.asarray(pool.comp_type) > 0).sum(1) == k)
    if len(idx) == 0:
        raise SystemExit(f"no random design with {k} components in the pool; pick another K")
    return list(np.resize(idx, n))


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--env", nargs="+", default=["flat", "cracks"])
    parser.add_argument("--components", type=int, nargs="+", default=[2, 4, 8])
    parser.add_argument("--batches", type=int, nargs="+", default=[4, 16, 64])
    parser.add_argument("--duration", type=float, default=1.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)

    cfg = config.load([f"sim.duration={args.duration}", f"sim.batch_sizes={sorted(args.batches)}"])
    substeps, n_control, _, _ = rollout_mod.schedule(cfg)
    steps = substeps * n_control
    pool = jax.jit(jax.vmap(encoders.decode))(genome.random(jax.random.key(0), 2048))
    rows = []
    print(f"device: {device_description()}; {steps} physics steps per robot, dt {cfg.sim.dt}")
    print(
        f"{'env':>6} {'K':>2} {'batch':>6} {'build s':>8} {'first s':>8} {'run s':>8} "
        f"{'steps/s':>10}"
    )
    specs = bucket_mod.specs_of(pool, cfg)
    for env in args.env:
        for k in args.components:
            for batch in args.batches:
                chosen = [specs[i] for i in designs_with(k, batch, pool)]
                start = time.perf_counter()
                b = bucket_mod.build_bucket(chosen, env, cfg)
                build = time.perf_counter() - start
                run = rollout_mod.compiled_rollout(k, env, cfg, b.in_axes)
                keys = jax.random.split(jax.random.key(1), len(b.in_select))
                cmd = jnp.zeros((len(b.in_select), 2 * cfg.grid.max_components))
                call = lambda b=b, keys=keys, cmd=cmd, run=run: run(  # noqa: E731
                    b.model, b.in_select, b.out_channel, b.out_scale, keys, cmd
                )
                start = time.perf_counter()
                jax.block_until_ready(call())
                first = time.perf_counter() - start
                median, times = time_call(call, args.repeats)
                rate = len(b.in_select) * steps / median
                rows.append(
                    {
                        "env": env,
                        "components": k,
                        "batch": len(b.in_select),
                        "physics_steps": steps,
                        "build_s": build,
                        "first_call_s": first,
                        "run_s": median,
                        "run_times_s": times,
                        "robot_steps_per_s": rate,
                    }
                )
                print(
                    f"{env:>6} {k:>2} {len(b.in_select):>6} {build:>8.2f} {first:>8.2f} "
                    f"{median:>8.3f} {rate:>10.0f}"
                )
    path = write_json("throughput", {"rows": rows, "dt": cfg.sim.dt}, args.out)
    print(f"wrote {path}")
    return {"rows": rows}


if __name__ == "__main__":
    main()
