"""Where the test suite's time goes: a pytest plugin that records, per test file, wall seconds,
CPU seconds (this process and the child processes it waited for) and JAX's own compile and trace
seconds, and per compiled program the same JAX events.

    python -m pytest -q -p benchmarks.suite_timing            # writes suite-timing-<worker>.json
    SQEVO_SUITE_TIMING=/tmp/t python -m pytest -q -p benchmarks.suite_timing
    python -m benchmarks.suite_timing /tmp/t                  # the tables, all workers merged

Each pytest-xdist worker (or the one process of a run without xdist) writes its own JSON file
into the directory ``SQEVO_SUITE_TIMING`` names (default: the current directory). The figures of
docs/performance.md §9 were recorded this way. A cold measurement needs a fresh JAX cache
(``SQEVO_JAX_CACHE`` pointed at an empty directory), as CI has.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import resource
import time
from pathlib import Path
from typing import Any

# JAX's monitoring events: (seconds column, count column) each is recorded under
EVENTS = {
    "/jax/core/compile/backend_compile_duration": ("compile_s", "compiles"),
    "/jax/core/compile/jaxpr_trace_duration": ("trace_s", "traces"),
}

Table = dict[str, dict[str, float]]  # name (a test file, a program) -> column -> value


def _table() -> Table:
    return collections.defaultdict(lambda: collections.defaultdict(float))


def _children_cpu_seconds() -> float:
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return kids.ru_utime + kids.ru_stime


def _cpu_seconds() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    return own.ru_utime + own.ru_stime + _children_cpu_seconds()


class _Recorder:
    def __init__(self) -> None:
        self.current = "<collection>"
        self.files = _table()
        self.programs = _table()
        self.started = time.perf_counter()

    def jax_event(self, event: str, duration_secs: float, **kwargs: str | int) -> None:
        if event not in EVENTS:
            return
        seconds, count = EVENTS[event]
        self.files[self.current][seconds] += duration_secs
        name = str(kwargs.get("fun_name"))
        # the trace event names a function, the compile event its program: f and jit(f)
        name = name[4:-1] if name.startswith("jit(") and name.endswith(")") else name
        self.programs[name][seconds] += duration_secs
        self.programs[name][count] += 1


_RECORDER: _Recorder | None = None


def _xdist_controller(config: Any) -> bool:
    """Whether this process hands the tests to pytest-xdist workers (and sees their reports)."""
    option = getattr(config, "option", None)
    workers = getattr(option, "numprocesses", None)
    return "PYTEST_XDIST_WORKER" not in os.environ and bool(workers)


def pytest_configure(config: Any) -> None:
    global _RECORDER
    if _xdist_controller(config):
        return  # the workers record; the controller would count their tests again
    _RECORDER = _Recorder()
    import jax  # here, not at import: the plugin must load before the tests configure JAX

    jax.monitoring.register_event_duration_secs_listener(_RECORDER.jax_event)


def pytest_runtest_logstart(nodeid: str, location: Any) -> None:
    # logstart .. logfinish spans a test's setup, call and teardown: its fixtures count too
    if _RECORDER is None:
        return
    _RECORDER.current = nodeid.split("::")[0]
    entry = _RECORDER.files[_RECORDER.current]
    entry["tests"] += 1
    entry["_t0"], entry["_c0"] = time.perf_counter(), _cpu_seconds()
    entry["_k0"] = _children_cpu_seconds()


def pytest_runtest_logfinish(nodeid: str, location: Any) -> None:
    if _RECORDER is None:
        return
    entry = _RECORDER.files[nodeid.split("::")[0]]
    entry["wall_s"] += time.perf_counter() - entry.pop("_t0")
    entry["cpu_s"] += _cpu_seconds() - entry.pop("_c0")
    entry["children_cpu_s"] += _children_cpu_seconds() - entry.pop("_k0")


def pytest_unconfigure(config: Any) -> None:
    global _RECORDER
    if _RECORDER is None:
        return
    import jax

    jax.monitoring.unregister_event_duration_listener(_RECORDER.jax_event)
    worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
    out = Path(os.environ.get("SQEVO_SUITE_TIMING", "."))
    out.mkdir(parents=True, exist_ok=True)
    record = {
        "worker": worker,
        "wall_s": time.perf_counter() - _RECORDER.started,
        "cpu_s": _cpu_seconds(),
        "files": {k: dict(v) for k, v in _RECORDER.files.items()},
        "programs": {k: dict(v) for k, v in _RECORDER.programs.items()},
    }
    (out / f"suite-timing-{worker}.json").write_text(json.dumps(record, indent=1))
    _RECORDER = None


def summarise(directory: Path, top: int = 20) -> str:
    """The per-file and per-program tables of every worker's record in ``directory``."""
    records = [json.loads(p.read_text()) for p in sorted(directory.glob("suite-timing-*.json"))]
    if not records:
        raise SystemExit(f"no suite-timing-*.json in {directory}")
    files, programs = _table(), _table()
    for rec in records:  # the workers' tables summed
        for merged, key in ((files, "files"), (programs, "programs")):
            for name, entry in rec[key].items():
                for column, value in entry.items():
                    merged[name][column] += value
    lines = [
        " | ".join(
            f"{r['worker']}: {r['wall_s']:.0f} s wall, {r['cpu_s']:.0f} CPU-s" for r in records
        ),
        "",
        "| file | tests | wall s | CPU-s | of which children | compile s | trace s |",
        "|---|---|---|---|---|---|---|",
    ]
    columns = ("tests", "wall_s", "cpu_s", "children_cpu_s", "compile_s", "trace_s")
    for name, e in sorted(files.items(), key=lambda kv: -kv[1].get("cpu_s", 0.0)):
        cells = [
            f"{e.get(c, 0.0):.0f}" if c == "tests" else f"{e.get(c, 0.0):.1f}" for c in columns
        ]
        lines.append(f"| `{name}` | " + " | ".join(cells) + " |")
    lines += ["", "| program | compiles | compile s | traces | trace s |", "|---|---|---|---|---|"]
    ranked = sorted(
        programs.items(), key=lambda kv: -(kv[1].get("compile_s", 0) + kv[1].get("trace_s", 0))
    )
    for name, e in ranked[:top]:
        lines.append(
            f"| `{name}` | {e.get('compiles', 0):.0f} | {e.get('compile_s', 0):.1f} "
            f"| {e.get('traces', 0):.0f} | {e.get('trace_s', 0):.1f} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("directory", nargs="?", default=".", type=Path)
    parser.add_argument("--top", type=int, default=20, help="programs listed")
    args = parser.parse_args()
    print(summarise(args.directory, args.top))


if __name__ == "__main__":
    main()
