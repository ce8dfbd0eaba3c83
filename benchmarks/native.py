"""The ``mujoco`` backend: closed-loop robot-steps/s against the open-loop mujoco.rollout ceiling.

    python -m benchmarks.native [--env flat cracks] [--batches 64 256 1024] [--duration 2]
                                [--components 8] [--threads 0] [--out DIR]

For each arena and batch size, random SQ-CPPN designs with K components (the batch repeats
them if too few) are built once; then

- closed loop: :func:`sqevo.sim.native.rollout_native` (controller every control period), the
  path ``sim.backend=mujoco`` takes; it records the actuator targets it sent;
- ceiling: one ``mujoco.rollout.rollout`` call over all steps replaying those targets open
  loop, on a persistent pool of every core: the same motion (so the same contacts and solver
  work) at the fastest the C engine goes on this machine. Constant zero controls would flatter
  the ceiling: robots at rest are cheaper to simulate than moving ones.

Both are timed after a warm-up (the controller's jit compile), median of ``--repeats``.
"""

from __future__ import annotations

import argparse
import os
import time

import jax
import mujoco
import mujoco.rollout
import numpy as np

from benchmarks.common import device_description, write_json
from sqevo import config, encoders, genome
from sqevo.sim import bucket as bucket_mod
from sqevo.sim import native, rollout


def _median(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return sorted(times)[len(times) // 2]


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--env", nargs="+", default=["flat", "cracks"])
    parser.add_argument("--batches", type=int, nargs="+", default=[64, 256, 1024])
    parser.add_argument("--components", type=int, default=8)
    parser.add_argument("--duration", type=float, default=2.0)
    parser.add_argument("--threads", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    cfg = config.load(
        [
            f"sim.duration={args.duration}",
            f"sim.threads={args.threads}",
            "sim.backend=mujoco",
            f"sim.batch_sizes={sorted(args.batches)}",
        ]
    )
    substeps, n_control, _, _ = rollout.schedule(cfg)
    steps = substeps * n_control
    pool = jax.jit(jax.vmap(encoders.decode))(genome.random(jax.random.key(0), 2048))
    idx = np.flatnonzero((np.asarray(pool.comp_type) > 0).sum(1) == args.components)
    specs = bucket_mod.specs_of(jax.tree.map(lambda a: a[idx], pool), cfg)
    n_threads = native.threads(cfg)
    print(
        f"device: {device_description()}, {n_threads} threads; K={args.components}; "
        f"{steps} physics steps per robot, dt {cfg.sim.dt}"
    )
    print(f"{'env':>6} {'batch':>6} {'ceiling steps/s':>16} {'closed loop':>12} {'ratio':>6}")
    rows = []
    for env in args.env:
        for batch in args.batches:
            chosen = [specs[i] for i in np.resize(np.arange(len(specs)), batch)]
            b = native.NativeBucket(chosen, env, cfg)
            datas = [mujoco.MjData(b.models[0]) for _ in range(n_threads)]
            keys = jax.random.split(jax.random.key(1), batch)
            cmds = np.zeros((batch, 2 * cfg.grid.max_components), np.float32)
            recorded = np.zeros((batch, n_control, b.models[0].nu))

            def closed(b=b, keys=keys, cmds=cmds, recorded=recorded):
                native.rollout_native(b, keys, cmds, cfg, controls_out=recorded)

            closed()  # warm-up (compiles the controller for this batch size), records controls
            replay = np.ascontiguousarray(np.repeat(recorded, substeps, axis=1))

            def ceiling(b=b, datas=datas, replay=replay):
                mujoco.rollout.rollout(
                    b.models, datas, b.state, replay, nstep=steps, persistent_pool=True
                )

            ceiling()
            t_ceiling = _median(ceiling, args.repeats)
            t_closed = _median(closed, args.repeats)
            r = {
                "env": env,
                "batch": batch,
                "components": args.components,
                "physics_steps": steps,
                "threads": n_threads,
                "ceiling_steps_per_s": batch * steps / t_ceiling,
                "closed_loop_steps_per_s": batch * steps / t_closed,
                "ratio": t_ceiling / t_closed,
            }
            rows.append(r)
            print(
                f"{env:>6} {batch:>6} {r['ceiling_steps_per_s']:>16,.0f} "
                f"{r['closed_loop_steps_per_s']:>12,.0f} {r['ratio']:>6.2f}"
            )
    payload = {"args": vars(args), "cores": os.cpu_count(), "rows": rows}
    print(f"wrote {write_json('native', payload, args.out)}")
    return payload


if __name__ == "__main__":
    main()
