"""Studies: many runs advanced together, each exactly as it runs alone; the design log."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest

from sqevo import config, genome, sim, study
from sqevo.evo import GridArchive, SyntheticEvaluator, designlog, run
from sqevo.evo.loop import decode_rows
from sqevo.evo.study import Study, StudyError, new_study, run_study, study_time
from sqevo.genome import DesignSpace

from .common import TEST_GRID, small

CACHE = Path(os.environ.get("SQEVO_JAX_CACHE", Path(__file__).resolve().parents[2] / ".jax_cache"))

# the simulator's runs: the CLI run's shapes (tests/test_train.py), so programs are shared
SIM = (
    "budget=8",
    "evo.queue_size=4",
    "evo.checkpoint_every=4",
    "sim.duration=0.5",
    "grid.max_components=2",
    "sim.backend=mujoco",
    "evo.export_elites=2",
    "evo.plots=false",
    f"cache_dir={CACHE}",
    TEST_GRID,
)
VARIANTS = ("me2hk_s", "mehk_s", "me2hk_c")
# the synthetic studies' runs (no plots: the CLI test checks them, ≈ 2.5 s a run here)
QUICK = ("budget=32", "evo.queue_size=16", "evo.plots=false", TEST_GRID)


def _log(run_dir: Path) -> dict[str, np.ndarray]:
    return designlog.read(run_dir)


def _archive(run_dir: Path) -> dict[str, np.ndarray]:
    with np.load(run_dir / "archive.npz") as z:
        return {k: z[k] for k in z.files}


def _metrics(run_dir: Path) -> list[dict]:
    timing = ("evals_per_s", "wall_s", "build_s", "dispatch_s", "wait_s")
    return [{k: v for k, v in r.items() if k not in timing} for r in run.read_metrics(run_dir)]


def _same_run(a: Path, b: Path) -> None:
    """Two run directories that evaluated the same designs with the same keys and results."""
    la, lb = _log(a), _log(b)
    assert la.keys() == lb.keys()
    for k in la:
        np.testing.assert_array_equal(la[k], lb[k], err_msg=k)
    aa, ab = _archive(a), _archive(b)
    for k in aa:
        np.testing.assert_array_equal(aa[k], ab[k], err_msg=k)
    assert _metrics(a) == _metrics(b)


# -- the synthetic evaluator: the scheduling alone ----------------------------------------------


class Counting(SyntheticEvaluator):
    """A synthetic evaluator that counts the submissions of every instance sharing its list."""

    def __init__(self, cfg, calls: list):
        super().__init__(cfg)
        self.calls = calls

    def submit(self, morphs, keys):
        self.calls.append(len(keys))
        return super().submit(morphs, keys)


def test_runs_of_a_study_share_submissions_and_each_evaluates_as_alone(tmp_path):
    # small()'s loop settings (tests/evo/common.py): the loop tests' compiled programs serve
    overrides = (
        "budget=96",
        "evo.queue_size=16",
        "evo.population_size=16",
        "cache_dir=",
        TEST_GRID,
    )
    overrides += ("evo.checkpoint_every=32", "evo.plots=false")
    spec = Study(("me2hk_s", "mehk_s"), ("flat",), (3, 4), overrides)
    shared: list[int] = []
    cfgs = {r.name: spec.run_config(r, tmp_path / "s") for r in spec.runs}
    evaluators = {name: Counting(cfg, shared) for name, cfg in cfgs.items()}
    summary = run_study(spec, tmp_path / "s", evaluators=evaluators)
    assert [r["status"] for r in summary["runs"]] == ["finished"] * 4
    alone_calls = 0
    for entry in spec.runs:
        calls: list[int] = []
        alone = tmp_path / entry.name
        run.train(cfgs[entry.name], run_dir=alone, evaluator=Counting(cfgs[entry.name], calls))
        alone_calls += len(calls)
        _same_run(alone, tmp_path / "s" / "runs" / entry.name)
    assert sum(shared) == 4 * 96  # every design once
    assert len(shared) < alone_calls  # in fewer, larger submissions
    assert max(shared) > 16  # some holding designs of several runs
    # where the study's time went: its clock is the runs' shared one
    t = summary["time"]
    assert t["loop_s"] == pytest.approx(max(r["wall_s"] for r in summary["runs"]))
    assert 0.0 <= t["simulator_share"] <= 1.0 and t["other_s"] >= 0.0
    assert t["build_s"] + t["simulator_s"] + t["other_s"] == pytest.approx(t["loop_s"])


def test_the_study_time_splits_the_wall_time_by_hand_counted_sums():
    # two runs' summaries (seconds of shared jobs already split between them) and a lost run
    rows = [
        {"wall_s": 10.0, "host_build_s": 2.0, "host_dispatch_s": 3.0, "device_wait_s": 1.0},
        {"wall_s": 9.5, "host_build_s": 1.0, "host_dispatch_s": 0.5, "device_wait_s": 0.5},
        {"status": "missing"},
    ]
    t = study_time(rows)
    # wall: the longer run's 10 s; build 2 + 1; simulator 3 + 1 + 0.5 + 0.5; the rest 10 - 8
    assert t == pytest.approx(
        {"loop_s": 10.0, "build_s": 3.0, "simulator_s": 5.0, "other_s": 2.0, "simulator_share": 0.5}
    )
    assert study_time([])["loop_s"] == 0.0


def test_the_design_log_holds_every_design_once_with_its_lineage(tmp_path):
    cfg = small("mehk_s")
    run.train(cfg, run_dir=tmp_path, evaluator=SyntheticEvaluator(cfg))
    log = designlog.read(tmp_path)
    ids = log["id"]
    assert sorted(ids.tolist()) == list(range(cfg.budget))
    first = ids < cfg.evo.queue_size  # the first queue: random designs
    assert np.all(log["parent"][first] == -1)
    parents = log["parent"][~first]
    assert np.all((parents >= 0) & (parents < ids[~first]))
    # a parent was evaluated in an earlier update than its child
    update_of = dict(zip(ids.tolist(), log["update"].tolist(), strict=True))
    assert all(update_of[p] < u for p, u in zip(parents, log["update"][~first], strict=True))
    # the grid projected from the log is the run's grid (AME is measured on it)
    space = DesignSpace.of(cfg)
    example = genome.example(space)
    grid = designlog.project(log, GridArchive.init(example, cfg.evo))
    a = _archive(tmp_path)
    np.testing.assert_array_equal(np.flatnonzero(np.asarray(grid.filled)), a["cells"])
    np.testing.assert_array_equal(np.asarray(grid.fitness)[a["cells"]], a["fitness"])


def test_a_resumed_run_logs_each_design_once(tmp_path):
    cfg = small("me2hk_s")

    def stop_at_100(u, s):
        if s.evaluated >= 100:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run.train(
            cfg, run_dir=tmp_path / "r", evaluator=SyntheticEvaluator(cfg), on_update=stop_at_100
        )
    run.train(cfg, run_dir=tmp_path / "r", resume=True, evaluator=SyntheticEvaluator(cfg))
    run.train(cfg, run_dir=tmp_path / "whole", evaluator=SyntheticEvaluator(cfg))
    _same_run(tmp_path / "r", tmp_path / "whole")


# -- bad input ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "argv, message",
    [
        (["variants=[me2hk_s,moon]"], "variants: got 'moon'; allowed: me2hk_s"),
        (["envs=[flat,lava]"], "envs: got 'lava'; allowed: flat, cracks"),
        (["replicates=0"], "replicates: got 0; must be an integer >= 1"),
        (["budget=-3"], "budget"),
    ],
)
def test_bad_study_input_is_one_line_naming_it(tmp_path, caplog, argv, message):
    out = tmp_path / "study"
    assert study.main([*argv, f"out={out}"]) == 2
    (line,) = [r.getMessage() for r in caplog.records if r.levelname == "ERROR"]
    assert message in line and "\n" not in line
    assert not out.exists()  # nothing written


def test_resume_of_a_directory_that_is_not_a_study_is_refused(tmp_path, caplog):
    (tmp_path / "keep.txt").write_text("mine")
    assert study.main([f"resume={tmp_path}"]) == 2
    assert "is not a study directory" in caplog.text
    assert [p.name for p in tmp_path.iterdir()] == ["keep.txt"]


def test_a_study_that_lost_a_run_names_it(tmp_path, caplog):
    spec = Study(("me2hk_s", "mehk_s"), ("flat",), (0,), QUICK)
    cfgs = {r.name: spec.run_config(r, tmp_path) for r in spec.runs}
    evaluators = {n: SyntheticEvaluator(c) for n, c in cfgs.items()}
    run_study(spec, tmp_path, evaluators=evaluators)
    before = (tmp_path / "study.yaml").read_text()
    shutil.rmtree(tmp_path / "runs" / "mehk_s-flat-s0")
    assert study.main([f"resume={tmp_path}"]) == 2
    assert "lost the run directory of mehk_s-flat-s0" in caplog.text
    assert (tmp_path / "study.yaml").read_text() == before


def test_a_new_study_never_overwrites_one(tmp_path, caplog):
    spec = Study(("me2hk_s",), ("flat",), (0,), ("budget=16", "evo.queue_size=16", TEST_GRID))
    (tmp_path / "runs").mkdir()
    (tmp_path / "study.yaml").write_text("format: 1\n")
    with pytest.raises(StudyError, match="already holds a study"):
        run_study(spec, tmp_path)
    assert (tmp_path / "study.yaml").read_text() == "format: 1\n"


def test_study_keys_and_presets(tmp_path):
    spec, out, resume = study.parse(
        ["variants=[mehk_c]", "envs=[cracks]", "replicates=3", "seed=5"]
    )
    assert spec is not None and resume is None and out is None
    assert [r.name for r in spec.runs] == [
        "mehk_c-cracks-s5",
        "mehk_c-cracks-s6",
        "mehk_c-cracks-s7",
    ]
    spec, _, _ = study.parse(["preset=quick_study", "replicates=1"])
    assert spec is not None and len(spec.seeds) == 1  # the command line wins over the preset
    quick = config.preset_study_keys("quick_study")
    assert set(spec.envs) == set(quick["envs"]) and spec.variants == tuple(config.variants())
    cfg = spec.run_config(spec.runs[0], tmp_path)
    assert cfg.budget == config.load(["preset=quick_study"]).budget


# -- the simulator ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def sim_study(tmp_path_factory):
    """A 3-run study (three variants, one arena) on the C engine, and each run alone."""
    root = tmp_path_factory.mktemp("study")
    spec = Study(VARIANTS, ("cracks",), (1,), SIM)
    run_study(spec, root / "study")
    alone = root / "alone"
    cfg = spec.run_config(spec.runs[2], root / "unused")
    run.train(cfg, run_dir=alone)
    return spec, root / "study", alone


def test_a_run_inside_a_study_equals_the_run_alone(sim_study):
    spec, study_dir, alone = sim_study
    # C engine: every robot is simulated alone, so sharing a batch changes no bit
    _same_run(alone, study_dir / "runs" / spec.runs[2].name)
    rows = [json.loads(x) for x in (study_dir / "progress.jsonl").read_text().splitlines()]
    assert rows[-1]["evaluated"] == rows[-1]["budget"] == 3 * 8
    assert rows[-1]["runs_done"] == 3 and rows[-1]["robot_steps_per_s"] > 0


def test_the_top_design_resimulates_to_its_logged_score(sim_study):
    spec, study_dir, _ = sim_study
    run_dir = study_dir / "runs" / spec.runs[0].name
    cfg = config.loads((run_dir / "config.yaml").read_text())
    log = designlog.read(run_dir)
    top = int(np.argmax(log["fitness"]))
    space = DesignSpace.of(cfg)
    example = genome.example(space)
    g = designlog.genomes(log, example, np.array([top]))
    morphs = decode_rows(cfg, g)
    np.testing.assert_array_equal(morphs.descriptors[0], log["descriptors"][top])
    key = designlog.eval_key(cfg, int(log["id"][top]))
    np.testing.assert_array_equal(jax.random.key_data(key), log["key"][top])
    result = sim.evaluate(morphs, cfg.env, key[None], cfg)
    assert float(result.score[0]) == log["fitness"][top] > 0


def test_ame_projection_from_the_log_is_the_runs_grid(sim_study):
    spec, study_dir, _ = sim_study
    run_dir = study_dir / "runs" / spec.runs[1].name  # mehk_s
    cfg = config.loads((run_dir / "config.yaml").read_text())
    assert cfg.algo == "ame"
    space = DesignSpace.of(cfg)
    example = genome.example(space)
    grid = designlog.project(
        designlog.read(run_dir), GridArchive.init(example, cfg.evo), cfg.evo.insert_unstable
    )
    a = _archive(run_dir)
    np.testing.assert_array_equal(np.flatnonzero(np.asarray(grid.filled)), a["cells"])
    np.testing.assert_array_equal(np.asarray(grid.fitness)[a["cells"]], a["fitness"])


def test_a_study_killed_and_resumed_equals_one_never_interrupted(sim_study, tmp_path):
    spec, reference, _ = sim_study
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "sqevo.study", "variants=[me2hk_s,mehk_s,me2hk_c]"]
    cmd += ["envs=[cracks]", "seeds=[1]", *SIM, f"out={out}"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 600
    # kill -9 once some run has checkpointed past its start
    while time.monotonic() < deadline and proc.poll() is None:
        if any(p.name > "ckpt-000000000.npz" for p in out.glob("runs/*/checkpoints/ckpt-*.npz")):
            break
        time.sleep(0.05)
    assert proc.poll() is None, proc.stderr.read()[-2000:] if proc.stderr else ""
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    proc.stderr.close()
    assert study.main([f"resume={out}"]) == 0
    for entry in spec.runs:
        _same_run(reference / "runs" / entry.name, out / "runs" / entry.name)
    assert json.loads((out / "summary.json").read_text())["runs"][0]["status"] == "finished"


def test_a_lone_run_submits_one_job_at_a_time_even_when_its_jobs_could_merge(tmp_path):
    # one bucket for every design, two jobs in flight: nothing but the run's own rule may
    # group designs, so every submission is one job
    cfg = small("me2hk_s", "sim.component_buckets=[8]", "budget=64")
    calls: list[int] = []
    rows = []
    run.train(
        cfg,
        run_dir=tmp_path,
        evaluator=Counting(cfg, calls),
        on_update=lambda u, s: rows.append(u.batch),
    )
    assert calls == rows and max(calls) <= cfg.evo.queue_size


def test_a_study_stopped_before_its_first_job_resumes(tmp_path):
    spec = Study(("me2hk_s", "mehk_s"), ("flat",), (0,), QUICK)
    cfgs = {r.name: spec.run_config(r, tmp_path) for r in spec.runs}
    evaluators = {n: SyntheticEvaluator(c) for n, c in cfgs.items()}

    new_study(spec, tmp_path)  # what a kill right after creating the study leaves
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == sorted(cfgs)
    summary = run_study(spec, tmp_path, resume=True, evaluators=evaluators)
    assert [r["status"] for r in summary["runs"]] == ["finished"] * 2


def test_the_command_lines_seeds_replace_the_presets_replicates():
    spec, _, _ = study.parse(["preset=quick_study", "seeds=[4,9]"])
    assert spec is not None and spec.seeds == (4, 9)


def test_a_run_from_before_the_design_log_resumes_with_its_log_starting_there(tmp_path):
    cfg = small("me2hk_s")

    def stop_at_100(u, s):
        if s.evaluated >= 100:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run.train(cfg, run_dir=tmp_path, evaluator=SyntheticEvaluator(cfg), on_update=stop_at_100)
    shutil.rmtree(tmp_path / "designs")  # as a run written before runs kept a log
    evaluated = json.loads((tmp_path / "summary.json").read_text())["evaluated"]
    run.train(cfg, run_dir=tmp_path, resume=True, evaluator=SyntheticEvaluator(cfg))
    log = designlog.read(tmp_path)
    assert len(log["id"]) == cfg.budget - evaluated


def test_a_study_keeps_the_configs_its_runs_began_with(tmp_path):
    """A study directory outlives the code that made it: each run's config is saved when the
    study is made, and a resume, projection or report reads that, not the overrides re-read
    under today's presets and defaults (here a saved value differs from what they give)."""
    spec = Study(("me2hk_s",), ("flat",), (0,), ("sim.duration=2",))
    (cfg,) = new_study(spec, tmp_path)
    (entry,) = spec.runs
    saved = tmp_path / "runs" / entry.name / "config.yaml"
    assert config.loads(saved.read_text()) == cfg
    saved.write_text(config.dump(config.replace(cfg, {"sim.duration": 3.0})))
    assert spec.run_config(entry, tmp_path).sim.duration == 3.0
    # read from a copy elsewhere, the config names the runs' directory where it now is
    moved = tmp_path.parent / (tmp_path.name + "-moved")
    shutil.copytree(tmp_path, moved)
    assert Path(spec.run_config(entry, moved).out) == moved / "runs"
