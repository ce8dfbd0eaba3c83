"""The paper's 160-run study projected from a real study's measured waves.

    python -m benchmarks.project STUDY_DIR [--designs 10000] [--duration 1200] [--out DIR]

A study advances its runs in waves: every run evaluates its queue, the round's designs are
simulated in shared jobs (one per arena), and the runs' next designs exist only once the
wave's results are in. A wave therefore costs its simulation plus the host work around it
(building models, archive inserts, new designs, logs), one after the other. The simulation
grows with the simulated seconds a design; the host work does not. So a study with the
paper's wave (80 runs an arena: 8,000 robots an arena a wave, at the paper's queue of 100),
run at a short duration and a small budget, projects the paper's study:

    waves x (simulation of a steady wave x paper steps / study steps + host work of one)
    + what the first wave costs beyond a steady one (compiles, first checkpoints)

with ``waves`` = designs a run / queue. Each wave is read from the runs' ``metrics.jsonl``
(one line per applied job, with its share of the job's ``build_s``, ``dispatch_s`` and
``wait_s``, and the run's ``wall_s`` on the study's shared clock; a run's wave w is its lines
up to w x queue designs evaluated): a wave's time is the latest ``wall_s`` of its lines less
the latest of the wave before; its simulation is the sum of ``dispatch_s + wait_s`` (on a GPU
MJX's rollout call returns when the rollout is done, so the simulation is in ``dispatch_s``).
Steady waves are the full waves (every run's whole queue) after the first.

With ``evo.overlap`` (the default) a run builds and dispatches its next job before it applies
the one in flight, so a wave's lines are applied while the next wave is built and simulated and
the gaps between their ``wall_s`` are not the waves' times (the last wave, with nothing left to
build, looks short). The host work a wave is then the study loop's time outside the simulator's
calls over its waves (in proportion to their robots), the first wave's host-side extras
included (an upper bound):

    waves x (simulation of a steady wave x paper steps / study steps
             + (loop time - simulation of every wave) x full wave's robots / study's robots)
    + what the first wave's simulation costs beyond a steady one (the rollouts' compiles)

The simulation is the loop's time blocked in the simulator's calls: on MJX all of it, but on the
C engine with overlap the part under model building is not seen, so project a C-engine study
run with ``evo.overlap=false``.

A study whose waves hold fewer robots than the paper's projects only where the simulator's
per-robot cost does not depend on the batch (the C engine); on a GPU it does, and the
projection says so (``wave_robots`` against ``paper_wave_robots``).
"""

from __future__ import annotations

import argparse
import json
import math
from collections import defaultdict
from pathlib import Path

from benchmarks.common import write_json
from benchmarks.study import PAPER_DURATION, steps_per_design
from sqevo import config
from sqevo.evo.run import read_metrics
from sqevo.evo.study import load_study

PAPER_RUNS_PER_ARENA = 80
PAPER_QUEUE = 100
PAPER_DESIGNS = 10_000  # a run's


def _metric_rows(study_dir: Path, names: list[str]) -> dict[str, list[dict]]:
    """Each run's metrics lines, from its run directory (or a study archive's merged
    ``run_metrics.jsonl``, whose lines carry the run's name); a torn last line is dropped."""
    rows: dict[str, list[dict]] = {}
    merged = study_dir / "run_metrics.jsonl"
    if merged.is_file():
        for line in merged.read_text().splitlines():
            try:
                r = json.loads(line)
            except json.JSONDecodeError:
                break
            rows.setdefault(r["run"], []).append(r)
    for name in names:
        if name not in rows:
            rows[name] = read_metrics(study_dir / "runs" / name)
    missing = [n for n in names if not rows.get(n)]
    if missing:
        raise SystemExit(f"{study_dir}: no metrics for {len(missing)} runs ({missing[0]}, ...)")
    return rows


def _study_device(study_dir: Path) -> str | None:
    """The device the study's runs named in its log ('... device NVIDIA H100 80GB HBM3')."""
    log = study_dir / "study.log"
    if log.is_file():
        for line in log.read_text().splitlines():
            if ", device " in line:
                return line.rsplit(", device ", 1)[1].strip()
    return None


def waves(rows: dict[str, list[dict]], queue: int) -> list[dict]:
    """Per wave: its wall time on the shared clock, simulation, model building and robots,
    summed over the runs. A run's wave w is its lines up to ``w x queue`` designs evaluated:
    one line per applied job, and a queue can go out as several jobs (one a bucket)."""
    by_wave: dict[int, list[dict]] = defaultdict(list)
    names: dict[int, set[str]] = defaultdict(set)
    for name, lines in rows.items():
        for r in lines:
            u = math.ceil(int(r["evaluated"]) / queue)
            by_wave[u].append(r)
            names[u].add(name)
    out, previous_end = [], 0.0
    for u in sorted(by_wave):
        lines = by_wave[u]
        end = max(float(r["wall_s"]) for r in lines)
        sim = sum(float(r.get("dispatch_s") or 0.0) + float(r.get("wait_s") or 0.0) for r in lines)
        build = sum(float(r.get("build_s") or 0.0) for r in lines)
        wall = end - previous_end
        out.append(
            {
                "wave": u,
                "wall_s": wall,
                "simulation_s": sim,
                "build_s": build,
                "other_host_s": wall - sim - build,
                "robots": sum(int(r["batch"]) for r in lines),
                "runs": len(names[u]),
            }
        )
        previous_end = end
    return out


def project(
    study_dir: Path, designs: int = PAPER_DESIGNS, duration: float = PAPER_DURATION
) -> dict:
    """The projection of the paper's study (module docstring) from one study directory."""
    study_dir = Path(study_dir)
    study = load_study(study_dir, require_runs=False)
    entries = study.runs
    cfgs = {e.name: study.run_config(e, study_dir) for e in entries}
    first = cfgs[entries[0].name]
    if len({(c.evo.queue_size, c.sim.duration, c.sim.dt) for c in cfgs.values()}) != 1:
        raise SystemExit("runs differ in queue, duration or timestep: project them apart")
    if any(c.sim.dispatch_thread for c in cfgs.values()):
        # its simulator seconds are only the loop's waiting: simulation that overlapped host
        # work would be counted as host work and not scaled
        raise SystemExit("a study run with sim.dispatch_thread cannot be projected this way")
    rows = _metric_rows(study_dir, [e.name for e in entries])
    queue = first.evo.queue_size
    w = waves(rows, queue)
    # a full wave is every run's queue (the last may be short: the budget's remainder)
    full = [x for x in w[1:] if x["robots"] == len(entries) * queue]
    if not full:
        raise SystemExit(f"{study_dir}: no full wave after the first; a projection needs one")
    parts = ("wall_s", "simulation_s", "build_s", "other_host_s")
    mean = {k: sum(x[k] for x in full) / len(full) for k in parts}
    paper_cfg = config.replace(first, {"sim.duration": duration})
    scale = steps_per_design(paper_cfg) / steps_per_design(first)
    n_waves = math.ceil(designs / queue)
    overlapped = first.evo.overlap
    if overlapped:
        # the waves' boundaries are not in the lines (module doc): host work from the loop
        loop = sum(x["wall_s"] for x in w)  # the last line's wall_s: the study's clock
        # per robot, so a short last wave (a budget that is no multiple of the queue) counts
        # for what it holds
        robots = sum(x["robots"] for x in w)
        host = (loop - sum(x["simulation_s"] for x in w)) * full[0]["robots"] / robots
        first_extra = w[0]["simulation_s"] - mean["simulation_s"]
        mean["other_host_s"] = host - mean["build_s"]
        mean["wall_s"] = mean["simulation_s"] + host
    else:
        host = mean["build_s"] + mean["other_host_s"]
        first_extra = w[0]["wall_s"] - mean["wall_s"]
    per_wave = mean["simulation_s"] * scale + host
    total = n_waves * per_wave + first_extra
    arenas = sorted({e.env for e in entries})
    runs_per_arena = {a: sum(e.env == a for e in entries) for a in arenas}
    wave_robots = max(x["robots"] for x in w)
    return {
        "study": str(study_dir),
        "arenas": arenas,
        "runs": len(entries),
        "runs_per_arena": runs_per_arena,
        "queue": queue,
        "study_duration_s": first.sim.duration,
        "dt": first.sim.dt,
        "overrides": list(study.overrides),
        "waves": w,
        "steady_wave": mean,
        # evo.overlap: host work from the loop's time over its waves, not from the waves' gaps
        "host_from_loop": overlapped,
        "steady_waves": len(full),
        "wave_robots": wave_robots,
        "paper_wave_robots": PAPER_RUNS_PER_ARENA * PAPER_QUEUE * len(arenas),
        "paper_waves": n_waves,
        "simulation_scale": scale,
        "paper_wave_s": per_wave,
        "paper_simulation_h": n_waves * mean["simulation_s"] * scale / 3600,
        "paper_host_h": n_waves * host / 3600,
        "first_wave_extra_s": first_extra,
        # the study projected is this study's arenas at 80 runs each: with both arenas, the
        # paper's 160 runs
        "projected_h": total / 3600,
        "host_share": n_waves * host / total,
        "paper_sized_waves": queue == PAPER_QUEUE
        and all(n == PAPER_RUNS_PER_ARENA for n in runs_per_arena.values()),
        "study_device": _study_device(study_dir),
    }


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("study_dir")
    p.add_argument("--designs", type=int, default=PAPER_DESIGNS, help="designs a run")
    p.add_argument("--duration", type=float, default=PAPER_DURATION, help="simulated s a design")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    r = project(Path(args.study_dir), args.designs, args.duration)
    s = r["steady_wave"]
    arenas = ", ".join(f"{a} {n}" for a, n in r["runs_per_arena"].items())
    host = s["build_s"] + s["other_host_s"]
    print(
        f"{r['study']}: {r['runs']} runs ({arenas}), {len(r['waves'])} waves of up to "
        f"{r['wave_robots']:,} robots, {r['study_duration_s']:g} s at dt {r['dt']:g}"
    )
    how = " (host work: the loop's time outside the simulator over its waves)" * r["host_from_loop"]
    print(
        f"  steady wave {s['wall_s']:.1f} s: simulation {s['simulation_s']:.1f} s, building "
        f"models {s['build_s']:.1f} s, other host work {s['other_host_s']:.1f} s; "
        f"first wave +{r['first_wave_extra_s']:.1f} s{how}"
    )
    print(
        f"  projected: {r['paper_waves']} waves x ({s['simulation_s']:.1f} s x "
        f"{r['simulation_scale']:g} + {host:.1f} s) = {r['projected_h']:.2f} h (simulation "
        f"{r['paper_simulation_h']:.2f} h, host work {r['paper_host_h']:.2f} h, "
        f"{100 * r['host_share']:.1f}%)"
    )
    if not r["paper_sized_waves"]:
        print(
            f"  note: the paper's waves hold {PAPER_RUNS_PER_ARENA} runs an arena; this study's "
            f"{r['runs_per_arena']}: on a GPU the per-robot cost depends on the batch"
        )
    path = write_json("project", r, args.out)
    print(f"-> {path}")
    return r


if __name__ == "__main__":
    main()
