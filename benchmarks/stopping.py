"""How the main job starts talking and how fast Ctrl-C stops it, as a user sees it.

    python -m benchmarks.stopping [--marker "s simulated"] [--after 5] [--out DIR] [key=value ...]

Starts ``python -m sqevo.train`` with the given overrides (default: the README's
``env=cracks``) in a fresh run directory, timestamps every stderr line, and once a line holding
``--marker`` has appeared (the first progress line of a job in flight: "s simulated" on the C
engine, "on the device" for MJX) waits ``--after`` seconds and sends SIGINT. It reports when
the first line, the first job line and the marker came, how long the process took to exit
after the signal and with which status, the summary's status and the checkpoints left; then it
resumes the run the same way once, to show that the resumed run reaches a job again.
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from benchmarks.common import write_json


def _session(cmd: list[str], marker: str, after: float, timeout: float) -> dict:
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    lines: list[tuple[float, str]] = []
    seen = threading.Event()

    def read() -> None:
        for line in proc.stderr:
            lines.append((time.monotonic() - t0, line.rstrip()))
            if marker in line:
                seen.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    got_marker = seen.wait(timeout)
    if got_marker:
        time.sleep(after)
    sent = time.monotonic()
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=300)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    stop_s = time.monotonic() - sent
    reader.join(timeout=5)

    def first(text: str) -> float | None:
        return next((t for t, line in lines if text in line), None)

    return {
        "command": cmd,
        "marker_seen": got_marker,
        "first_line_s": lines[0][0] if lines else None,
        "first_job_line_s": first("job 1:"),
        "marker_s": first(marker),
        "sigint_at_s": sent - t0,
        "exit_after_sigint_s": stop_s,
        "returncode": proc.returncode,
        "resume_line": next((line for _, line in lines if "Resume with" in line), None),
        "log": [f"{t:7.1f} s  {line[:240]}" for t, line in lines],
    }


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--marker", default="s simulated")
    parser.add_argument("--after", type=float, default=5.0, help="seconds after the marker")
    parser.add_argument("--timeout", type=float, default=540.0, help="wait at most this long")
    parser.add_argument("--out", type=Path, default=None)
    args, overrides = parser.parse_known_args(argv)
    overrides = overrides or ["env=cracks"]
    runs = Path(tempfile.mkdtemp(prefix="sqevo-stopping-"))
    base = [sys.executable, "-m", "sqevo.train", *overrides, f"out={runs}"]
    sessions = [_session(base, args.marker, args.after, args.timeout)]
    (run_dir,) = runs.iterdir()
    first = json.loads((run_dir / "summary.json").read_text())
    sessions[0]["summary_status"] = first["status"]
    sessions[0]["checkpoints"] = sorted(p.name for p in (run_dir / "checkpoints").iterdir())
    resume = [sys.executable, "-m", "sqevo.train", f"resume={run_dir}"]
    sessions.append(_session(resume, args.marker, args.after, args.timeout))
    second = json.loads((run_dir / "summary.json").read_text())
    sessions[1]["summary_status"] = second["status"]
    sessions[1]["checkpoints"] = sorted(p.name for p in (run_dir / "checkpoints").iterdir())

    def sec(v: float | None) -> str:
        return "never" if v is None else f"{v:.1f} s"

    for name, s in zip(("fresh", "resumed"), sessions, strict=True):
        print(
            f"{name}: first line {sec(s['first_line_s'])}, job 1 line "
            f"{sec(s['first_job_line_s'])}, marker {sec(s['marker_s'])}; SIGINT at "
            f"{s['sigint_at_s']:.1f} s -> exit "
            f"{s['returncode']} after {s['exit_after_sigint_s']:.2f} s; summary "
            f"{s['summary_status']}, checkpoints {s['checkpoints']}",
            flush=True,
        )
    path = write_json("stopping", {"overrides": overrides, "sessions": sessions}, args.out)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
