"""Checkpoints: exact resume after a kill or Ctrl-C, damaged files, atomic writes, config checks."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import jax
import numpy as np
import pytest

from sqevo import config
from sqevo import train as train_cli
from sqevo.evo import SyntheticEvaluator, checkpoint
from sqevo.evo.run import read_metrics, train
from tests.evo.common import small


def archive(run_dir):
    with np.load(run_dir / "archive.npz") as z:
        return {k: z[k] for k in z.files}


def assert_same_archive(a, b):
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted run (ME and AME) to compare resumed runs with."""
    out = {}
    for variant in ("me2hk_s", "mehk_s"):
        cfg = small(variant)
        run_dir = tmp_path_factory.mktemp(f"ref-{variant}")
        summary = train(cfg, run_dir, evaluator=SyntheticEvaluator(cfg))
        out[variant] = (run_dir, summary)
    return out


def interrupt_at(evaluated: int):
    def on_update(u, s):
        if u.evaluated >= evaluated:
            raise KeyboardInterrupt

    return on_update


@pytest.mark.parametrize("variant", ["me2hk_s", "mehk_s"])
def test_ctrl_c_then_resume_equals_the_uninterrupted_run(variant, reference, tmp_path):
    cfg = small(variant)
    with pytest.raises(KeyboardInterrupt):
        train(cfg, tmp_path, evaluator=SyntheticEvaluator(cfg), on_update=interrupt_at(100))
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "interrupted" and 100 <= summary["evaluated"] < cfg.budget
    assert checkpoint.checkpoints(tmp_path)
    resumed = train(cfg, tmp_path, resume=True, evaluator=SyntheticEvaluator(cfg))
    ref_dir, ref = reference[variant]
    assert resumed["evaluated"] == ref["evaluated"] == cfg.budget
    assert_same_archive(archive(tmp_path), archive(ref_dir))
    for key in ("coverage", "qd_score", "max_fitness"):
        assert resumed[key] == ref[key]
    # the metrics log has one row per update, none repeated, as the uninterrupted run's
    rows, ref_rows = read_metrics(tmp_path), read_metrics(ref_dir)
    assert [r["update"] for r in rows] == [r["update"] for r in ref_rows]
    assert [r["coverage"] for r in rows] == [r["coverage"] for r in ref_rows]


KILLED = textwrap.dedent(
    """
    import os, signal, sys
    from pathlib import Path
    import jax
    # the parent test process compiled the same programs: reuse them from its cache
    jax.config.update("jax_compilation_cache_dir", sys.argv[3])
    from sqevo import config
    from sqevo.evo import SyntheticEvaluator
    from sqevo.evo.run import train
    cfg = config.loads(Path(sys.argv[2]).read_text())
    def on_update(u, s):
        if u.evaluated >= 130:
            os.kill(os.getpid(), signal.SIGKILL)  # no cleanup, no final checkpoint
    train(cfg, Path(sys.argv[1]), evaluator=SyntheticEvaluator(cfg), on_update=on_update)
    """
)


def test_resume_after_sigkill_equals_the_uninterrupted_run(reference, tmp_path):
    cfg = small("me2hk_s")
    run_dir = tmp_path / "run"
    (tmp_path / "cfg.yaml").write_text(config.dump(cfg))
    (tmp_path / "killed.py").write_text(KILLED)
    proc = subprocess.run(
        [
            sys.executable,
            str(tmp_path / "killed.py"),
            str(run_dir),
            str(tmp_path / "cfg.yaml"),
            jax.config.jax_compilation_cache_dir,
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == -9, proc.stderr[-2000:]
    assert json.loads((run_dir / "summary.json").read_text())["status"] == "running"
    saved = checkpoint.checkpoints(run_dir)
    assert saved and all(int(p.stem.split("-")[1]) < cfg.budget for p in saved)
    assert not list((run_dir / "checkpoints").glob("*.tmp"))
    train(cfg, run_dir, resume=True, evaluator=SyntheticEvaluator(cfg))
    assert_same_archive(archive(run_dir), archive(reference["me2hk_s"][0]))


def test_damaged_newest_checkpoint_falls_back_to_the_previous_one(reference, tmp_path, caplog):
    cfg = small("me2hk_s")
    with pytest.raises(KeyboardInterrupt):
        train(cfg, tmp_path, evaluator=SyntheticEvaluator(cfg), on_update=interrupt_at(150))
    found = checkpoint.checkpoints(tmp_path)
    assert len(found) == 2
    newest = found[-1]
    data = newest.read_bytes()
    newest.write_bytes(data[: len(data) // 2])  # truncated, as by a full disk
    with pytest.raises(checkpoint.CheckpointError, match="unreadable"):
        checkpoint.load(newest, cfg)
    caplog.set_level("WARNING")
    train(cfg, tmp_path, resume=True, evaluator=SyntheticEvaluator(cfg))
    assert "skipping checkpoint" in caplog.text and newest.name in caplog.text
    assert "resuming from the older checkpoint" in caplog.text
    assert_same_archive(archive(tmp_path), archive(reference["me2hk_s"][0]))


def test_flipped_bytes_are_detected(reference, tmp_path):
    cfg = small("me2hk_s")
    path = checkpoint.checkpoints(reference["me2hk_s"][0])[-1]
    data = bytearray(path.read_bytes())
    with np.load(path) as z:
        assert z.files  # readable before
    # flip bytes inside the stored arrays (past the zip headers of the first members)
    for i in range(len(data) // 3, len(data) // 3 + 16):
        data[i] ^= 0xFF
    bad = tmp_path / path.name
    bad.write_bytes(bytes(data))
    with pytest.raises(checkpoint.CheckpointError):
        checkpoint.load(bad, cfg)


def test_a_write_that_dies_before_the_rename_leaves_no_torn_file(reference, tmp_path, monkeypatch):
    cfg = small("me2hk_s")
    state = checkpoint.load(checkpoint.checkpoints(reference["me2hk_s"][0])[-1], cfg)
    first = checkpoint.save(tmp_path, state, cfg)

    def die(*args):
        raise OSError("killed mid-write")

    monkeypatch.setattr(os, "replace", die)
    state.evaluated += 1  # a later checkpoint name
    with pytest.raises(OSError):
        checkpoint.save(tmp_path, state, cfg)
    monkeypatch.undo()
    assert checkpoint.checkpoints(tmp_path) == [first]
    assert checkpoint.load(first, cfg).evaluated == state.evaluated - 1


def test_checkpoint_round_trip_is_exact(reference):
    cfg = small("mehk_s")
    run_dir = reference["mehk_s"][0]
    state = checkpoint.load(checkpoint.checkpoints(run_dir)[-1], cfg)
    with np.load(run_dir / "archive.npz") as z:
        np.testing.assert_array_equal(np.flatnonzero(np.asarray(state.grid.filled)), z["cells"])
        np.testing.assert_array_equal(np.asarray(state.grid.fitness)[z["cells"]], z["fitness"])
    assert state.evaluated == cfg.budget and bool(np.all(np.asarray(state.container.filled)))


def test_resume_refuses_a_changed_config_and_names_the_keys(reference, caplog):
    run_dir = reference["me2hk_s"][0]
    code = train_cli.main([f"resume={run_dir}", "sim.dt=0.02", "evo.queue_size=8"])
    assert code == 2
    assert "evo.queue_size (16 -> 8)" in caplog.text and "sim.dt (0.01 -> 0.02)" in caplog.text
    assert "only budget, sim.devices and dist.* may differ" in caplog.text


def test_only_where_a_run_runs_and_its_budget_may_change_on_resume():
    allowed = ["budget", "sim.devices", "dist.coordinator", "dist.process_id"]
    assert all(checkpoint.resumable_change(k) for k in allowed)
    assert not any(checkpoint.resumable_change(k) for k in ["sim.dt", "seed", "evo.queue_size"])


def test_resume_with_a_larger_budget_extends_the_run(reference, tmp_path):
    cfg = small("me2hk_s", "budget=120")
    train(cfg, tmp_path, evaluator=SyntheticEvaluator(cfg))
    longer = config.load([f"config={tmp_path / 'config.yaml'}", "budget=200"])
    summary = train(longer, tmp_path, resume=True, evaluator=SyntheticEvaluator(longer))
    assert summary["evaluated"] == 200 and summary["status"] == "finished"
    assert read_metrics(tmp_path)[-1]["evaluated"] == 200


def test_a_checkpoint_of_another_config_is_refused(reference):
    path = checkpoint.checkpoints(reference["me2hk_s"][0])[-1]
    with pytest.raises(checkpoint.CheckpointError, match="evo.queue_size"):
        checkpoint.load(path, small("me2hk_s", "evo.queue_size=8"))


def test_no_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(checkpoint.CheckpointError, match="no checkpoint"):
        checkpoint.load_latest(tmp_path, small())


def test_a_fresh_run_never_overwrites_an_existing_one(reference):
    run_dir = reference["me2hk_s"][0]
    before = (run_dir / "metrics.jsonl").read_text()
    with pytest.raises(FileExistsError, match="already holds a run"):
        train(small("me2hk_s"), run_dir, evaluator=SyntheticEvaluator(small("me2hk_s")))
    assert (run_dir / "metrics.jsonl").read_text() == before
