"""MuJoCo Warp against MJX's JAX engine on the same robots, same commands, in one process.

    python -m benchmarks.mjwarp [--env flat cracks] [--batch 8192 16384] [--duration 1]
                                [--unique 256] [--overrides preset=gpu_jax ...] [--nconmax 48]
                                [--njmax 256] [--skip-jax | --skip-warp] [--no-graph]
                                [--trace-every SECONDS]

MuJoCo Warp is the GPU engine that MuJoCo-MJX 3.17 ships as ``impl='warp'`` (vendored under
``mujoco.mjx.third_party.mujoco_warp``; it needs the ``warp-lang`` package: sqevo's
``[warp]`` extra, and its test extra). It differs from MJX's JAX engine where our robots pay
(docs/performance.md §6): it keeps only the contacts that exist instead of a slot per
candidate geom pair, and its Newton loop lets converged worlds drop out instead of running
every robot to the slowest one.
This probe asks what that is worth before any of sqevo is moved onto it.

Both engines get the same random 8-component designs (``--unique`` distinct ones tiled to the
batch, world w being design w % unique, as ``benchmarks.levers`` does), compiled by MuJoCo's
own compiler with the run's solver settings, and the same open-loop commands: a uniform random
output in [-1, 1] per actuator and control step, scaled to its target as the controller's
would be (``closed_loop.controller_io``). Each control step sets the targets, runs its
substeps with the sensors off and evaluates the position sensors once, as sqevo's rollout does.
The controller itself is left out on both sides (it is the same JAX code whichever engine
steps the physics). MuJoCo Warp runs as a CUDA graph of one control step, launched
``n_control`` times.

Reported per arena and batch: robot-steps/s and simulated robot-s/s for each engine, the
ratio, robots flagged unstable (non-finite or faster than ``sim.unstable_speed``) and how far
the two engines' final chassis positions lie apart (median over robots: a chaotic system
diverges, so this says "same physics" only roughly), MuJoCo Warp's contacts over all worlds
and the most constraint rows one world held (its arrays are sized by ``--nconmax`` per world
and ``--njmax``).

On an H100 (2026-12-22) MJX's first rollout after MuJoCo Warp had run in the same process did
not return within 135 s (cause not established): time the two sides in two processes
(``--skip-jax``, then ``--skip-warp``; the designs and commands are the same in both).
``--trace-every`` dumps every thread's stack periodically, for a call that hangs.
"""

from __future__ import annotations

import argparse
import dataclasses
import faulthandler
import json
import sys
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from benchmarks.common import device_description, time_call, write_json
from benchmarks.throughput import designs_with, tiled_bucket
from sqevo import config, encoders, genome
from sqevo.sim import bucket as bucket_mod
from sqevo.sim import closed_loop
from sqevo.sim import rollout as rollout_mod
from sqevo.sim.robot import compile_models


def command_table(chosen, cfg, n_control: int, seed: int = 0) -> np.ndarray:
    """float32 [n_control, unique, nu]: each design's actuator targets per control step."""
    scale = np.stack([closed_loop.controller_io(s, cfg)[2] for s in chosen])  # [U, nu]
    rng = np.random.default_rng(seed)
    y = rng.uniform(-1.0, 1.0, (n_control, *scale.shape)).astype(np.float32)
    return y * scale[None]


def _unstable(qpos: np.ndarray, qvel: np.ndarray, limit: float) -> np.ndarray:
    finite = np.isfinite(qpos).all(axis=1) & np.isfinite(qvel).all(axis=1)
    fast = np.abs(np.where(np.isfinite(qvel), qvel, 0.0)).max(axis=1) > limit
    return ~finite | fast


def time_jax(chosen, env, cfg, batch, table, substeps, repeats) -> dict[str, Any]:
    """MJX's JAX engine: the bucket tiled to ``batch``, the command table replayed."""
    b = tiled_bucket(bucket_mod.build_bucket(chosen, env, cfg), batch)
    unique = table.shape[1]
    rows = jnp.arange(batch) % unique
    cmds = jnp.asarray(table)[:, rows]  # [n_control, B, nu]

    def one(m, d, ctrl):
        return rollout_mod.advance(m, d.replace(ctrl=ctrl), substeps)

    def run(m, cmds):
        d0 = jax.vmap(lambda mm: mjx.forward(mm, mjx.make_data(mm)), in_axes=(b.in_axes,))(m)
        step = jax.vmap(one, in_axes=(b.in_axes, 0, 0))

        def body(d, ctrl):
            return step(m, d, ctrl), None

        d, _ = jax.lax.scan(body, d0, cmds)
        return d.qpos, d.qvel

    fn = jax.jit(run)
    start = time.perf_counter()
    compiled = fn.lower(b.model, cmds).compile()
    compile_s = time.perf_counter() - start
    qpos, qvel = (np.asarray(a) for a in compiled(b.model, cmds))  # warm-up; same every run
    median, times = time_call(lambda: compiled(b.model, cmds), repeats)
    steps = substeps * table.shape[0]
    return {
        "jax_compile_s": compile_s,
        "jax_run_s": median,
        "jax_run_times_s": times,
        "jax_steps_per_s": batch * steps / median,
        "jax_robot_s_per_s": batch * steps / median * cfg.sim.dt,
        "jax_unstable": int(_unstable(qpos, qvel, cfg.sim.unstable_speed).sum()),
        "_jax_xy": qpos[:, :2],
    }


def warp_model(models: list[mujoco.MjModel], mjw, wp):
    """The first model on the device, every morphology-dependent field batched over designs."""
    fields = {f.name for f in dataclasses.fields(mjw.Model)}
    names = sorted(
        n[1:] for n in bucket_mod.BATCHED_FIELDS if n.count(".") == 1 and n[1:] in fields
    )
    m = mjw.put_model(models[0], batch_sizes={n: len(models) for n in names})
    batched = []
    for n in names:
        arr = getattr(m, n)
        values = np.stack([np.asarray(getattr(mm, n)) for mm in models]).astype(np.float32)
        if arr.shape[0] != len(models):
            continue  # not a batched field in this MuJoCo Warp version
        values = values.reshape((len(models), *arr.shape[1:], *getattr(arr.dtype, "_shape_", ())))
        arr.assign(wp.array(values, dtype=arr.dtype, device=arr.device))
        batched.append(n)
    return m, batched


def _phase(what: str) -> None:
    print(f"  [{time.strftime('%H:%M:%S')}] {what}", flush=True)


def time_warp(
    models, cfg, batch, table, substeps, repeats, nconmax, njmax, graph_on: bool = True
) -> dict[str, Any]:
    """MuJoCo Warp: the designs batched in the model, one control step as a CUDA graph (or,
    without ``graph_on``, as plain kernel launches)."""
    import warp as wp
    from mujoco.mjx.third_party import mujoco_warp as mjw

    from benchmarks._warp_kernels import set_ctrl, tick

    _phase(f"MuJoCo Warp: model and data for {batch} worlds")
    m, batched = warp_model(models, mjw, wp)
    # MJX's JAX engine caps its iterations silently; MuJoCo Warp would print a line each time
    m.opt.warn_overflow = 0
    quiet = dataclasses.replace(
        m, opt=dataclasses.replace(m.opt, disableflags=m.opt.disableflags | mjw.DisableBit.SENSOR)
    )
    d = mjw.make_data(models[0], nworld=batch, nconmax=nconmax, njmax=njmax)
    unique = len(models)
    qpos0 = np.stack([mm.qpos0 for mm in models])[np.arange(batch) % unique].astype(np.float32)
    d.qpos.assign(wp.array(qpos0, dtype=float, device=d.qpos.device))
    mjw.forward(m, d)
    n_control = table.shape[0]
    table_w = wp.array(table.astype(np.float32), dtype=float, device=d.ctrl.device)
    counter = wp.zeros(1, dtype=int, device=d.ctrl.device)

    def control_step():
        wp.launch(
            set_ctrl,
            dim=(batch, models[0].nu),
            inputs=[table_w, counter, unique, n_control],
            outputs=[d.ctrl],
        )
        wp.launch(tick, dim=1, inputs=[counter])
        for _ in range(substeps):
            mjw.step(quiet, d)
        mjw.sensor_pos(m, d)

    device = wp.get_device()
    graph = None
    start = time.perf_counter()
    _phase("first control step (compiles the kernels)")
    control_step()
    wp.synchronize_device(device)
    if device.is_cuda and graph_on:
        _phase("capturing a control step")
        with wp.ScopedCapture(device=device) as capture:
            control_step()
        graph = capture.graph
    compile_s = time.perf_counter() - start
    _phase("timing")

    def run_all():
        counter.zero_()
        if graph is not None:
            for _ in range(n_control):
                wp.capture_launch(graph)
        else:
            for _ in range(n_control):
                control_step()
        wp.synchronize_device(device)

    times, stats = [], {}
    for r in range(repeats + 1):  # the first run from the start state is a warm-up
        d.qpos.assign(wp.array(qpos0, dtype=float, device=d.qpos.device))
        d.qvel.zero_()
        d.qacc_warmstart.zero_()
        d.time.zero_()
        mjw.forward(m, d)
        wp.synchronize_device(device)
        start = time.perf_counter()
        run_all()
        if r:
            times.append(time.perf_counter() - start)
    qpos, qvel = d.qpos.numpy(), d.qvel.numpy()
    nefc = d.nefc.numpy()
    stats["warp_max_nefc"] = int(nefc.max())
    stats["warp_mean_nefc"] = float(nefc.mean())
    if hasattr(d, "nacon"):
        stats["warp_nacon"] = int(d.nacon.numpy()[0])
    median = sorted(times)[len(times) // 2]
    steps = substeps * n_control
    return {
        "warp_compile_s": compile_s,
        "warp_graph": graph is not None,
        "warp_batched_fields": batched,
        "warp_run_s": median,
        "warp_run_times_s": times,
        "warp_steps_per_s": batch * steps / median,
        "warp_robot_s_per_s": batch * steps / median * cfg.sim.dt,
        "warp_unstable": int(_unstable(qpos, qvel, cfg.sim.unstable_speed).sum()),
        "_warp_xy": qpos[:, :2],
        **stats,
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--env", nargs="+", default=["flat", "cracks"])
    parser.add_argument("--batch", type=int, nargs="+", default=[8192, 16384])
    parser.add_argument("--duration", type=float, default=1.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--unique", type=int, default=256)
    parser.add_argument("--overrides", nargs="*", default=["preset=gpu_jax"])
    parser.add_argument("--nconmax", type=int, default=48, help="MuJoCo Warp contacts per world")
    parser.add_argument("--njmax", type=int, default=256, help="MuJoCo Warp rows per world")
    parser.add_argument("--skip-jax", action="store_true", help="MuJoCo Warp alone")
    parser.add_argument("--skip-warp", action="store_true", help="MJX's JAX engine alone")
    parser.add_argument("--no-graph", action="store_true", help="plain launches, no CUDA graph")
    parser.add_argument(
        "--trace-every", type=float, default=0, help="dump every thread's stack each S seconds"
    )
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    if args.trace_every:
        faulthandler.dump_traceback_later(args.trace_every, repeat=True)

    cfg = config.load(
        [f"sim.duration={args.duration}", f"sim.batch_sizes=[{args.unique}]", *args.overrides]
    )
    substeps, n_control, _, _ = closed_loop.schedule(cfg)
    pool = encoders.batch_decoder()(genome.random(jax.random.key(0), 4096))
    specs = bucket_mod.specs_of(pool, cfg)
    chosen = [specs[i] for i in designs_with(8, args.unique, pool)]
    table = command_table(chosen, cfg, n_control)
    partial = Path(args.out or ".") / "mjwarp-partial.json"
    partial.parent.mkdir(parents=True, exist_ok=True)
    print(
        f"device: {device_description()}; {substeps * n_control} steps of {cfg.sim.dt:g} s; "
        f"overrides {args.overrides}",
        flush=True,
    )
    rows = []
    for env in args.env:
        models = compile_models(chosen, env, cfg)
        for batch in args.batch:
            row: dict[str, Any] = {"env": env, "batch": batch, "unique": len(chosen)}
            try:
                if not args.skip_warp:
                    row |= time_warp(
                        models,
                        cfg,
                        batch,
                        table,
                        substeps,
                        args.repeats,
                        args.nconmax,
                        args.njmax,
                        graph_on=not args.no_graph,
                    )
            except Exception as e:  # noqa: BLE001 - a probe reports what failed and goes on
                row["warp_error"] = f"{type(e).__name__}: {e}"
            if not args.skip_jax:
                _phase("MJX's JAX engine")
                row |= time_jax(chosen, env, cfg, batch, table, substeps, args.repeats)
            if "_warp_xy" in row and "_jax_xy" in row:
                gap = np.linalg.norm(row["_warp_xy"] - row["_jax_xy"], axis=1)
                row["final_xy_gap_median_m"] = float(np.nanmedian(gap))
                row["final_xy_gap_p90_m"] = float(np.nanpercentile(gap, 90))
            rows.append(row)
            w, j = row.get("warp_robot_s_per_s"), row.get("jax_robot_s_per_s")
            if w and j:
                row["warp_over_jax"] = w / j
            nan = float("nan")
            print(
                f"{env:6s} {batch:6d} warp {w or nan:>9,.0f} robot-s/s "
                f"(unstable {row.get('warp_unstable')}, max rows {row.get('warp_max_nefc')}) "
                f"jax {j or nan:>9,.0f} (unstable {row.get('jax_unstable')}) "
                f"ratio {row.get('warp_over_jax', nan):.2f} "
                f"final xy gap {row.get('final_xy_gap_median_m', nan):.4f} m "
                f"{row.get('warp_error', '')}",
                flush=True,
            )
            partial.write_text(json.dumps(_public(rows), indent=1))
    payload = {"args": vars(args), "device": device_description(), "rows": _public(rows)}
    path = write_json("mjwarp", payload, args.out)
    print(f"wrote {path}")
    return payload


def _public(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows]


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
