"""The main job's command line: validation and an honest report of what is missing."""

from __future__ import annotations

import subprocess
import sys

from sqevo import train


def test_bad_override_fails_fast_with_the_key(caplog):
    assert train.main(["env=moon"]) == 2
    assert "env: got 'moon'; allowed: flat, cracks" in caplog.text


def test_main_job_says_what_is_missing_and_writes_nothing(tmp_path):
    out = tmp_path / "runs"
    proc = subprocess.run(
        [sys.executable, "-m", "sqevo.train", "env=cracks", f"out={out}"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 1
    assert "variant me2hk_s, env cracks" in proc.stderr
    assert "not implemented" in proc.stderr and "evolution loop" in proc.stderr
    assert not out.exists()
