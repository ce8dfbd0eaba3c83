"""Checkpoints: damaged files, atomic writes, round trips, config checks, extending a run.

Resuming after Ctrl-C, SIGTERM or SIGKILL at random instants is tests/evo/test_interrupts.py's."""

from __future__ import annotations

import os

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
    assert "only budget, sim.devices, sim.dispatch_thread, dist.* may differ" in caplog.text


def test_only_where_a_run_runs_and_its_budget_may_change_on_resume():
    allowed = ["budget", "sim.devices", "dist.coordinator", "dist.process_id"]
    allowed.append("sim.dispatch_thread")
    assert all(checkpoint.resumable_change(k) for k in allowed)
    refused = ["sim.dt", "seed", "evo.queue_size", "distance", "sim.devices_x", "sim.warp_graph"]
    assert not any(checkpoint.resumable_change(k) for k in refused)


def test_resume_with_a_larger_budget_extends_the_run(reference, tmp_path):
    cfg = small("me2hk_s", "budget=120")
    train(cfg, tmp_path, evaluator=SyntheticEvaluator(cfg))
    longer = config.load([f"config={tmp_path / 'config.yaml'}", "budget=200"])
    summary = train(longer, tmp_path, resume=True, evaluator=SyntheticEvaluator(longer))
    assert summary["evaluated"] == 200 and summary["status"] == "finished"
    assert read_metrics(tmp_path)[-1]["evaluated"] == 200


def test_a_smaller_budget_on_resume_still_reads_the_newest_checkpoint(reference, caplog):
    # the genome store is sized for every design the checkpoint created, not for the new
    # budget, so the newest checkpoint fits and nothing is skipped as damaged
    run_dir = reference["me2hk_s"][0]
    fewer = config.replace(small("me2hk_s"), {"budget": 60})
    state, path = checkpoint.load_latest(run_dir, fewer)
    assert path == checkpoint.checkpoints(run_dir)[-1] and "skipping" not in caplog.text
    assert state.evaluated == 240 and state.grid.capacity == 240 > int(state.grid.count) > 60
    assert_same_archive(
        {k: v for k, v in state.grid.to_arrays().items() if k in ("cells", "fitness")},
        {k: v for k, v in archive(run_dir).items() if k in ("cells", "fitness")},
    )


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
