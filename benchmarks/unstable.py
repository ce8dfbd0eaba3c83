"""What one unstable robot costs the rest of its MJX batch.

    python -m benchmarks.unstable [--env flat] [--robots 8] [--components 2] [--duration 4]
                                  [--unique 256] [--repeats 3] [--set KEY=VALUE ...] [--out DIR]

A bucket of ``--robots`` random SQ-CPPN designs with exactly ``--components`` components (up
to ``--unique`` distinct ones, repeated) runs closed loop (the homeokinetic controller) twice
in one compiled program: as drawn, and with robot 0's actuators turned into positive feedback
with no force limit (gain x 1e3, bias x -1e3), which makes it explode within its first control
steps and be flagged unstable. Both runs are timed after a warm-up; the ratio is what the
flagged robot costs its batch mates.

Why: a flagged robot stays frozen, but under vmap its physics step still runs every control
step. Stepped from its last sane state it re-ran its explosion each time, so the Newton solve
and its line search ran to their limits and the whole batch waited for it (MJX's vmapped while
loops stop when their last robot does). The rollout now parks a flagged robot's step out of
contact, at rest, with no actuator force (``rollout._parked``). The script uses only the
public rollout, so the same command measures the code before and after.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import jax
import numpy as np

from benchmarks.common import device_description, time_call, write_json
from benchmarks.throughput import designs_with, tiled_bucket
from sqevo import config, encoders, genome
from sqevo.sim import bucket as bucket_mod
from sqevo.sim import rollout as rollout_mod


def broken(model, row: int = 0):
    """``model`` with robot ``row``'s actuators as unbounded positive feedback."""
    return model.replace(
        actuator_gainprm=model.actuator_gainprm.at[row].multiply(1e3),
        actuator_biasprm=model.actuator_biasprm.at[row].multiply(-1e3),
        actuator_forcerange=model.actuator_forcerange.at[row].multiply(1e9),
    )


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--env", default="flat")
    p.add_argument("--robots", type=int, default=8)
    p.add_argument("--components", type=int, default=2)
    p.add_argument("--duration", type=float, default=4.0)
    p.add_argument("--unique", type=int, default=256, help="distinct designs, tiled")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--set", nargs="*", default=[], help="config overrides (physics settings)")
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)
    if args.robots < 2:
        p.error("--robots: at least 2 (one broken robot and its batch mates)")
    cfg = config.load(["sim.backend=mjx", f"sim.duration={args.duration}", *args.set])
    pool = encoders.batch_decoder(cfg)(genome.random(jax.random.key(0), 1024, "sq_cppn", cfg))
    # up to --unique distinct designs, repeated to --robots rows
    idx = designs_with(args.components, min(args.unique, args.robots), pool)
    specs = bucket_mod.specs_of(pool, cfg)
    bucket = bucket_mod.build_bucket([specs[i] for i in idx], args.env, cfg)
    bucket = tiled_bucket(bucket, args.robots)
    if bucket.model.actuator_gainprm.shape[1] == 0:
        raise SystemExit("these robots have no actuators to break; pick --components > 0")
    keys = jax.random.split(jax.random.key(1), args.robots)
    cmd = np.zeros((args.robots, 2 * cfg.grid.max_components), np.float32)
    rows = {}
    for name, model in (("clean", bucket.model), ("one_unstable", broken(bucket.model))):
        b = dataclasses.replace(bucket, model=model)

        def run(b=b):
            return rollout_mod.rollout_bucket(b, keys, cmd, args.env, cfg, open_loop=False)

        out = jax.block_until_ready(run())  # compiles on the first call, warms the second
        median, times = time_call(run, args.repeats)
        rows[name] = {
            "seconds": median,
            "times": times,
            "unstable": np.asarray(out.unstable).astype(int).tolist(),
        }
        print(f"{name:13s} {median:8.3f} s  unstable robots {int(np.sum(out.unstable))}")
    if not rows["one_unstable"]["unstable"][0]:
        raise SystemExit("the broken robot was not flagged unstable: nothing was measured")
    ratio = rows["one_unstable"]["seconds"] / rows["clean"]["seconds"]
    print(f"one unstable robot makes its batch {ratio:.2f}x as slow ({device_description()})")
    payload = {
        "env": args.env,
        "robots": args.robots,
        "components": args.components,
        "duration": args.duration,
        "overrides": args.set,
        "rows": rows,
        "ratio": ratio,
    }
    path = write_json("unstable", payload, args.out)
    print(f"wrote {path}")
    return payload


if __name__ == "__main__":
    main(sys.argv[1:])
