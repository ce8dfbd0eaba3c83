"""Arithmetic of the benchmark harness that a reader takes on trust (no timing here)."""

from __future__ import annotations

import json
import types

import pytest

from benchmarks import study
from benchmarks.loop import project


def test_loop_projection_scales_device_time_with_duration_and_host_time_with_designs():
    # 10 designs of 2 simulated seconds: 3 s blocked on the device, 2 s of host work
    run = {
        "overlap": False,
        "evaluated": 10,
        "wall_s": 5.0,
        "wait_s": 3.0,
        "job_sizes": [4, 6],
        "job_wait_s": [1.0, 2.0],
    }
    p = project(run, duration=2.0, dt=0.01, designs=100, seconds=20.0)
    # device: 3 s x (20 / 2) x (100 / 10); host: 2 s x (100 / 10)
    assert p["device_s"] == pytest.approx(300.0) and p["host_s"] == pytest.approx(20.0)
    assert p["overlapped_s"] == pytest.approx(300.0) and p["serial_s"] == pytest.approx(320.0)
    assert p["robot_steps"] == 100 * 2000
    # jobs: 4 x 200 steps in 1 s, 6 x 200 in 2 s -> 800 and 600 robot-steps/s
    assert p["job_steps_per_s_median"] == pytest.approx(700.0)
    with pytest.raises(ValueError, match="without overlap"):
        project({**run, "overlap": True}, 2.0, 0.01, 100, 20.0)


def test_the_study_benchmark_runs_at_a_tiny_size(tmp_path):
    # the shapes of tests/evo/test_study.py's simulator runs: programs compiled there are reused
    argv = ["--variants", "me2hk_s", "mehk_s", "--budget", "8", "--queue", "4"]
    argv += ["--duration", "0.5", "--set", "grid.max_components=2", "--no-warmup", "--project"]
    r = study.main([*argv, "--out", str(tmp_path)])
    assert r["sequential"]["designs"] == r["study"]["designs"] == 16
    assert r["study"]["robot_steps"] == 16 * 50  # 0.5 s at dt 0.01
    for side in ("study", "sequential"):  # simulated robot-seconds per wall second
        assert r[side]["robot_s_per_s"] == pytest.approx(r[side]["robot_steps_per_s"] * 0.01)
    assert r["speedup"] == pytest.approx(
        r["study"]["robot_steps_per_s"] / r["sequential"]["robot_steps_per_s"]
    )
    p = r["projection"]
    assert p["paper_robot_steps"] == 160 * 10_000 * 120_000
    hours = p["paper_robot_steps"] / r["study"]["robot_steps_per_s"] / 3600
    assert p["this_machine_h"] == pytest.approx(hours)
    assert p["host_16_cores_h"] == pytest.approx(hours * r["cores"] / 16)
    # host work: the study's time outside the simulator's calls, per design
    t = r["study"]["time"]
    assert t["simulator_s"] > 0 and t["build_s"] > 0  # both were timed
    assert r["host_s_per_design"] == pytest.approx((t["build_s"] + t["other_s"]) / 16)
    host_h = 160 * 10_000 * r["host_s_per_design"] / 3600
    assert p["host_h"] == pytest.approx(host_h)
    # the simulator's measured seconds for 16 x 50 robot-steps, scaled to the paper's
    sim_h = t["simulator_s"] * p["paper_robot_steps"] / (16 * 50) / 3600
    assert p["simulator_h"] == pytest.approx(sim_h)
    assert p["serial_h"] == pytest.approx(host_h + sim_h)
    assert len(list(tmp_path.glob("study-*.json"))) == 1


def test_every_lever_variant_is_a_setting_the_config_accepts():
    # a GPU call is scarce: a lever whose overrides name a wrong key or value must fail here
    from benchmarks.levers import VARIANTS, _schedule
    from sqevo import config

    for v in VARIANTS.values():
        assert v.envs and set(v.envs) <= {"flat", "cracks"}, v.name
        cfg = config.load(list(v.overrides))
        substeps, steps = _schedule(cfg)
        assert substeps * cfg.sim.dt == pytest.approx(cfg.control.period), v.name
        assert steps == substeps * round(cfg.sim.duration / cfg.control.period), v.name


def test_a_stability_setting_is_its_shorthand_or_its_overrides():
    from benchmarks.stability import setting_overrides

    solver = ["sim.solver_iterations=15", "sim.ls_iterations=4"]
    assert setting_overrides("15/4", 0.05) == solver
    assert setting_overrides("15/4/0", 0.05) == solver
    assert setting_overrides("15/4/3", 0.1) == [
        *solver,
        "sim.solver_first_pass=3",
        "sim.solver_tail=0.1",
    ]
    assert setting_overrides("preset=gpu sim.dt=0.025", 0.05) == ["preset=gpu", "sim.dt=0.025"]
    assert setting_overrides("", 0.05) == []


def test_a_result_file_is_never_written_over(tmp_path, monkeypatch):
    # three results of one benchmark within the same second (a sweep of quick runs) keep all
    import datetime
    import types

    from benchmarks import common

    class Frozen(datetime.datetime):
        @classmethod
        def now(cls, tz=None):
            return cls(2026, 12, 20, 11, 14, 5, tzinfo=tz)

    monkeypatch.setattr(
        common, "datetime", types.SimpleNamespace(datetime=Frozen, UTC=datetime.UTC)
    )
    monkeypatch.setenv("XLA_FLAGS", "--xla_gpu_enable_command_buffer=WHILE")
    paths = [common.write_json("sweep", {"setting": i}, tmp_path) for i in range(3)]
    stem = "sweep-20261220-111405-cpu"
    assert [p.name for p in paths] == [f"{stem}.json", f"{stem}-2.json", f"{stem}-3.json"]
    assert [json.loads(p.read_text())["setting"] for p in paths] == [0, 1, 2]
    # the XLA flags a figure was measured under travel with it
    assert json.loads(paths[0].read_text())["xla_flags"] == "--xla_gpu_enable_command_buffer=WHILE"


def test_the_suite_timing_plugin_records_files_and_programs(tmp_path, monkeypatch):
    # its hooks driven by hand, in this process: two tests of one file, one compiling a program
    import jax
    import jax.numpy as jnp

    from benchmarks import suite_timing

    monkeypatch.setenv("SQEVO_SUITE_TIMING", str(tmp_path))
    monkeypatch.setenv("PYTEST_XDIST_WORKER", "gw9")
    # where the plugin times this very suite (-p benchmarks.suite_timing), its recorder is kept
    # for it: the hooks driven here would otherwise replace it and write this worker's record
    # into tmp_path, leaving the suite's directory without it
    monkeypatch.setattr(suite_timing, "_RECORDER", None)
    suite_timing.pytest_configure(None)
    try:
        for test in ("a", "b"):
            suite_timing.pytest_runtest_logstart(f"tests/x.py::{test}", None)
            if test == "a":

                def suite_timing_probe(x):
                    return jnp.sin(x) * 3.0

                jax.jit(suite_timing_probe)(jnp.arange(7.0)).block_until_ready()
            suite_timing.pytest_runtest_logfinish(f"tests/x.py::{test}", None)
    finally:
        suite_timing.pytest_unconfigure(None)
    record = json.loads((tmp_path / "suite-timing-gw9.json").read_text())
    entry = record["files"]["tests/x.py"]
    assert entry["tests"] == 2 and entry["wall_s"] > 0 and entry["compile_s"] > 0
    assert record["programs"]["suite_timing_probe"]["compiles"] == 1
    table = suite_timing.summarise(tmp_path)
    assert "| `tests/x.py` | 2 |" in table and "`suite_timing_probe`" in table


@pytest.mark.parametrize(
    "args", [["--scale", "-1"], ["--scale-duration", "0"], ["--max-unstable", "1.5"]]
)
def test_the_fidelity_benchmark_refuses_a_bad_check_at_scale(args, capsys):
    # refused before any robot is simulated: a wrong bound must not cost a GPU call
    from benchmarks import fidelity

    with pytest.raises(SystemExit) as exit_:
        fidelity.main(args)
    assert exit_.value.code == 2
    assert f"{args[0]}: got" in capsys.readouterr().err


def test_the_fidelity_benchmark_fails_a_setting_that_fails_only_at_scale(tmp_path, monkeypatch):
    # the gate's pieces faked: the 36-robot checks pass, the check at scale fails in one arena
    from benchmarks import fidelity as bench
    from sqevo.sim import fidelity

    calls = []
    passing = fidelity.GateResult("flat", True, [], 0)
    monkeypatch.setattr(fidelity, "load_reference", lambda path: {"seed0_flat_score": 0})
    monkeypatch.setattr(fidelity, "designs", lambda cfg: (types.SimpleNamespace(comp_type=[0]), []))
    monkeypatch.setattr(fidelity, "evaluate_set", lambda *a, **k: {})
    monkeypatch.setattr(fidelity, "compare", lambda *a, **k: [passing])

    def at_scale(cfg, envs, robots, duration, max_share):
        calls.append((tuple(envs), robots, duration, max_share))
        return [fidelity.ScaleResult("flat", robots, duration, 3, max_share)]

    monkeypatch.setattr(fidelity, "stability_at_scale", at_scale)
    argv = ["--scale", "64", "--scale-duration", "2", "--out", str(tmp_path)]
    assert bench.main(argv) == 1  # 3 of 64 is over 1%
    assert calls == [(("flat",), 64, 2.0, 0.01)]
    (path,) = tmp_path.glob("fidelity-*.json")
    (row,) = json.loads(path.read_text())["scale"]
    assert row["unstable"] == 3 and row["passed"] is False
    assert bench.main([*argv, "--max-unstable", "0.05"]) == 0  # within a 5% bound
    calls.clear()
    assert bench.main(["--scale", "0", "--out", str(tmp_path)]) == 0 and calls == []


@pytest.mark.slow  # ≈ 50 s cold on two cores; the probe is a one-off measurement's harness
def test_the_mujoco_warp_probe_matches_mjx_where_warp_is_installed(tmp_path):
    """benchmarks.mjwarp on Warp's CPU backend (a slow test: the suite skips it): both
    engines replay the same commands on the same designs and end where the other does."""
    pytest.importorskip("warp")
    from benchmarks import mjwarp

    payload = mjwarp.main(
        ["--env", "flat", "--batch", "4", "--unique", "2", "--duration", "0.1", "--repeats", "1"]
        + ["--out", str(tmp_path)]
    )
    (row,) = payload["rows"]
    assert "warp_error" not in row, row.get("warp_error")
    assert row["warp_batched_fields"] and "geom_size" in row["warp_batched_fields"]
    assert row["warp_unstable"] == row["jax_unstable"] == 0
    assert row["warp_steps_per_s"] > 0 and row["jax_steps_per_s"] > 0
    # 0.1 s of the same commands: float32 engines agree to well under a millimetre or two
    assert row["final_xy_gap_median_m"] < 2e-3


def test_the_study_projection_scales_a_steady_wave_to_the_paper(tmp_path):
    from benchmarks import project as project_mod
    from sqevo.evo.study import Study, new_study

    overrides = ("budget=30", "evo.queue_size=10", "sim.duration=2", "evo.overlap=false")
    new_study(Study(("me2hk_s", "mehk_s"), ("flat",), (0,), overrides), tmp_path)
    # three waves of the two runs' queues; each line is one applied job with its share of the
    # shared job (evaluated, wall_s on the shared clock, build_s, dispatch_s, wait_s, batch).
    # The first run's second queue went out as two jobs (two buckets): 6 + 4 designs
    lines = {
        "me2hk_s-flat-s0": [
            (10, 30.0, 2.0, 5.0, 1.0, 10),
            (16, 36.0, 1.0, 1.0, 0.2, 6),
            (20, 40.0, 0.5, 1.0, 0.3, 4),
            (30, 50.0, 1.5, 2.0, 0.5, 10),
        ],
        "mehk_s-flat-s0": [
            (10, 31.0, 2.0, 5.0, 1.0, 10),
            (20, 41.0, 1.5, 2.0, 0.5, 10),
            (30, 51.0, 1.5, 2.0, 0.5, 10),
        ],
    }
    keys = ("evaluated", "wall_s", "build_s", "dispatch_s", "wait_s", "batch")
    for name, rows in lines.items():
        text = [
            json.dumps(dict(zip(keys, r, strict=True)) | {"update": i}) for i, r in enumerate(rows)
        ]
        (tmp_path / "runs" / name / "metrics.jsonl").write_text("\n".join(text) + "\n")
    r = project_mod.project(tmp_path, designs=100, duration=20.0)
    first, second, third = r["waves"]
    assert first["wall_s"] == pytest.approx(31.0) and first["robots"] == 20
    # the split queue is one wave: 41 - 31 s, simulation 1.2 + 1.3 + 2.5 s, models 3 s
    assert second["wall_s"] == pytest.approx(10.0) and second["robots"] == 20
    assert second["simulation_s"] == pytest.approx(5.0) and second["build_s"] == pytest.approx(3.0)
    assert second["other_host_s"] == pytest.approx(2.0) and second["runs"] == 2
    assert third["simulation_s"] == pytest.approx(5.0) and r["steady_waves"] == 2
    # 100 designs at a queue of 10: 10 waves; 20 s against 2 s of simulation: x10
    assert r["paper_waves"] == 10 and r["simulation_scale"] == pytest.approx(10.0)
    hours = (10 * (5.0 * 10 + 5.0) + (31.0 - 10.0)) / 3600
    assert r["projected_h"] == pytest.approx(hours)
    assert r["paper_host_h"] == pytest.approx(10 * 5.0 / 3600)
    assert not r["paper_sized_waves"]  # 2 runs an arena at a queue of 10, not 80 at 100


def test_the_study_projection_with_overlap_takes_host_work_from_the_loop(tmp_path):
    """With evo.overlap a run dispatches its next job before applying the one in flight, so the
    gaps between waves' lines are not the waves' times (the last looks short): host work is the
    loop's time outside the simulator over the waves, the simulation each wave's own."""
    from benchmarks import project as project_mod
    from sqevo.evo.study import Study, new_study

    overrides = ("budget=30", "evo.queue_size=10", "sim.duration=2")  # overlap on: the default
    new_study(Study(("me2hk_s", "mehk_s"), ("flat",), (0,), overrides), tmp_path)
    keys = ("evaluated", "wall_s", "build_s", "dispatch_s", "wait_s", "batch")
    lines = {
        "me2hk_s-flat-s0": [(10, 30.0, 2.0, 5.0, 1.0, 10), (20, 45.0, 1.5, 2.0, 0.5, 10)]
        + [(30, 52.0, 1.5, 2.0, 0.5, 10)],
        "mehk_s-flat-s0": [(10, 31.0, 2.0, 5.0, 1.0, 10), (20, 46.0, 1.5, 2.0, 0.5, 10)]
        + [(30, 53.0, 1.5, 2.0, 0.5, 10)],
    }
    for name, rows in lines.items():
        text = [
            json.dumps(dict(zip(keys, r, strict=True)) | {"update": i}) for i, r in enumerate(rows)
        ]
        (tmp_path / "runs" / name / "metrics.jsonl").write_text("\n".join(text) + "\n")
    r = project_mod.project(tmp_path, designs=100, duration=20.0)
    assert r["host_from_loop"]
    # loop 53 s, simulation 12 + 5 + 5 s: 31 s of host work over 3 waves; steady simulation
    # 5 s, scaled x10 for 10 waves; the first wave's simulation 7 s beyond a steady one's
    host = (53.0 - 22.0) / 3
    assert r["steady_wave"]["simulation_s"] == pytest.approx(5.0)
    assert r["steady_wave"]["other_host_s"] == pytest.approx(host - 3.0)
    assert r["first_wave_extra_s"] == pytest.approx(7.0)
    assert r["projected_h"] == pytest.approx((10 * (5.0 * 10 + host) + 7.0) / 3600)
    assert r["paper_host_h"] == pytest.approx(10 * host / 3600)


def test_the_study_projection_refuses_a_study_whose_rollouts_overlapped_host_work(tmp_path):
    from benchmarks import project as project_mod
    from sqevo.evo.study import Study, new_study

    overrides = ("budget=20", "evo.queue_size=10", "sim.dispatch_thread=true")
    new_study(Study(("me2hk_s",), ("flat",), (0,), overrides), tmp_path)
    with pytest.raises(SystemExit, match="dispatch_thread"):
        project_mod.project(tmp_path)
