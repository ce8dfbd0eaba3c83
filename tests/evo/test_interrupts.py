"""Stopping never loses a run: SIGINT at any instant, SIGKILL at any instant, crashes mid-update.

Every interrupted run here is resumed and must end exactly where the uninterrupted run ends
(same archive, same metrics rows). The synthetic evaluator keeps the runs to seconds.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import jax
import numpy as np
import pytest

from sqevo import config
from sqevo.evo import SyntheticEvaluator, checkpoint, outputs
from sqevo.evo.loop import Evolution, max_job
from sqevo.evo.run import read_metrics, train
from tests.evo.common import small as _small


def small(variant: str = "me2hk_s", *extra: str) -> config.Config:
    # half the loop tests' budget (still a dozen updates and three checkpoints by count)
    return _small(variant, "budget=120", *extra)


def archive(run_dir):
    with np.load(run_dir / "archive.npz") as z:
        return {k: z[k] for k in z.files}


def assert_same_run(run_dir, ref_dir):
    a, b = archive(run_dir), archive(ref_dir)
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    rows, ref_rows = read_metrics(run_dir), read_metrics(ref_dir)
    for key in ("update", "evaluated", "coverage", "qd_score", "added"):
        assert [r[key] for r in rows] == [r[key] for r in ref_rows], key
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["status"] == "finished"


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """Uninterrupted runs (MAP-Elites and AME) and the wall time of a warm run."""
    out = {}
    for variant in ("me2hk_s", "mehk_s"):
        cfg = small(variant)
        run_dir = tmp_path_factory.mktemp(f"ref-{variant}")
        train(cfg, run_dir, evaluator=SyntheticEvaluator(cfg))  # compiles what the runs share
        start = time.perf_counter()  # the wall time of a warm run: where interrupts can land
        train(cfg, tmp_path_factory.mktemp(f"warm-{variant}"), evaluator=SyntheticEvaluator(cfg))
        out[variant] = (run_dir, time.perf_counter() - start)
    return out


class _LateSignals:
    """Catches SIGINTs that land after train() has restored the previous handler."""

    def __enter__(self):
        self.count = 0
        self._previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def _handle(self, signum, frame):
        self.count += 1

    def __exit__(self, *exc):
        signal.signal(signal.SIGINT, self._previous)


def train_until_finished(cfg, run_dir, first_attempt) -> bool:
    """Runs ``first_attempt()`` (a train call that may be interrupted), then resumes until the run
    finishes. Returns whether the first attempt was interrupted."""
    try:
        first_attempt()
        return False
    except KeyboardInterrupt:
        summary = json.loads((run_dir / "summary.json").read_text())
        assert summary["status"] == "interrupted"
        assert checkpoint.checkpoints(run_dir)
        train(cfg, run_dir, resume=True, evaluator=SyntheticEvaluator(cfg))
        return True


def test_train_runs_in_the_main_thread_here():
    # the handlers are only installed from the main thread (pytest-xdist runs tests there)
    assert threading.current_thread() is threading.main_thread()


@pytest.mark.parametrize("variant", ["me2hk_s", "mehk_s"])
def test_sigint_at_random_instants_resumes_to_the_uninterrupted_run(variant, reference, tmp_path):
    ref_dir, wall = reference[variant]
    cfg = small(variant)
    rng = np.random.default_rng(19 if variant == "me2hk_s" else 20)
    # instants over a warm run's wall time, until three have interrupted a run (a run can go
    # faster than the reference did, so a late instant may find it finished)
    delays = rng.uniform(0.0, wall, 10)
    interrupted = 0
    for i, delay in enumerate(delays):
        if interrupted == 3:
            break
        run_dir = tmp_path / f"run{i}"
        timer = threading.Timer(
            delay, signal.pthread_kill, (threading.main_thread().ident, signal.SIGINT)
        )
        with _LateSignals():
            timer.start()
            try:
                interrupted += train_until_finished(
                    cfg,
                    run_dir,
                    lambda d=run_dir: train(cfg, d, evaluator=SyntheticEvaluator(cfg)),
                )
            finally:
                timer.cancel()
                timer.join()
        assert_same_run(run_dir, ref_dir)
    assert interrupted >= 3, f"only {interrupted} of {len(delays)} instants interrupted the run"


def _self_interrupt(monkeypatch, owner, name, on_call: int):
    """Makes ``owner.name`` deliver SIGINT to this process at the start of its ``on_call``-th
    call, then carry on (the handler runs at once, inside the call)."""
    original = getattr(owner, name)
    calls = [0]

    def wrapped(*args, **kwargs):
        calls[0] += 1
        if calls[0] == on_call:
            os.kill(os.getpid(), signal.SIGINT)
        return original(*args, **kwargs)

    monkeypatch.setattr(owner, name, wrapped)
    return calls


@pytest.mark.parametrize(
    "where",
    [
        (SyntheticEvaluator, "submit", 3),  # while dispatching a job
        (Evolution, "apply", 4),  # while inserting a job's results
        (checkpoint, "_digest", 2),  # in the middle of a checkpoint write
        (outputs, "export_elites", 1),  # while writing the final outputs
    ],
    ids=["dispatch", "insert", "checkpoint-write", "final-outputs"],
)
def test_sigint_during_each_phase_resumes_to_the_uninterrupted_run(
    where, reference, tmp_path, monkeypatch
):
    cfg = small("me2hk_s")
    calls = _self_interrupt(monkeypatch, *where)
    with _LateSignals() as late:
        interrupted = train_until_finished(
            cfg, tmp_path, lambda: train(cfg, tmp_path, evaluator=SyntheticEvaluator(cfg))
        )
    assert calls[0] >= where[2] and interrupted and late.count == 0
    assert_same_run(tmp_path, reference["me2hk_s"][0])


def test_a_second_sigint_raises_at_once_and_leaves_the_disk_readable(reference, tmp_path):
    cfg = small("me2hk_s")
    after_second = []

    def twice(u, s):
        if u.update == 3:
            os.kill(os.getpid(), signal.SIGINT)  # a stop request
            os.kill(os.getpid(), signal.SIGINT)  # raises KeyboardInterrupt right here
            after_second.append(u.update)  # never reached

    with pytest.raises(KeyboardInterrupt):
        train(cfg, tmp_path, evaluator=SyntheticEvaluator(cfg), on_update=twice)
    assert after_second == []
    # nothing written after the second: the summary is still the one written at the start
    assert json.loads((tmp_path / "summary.json").read_text())["status"] == "running"
    for path in checkpoint.checkpoints(tmp_path):
        checkpoint.load(path, cfg)
    train(cfg, tmp_path, resume=True, evaluator=SyntheticEvaluator(cfg))
    assert_same_run(tmp_path, reference["me2hk_s"][0])


def test_a_crash_between_insert_and_publish_leaves_a_resumable_state(
    reference, tmp_path, monkeypatch
):
    # the update's inserts have run when the queue is refilled: an exception there used to
    # find the saved state's archive donated to the insert ("Array has been deleted")
    cfg = small("me2hk_s")
    original = Evolution._filled
    calls = [0]

    def failing(self, s):
        calls[0] += 1
        if calls[0] == 5:
            raise RuntimeError("injected failure after the insert")
        return original(self, s)

    monkeypatch.setattr(Evolution, "_filled", failing)
    with pytest.raises(RuntimeError, match="injected"):
        train(cfg, tmp_path, evaluator=SyntheticEvaluator(cfg))
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "failed" and "injected" in summary["error"]
    monkeypatch.undo()
    train(cfg, tmp_path, resume=True, evaluator=SyntheticEvaluator(cfg))
    assert_same_run(tmp_path, reference["me2hk_s"][0])


def _saves(monkeypatch) -> list[int]:
    saved: list[int] = []
    original = checkpoint.save

    def recording(run_dir, state, cfg, keep=None):
        saved.append(state.evaluated)
        return original(run_dir, state, cfg, keep)

    monkeypatch.setattr(checkpoint, "save", recording)
    return saved


def test_checkpoints_come_before_the_first_job_after_it_and_at_the_end(tmp_path, monkeypatch):
    cfg = small("me2hk_s", "evo.checkpoint_every=100000", "evo.checkpoint_minutes=1000")
    saved = _saves(monkeypatch)
    train(cfg, tmp_path, evaluator=SyntheticEvaluator(cfg))
    first_job = read_metrics(tmp_path)[0]["evaluated"]
    assert saved == [0, first_job, cfg.budget]


def test_checkpoints_by_time_follow_every_job_when_the_interval_is_short(tmp_path, monkeypatch):
    cfg = small("me2hk_s", "evo.checkpoint_every=100000", "evo.checkpoint_minutes=1e-9")
    saved = _saves(monkeypatch)
    train(cfg, tmp_path, evaluator=SyntheticEvaluator(cfg))
    evaluated = [r["evaluated"] for r in read_metrics(tmp_path)]
    assert saved == [0, *evaluated, cfg.budget]


CHILD = textwrap.dedent(
    """
    import sys
    from pathlib import Path
    import jax
    # the parent test process compiled the same programs: reuse them from its cache
    jax.config.update("jax_compilation_cache_dir", sys.argv[3])
    from sqevo import config
    from sqevo.evo import SyntheticEvaluator
    from sqevo.evo.run import train
    cfg = config.loads(Path(sys.argv[2]).read_text())
    resume = sys.argv[4] == "resume"
    train(cfg, Path(sys.argv[1]), resume=resume, evaluator=SyntheticEvaluator(cfg))
    """
)


def _kill_when(
    run_dir, cfg_path, script, resume: bool, ready, within: float, job_s: float
) -> list[dict]:
    """Starts the child run, SIGKILLs it ``within`` (a fraction in [0, 1)) of a job after
    ``ready(run_dir)`` holds; returns the metrics rows it had written. A job's length is
    measured from the rows the child writes meanwhile, or, before it has written two, is
    ``job_s`` (a fixed delay outlasted the rest of the run on a fast machine, where the child
    then finished before the kill)."""
    proc = subprocess.Popen(
        [
            sys.executable,
            str(script),
            str(run_dir),
            str(cfg_path),
            jax.config.jax_compilation_cache_dir,
            "resume" if resume else "fresh",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 300
        rows = len(read_metrics(run_dir))
        marks: list[tuple[float, int]] = []  # (when, rows) as the file grows
        while True:
            now = len(read_metrics(run_dir))
            if now < rows:  # a resume cuts the file back to its checkpoint: time anew
                marks = []
            elif now > rows:
                marks.append((time.monotonic(), now))
            rows = now
            if ready(run_dir):
                break
            assert proc.poll() is None, f"the child ended first: {proc.stderr.read()[-2000:]}"
            assert time.monotonic() < deadline, "the child made no progress"
            time.sleep(0.005)
        if len(marks) > 1:
            (t0, r0), (t1, r1) = marks[0], marks[-1]
            job_s = (t1 - t0) / (r1 - r0)
        try:
            proc.wait(timeout=within * job_s)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read()[-2000:]
    return read_metrics(run_dir)


def test_sigkill_at_random_instants_then_resume_loses_at_most_an_interval_and_a_job(
    reference, tmp_path
):
    cfg = small("me2hk_s")
    cfg_path, script = tmp_path / "cfg.yaml", tmp_path / "child.py"
    cfg_path.write_text(config.dump(cfg))
    script.write_text(CHILD)
    run_dir = tmp_path / "run"
    rng = np.random.default_rng(21)
    jobs = len(read_metrics(reference["me2hk_s"][0]))  # metrics rows of the whole run
    job_s = reference["me2hk_s"][1] / jobs  # a job's length in a warm run on this machine
    # first kill: as soon as the run's first checkpoint exists (before or around its first job)
    first_ckpt = run_dir / "checkpoints" / "ckpt-000000000.npz"
    # (a third kill cost another child process, ≈ 15 s, and reached no state the two do not)
    plans = [(False, lambda d: first_ckpt.exists()), (True, None)]
    for resume, ready in plans:
        if ready is None:  # later kills: once the run has applied a random number of jobs
            before = len(read_metrics(run_dir))
            # and before the run's last two jobs, so the kill lands mid-run
            target = min(before + int(rng.integers(2, 8)), jobs - 2)
            assert target > before, f"the first kill came late: {before} of {jobs} jobs done"
            ready = lambda d, t=target: len(read_metrics(d)) >= t  # noqa: E731
        # then a random instant within about a job: mid-simulation, mid-insert or mid-write
        within = rng.uniform(0.0, 1.0)
        rows = _kill_when(run_dir, cfg_path, script, resume, ready, within, job_s)
        assert json.loads((run_dir / "summary.json").read_text())["status"] == "running"
        state, _ = checkpoint.load_latest(run_dir, cfg)  # always resumable
        reached = rows[-1]["evaluated"] if rows else 0
        assert 0 <= reached - state.evaluated <= cfg.evo.checkpoint_every + max_job(cfg)
    train(cfg, run_dir, resume=True, evaluator=SyntheticEvaluator(cfg))
    assert_same_run(run_dir, reference["me2hk_s"][0])


WATCHED = textwrap.dedent(
    """
    import sys
    import numpy as np
    from sqevo.evo.interrupts import stop_requests
    a = np.random.default_rng(0).standard_normal((4000, 4000))
    with stop_requests(hard_exit=True) as stop:
        print("ready", flush=True)
        np.linalg.svd(a)  # long C code: Python runs no signal handler until it returns
        print("returned", stop.is_set(), flush=True)
    """
)


def test_a_second_ctrl_c_ends_the_job_even_while_the_main_thread_is_in_c_code(tmp_path):
    script = tmp_path / "watched.py"
    script.write_text(WATCHED)
    proc = subprocess.Popen(
        [sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(0.5)  # inside the SVD
        proc.send_signal(signal.SIGINT)
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        sent = time.monotonic()
        out, err = proc.communicate(timeout=120)
        ended_in = time.monotonic() - sent
    finally:
        proc.kill()
    assert "returned" not in out  # it did not wait for the C call to finish
    assert proc.returncode == 130 and ended_in < 5, (proc.returncode, ended_in, err)
    # the first was announced at once, from the watcher, the second ended the process
    assert "SIGINT: stopping" in err and "second interrupt: quitting at once" in err
