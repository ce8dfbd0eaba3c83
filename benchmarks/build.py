"""Host time to build MJX buckets, per robot: the bucket builder against converting every robot.

    python -m benchmarks.build [--designs 400] [--env flat cracks] [--out DIR]

Draws random SQ-CPPN designs, keeps those of the most common slot count (one bucket) and, per
arena, times ``build_bucket`` (MuJoCo compile of every robot, ``mjx.put_model`` of the first,
the rest read from MuJoCo's arrays) against compiling and converting every robot with
``mjx.put_model`` (what building a bucket cost before, without its stacking). This is the host
work every MJX design costs, on one core, before the device simulates it.
"""

from __future__ import annotations

import argparse
import collections
import time

import jax

from benchmarks.common import device_description, write_json
from sqevo import config, encoders, genome
from sqevo.sim import bucket as bucket_mod
from sqevo.sim.robot import compile_model


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--designs", type=int, default=400)
    p.add_argument("--env", nargs="+", default=["flat", "cracks"])
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    cfg = config.load(["sim.backend=mjx", "preset=gpu_jax"])
    pool = encoders.batch_decoder()(genome.random(jax.random.key(0), args.designs))
    specs = bucket_mod.specs_of(pool, cfg)
    k = collections.Counter(len(s.slots) for s in specs).most_common(1)[0][0]
    same = [s for s in specs if len(s.slots) == k]
    rows = []
    for env in args.env:
        bucket_mod.build_bucket(same[:2], env, cfg)  # first-call costs out of the timing
        start = time.perf_counter()
        bucket_mod.build_bucket(same, env, cfg)
        bucket_s = time.perf_counter() - start
        start = time.perf_counter()
        for s in same:
            bucket_mod._put(compile_model(s, env, cfg))
        each_s = time.perf_counter() - start
        start = time.perf_counter()
        for s in same:
            compile_model(s, env, cfg)
        compile_s = time.perf_counter() - start
        row = {
            "env": env,
            "robots": len(same),
            "slots": k,
            "build_bucket_ms_per_robot": 1e3 * bucket_s / len(same),
            "put_each_ms_per_robot": 1e3 * each_s / len(same),
            "mujoco_compile_ms_per_robot": 1e3 * compile_s / len(same),
        }
        rows.append(row)
        print(
            f"{env:6s} {len(same)} robots of {k} slots: build_bucket "
            f"{row['build_bucket_ms_per_robot']:.1f} ms a robot; compile + put_model each "
            f"{row['put_each_ms_per_robot']:.1f}; MuJoCo compile alone "
            f"{row['mujoco_compile_ms_per_robot']:.1f}",
            flush=True,
        )
    payload = {"device": device_description(), "rows": rows}
    print(f"-> {write_json('build', payload, args.out)}")
    return payload


if __name__ == "__main__":
    main()
