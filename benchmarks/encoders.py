"""Decoded genomes per second for both encodings over batch sizes, on whatever device JAX sees.

    python -m benchmarks.encoders [--sizes 256 1024 4096 16384] [--repeats 3] [--out DIR]

Compile time and run time are measured separately; every run blocks on its result.
"""

from __future__ import annotations

import argparse
import time

import jax

from benchmarks.common import device_description, time_call, write_json
from sqevo import encoders, genome


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sizes", type=int, nargs="+", default=[256, 1024, 4096, 16384])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--encodings", nargs="+", default=list(genome.ENCODINGS))
    parser.add_argument(
        "--out", default=None, help="directory for the JSON (default benchmarks/results)"
    )
    args = parser.parse_args(argv)

    decode = jax.jit(jax.vmap(encoders.decode))
    rows = []
    print(f"device: {device_description()}")
    print(f"{'encoding':>10} {'batch':>7} {'compile s':>10} {'run s':>9} {'genomes/s':>11}")
    for encoding in args.encodings:
        for size in args.sizes:
            pop = genome.random(jax.random.key(size), size, encoding=encoding)
            jax.block_until_ready(pop)
            start = time.perf_counter()
            jax.block_until_ready(decode(pop))  # compile (or cache load) + first run
            first = time.perf_counter() - start
            median, times = time_call(lambda p=pop: decode(p), args.repeats)
            rate = size / median
            rows.append(
                {
                    "encoding": encoding,
                    "batch": size,
                    "first_call_s": first,
                    "run_s": median,
                    "run_times_s": times,
                    "genomes_per_s": rate,
                }
            )
            print(f"{encoding:>10} {size:>7} {first:>10.2f} {median:>9.4f} {rate:>11.0f}")
    path = write_json("encoders", {"rows": rows}, args.out)
    print(f"wrote {path}")
    return {"rows": rows}


if __name__ == "__main__":
    main()
