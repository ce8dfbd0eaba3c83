"""The fidelity gate: physics settings may be changed for speed only if robots behave the same.

A fixed, versioned set of robots from the real encoders (both encodings, every component count,
``PER_COUNT`` designs each) is scored in both arenas under a reference: the MuJoCo C engine with
every contact MuJoCo generates for our models (robot geoms against floor, walls and terrain)
at half the run's timestep, for ``DURATION`` simulated seconds, with two controller-noise
seeds. A candidate setting (another backend, timestep, solver or contact configuration) is
scored on the same robots with the first seed and :func:`compare` decides:

1. **Distribution.** For each measure below, the candidate's values and the reference's come
   from the same distribution: two-sample Kolmogorov-Smirnov statistic below its 5% critical
   value.
2. **Per robot.** The mean absolute difference to the reference is at most ``1.5 x`` the
   reference's own difference between its two noise seeds, plus a slack of one tile / 5 cm.
   Both hold for two measures: the score in tiles, and the chassis' path length (a continuous
   measure; most random robots visit few tiles in a minute but move measurably). The
   homeokinetic controller amplifies tiny differences (it is driven by sensor noise), so the
   same robot with another noise seed is the natural yardstick of "the same behaviour": a
   setting that moves robots more than the noise does changes what they do.
3. **Stability.** No robot that is stable in the reference goes unstable.
4. **Stability at scale** (:func:`stability_at_scale`). The 36 robots cannot see a rate of
   blow-ups of a few in a thousand, and the faster settings lose that many (dt 0.05 with the
   two-pass solve passed checks 1-3 on flat and flags 15% of random designs): so
   ``SCALE_ROBOTS`` random designs (both encodings, drawn as a run's first wave is) are
   simulated for ``SCALE_DURATION`` s per arena, and at most ``MAX_UNSTABLE_SHARE`` of them
   may be flagged unstable. The bound is decided, not derived: on cracks `preset=gpu_jax`
   flags 0.6% of these designs in 20 s on MJX's own engine, dt 0.025 1.6%, the C engine at
   15 / 4 1.4%, the two-pass solve 3-5% within 1 s (docs/performance.md §7); MuJoCo Warp at
   `preset=gpu` none.

``python -m benchmarks.fidelity`` runs the gate for any backend and overrides (also on a GPU);
tests/sim/test_fidelity.py checks the stored reference, that the default C backend passes and
that a physically wrong setting fails.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import jax
import numpy as np

from sqevo import config, encoders, genome, sim
from sqevo.config import Config
from sqevo.registry import ARENAS
from sqevo.sim.bucket import bucket_sizes

__all__ = [
    "Check",
    "DURATION",
    "GateResult",
    "REFERENCE_PATH",
    "VERSION",
    "build_reference",
    "compare",
    "designs",
    "evaluate_set",
    "ks_statistic",
    "load_reference",
    "reference_config",
    "reference_envs",
    "ScaleResult",
    "scale_designs",
    "stability_at_scale",
]

VERSION = 1  # bump when the set, the reference physics or the duration change
DURATION = 60.0  # simulated seconds per robot (at 30 s nearly every random robot scored 1 tile)
PER_COUNT = 2  # designs per (encoding, component count)
POOL = 2048  # random genomes drawn per encoding to find every component count
_CHUNK = 1024  # rows per decode call
REFERENCE_PATH = Path(__file__).resolve().parents[2] / "experiments/fidelity/reference-v1.npz"
SCALE_ROBOTS = 512  # random designs per arena in the check at scale (half per encoding)
SCALE_DURATION = 20.0  # simulated seconds each: the rate grows with the time (0.15% at 2 s)
MAX_UNSTABLE_SHARE = 0.01  # decided: above preset=gpu_jax's 0.6% on cracks, below dt 0.025's 1.6%


def reference_envs(reference: dict) -> tuple[str, ...]:
    """The arenas a reference was built for (its ``seed0_<env>_score`` arrays), in order."""
    suffix = "_score"
    return tuple(
        k[len("seed0_") : -len(suffix)]
        for k in reference
        if k.startswith("seed0_") and k.endswith(suffix)
    )


def _checked(envs: Iterable[str]) -> tuple[str, ...]:
    envs = tuple(envs)
    if unknown := [e for e in envs if e not in ARENAS]:
        raise ValueError(f"env: got {', '.join(unknown)}; allowed: {', '.join(ARENAS.names())}")
    return envs


def designs(cfg: Config) -> tuple[encoders.Morphology, list[tuple[str, int, int]]]:
    """The gate's robots: a Morphology batch and, per row, (encoding, K, index in its pool).

    For each encoding, ``POOL`` random genomes from a key fixed by ``VERSION``; the first
    ``PER_COUNT`` with each component count 0..max_components are taken, in draw order.
    """
    morphs: list[encoders.Morphology] = []
    rows: list[tuple[str, int, int]] = []
    for e, encoding in enumerate(genome.ENCODINGS):
        g = genome.random(jax.random.key(1000 * VERSION + e), POOL, encoding, cfg)
        # in chunks of _CHUNK rows through the shared decode: a batch size others decode too
        m = encoders.decode_in_chunks(g, _CHUNK, cfg)
        k = bucket_sizes(np.asarray(m.comp_type))
        for count in range(cfg.grid.max_components + 1):
            for i in np.flatnonzero(k == count)[:PER_COUNT]:
                rows.append((encoding, count, int(i)))
                morphs.append(jax.tree.map(lambda a, i=i: np.asarray(a[i]), m))
    batch = jax.tree.map(lambda *a: np.stack(a), *morphs)
    return batch, rows


def reference_config(cfg: Config) -> Config:
    """The reference physics for ``cfg``: the C engine, half the timestep, same control period."""
    return config.replace(
        cfg, {"sim.backend": "mujoco", "sim.dt": cfg.sim.dt / 2, "sim.duration": DURATION}
    )


def evaluate_set(
    morphs: encoders.Morphology, cfg: Config, seed: int, envs: tuple[str, ...] | None = None
) -> dict[str, np.ndarray]:
    """Per arena and robot for one noise seed: score, visited tiles, instability, and the path
    length of the chassis (metres along its xy trajectory sampled every
    ``sim.trajectory_every``), a continuous measure of how much it moves. ``envs``: arena
    names (every registered arena when omitted)."""
    out = {}
    n = len(morphs.comp_type)
    keys = jax.random.split(jax.random.key(seed), n)
    for env in _checked(ARENAS.names() if envs is None else envs):
        res = sim.evaluate(morphs, env, keys, cfg, trajectory=True)
        out[f"{env}_score"] = np.asarray(res.score)
        out[f"{env}_visited"] = np.asarray(res.visited)
        out[f"{env}_unstable"] = np.asarray(res.unstable)
        steps = np.diff(np.asarray(res.trajectory, np.float64), axis=1)
        out[f"{env}_path"] = np.linalg.norm(steps, axis=2).sum(axis=1)
    return out


def build_reference(
    cfg: Config, path: Path = REFERENCE_PATH, envs: tuple[str, ...] | None = None
) -> Path:
    """Computes and writes the reference (both noise seeds) for the run config ``cfg`` in
    ``envs`` (every registered arena when omitted)."""
    morphs, rows = designs(cfg)
    ref_cfg = reference_config(cfg)
    payload: dict[str, Any] = {"version": VERSION, "config": config.dump(ref_cfg)}
    payload["encoding"] = np.array([r[0] for r in rows])
    payload["components"] = np.array([r[1] for r in rows])
    payload["pool_index"] = np.array([r[2] for r in rows])
    for seed in (0, 1):
        for k, v in evaluate_set(morphs, ref_cfg, seed, envs).items():
            payload[f"seed{seed}_{k}"] = v
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **payload)
    return path


def load_reference(path: Path = REFERENCE_PATH) -> dict:
    with np.load(path, allow_pickle=False) as f:
        ref = {k: f[k] for k in f.files}
    if int(ref["version"]) != VERSION:
        raise ValueError(f"{path} is version {int(ref['version'])}; the gate is version {VERSION}")
    return ref


def ks_statistic(a: np.ndarray, b: np.ndarray) -> float:
    """Two-sample Kolmogorov-Smirnov statistic: the largest gap between the empirical CDFs."""
    a, b = np.sort(np.asarray(a, float)), np.sort(np.asarray(b, float))
    grid = np.concatenate([a, b])
    cdf_a = np.searchsorted(a, grid, side="right") / len(a)
    cdf_b = np.searchsorted(b, grid, side="right") / len(b)
    return float(np.max(np.abs(cdf_a - cdf_b)))


@dataclasses.dataclass
class Check:
    """One behavioural measure of the gate in one arena."""

    measure: str  # "tiles" or "path_m"
    ks: float
    ks_critical: float
    mean_abs_diff: float
    allowed: float
    seed_to_seed: float

    @property
    def passed(self) -> bool:
        return self.ks <= self.ks_critical and self.mean_abs_diff <= self.allowed


@dataclasses.dataclass
class GateResult:
    env: str
    passed: bool
    checks: list[Check]
    new_unstable: int

    def line(self) -> str:
        parts = [f"{self.env:>6}: {'pass' if self.passed else 'FAIL'}"]
        for c in self.checks:
            parts.append(
                f"{c.measure}: KS {c.ks:.3f} (<= {c.ks_critical:.3f}), mean |d| "
                f"{c.mean_abs_diff:.3f} (<= {c.allowed:.3f}; seed to seed {c.seed_to_seed:.3f})"
            )
        parts.append(f"newly unstable {self.new_unstable}")
        return "  ".join(parts)


# slack added to 1.5 x the seed-to-seed difference: one tile, 5 cm of path
_SLACK = {"tiles": 1.0, "path_m": 0.05}


def _check(measure: str, cand: np.ndarray, ref0: np.ndarray, ref1: np.ndarray) -> Check:
    noise = float(np.mean(np.abs(ref1 - ref0)))
    return Check(
        measure=measure,
        ks=ks_statistic(cand, ref0),
        ks_critical=1.358 * math.sqrt(2.0 / len(ref0)),  # alpha = 0.05, equal sample sizes
        mean_abs_diff=float(np.mean(np.abs(cand - ref0))),
        allowed=1.5 * noise + _SLACK[measure],
        seed_to_seed=noise,
    )


def compare(
    candidate: dict, reference: dict, tiles: int, envs: tuple[str, ...] | None = None
) -> list[GateResult]:
    """The gate for each arena (those of the reference when ``envs`` is omitted):
    ``candidate`` from :func:`evaluate_set` with seed 0."""
    results = []
    for env in reference_envs(reference) if envs is None else envs:
        checks = [
            _check(
                "tiles",
                candidate[f"{env}_score"] * tiles**2,
                reference[f"seed0_{env}_score"] * tiles**2,
                reference[f"seed1_{env}_score"] * tiles**2,
            ),
            _check(
                "path_m",
                candidate[f"{env}_path"],
                reference[f"seed0_{env}_path"],
                reference[f"seed1_{env}_path"],
            ),
        ]
        stable = ~reference[f"seed0_{env}_unstable"]
        new_unstable = int(np.sum(candidate[f"{env}_unstable"] & stable))
        passed = all(c.passed for c in checks) and new_unstable == 0
        results.append(GateResult(env, passed, checks, new_unstable))
    return results


@dataclasses.dataclass(frozen=True)
class ScaleResult:
    """The check at scale in one arena: how many of ``robots`` random designs went unstable
    within ``duration`` simulated seconds, against the bound ``max_share``."""

    env: str
    robots: int
    duration: float
    unstable: int
    max_share: float

    def __post_init__(self) -> None:
        if self.robots < 1 or not 0 <= self.unstable <= self.robots:
            raise ValueError(f"robots {self.robots}, unstable {self.unstable}: need 0 <= u <= r")

    @property
    def share(self) -> float:
        return self.unstable / self.robots

    @property
    def passed(self) -> bool:
        return self.share <= self.max_share

    def line(self) -> str:
        return (
            f"{self.env:>6}: {'pass' if self.passed else 'FAIL'} at scale: {self.unstable} of "
            f"{self.robots} random designs unstable within {self.duration:g} s "
            f"({100 * self.share:.2f}%, at most {100 * self.max_share:g}%)"
        )


def scale_designs(cfg: Config, robots: int = SCALE_ROBOTS) -> encoders.Morphology:
    """``robots`` random designs, half of each encoding (the first encoding takes an odd one),
    from keys fixed by ``VERSION``: the kind of designs a run's first wave simulates."""
    if robots < 1:
        raise ValueError(f"robots: got {robots}; allowed: >= 1")
    parts = []
    for e, encoding in enumerate(genome.ENCODINGS):
        n = robots // len(genome.ENCODINGS) + (e < robots % len(genome.ENCODINGS))
        if n:
            g = genome.random(jax.random.key(2000 * VERSION + e), n, encoding, cfg)
            parts.append(encoders.decode_in_chunks(g, _CHUNK, cfg))
    return jax.tree.map(lambda *a: np.concatenate(a), *parts)


def stability_at_scale(
    cfg: Config,
    envs: Iterable[str] | None = None,
    robots: int = SCALE_ROBOTS,
    duration: float = SCALE_DURATION,
    max_share: float = MAX_UNSTABLE_SHARE,
    seed: int = 0,
) -> list[ScaleResult]:
    """Check 4 of the gate for the candidate setting ``cfg`` (its backend and physics):
    :func:`scale_designs` simulated for ``duration`` s in each arena (every registered arena
    when ``envs`` is omitted), each with its own noise key from ``seed``."""
    if duration <= 0:
        raise ValueError(f"duration: got {duration}; allowed: > 0")
    if not 0 <= max_share <= 1:
        raise ValueError(f"max_share: got {max_share}; allowed: 0 to 1")
    arenas = _checked(ARENAS.names() if envs is None else envs)  # before any decoding
    morphs = scale_designs(cfg, robots)
    run_cfg = config.replace(cfg, {"sim.duration": duration})
    keys = jax.random.split(jax.random.key(seed), robots)
    out = []
    for env in arenas:
        res = sim.evaluate(morphs, env, keys, run_cfg)
        out.append(ScaleResult(env, robots, duration, int(np.sum(res.unstable)), max_share))
    return out
