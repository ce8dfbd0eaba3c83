"""The study report: statistics against hand-computed values, the report of a tiny study."""

from __future__ import annotations

import ctypes.util
import dataclasses
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import jax
import matplotlib.image
import numpy as np
import pytest

from sqevo import config
from sqevo.evo import SyntheticEvaluator
from sqevo.evo.study import Study, run_study
from sqevo.report import build, data, figures, stats
from tests.evo.common import TEST_GRID

CACHE = Path(os.environ.get("SQEVO_JAX_CACHE", Path(__file__).resolve().parents[1] / ".jax_cache"))


def test_cliffs_delta_matches_a_hand_count():
    a, b = [1, 2, 3], [2, 4]
    # pairs a>b: (3,2) = 1; a<b: (1,2) (1,4) (2,4) (3,4) = 4; ties (2,2): 1 -> (1 - 4) / 6
    assert stats.cliffs_delta(a, b) == pytest.approx(-3 / 6)
    assert stats.cliffs_delta([5, 6], [1, 2]) == 1.0


def test_mann_whitney_matches_the_exact_distribution():
    # every a above every b with n = 3, 3: U = 9, exact two-sided p = 2 / C(6, 3) = 0.1
    c = stats.compare([4, 5, 6], [1, 2, 3])
    assert c.u == 9 and c.p == pytest.approx(0.1) and c.delta == 1.0
    assert stats.min_p_value(3, 3) == pytest.approx(0.1) and not c.testable
    # n = 7, 7 can reach the paper's level: 2 / C(14, 7) = 0.000583
    c = stats.compare(range(10, 17), range(7))
    assert c.p == pytest.approx(2 / 3432) and c.significant and c.large and c.markers() == "*L"
    # U of a known interleaving: a = 1 3 5, b = 2 4 6 -> U_a = 0 + 1 + 2 = 3
    assert stats.compare([1, 3, 5], [2, 4, 6]).u == 3


def test_the_trajectory_heat_map_counts_time_per_tile_rows_y_columns_x():
    # a 4-m arena of 16 x 16 tiles (0.25 m): three samples in the corner tile (x, y < -1.75),
    # one just right of the centre, one far right on the bottom row; a sample past the right
    # edge counts in the edge's tile, as the score counts it
    xy = np.array(
        [[-1.9, -1.9], [-1.8, -1.85], [-1.76, -1.99], [0.1, 0.1], [1.1, -1.9], [2.5, 0.0]]
    )
    share = figures.tile_time(xy, config.Config().arena)
    assert share.shape == (16, 16)
    want = np.zeros((16, 16))
    want[0, 0], want[8, 8], want[0, 12], want[8, 15] = 3 / 6, 1 / 6, 1 / 6, 1 / 6  # [y, x]
    np.testing.assert_allclose(share, want)


def test_mean_std_is_the_sample_std():
    m, s = stats.mean_std([1.0, 2.0, 3.0, 4.0])
    assert m == 2.5 and s == pytest.approx(np.std([1, 2, 3, 4], ddof=1))
    assert stats.mean_std([7.0]) == (7.0, 0.0)


@pytest.fixture(scope="module")
def synthetic_study(tmp_path_factory):
    root = tmp_path_factory.mktemp("report")
    # no per-run plots: the CLI test checks them, and the report draws its own (≈ 2.5 s a run)
    spec = Study(
        ("me2hk_s", "mehk_s"),
        ("flat",),
        (0, 1, 2),
        ("budget=64", "evo.queue_size=16", "evo.plots=false", TEST_GRID),
    )
    cfgs = {r.name: spec.run_config(r, root) for r in spec.runs}
    run_study(spec, root, evaluators={n: SyntheticEvaluator(c) for n, c in cfgs.items()})
    return spec, root


def test_the_report_of_a_tiny_study_has_every_figure_and_the_table(synthetic_study, tmp_path):
    spec, root = synthetic_study
    page = build.build_report(root, tmp_path / "r", replays=False)
    md = (tmp_path / "r" / "report.md").read_text()
    html = page.read_text()
    pngs = sorted((tmp_path / "r" / "figures").glob("*.png"))
    names = {p.stem for p in pngs}
    assert {"curve_coverage", "curve_qd_score", "curve_max_fitness", "coverage_vs_fitness"} <= names
    assert {"top1_wheels_limbs", "pairplot_flat_me2hk_s", "pairplot_flat_mehk_s"} <= names
    for p in pngs:
        assert matplotlib.image.imread(p).ndim == 3  # a valid image
        assert p.with_suffix(".svg").is_file()
    assert html.startswith("<!DOCTYPE html>") and html.count("data:image/png;base64,") == len(pngs)
    # the table: one row per arena and variant, n = 3 each, the pair compared per metric
    assert md.count("| flat | ME²HK^S | 3 |") == 1 and md.count("| flat | MEHK^S | 3 |") == 1
    assert md.count("ME²HK^S vs MEHK^S") == 3
    assert "not testable at this n" in md  # n = 3 cannot reach p < 0.001
    report = json.loads((tmp_path / "r" / "report.json").read_text())
    assert report["missing"] == [] and len(report["rows"]) == 2


def test_a_missing_run_is_reported_by_name(synthetic_study, tmp_path):
    _, root = synthetic_study
    copy = tmp_path / "study"
    shutil.copytree(root, copy)
    shutil.rmtree(copy / "runs" / "mehk_s-flat-s1")
    build.build_report(copy, tmp_path / "r", replays=False)
    md = (tmp_path / "r" / "report.md").read_text()
    assert "`mehk_s-flat-s1`: unreadable run directory" in md
    assert "| flat | MEHK^S | 2 |" in md


def test_a_replay_of_the_best_logged_design_reproduces_its_score(tmp_path):
    overrides = ("budget=8", "evo.queue_size=4", "evo.checkpoint_every=4", "sim.duration=0.5")
    overrides += ("grid.max_components=2", "sim.backend=mujoco", "evo.plots=false")
    overrides += ("evo.export_elites=1", f"cache_dir={CACHE}", TEST_GRID)
    spec = Study(("me2hk_s",), ("cracks",), (1,), overrides)
    run_study(spec, tmp_path)
    (run,) = data.load(tmp_path).runs
    r = build.replay_best(run)
    assert r.replayed == r.logged == run.summary["max_fitness"]
    assert r.trajectory.shape[1] == 2 and len(r.trajectory) >= 5  # every 0.1 s of 0.5 s
    # the whole report with replays: the paths always, the pictures where OpenGL works here,
    # else named as skipped with the reason
    build.build_report(tmp_path, tmp_path / "r")
    report = json.loads((tmp_path / "r" / "report.json").read_text())
    assert (tmp_path / "r" / "figures" / "paths_cracks.png").is_file()
    picture = tmp_path / "r" / "figures" / "robot_cracks_me2hk_s.png"
    skipped = [what for what, _ in report["skipped"]]
    assert picture.is_file() != any("picture" in w for w in skipped)
    assert report["replays"][0]["logged"] == report["replays"][0]["replayed"]
    # an exact replay needs no caveat; one that differs (an MJX run replayed on another
    # device) says that the paths show the replay
    page = (tmp_path / "r" / "report.md").read_text()
    assert "replays differ" not in page
    off = dataclasses.replace(r, replayed=r.logged + 0.01)
    assert "1 of 2 replays differ" in "\n".join(build.replay_lines([r, off]))
    assert build.replay_lines([]) == []


@pytest.mark.skipif(
    ctypes.util.find_library("OSMesa") is None,
    reason="no software OpenGL here (apt-get install libosmesa6; docs/report.md)",
)
def test_a_robot_picture_with_software_opengl_is_not_blank(tmp_path):
    code = (
        "import jax, numpy as np\n"
        "from sqevo import config, encoders\n"
        "from sqevo.report import render\n"
        "from tests.helpers import index, random_genomes\n"
        "assert render.gl_problem() is None, render.gl_problem()\n"
        "cfg = config.Config()\n"
        # drawn and decoded by programs other tests compile (128 designs), not eagerly
        "morphs = encoders.batch_decoder(cfg)(random_genomes(jax.random.key(3), 128))\n"
        "img = render.picture(index(morphs, 0), 'flat', cfg, size=(96, 128))\n"
        f"np.save({str(tmp_path / 'img.npy')!r}, img)\n"
    )
    env = {**os.environ, "MUJOCO_GL": "osmesa", "PYOPENGL_PLATFORM": "osmesa"}
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    img = np.load(tmp_path / "img.npy")
    assert img.shape == (96, 128, 3) and img.dtype == np.uint8
    assert img.std() > 5  # not one flat colour
    # the chassis colour is in the picture
    orange = (img[..., 0] > 150) & (img[..., 1] > 80) & (img[..., 2] < 110)
    assert orange.sum() > 20


def test_a_run_is_replayed_on_the_engine_it_ran_on_not_this_machines_default(monkeypatch):
    """sim.backend=auto resolves where the run ran: a study from a GPU (MJX) must not be
    replayed on the C engine of the CPU machine that builds its report."""
    from sqevo import config as config_mod

    def run_with(backend: str, summary: dict) -> data.RunData:
        cfg = config_mod.load([f"sim.backend={backend}"])
        return data.RunData(None, Path("."), cfg, summary, [])  # type: ignore[arg-type]

    assert build.engine_of(run_with("auto", {"backend": "mjx", "device": "cpu (2 cores)"})) == "mjx"
    assert build.engine_of(run_with("auto", {"device": "NVIDIA H200 x1"})) == "mjx"
    assert build.engine_of(run_with("auto", {"device": "cpu (2 cores)"})) == "mujoco"
    assert build.engine_of(run_with("mujoco", {"backend": "mjx"})) == "mujoco"
    # a GPU run replayed on a CPU: its batch padding (8192 robots a job) is dropped
    monkeypatch.setattr(jax, "default_backend", lambda: "cpu")
    assert build.ran_elsewhere(run_with("auto", {"device": "NVIDIA H200 x1"}))
    assert not build.ran_elsewhere(run_with("auto", {"device": "cpu (2 cores)"}))


def test_a_report_skips_replays_whose_engine_is_not_installed_here(
    synthetic_study, tmp_path, monkeypatch
):
    """A study from a GPU on MuJoCo Warp, reported on a machine without warp-lang: the report
    builds, naming the replays it skipped and why, instead of failing half-way."""
    from mujoco.mjx import warp as mjx_warp

    from sqevo import config as config_mod

    _, root = synthetic_study
    copy = tmp_path / "study"
    shutil.copytree(root, copy)
    for saved in (copy / "runs").glob("*/config.yaml"):
        cfg = config_mod.loads(saved.read_text())
        warp = {"sim.backend": "mjx", "sim.mjx_impl": "warp"}
        saved.write_text(config_mod.dump(config_mod.replace(cfg, warp)))
    monkeypatch.setattr(mjx_warp, "WARP_INSTALLED", False)
    build.build_report(copy, tmp_path / "r")
    report = json.loads((tmp_path / "r" / "report.json").read_text())
    reasons = dict(report["skipped"])
    for v in ("ME²HK^S", "MEHK^S"):
        assert "needs NVIDIA's warp-lang" in reasons[f"replay of the best {v} design in flat"]
    assert report["replays"] == []
    assert not (tmp_path / "r" / "figures" / "paths_flat.png").exists()
