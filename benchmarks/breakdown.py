"""Where an MJX physics step goes: each stage of ``mjx.step`` timed alone over a batch.

    python -m benchmarks.breakdown [--env flat cracks] [--batch 16384] [--unique 256]
                                   [--physics "sim.solver_iterations=10 sim.ls_iterations=4" ...]
                                   [--warm-steps 100] [--calls 10] [--repeats 3] [--out DIR]

For each arena and physics setting: random SQ-CPPN designs with 8 components (``--unique``
distinct, tiled to ``--batch``) are driven for ``--warm-steps`` physics steps with constant random
actuator targets (so wheels turn and contacts are live, as in a closed loop), and from that state
every stage of a physics step is jitted and timed on its own, vmapped over the batch with the
bucket's batched model fields:

- ``smooth``: kinematics, centre of mass, composite inertia, mass-matrix factor;
- ``collision``: MJX's narrow phase over the static pair set (every slot, touching or not);
- ``constraint``: the solver rows of those contacts and of the joint limits;
- ``dynamics``: velocity, passive, bias (RNE), actuation, smooth acceleration;
- ``solve``: the Newton solver (``sim.solver_iterations`` / ``sim.ls_iterations``);
- ``integrate``: implicitfast;
- ``rays``: the rangefinders (``sensor_pos``; the rollout runs them once per control step);
- ``controller``: one homeokinetic step for every robot (once per control step);
- ``step``: the whole ``mjx.step`` without sensors, the reference the stages should add up to.
- ``step_two_pass``: with ``sim.solver_first_pass`` set, the step with the two-pass solve.

Each timing is the median over ``--repeats`` of ``--calls`` dispatches of the compiled stage,
blocked once at the end, in ms per call over the whole batch and in ns per robot. The state's
Newton iteration counts (``solver_niter``: under vmap the batch runs until its slowest robot
converges) and the contact and row counts are reported too. Writes JSON and a Markdown table.

``--c-engine`` instead counts the Newton iterations of every physics step on the MuJoCo C
engine, robot by robot (float64; runs on any machine): how many iterations a step needs, where
a vmapped MJX batch pays for its slowest robot's.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx
from mujoco.mjx._src import collision_driver, constraint, forward, sensor, smooth, solver

from benchmarks.common import device_description, write_json
from benchmarks.throughput import designs_with, tiled_bucket
from sqevo import config, encoders, genome
from sqevo.control import controller_of
from sqevo.control import homeokinesis as hk
from sqevo.sim import bucket as bucket_mod
from sqevo.sim import closed_loop
from sqevo.sim import rollout as rollout_mod
from sqevo.sim import solver as two_pass

_quiet = rollout_mod.without_sensors


def _smooth(m, d):
    for fn in (smooth.kinematics, smooth.com_pos, smooth.crb, smooth.factor_m):
        d = fn(m, d)
    return d


def _dynamics(m, d):
    d = forward.fwd_velocity(m, d)
    d = forward.fwd_actuation(m, d)
    return forward.fwd_acceleration(m, d)


STAGES = {
    "smooth": _smooth,
    "collision": collision_driver.collision,
    "constraint": constraint.make_constraint,
    "dynamics": _dynamics,
    "solve": solver.solve,
    "integrate": forward.implicit,
    "rays": sensor.sensor_pos,
    "step": lambda m, d: mjx.step(_quiet(m), d),
}


def newton_iterations(m: mjx.Model, d: mjx.Data) -> jax.Array:
    """int: the Newton iterations ``solver.solve`` takes for one robot from state ``d``.

    MJX does not return its iteration count, so the solver's ``while_loop`` is wrapped while
    this is traced to hand out the final count (vmapped, each robot keeps its own: a converged
    robot's carry stops changing while the rest of the batch iterates on).
    """
    captured = []
    original = jax.lax.while_loop

    def while_loop(cond, body, init):
        out = original(cond, body, init)
        captured.append(out.solver_niter)
        return out

    jax.lax.while_loop = while_loop
    try:
        solver.solve(m, d)
    finally:
        jax.lax.while_loop = original
    if not captured:  # iterations == 1: no loop
        return jnp.int32(1)
    return captured[-1]


TOLERANCES = (1e-8, 1e-7, 1e-6, 1e-5, 1e-4)


def _time(fn, args, calls: int, repeats: int) -> float:
    """Median seconds per call of a compiled ``fn(*args)`` (``calls`` dispatches, one block)."""
    jax.block_until_ready(fn(*args))
    per_call = []
    for _ in range(repeats):
        start = time.perf_counter()
        out = [fn(*args) for _ in range(calls)]
        jax.block_until_ready(out)
        per_call.append((time.perf_counter() - start) / calls)
    return float(np.median(per_call))


def warm_state(b: bucket_mod.Bucket, warm_steps: int, seed: int = 0):
    """The batch after ``warm_steps`` physics steps under constant random actuator targets."""
    batch = len(b.in_select)

    def one(m, scale, key):
        d = mjx.forward(m, mjx.make_data(m))
        ctrl = jax.random.uniform(key, (m.nu,), minval=-1.0, maxval=1.0) * scale
        d = d.replace(ctrl=ctrl)
        return jax.lax.fori_loop(0, warm_steps, lambda _, dd: mjx.step(_quiet(m), dd), d)

    keys = jax.random.split(jax.random.key(seed), batch)
    run = jax.jit(jax.vmap(one, in_axes=(b.in_axes, 0, 0)))
    return jax.block_until_ready(run(b.model, b.out_scale, keys))


def breakdown(b: bucket_mod.Bucket, cfg, warm_steps: int, calls: int, repeats: int) -> dict:
    """Per-stage ms per call (whole batch) of one physics step from a warm state."""
    batch = len(b.in_select)
    start = time.perf_counter()
    d = warm_state(b, warm_steps)
    row = {"warm_s": time.perf_counter() - start}
    count = jax.jit(jax.vmap(newton_iterations, in_axes=(b.in_axes, 0)))
    niter = np.asarray(count(b.model, d))
    # the same state under looser tolerances (a traced field: no recompile)
    by_tolerance = {}
    for tol in TOLERANCES:
        loose = b.model.replace(opt=b.model.opt.replace(tolerance=jnp.float32(tol)))
        n = np.asarray(count(loose, d))
        by_tolerance[f"{tol:g}"] = np.bincount(n, minlength=cfg.sim.solver_iterations + 1).tolist()
    row |= {
        "solver_niter_max": int(niter.max()),
        "solver_niter_mean": float(niter.mean()),
        "solver_niter_p99": float(np.percentile(niter, 99)),
        "solver_niter_histogram_by_tolerance": by_tolerance,
        "ncon": int(d._impl.contact.dist.shape[-1]),
        "nefc": int(d._impl.efc_J.shape[-2]),
        "nv": int(d.qvel.shape[-1]),
        "unstable_after_warm": int((~np.isfinite(np.asarray(d.qvel)).all(axis=1)).sum()),
    }
    stages = dict(STAGES)
    if cfg.sim.solver_first_pass:  # the two-pass Newton solve too (sqevo/sim/solver.py)
        first, tail = cfg.sim.solver_first_pass, cfg.sim.solver_tail
        stages["step_two_pass"] = lambda m, d: two_pass.step(_quiet(m), d, first, tail)
    for name, fn in stages.items():
        compiled = jax.jit(jax.vmap(fn, in_axes=(b.in_axes, 0)))
        row[f"{name}_ms"] = 1e3 * _time(compiled, (b.model, d), calls, repeats)

    # the controller, as the rollout runs it: readings -> HK step -> actuator targets
    n_io = b.in_select.shape[1]
    k = b.n_components

    scales = closed_loop.ReadingScales.of(cfg.robot)

    def control_one(hs, qpos, qvel, sensordata, in_select, out_channel, out_scale, key):
        sensed = closed_loop.readings(qpos, qvel, sensordata, k, scales)
        return closed_loop.control(
            hs,
            sensed,
            in_select,
            out_channel,
            out_scale,
            key,
            jnp.zeros(out_channel.shape),
            k=k,
            open_loop=False,
            controller=controller_of(cfg.control),
        )

    init = jax.vmap(lambda s, o: hk.init(n_io, n_io, *closed_loop.io_masks(s, o), cfg.control))
    hs = init(b.in_select, b.out_channel)
    hs = hs.replace(t=hs.t + 1)  # past the first step, so the learning rule runs
    keys = jax.random.split(jax.random.key(2), batch)
    control = jax.jit(jax.vmap(control_one))
    args = (hs, d.qpos, d.qvel, d.sensordata, b.in_select, b.out_channel, b.out_scale, keys)
    row["controller_ms"] = 1e3 * _time(control, args, calls, repeats)
    parts = ("smooth", "collision", "constraint", "dynamics", "solve", "integrate")
    row["stages_sum_ms"] = sum(row[f"{p}_ms"] for p in parts)
    substeps = closed_loop.schedule(cfg)[0]
    # one physics step's share of a control step: rays and controller run once per substeps
    row["per_physics_step_ms"] = row["step_ms"] + (row["rays_ms"] + row["controller_ms"]) / substeps
    row["predicted_steps_per_s"] = batch / (1e-3 * row["per_physics_step_ms"])
    for key in [k for k in row if k.endswith("_ms")]:
        row[key.replace("_ms", "_ns_per_robot")] = 1e6 * row[key] / batch
    return row


def c_engine_iterations(specs, env: str, cfg, steps: int, hold: int, seed: int = 0) -> dict:
    """Newton iterations per physics step on the MuJoCo C engine (float64, no batch).

    Each robot is stepped ``steps`` times under uniform random actuator targets redrawn every
    ``hold`` steps (as a controller moves them); returns the histogram over all robot-steps
    (index = iterations, the last bin the cap) and the shares a vmapped batch would pay for.
    """
    import mujoco

    from sqevo.sim.robot import compile_model

    rng = np.random.default_rng(seed)
    cap = cfg.sim.solver_iterations
    counts = np.zeros(cap + 1, np.int64)
    for spec in specs:
        m = compile_model(spec, env, cfg)
        d = mujoco.MjData(m)
        lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
        for t in range(steps):
            if t % hold == 0 and m.nu:
                d.ctrl[:] = rng.uniform(lo, hi)
            mujoco.mj_step(m, d)
            counts[min(int(d.solver_niter[0]), cap)] += 1
    share = np.cumsum(counts) / counts.sum()
    return {
        "c_niter_histogram": counts.tolist(),
        "c_niter_mean": float((np.arange(cap + 1) * counts).sum() / counts.sum()),
        "c_share_within_3": float(share[min(3, cap)]),
        "c_share_within_5": float(share[min(5, cap)]),
        "c_share_at_cap": float(counts[cap] / counts.sum()),
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--env", nargs="+", default=["flat", "cracks"])
    parser.add_argument("--batch", type=int, default=16384)
    parser.add_argument("--unique", type=int, default=256)
    parser.add_argument("--components", type=int, default=8)
    parser.add_argument(
        "--physics",
        nargs="+",
        default=["sim.solver_iterations=10 sim.ls_iterations=4"],
        help="one string of config overrides per setting",
    )
    parser.add_argument("--warm-steps", type=int, default=100)
    parser.add_argument("--calls", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", default=None)
    parser.add_argument(
        "--c-engine",
        action="store_true",
        help="count the C engine's Newton iterations per step instead (runs anywhere): "
        "--unique robots, --warm-steps steps each, targets redrawn every 25 steps",
    )
    args = parser.parse_args(argv)

    pool = encoders.batch_decoder()(genome.random(jax.random.key(0), 4096))
    print(f"device: {device_description()}; host {os.cpu_count()} cores", flush=True)
    rows = []
    partial = Path(args.out or ".") / "breakdown-partial.json"
    partial.parent.mkdir(parents=True, exist_ok=True)
    for env in args.env:
        for physics in args.physics:
            cfg = config.load([f"sim.batch_sizes=[{args.unique}]", *physics.split()])
            specs = bucket_mod.specs_of(pool, cfg)
            chosen = [specs[i] for i in designs_with(args.components, args.unique, pool)]
            if args.c_engine:
                row = {"env": env, "physics": physics, "robots": len(chosen)}
                row |= c_engine_iterations(chosen, env, cfg, args.warm_steps, hold=25)
                rows.append(row)
                print(
                    f"{env:6s} {physics:45s} C engine: mean {row['c_niter_mean']:.2f} "
                    f"iterations, <= 3: {row['c_share_within_3']:.4f}, <= 5: "
                    f"{row['c_share_within_5']:.4f}, at the cap: {row['c_share_at_cap']:.5f}; "
                    f"histogram {row['c_niter_histogram']}",
                    flush=True,
                )
                continue
            b = tiled_bucket(bucket_mod.build_bucket(chosen, env, cfg), args.batch)
            row = {"env": env, "physics": physics, "batch": args.batch}
            row |= breakdown(b, cfg, args.warm_steps, args.calls, args.repeats)
            rows.append(row)
            partial.write_text(json.dumps(rows, indent=1))  # a timeout keeps what was measured
            print(
                f"{env:6s} {physics:45s} "
                + " ".join(
                    f"{s} {row[k]:.2f}"
                    for s in [*STAGES, "step_two_pass", "controller"]
                    if (k := f"{s}_ms") in row
                )
                + f" ms; niter max {row['solver_niter_max']} mean {row['solver_niter_mean']:.1f}"
                f"; predicted {row['predicted_steps_per_s']:,.0f} robot-steps/s",
                flush=True,
            )
            for tol, hist in row["solver_niter_histogram_by_tolerance"].items():
                print(f"    tolerance {tol}: robots per Newton iteration count {hist}", flush=True)
    payload = {"args": vars(args), "rows": rows}
    path = write_json("breakdown", payload, args.out)
    if args.c_engine:
        print(f"wrote {path}")
        return payload
    cols = [*STAGES, "controller"]
    lines = [
        f"device: {device_description()}; batch {args.batch}; ms per call over the whole batch",
        "",
        "| arena | physics | ncon | nefc | nv | niter max / mean | "
        + " | ".join(cols)
        + " | stages sum | predicted robot-steps/s |",
        "|" + "---|" * (len(cols) + 8),
    ]
    for r in rows:
        lines.append(
            f"| {r['env']} | {r['physics']} | {r['ncon']} | {r['nefc']} | {r['nv']} | "
            f"{r['solver_niter_max']} / {r['solver_niter_mean']:.1f} | "
            + " | ".join(f"{r[f'{c}_ms']:.2f}" for c in cols)
            + f" | {r['stages_sum_ms']:.2f} | {r['predicted_steps_per_s']:,.0f} |"
        )
    path.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {path}")
    return payload


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
