"""Homeokinetic controller steps per second (vmapped over robots, inside lax.scan).

    python -m benchmarks.controller [--batches 1024 16384] [--n-in 16] [--n-out 12] [--steps 100]

Each robot runs ``--steps`` controller steps on a precomputed random input sequence (so only the
controller is timed), with sensor noise on (a PRNG split per step, as in a rollout).
Compile and run are timed separately; runs block on the result.
"""

from __future__ import annotations

import argparse
import time

import jax

from benchmarks.common import device_description, time_call, write_json
from sqevo.control import homeokinesis as hk


def build(n_in: int, n_out: int):
    def rollout(keys, xs):
        def one(key, x_seq):
            state = hk.init(n_in, n_out)
            step_keys = jax.random.split(key, x_seq.shape[0])
            state, ys = jax.lax.scan(
                lambda s, xk: hk.step(s, xk[0], xk[1]), state, (x_seq, step_keys)
            )
            return state.C, ys[-1]

        return jax.vmap(one, in_axes=(0, 1))(keys, xs)

    return jax.jit(rollout)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--batches", type=int, nargs="+", default=[1024, 16384])
    parser.add_argument("--n-in", type=int, default=16)
    # 16 / 16: the simulator pads every robot's controller to 2 x grid.max_components
    # sensors and motors, whatever its own count (docs/simulation.md)
    parser.add_argument("--n-out", type=int, default=16)
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)

    run = build(args.n_in, args.n_out)
    rows = []
    print(f"device: {device_description()}; {args.n_in} in / {args.n_out} out; {args.steps} steps")
    print(f"{'robots':>7} {'compile s':>10} {'run s':>9} {'steps/s':>12}")
    for batch in args.batches:
        xs = jax.random.uniform(
            jax.random.key(batch), (args.steps, batch, args.n_in), minval=-1, maxval=1
        )
        keys = jax.random.split(jax.random.key(0), batch)
        start = time.perf_counter()
        jax.block_until_ready(run(keys, xs))
        first = time.perf_counter() - start
        median, times = time_call(lambda k=keys, x=xs: run(k, x), args.repeats)
        rate = batch * args.steps / median
        rows.append(
            {
                "robots": batch,
                "n_in": args.n_in,
                "n_out": args.n_out,
                "steps": args.steps,
                "first_call_s": first,
                "run_s": median,
                "run_times_s": times,
                "controller_steps_per_s": rate,
            }
        )
        print(f"{batch:>7} {first:>10.2f} {median:>9.3f} {rate:>12.0f}")
    path = write_json("controller", {"rows": rows}, args.out)
    print(f"wrote {path}")
    return {"rows": rows}


if __name__ == "__main__":
    main()
