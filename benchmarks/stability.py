"""Does a solver setting let robots sink into the terrain? Many robots, one run, MJX.

    python -m benchmarks.stability [--env cracks flat] [--robots 2048] [--components 8]
                                   [--duration 2] [--settings 100/50 15/4 "preset=gpu_jax" ...]
                                   [--modes rest closed] [--out DIR]

Each setting is a list of config overrides in one argument (``"preset=gpu_jax sim.dt=0.025"``), or
the shorthand "Newton iterations / line-search iterations", optionally "/ first pass" (the
two-pass solve of ``sim.solver_first_pass``, with ``--tail``); "" is the run's defaults. The
first setting is the reference. Each setting builds its own robot specs and bucket, so settings
that change the robots or the model (``robot.*``, ``sim.max_contacts``, ``sim.dt``) are measured
as a run would simulate them; the designs are decoded once, under the default design space.
Every setting simulates the same ``--robots`` distinct random SQ-CPPN designs with exactly
``--components`` components, in two modes: ``rest`` (open loop, every actuator target 0: a
robot should stand still, so any sinking or bouncing is the contact solve's doing) and
``closed`` (the homeokinetic controller, as in a run). Per robot it records the chassis' lowest
height (``EvalResult.lowest_z``), its final height and the instability flag, and reports
against the reference: how many robots sink more than 5 / 10 mm below their reference lowest
height, the worst sink, how many end more than 2 cm above or below their reference height at
rest (thrown or sunk), and how many are flagged unstable, with the castor count of the worst.

Why: on MJX's height field an eight-castor robot sank 1.6 cm and was thrown at 10 / 4 while
the C engine kept it still (docs/performance.md §7); the instability flag fires only in the
extreme cases and chaotically, so the sinking is what this measures, over thousands of robots.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.common import device_description, write_json
from benchmarks.throughput import designs_with
from sqevo import config, encoders, genome
from sqevo.encoders.grid import CASTOR
from sqevo.sim import bucket as bucket_mod
from sqevo.sim import devices
from sqevo.sim import rollout as rollout_mod


def setting_overrides(setting: str, tail: float) -> list[str]:
    """The config overrides a ``--settings`` entry stands for: "I/L" or "I/L/F" (Newton and
    line-search iterations, and the two-pass solve's first pass with ``solver_tail=tail``), or
    the overrides themselves, separated by spaces."""
    parts = setting.split("/")
    if len(parts) in (2, 3) and all(p.strip().isdigit() for p in parts):
        it, ls, *first = (int(p) for p in parts)
        out = [f"sim.solver_iterations={it}", f"sim.ls_iterations={ls}"]
        if first and first[0]:
            out += [f"sim.solver_first_pass={first[0]}", f"sim.solver_tail={tail}"]
        return out
    return setting.split()


def run_setting(b, env: str, cfg, keys, open_loop: bool) -> dict[str, np.ndarray]:
    cmd = jnp.zeros((len(b.in_select), 2 * cfg.grid.max_components))
    start = time.perf_counter()
    out = devices.gather(rollout_mod.rollout_bucket(b, keys, cmd, env, cfg, open_loop))
    seconds = time.perf_counter() - start
    n = b.n_real
    return {
        "lowest_z": np.asarray(out.lowest_z)[:n],
        "final_z": np.asarray(out.final_pos)[:n, 2],
        "unstable": np.asarray(out.unstable)[:n],
        "seconds": seconds,
    }


def compare(ref: dict, got: dict, castors: np.ndarray) -> dict:
    sink = got["lowest_z"] - ref["lowest_z"]  # negative: lower than the reference went
    off = got["final_z"] - ref["final_z"]
    worst = np.argsort(sink)[:5]
    return {
        "sink_over_5mm": int((sink < -0.005).sum()),
        "sink_over_10mm": int((sink < -0.010).sum()),
        "worst_sink_m": float(sink.min()),
        "sink_p1_m": float(np.percentile(sink, 1)),
        "final_off_over_2cm": int((np.abs(off) > 0.02).sum()),
        "unstable": int(got["unstable"].sum()),
        "ref_unstable": int(ref["unstable"].sum()),
        "worst_robots": worst.tolist(),
        "worst_castors": castors[worst].tolist(),
        "mean_castors": float(castors.mean()),
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--env", nargs="+", default=["cracks", "flat"])
    parser.add_argument("--robots", type=int, default=2048)
    parser.add_argument("--components", type=int, default=8)
    parser.add_argument("--duration", type=float, default=2.0)
    parser.add_argument("--settings", nargs="+", default=["100/50", "10/4", "15/4", "20/4"])
    modes = ["rest", "closed"]
    parser.add_argument("--modes", nargs="+", default=modes, choices=modes)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--tail", type=float, default=0.05, help="solver_tail, 3-part settings")
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    base = [f"sim.duration={args.duration}", f"sim.batch_sizes=[{args.robots}]"]
    settings = [(name, setting_overrides(name, args.tail)) for name in args.settings]
    for _, overrides in settings:
        config.load([*base, *overrides])  # a bad setting fails before any simulation

    # ~84% of random designs have 8 components; at least the throughput benchmarks' pool of
    # 4096, so the first 64 K = 8 designs are theirs (performance.md §7: robot 45 has 8 castors)
    n_pool = max(4096, int(args.robots / 0.8) + 64)
    pool = encoders.batch_decoder()(genome.random(jax.random.key(args.seed), n_pool))
    idx = designs_with(args.components, args.robots, pool)
    castors = (np.asarray(pool.comp_type)[idx] == CASTOR).sum(axis=1)
    keys = jax.random.split(jax.random.key(1), len(idx))
    print(f"device: {device_description()}; {len(idx)} robots, K={args.components}", flush=True)
    partial = Path(args.out or ".") / "stability-partial.json"
    partial.parent.mkdir(parents=True, exist_ok=True)
    rows = []
    for env in args.env:
        refs: dict[str, dict] = {}  # per mode
        for name, overrides in settings:
            cfg = config.load([*base, *overrides])
            start = time.perf_counter()
            # the robots' specs too: robot.* settings (masses, gains, friction) live in them
            specs = bucket_mod.specs_of(pool, cfg)
            b = bucket_mod.build_bucket([specs[i] for i in idx], env, cfg)
            build_s = time.perf_counter() - start
            for mode in args.modes:
                got = run_setting(b, env, cfg, keys, mode == "rest")
                row = {"env": env, "mode": mode, "setting": name, "overrides": overrides}
                row |= {"build_s": build_s, "s": got["seconds"]}
                row["lowest_z_p1_p50"] = np.percentile(got["lowest_z"], [1, 50]).tolist()
                if mode not in refs:
                    refs[mode] = got
                    row["unstable"] = int(got["unstable"].sum())
                else:
                    row |= compare(refs[mode], got, castors)
                rows.append(row)
                print(row, flush=True)
                partial.write_text(json.dumps(rows, indent=1))  # a timeout keeps these
    payload = {"args": vars(args), "rows": rows}
    path = write_json("stability", payload, args.out)
    print(f"wrote {path}")
    return payload


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
