"""Simulation throughput per arena, bucket and batch size: MJX against the MuJoCo C engine.

    python -m benchmarks.throughput [--env flat cracks] [--components 8] [--batches 256 1024]
                                    [--duration 1.0] [--repeats 3] [--backend both|mjx|mujoco]
                                    [--threads 0] [--unique 256] [--out DIR]
    python -m benchmarks.throughput loop [benchmarks.loop options]   # the whole training loop

For each arena, component count K and batch size, robots are random SQ-CPPN designs with exactly
K components (at most ``--unique`` distinct ones, repeated to fill the batch: building thousands
of models on the host would dominate the benchmark, and repeats simulate like new robots).

- ``mjx``: host time to build the bucket, XLA compile time, device memory per robot (XLA's
  memory analysis of the compiled rollout: arguments + outputs + temporaries), then the median
  of ``--repeats`` blocked closed-loop runs as robot-steps/s (robots x physics steps / second);
- ``mujoco``: the same models with the C engine on ``--threads`` cores (0: all): the closed loop
  of ``sim.backend=mujoco`` and the open-loop ``mujoco.rollout`` ceiling replaying the closed
  loop's own actuator targets in one call (same motion, same contacts);
- ``ratio``: MJX closed loop / C open-loop ceiling, the GPU goal's comparison (>= 5x).

Writes JSON (every row and raw time) and a Markdown table next to it; with matplotlib, a plot
of robot-steps/s against batch size.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import os
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import mujoco.rollout
import numpy as np

from benchmarks.common import device_description, time_call, write_json
from sqevo import config, encoders, genome
from sqevo.sim import bucket as bucket_mod
from sqevo.sim import closed_loop, native
from sqevo.sim import rollout as rollout_mod


def designs_with(k: int, n: int, pool) -> np.ndarray:
    """Indices of up to n random designs with exactly k components."""
    idx = np.flatnonzero(bucket_mod.bucket_sizes(pool.comp_type) == k)
    if len(idx) == 0:
        raise SystemExit(f"no random design with {k} components in the pool; pick another K")
    return idx[:n]


def tiled_bucket(b: bucket_mod.Bucket, batch: int) -> bucket_mod.Bucket:
    """The bucket's robots repeated to ``batch`` rows (batched model leaves only)."""
    reps = -(-batch // len(b.in_select))

    def tile(x, axis):
        return x if axis is None else jnp.tile(x, (reps,) + (1,) * (x.ndim - 1))[:batch]

    model = jax.tree.map(tile, b.model, b.in_axes, is_leaf=lambda x: x is None)
    rows = lambda x: tile(x, 0)  # noqa: E731
    return dataclasses.replace(
        b,
        model=model,
        in_select=rows(b.in_select),
        out_channel=rows(b.out_channel),
        out_scale=rows(b.out_scale),
        n_real=batch,
    )


def tiled_native(nb: native.NativeBucket, batch: int) -> native.NativeBucket:
    """A NativeBucket whose robots repeat ``nb``'s to ``batch`` (models shared, not copied)."""
    out = copy.copy(nb)
    idx = np.resize(np.arange(len(nb.models)), batch)
    out.models = [nb.models[i] for i in idx]
    for name in ("in_select", "out_channel", "out_scale", "state", "sensordata"):
        setattr(out, name, getattr(nb, name)[idx].copy())
    return out


def time_mjx(
    b: bucket_mod.Bucket, env: str, cfg, steps: int, repeats: int, open_loop: bool = False
) -> dict:
    """Compile time, median robot-steps/s, memory per robot and unstable count of one MJX
    bucket; ``open_loop`` leaves the controller out (fixed zero targets), for its share."""
    batch = len(b.in_select)
    keys = jax.random.split(jax.random.key(1), batch)
    cmd = jnp.zeros((batch, 2 * cfg.grid.max_components))
    run, args = rollout_mod.rollout_program(b, keys, cmd, env, cfg, open_loop)
    start = time.perf_counter()
    compiled = run.lower(*args).compile()
    compile_s = time.perf_counter() - start
    mem = compiled.memory_analysis()
    total = None
    if mem is not None:
        total = (
            mem.argument_size_in_bytes
            + mem.output_size_in_bytes
            + mem.temp_size_in_bytes
            - mem.alias_size_in_bytes
        )
    start = time.perf_counter()
    out = jax.block_until_ready(compiled(*args))
    first_s = time.perf_counter() - start
    median, times = time_call(lambda: compiled(*args), repeats)
    return {
        "mjx_compile_s": compile_s,
        "mjx_first_run_s": first_s,
        "mjx_run_s": median,
        "mjx_run_times_s": times,
        "mjx_steps_per_s": batch * steps / median,
        "mjx_bytes_per_robot": None if total is None else total / batch,
        "mjx_unstable": int(np.asarray(out.unstable).sum()),
    }


def time_native(
    nb: native.NativeBucket, cfg, steps: int, substeps: int, repeats: int, streams=None
) -> list[dict]:
    """The closed loop for each ``sim.streams`` count in ``streams`` (default: the config's)
    against the open-loop ceiling, timed in turn within each repeat; one row per count."""
    batch, n_threads = len(nb.models), native.threads(cfg)
    streams = list(streams or [cfg.sim.streams])
    _, n_control, _, _ = closed_loop.schedule(cfg)
    keys = jax.random.split(jax.random.key(1), batch)
    cmds = np.zeros((batch, 2 * cfg.grid.max_components), np.float32)
    recorded = np.zeros((batch, n_control, nb.models[0].nu))
    # the controller batch is the robot count, as in a run whose bucket fills a batch size: the
    # caller's sim.batch_sizes (the distinct designs' count) would pad 64 robots to 256 rows
    # (before 2026-12-16, fourth session, it did: the 64-robot ratios were 4x the controller)
    sim_cfg = dataclasses.replace(cfg.sim, batch_sizes=(batch,))
    cfgs = {
        s: dataclasses.replace(cfg, sim=dataclasses.replace(sim_cfg, streams=s)) for s in streams
    }
    closed = {s: (lambda c=c: native.rollout_native(nb, keys, cmds, c)) for s, c in cfgs.items()}
    record_cfg = cfgs[streams[0]]
    native.rollout_native(nb, keys, cmds, record_cfg, controls_out=recorded)  # warm-up, records
    for s in streams:
        closed[s]()  # warm-up: each stream count may compile its own controller batch size
    replay = np.ascontiguousarray(np.repeat(recorded, substeps, axis=1))
    datas = [mujoco.MjData(nb.models[0]) for _ in range(n_threads)]
    roller = native._roller(n_threads)
    state_out = np.zeros((batch, steps, nb.state.shape[1]))
    sens_out = np.zeros((batch, steps, nb.nsensor))

    def ceiling():
        roller.rollout(
            nb.models,
            datas,
            nb.state,
            replay,
            skip_checks=True,
            nstep=steps,
            state=state_out,
            sensordata=sens_out,
        )

    ceiling()
    # interleaved, so a drift in the machine's speed hits every variant alike
    t_open, t_closed = [], {s: [] for s in streams}
    for _ in range(repeats):
        t_open += time_call(ceiling, 1)[1]
        for s in streams:
            t_closed[s] += time_call(closed[s], 1)[1]
    open_s = float(np.median(t_open))
    rows = []
    for s in streams:
        closed_s = float(np.median(t_closed[s]))
        rows.append(
            {
                "c_threads": n_threads,
                "c_streams": s,
                "c_open_run_s": open_s,
                "c_closed_run_s": closed_s,
                "c_open_times_s": t_open,
                "c_closed_times_s": t_closed[s],
                "c_open_steps_per_s": batch * steps / open_s,
                "c_closed_steps_per_s": batch * steps / closed_s,
                "c_closed_over_open": open_s / closed_s,
            }
        )
    return rows


def markdown(rows: list[dict], header: str) -> str:
    cols = [
        ("env", "env", "{}"),
        ("K", "components", "{}"),
        ("batch", "batch", "{}"),
        ("MJX compile s", "mjx_compile_s", "{:.1f}"),
        ("MJX MB/robot", "mjx_bytes_per_robot", "{:.2f}"),
        ("MJX steps/s", "mjx_steps_per_s", "{:,.0f}"),
        ("MJX robot-s/s", "mjx_robot_s_per_s", "{:,.0f}"),
        ("C streams", "c_streams", "{}"),
        ("C closed steps/s", "c_closed_steps_per_s", "{:,.0f}"),
        ("C closed robot-s/s", "c_closed_robot_s_per_s", "{:,.0f}"),
        ("C open steps/s", "c_open_steps_per_s", "{:,.0f}"),
        ("C closed/open", "c_closed_over_open", "{:.2f}"),
        ("MJX / C open", "ratio", "{:.2f}"),
    ]
    cols = [c for c in cols if any(r.get(c[1]) is not None for r in rows)]
    lines = [header, "", "| " + " | ".join(c[0] for c in cols) + " |"]
    lines.append("|" + "---|" * len(cols))
    for r in rows:
        cells = []
        for _, key, fmt in cols:
            v = r.get(key)
            if key == "mjx_bytes_per_robot" and v is not None:
                v = v / 1e6
            cells.append("—" if v is None else fmt.format(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot(rows: list[dict], path: Path) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    fig, ax = plt.subplots(figsize=(6, 4))
    for env in sorted({r["env"] for r in rows}):
        for k in sorted({r["components"] for r in rows}):
            sel = [r for r in rows if r["env"] == env and r["components"] == k]
            batches = [r["batch"] for r in sel]
            for key, style, label in (
                ("mjx_steps_per_s", "-o", "MJX"),
                ("c_open_steps_per_s", "--s", "C open loop"),
                ("c_closed_steps_per_s", ":^", "C closed loop"),
            ):
                if all(r.get(key) for r in sel):
                    ax.plot(batches, [r[key] for r in sel], style, label=f"{label}, {env}, K={k}")
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("robots per batch")
    ax.set_ylabel("robot-steps / s")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> dict:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["loop"]:
        from benchmarks import loop

        return loop.main(argv[1:])
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--env", nargs="+", default=["flat", "cracks"])
    parser.add_argument("--components", type=int, nargs="+", default=[8])
    parser.add_argument("--batches", type=int, nargs="+", default=[64, 256, 1024])
    parser.add_argument("--duration", type=float, default=1.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--backend", choices=["both", "mjx", "mujoco"], default="both")
    parser.add_argument("--threads", type=int, default=0, help="C engine threads (0: all cores)")
    parser.add_argument(
        "--streams",
        type=int,
        nargs="+",
        default=None,
        help="sim.streams counts of the C closed loop, timed in turn (default: the config's)",
    )
    parser.add_argument("--unique", type=int, default=256, help="distinct robots per batch")
    parser.add_argument("--overrides", nargs="*", default=[], help="extra config overrides")
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)

    cfg = config.load(
        [
            f"sim.duration={args.duration}",
            f"sim.threads={args.threads}",
            # buckets are built at their own size and tiled to each batch
            f"sim.batch_sizes=[{args.unique}]",
            *args.overrides,
        ]
    )
    substeps, n_control, _, _ = closed_loop.schedule(cfg)
    steps = substeps * n_control
    pool = encoders.batch_decoder()(genome.random(jax.random.key(0), 4096))
    specs = bucket_mod.specs_of(pool, cfg)
    header = (
        f"device: {device_description()}; host {os.cpu_count()} cores; {steps} physics steps "
        f"per robot, dt {cfg.sim.dt}; overrides {args.overrides or 'none'}"
    )
    print(header, flush=True)
    rows = []
    for env in args.env:
        for k in args.components:
            chosen = [specs[i] for i in designs_with(k, args.unique, pool)]
            start = time.perf_counter()
            base_mjx = (
                bucket_mod.build_bucket(chosen, env, cfg) if args.backend != "mujoco" else None
            )
            base_c = native.NativeBucket(chosen, env, cfg) if args.backend != "mjx" else None
            build = time.perf_counter() - start
            for batch in args.batches:
                row = {
                    "env": env,
                    "components": k,
                    "batch": batch,
                    "distinct_robots": len(chosen),
                    "physics_steps": steps,
                    "build_s": build,
                }
                if base_mjx is not None:
                    row |= time_mjx(tiled_bucket(base_mjx, batch), env, cfg, steps, args.repeats)
                variants = [row]
                if base_c is not None:
                    timed = time_native(
                        tiled_native(base_c, batch),
                        cfg,
                        steps,
                        substeps,
                        args.repeats,
                        args.streams,
                    )
                    variants = [row | t for t in timed]
                for v in variants:
                    if base_mjx is not None and base_c is not None:
                        v["ratio"] = v["mjx_steps_per_s"] / v["c_open_steps_per_s"]
                    # the measure that counts: simulated robot-seconds per wall second (a
                    # longer timestep is worth what it saves, not more steps)
                    v["dt"] = cfg.sim.dt
                    for engine in ("mjx", "c_closed", "c_open"):
                        if f"{engine}_steps_per_s" in v:
                            v[f"{engine}_robot_s_per_s"] = v[f"{engine}_steps_per_s"] * cfg.sim.dt
                    rows.append(v)
                    print(markdown([v], "").strip().splitlines()[-1], flush=True)
    payload = {"args": vars(args), "cores": os.cpu_count(), "rows": rows}
    path = write_json("throughput", payload, args.out)
    table = markdown(rows, header)
    path.with_suffix(".md").write_text(table)
    plot(rows, path.with_suffix(".png"))
    print(table)
    print(f"wrote {path} (+ .md, .png)")
    return payload


if __name__ == "__main__":
    main()
