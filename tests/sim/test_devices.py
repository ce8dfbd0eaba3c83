"""Sharding a bucket over devices and processes (sim.devices, dist.*) changes no result.

JAX fixes the device count when it starts, so each case runs tests/sim/devices_worker.py in
fresh processes with ``--xla_force_host_platform_device_count``.

Bitwise, scores, visited tiles and instability flags must be equal. Trajectories are compared
to 1e-4 m: XLA compiles a different program for each per-device batch (8 robots on one device,
2 on each of four), whose float32 physics rounds differently. That drift is MJX's own: on the
single-device path buckets padded to 4 and to 16 robots agree to < 1e-6 m at 0.5 s and then
drift apart, open loop as well as closed (tests/sim/test_sim.py, docs/performance.md §9,
2026-12-16), which is why the workers simulate only 0.5 s; a leak between robots or a wrong
key would move a robot by millimetres by then.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
FIELDS = ("score", "visited", "unstable")


def _env(n_devices: int) -> dict:
    env = dict(os.environ)
    env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={n_devices}"
    env["JAX_PLATFORMS"] = "cpu"
    return env


def _cache() -> str:
    return os.environ.get("SQEVO_JAX_CACHE", str(ROOT / ".jax_cache"))


def _worker(out: Path, *args: str) -> list[str]:
    return [sys.executable, "-m", "tests.sim.devices_worker", str(out), "--cache", _cache(), *args]


def _assert_same(a, b, ka: str, kb: str) -> None:
    for f in FIELDS:
        np.testing.assert_array_equal(a[f"eval_{ka}_{f}"], b[f"eval_{kb}_{f}"], err_msg=f)
    np.testing.assert_allclose(
        a[f"eval_{ka}_trajectory"], b[f"eval_{kb}_trajectory"], atol=1e-4, rtol=0
    )


@pytest.fixture(scope="module")
def one_process(tmp_path_factory):
    out = tmp_path_factory.mktemp("devices") / "single.npz"
    subprocess.run(
        _worker(out, "--devices", "1", "4", "--evolve", "1", "4"),
        cwd=ROOT,
        env=_env(4),
        check=True,
        timeout=900,
    )
    return out


def test_four_devices_give_the_one_device_results(one_process):
    r = np.load(one_process)
    assert int(r["device_count"]) == 4
    assert int(r["eval_1_mesh"]) == 1 and int(r["eval_4_mesh"]) == 4
    # designs of 0 and 2 components share one 2-slot bucket (sim.component_buckets) of 4
    # robots (one queue), padded to 6 rows on one device and to 8 on four (6 does not split
    # evenly): the padding never shows
    assert set(r["eval_1_components"]) == {0, 2}
    _assert_same(r, r, "1", "4")
    assert r["eval_1_score"].min() > 0  # every robot at least visits its start tile


def test_the_archive_after_evolution_is_the_same_on_any_device_count(one_process):
    r = np.load(one_process)
    assert int(r["evo_1_evaluated"]) == int(r["evo_4_evaluated"]) == 8
    assert np.isfinite(r["evo_1_fitness"]).sum() > 0
    np.testing.assert_array_equal(r["evo_1_fitness"], r["evo_4_fitness"])


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def test_two_processes_share_a_batch_through_jax_distributed(tmp_path, one_process):
    """Two processes of two CPU devices each form one 4-device mesh (jax.distributed, gloo
    collectives): both get every robot's result, equal to one process on one device. (That the
    archive does not depend on the device count is the single-process test's; evolving here too
    doubled this test's time.)"""
    address = f"localhost:{_free_port()}"
    outs = [tmp_path / f"rank{i}.npz" for i in range(2)]
    procs = [
        subprocess.Popen(
            _worker(
                outs[i],
                "--coordinator",
                address,
                "--processes",
                "2",
                "--rank",
                str(i),
                "--morphs",  # the single process's robots, not drawn and decoded again
                str(one_process),
            ),
            cwd=ROOT,
            env=_env(2),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for i in range(2)
    ]
    logs = []
    for p in procs:
        try:
            logs.append(p.communicate(timeout=900)[0])
        except subprocess.TimeoutExpired:
            for q in procs:
                q.kill()
            raise
    for p, log in zip(procs, logs, strict=True):
        assert p.returncode == 0, log[-3000:]
    a, b = (np.load(o) for o in outs)
    assert int(a["process_count"]) == 2 and int(a["device_count"]) == 4
    assert int(a["eval_all_mesh"]) == 4
    for k in a.files:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)  # the processes agree exactly
    _assert_same(a, np.load(one_process), "all", "1")
