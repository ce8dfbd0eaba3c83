"""The main job end to end on CPU with the real simulator (tiny budget, half a simulated second)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import matplotlib.image
import mujoco
import numpy as np
import pytest

from sqevo import config, encoders, train
from sqevo.evo import checkpoint
from sqevo.evo.loop import decode_rows

CACHE = Path(os.environ.get("SQEVO_JAX_CACHE", Path(__file__).resolve().parents[1] / ".jax_cache"))
BUDGET = 8


def test_bad_override_fails_fast_with_the_key(caplog):
    assert train.main(["env=moon"]) == 2
    assert "env: got 'moon'; allowed: flat, cracks" in caplog.text


def test_resume_of_something_that_is_not_a_run_is_refused(tmp_path, caplog):
    assert train.main([f"resume={tmp_path}"]) == 2
    assert "has no config.yaml" in caplog.text


def test_resume_without_a_checkpoint_fails_with_a_message(tmp_path, caplog):
    (tmp_path / "config.yaml").write_text(config.dump(config.Config()))
    assert train.main([f"resume={tmp_path}"]) == 1
    assert "no checkpoint" in caplog.text


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    cmd = [
        sys.executable,
        "-m",
        "sqevo.train",
        "env=cracks",
        f"budget={BUDGET}",
        "evo.queue_size=4",
        "evo.checkpoint_every=4",
        "sim.duration=0.5",
        "grid.max_components=2",  # few bucket shapes: few MJX compiles on a CPU
        f"out={out}",
        f"cache_dir={CACHE}",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1200)
    assert proc.returncode == 0, proc.stderr[-3000:]
    (run_dir,) = out.iterdir()
    return run_dir, proc


def test_cli_names_the_run_and_shows_progress(cli_run):
    run_dir, proc = cli_run
    assert run_dir.name.startswith("me2hk_s-cracks-s0-")
    assert f"{BUDGET}/{BUDGET} designs" in proc.stderr and "ETA" in proc.stderr
    assert "coverage" in proc.stderr and "best" in proc.stderr
    assert "Using JAX default device" not in proc.stderr  # other libraries' chatter stays quiet


def _archive(run_dir):
    with np.load(run_dir / "archive.npz") as z:
        return {k: z[k] for k in z.files}


def test_summary_matches_the_archive(cli_run):
    run_dir, _ = cli_run
    s = json.loads((run_dir / "summary.json").read_text())
    a = _archive(run_dir)
    assert s["status"] == "finished" and s["variant"] == "me2hk_s" and s["env"] == "cracks"
    assert s["evaluated"] == BUDGET and s["budget"] == BUDGET
    assert s["coverage"] == len(a["cells"]) >= 1
    assert s["qd_score"] == pytest.approx(float(a["fitness"].sum()))
    assert s["max_fitness"] == pytest.approx(float(a["fitness"].max()))
    # scores are visited tiles / 256; a stable robot visits at least its start tile
    tiles = a["fitness"] * 256
    np.testing.assert_allclose(tiles, np.round(tiles), atol=1e-4)
    assert np.all(tiles >= 1)
    assert s["wall_s"] > 0 and s["evals_per_s"] > 0 and s["device"].startswith("cpu")
    assert s["backend"] == "mujoco"  # what sim.backend=auto became here (a replay needs it)
    for f in s["files"]:
        assert (run_dir / f).is_file(), f


def test_metrics_log_one_row_per_update(cli_run):
    run_dir, _ = cli_run
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert [r["update"] for r in rows] == list(range(1, len(rows) + 1))
    evaluated = [r["evaluated"] for r in rows]
    assert evaluated == sorted(evaluated) and evaluated[-1] == BUDGET
    assert sum(r["batch"] for r in rows) == BUDGET
    coverage = [r["coverage"] for r in rows]
    assert coverage == sorted(coverage)  # the archive never loses a cell
    s = json.loads((run_dir / "summary.json").read_text())
    assert rows[-1]["coverage"] == s["coverage"]
    assert rows[-1]["qd_score"] == pytest.approx(s["qd_score"])
    assert all(r["evals_per_s"] > 0 and r["wait_s"] >= 0 for r in rows)


def test_checkpoint_holds_the_final_archive(cli_run):
    run_dir, _ = cli_run
    cfg = config.loads((run_dir / "config.yaml").read_text())
    assert cfg.env == "cracks" and cfg.budget == BUDGET and cfg.grid.max_components == 2
    state, path = checkpoint.load_latest(run_dir, cfg)
    assert path.name == f"ckpt-{BUDGET:09d}.npz" and state.evaluated == BUDGET
    a = _archive(run_dir)
    np.testing.assert_array_equal(np.flatnonzero(np.asarray(state.grid.filled)), a["cells"])
    np.testing.assert_array_equal(np.asarray(state.grid.fitness)[a["cells"]], a["fitness"])


def test_elites_are_loadable_mujoco_models_of_the_archive(cli_run):
    run_dir, _ = cli_run
    cfg = config.loads((run_dir / "config.yaml").read_text())
    a = _archive(run_dir)
    index = json.loads((run_dir / "elites" / "index.json").read_text())
    assert len(index) == len(a["cells"])  # fewer elites than evo.export_elites: all exported
    fitness = [e["fitness"] for e in index]
    assert fitness == sorted(fitness, reverse=True)
    state, _ = checkpoint.load_latest(run_dir, cfg)
    cells = [e["cell"] for e in index]
    morphs = decode_rows(cfg, state.grid.genomes_at(cells))
    for j, e in enumerate(index):
        row = int(np.flatnonzero(a["cells"] == e["cell"])[0])
        assert e["fitness"] == pytest.approx(float(a["fitness"][row]))
        np.testing.assert_allclose(
            [e["descriptors"][d] for d in encoders.DESCRIPTORS], a["descriptors"][row]
        )
        model = mujoco.MjModel.from_xml_string((run_dir / "elites" / e["file"]).read_text())
        assert model.nhfield == 1  # the cracks arena came with it
        # the exported robot is the elite's genome decoded: one two-hinge slot per component
        k = int((np.asarray(morphs.comp_type[j]) > 0).sum())
        assert model.nu == 2 * k and model.njnt == 1 + 2 * k


def test_plots_are_real_images(cli_run):
    run_dir, _ = cli_run
    for name in ("progress.png", "archive.png"):
        img = matplotlib.image.imread(run_dir / "plots" / name)
        assert img.shape[0] > 200 and img.shape[1] > 200
        assert float(np.std(img[..., :3])) > 0.01, name  # not a blank canvas


def test_exported_archive_genomes_decode_to_their_cells(cli_run):
    run_dir, _ = cli_run
    cfg = config.loads((run_dir / "config.yaml").read_text())
    state, _ = checkpoint.load_latest(run_dir, cfg)
    a = _archive(run_dir)
    genomes = state.grid.genomes_at(a["cells"])
    morphs = decode_rows(cfg, genomes)
    np.testing.assert_allclose(np.asarray(morphs.descriptors), a["descriptors"])


def test_help_prints_the_usage_and_exits_0(capsys):
    assert train.main(["--help"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: python -m sqevo.train")
    for word in ("preset=NAME", "variant=NAME", "config=PATH", "resume=RUN_DIR"):
        assert word in out
    assert "python -m sqevo.config" in out
    assert all(v in out for v in config.variants()) and all(p in out for p in config.presets())


def test_the_config_listing_names_the_keys_that_are_not_settings():
    proc = subprocess.run(
        [sys.executable, "-m", "sqevo.config"], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    for key in ("variant =", "preset =", "config =", "resume =", "evo.checkpoint_minutes ="):
        assert key in proc.stdout


def test_malformed_yaml_is_one_line_naming_file_line_and_column(tmp_path, caplog):
    bad = tmp_path / "bad.yaml"
    bad.write_text("budget: 3\nsim:\n  dt: [0.1\n")
    assert train.main([f"config={bad}"]) == 2
    errors = [r.getMessage() for r in caplog.records if r.levelname == "ERROR"]
    assert len(errors) == 1 and "\n" not in errors[0]
    assert f"{bad}:4:1: not valid YAML" in errors[0]
    assert "Traceback" not in caplog.text


def test_warp_import_messages_are_silenced():
    proc = subprocess.run(
        [sys.executable, "-c", "import sqevo.sim"], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    assert "warp" not in (proc.stdout + proc.stderr).lower()


def _long_cli_run(out: Path) -> subprocess.Popen:
    """The main job on the C engine with rollouts far longer than the test: it can only end by
    being stopped."""
    cmd = [
        sys.executable,
        "-m",
        "sqevo.train",
        "sim.backend=mujoco",
        "env=flat",
        "budget=8",
        "evo.queue_size=4",
        "grid.max_components=2",
        "sim.duration=3000",
        "evo.progress_every=0.5",
        f"out={out}",
        f"cache_dir={CACHE}",
    ]
    return subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)


def _read_until(proc: subprocess.Popen, marker: str, timeout: float = 600) -> list[str]:
    """The stderr lines up to and including the first holding ``marker``."""
    lines: list[str] = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if not line:
            raise AssertionError("the run ended first:\n" + "".join(lines[-40:]))
        lines.append(line)
        if marker in line:
            return lines
    raise AssertionError(f"no {marker!r} line in {timeout} s:\n" + "".join(lines[-40:]))


def test_ctrl_c_mid_rollout_exits_130_promptly_with_a_resumable_run(tmp_path):
    proc = _long_cli_run(tmp_path)
    try:
        lines = _read_until(proc, "robot-steps/s")
        assert any("starting (compiling on first use)" in x or "s simulated" in x for x in lines)
        sent = time.monotonic()
        proc.send_signal(signal.SIGINT)
        _, rest = proc.communicate(timeout=120)
        stopped_in = time.monotonic() - sent
    finally:
        proc.kill()
    assert proc.returncode == 130, rest[-3000:]
    assert stopped_in < 60, f"took {stopped_in:.1f} s to stop"  # not the rollout's hours
    assert "Resume with: python -m sqevo.train resume=" in rest
    assert "Traceback" not in rest
    (run_dir,) = tmp_path.iterdir()
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["evaluated"] == 0
    cfg = config.loads((run_dir / "config.yaml").read_text())
    state, _ = checkpoint.load_latest(run_dir, cfg)
    assert state.evaluated == 0 and len(state.inflight) > 0  # the jobs cut short, to redo


def test_a_second_ctrl_c_quits_at_once_and_leaves_the_checkpoints_readable(tmp_path):
    proc = _long_cli_run(tmp_path)
    try:
        _read_until(proc, "s simulated")
        proc.send_signal(signal.SIGINT)
        proc.send_signal(signal.SIGINT)
        sent = time.monotonic()
        proc.communicate(timeout=120)
        stopped_in = time.monotonic() - sent
    finally:
        proc.kill()
    assert proc.returncode in (130, -signal.SIGINT), proc.returncode
    assert stopped_in < 60
    (run_dir,) = tmp_path.iterdir()
    cfg = config.loads((run_dir / "config.yaml").read_text())
    for path in checkpoint.checkpoints(run_dir):
        checkpoint.load(path, cfg)
