"""Shared helpers for the benchmark scripts: timing, device description, JSON output."""

from __future__ import annotations

import datetime
import json
import os
import platform
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax

RESULTS_DIR = Path(__file__).resolve().parent / "results"


def device_description() -> str:
    """The first JAX device as words, e.g. 'cpu (2 cores)' or 'NVIDIA H100 80GB HBM3'."""
    dev = jax.devices()[0]
    if dev.platform == "cpu":
        return f"cpu ({os.cpu_count()} cores, {platform.processor() or platform.machine()})"
    return getattr(dev, "device_kind", dev.platform)


def time_call(fn: Callable[[], Any], repeats: int = 3) -> tuple[float, list[float]]:
    """Median wall time of ``fn()`` (blocked on its result) over ``repeats`` calls, and all."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - start)
    return sorted(times)[len(times) // 2], times


def write_json(name: str, payload: dict[str, Any], out_dir: Path | None = None) -> Path:
    """Writes ``payload`` plus date, device, versions and ``XLA_FLAGS`` (they change what a
    figure means, e.g. CUDA command buffers) to ``<out_dir>/<name>-<date>.json``, never over an
    earlier file (two runs in one second get ``-2``, ``-3``, ...)."""
    out_dir = Path(out_dir) if out_dir else RESULTS_DIR
    out_dir.mkdir(parents=True, exist_ok=True)
    stamp = datetime.datetime.now(datetime.UTC)
    payload = {
        "date": stamp.strftime("%Y-%m-%d %H:%M UTC"),
        "device": device_description(),
        "jax": jax.__version__,
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        **payload,
    }
    base = f"{name}-{stamp.strftime('%Y%m%d-%H%M%S')}-{jax.devices()[0].platform}"
    text, copy = json.dumps(payload, indent=2), 1
    while True:
        path = out_dir / (f"{base}.json" if copy == 1 else f"{base}-{copy}.json")
        try:
            with path.open("x") as f:  # exclusive create: an existing result is never replaced
                f.write(text)
            return path
        except FileExistsError:
            copy += 1
