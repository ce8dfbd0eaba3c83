"""Small evolution configs and evaluator wrappers for the loop and checkpoint tests."""

from __future__ import annotations

import jax
import numpy as np

from sqevo import config
from sqevo.evo import SyntheticEvaluator

# The grid of the tests' runs: 2,592 cells instead of the paper's 165,888. Every job's insert
# copies the archive's per-cell arrays (containers.insert is not donated), and its selection
# and insert run over every cell: with a small grid a synthetic-evaluator run is host
# bookkeeping of a few arrays.
TEST_GRID = "evo.archive_bins=[4,3,4,6,3,3]"


def small(variant: str = "me2hk_s", *extra: str) -> config.Config:
    return config.load(
        [
            f"variant={variant}",
            TEST_GRID,
            "budget=240",
            "evo.queue_size=16",
            "evo.population_size=16",
            "evo.checkpoint_every=40",
            "evo.export_elites=5",
            "evo.plots=false",  # the CLI test checks the plots; here they would only cost time
            "cache_dir=",
            *extra,
        ]
    )


class Recording:
    """Wraps an evaluator; records the order of submits and waits, and every job's designs."""

    def __init__(self, inner):
        self.inner = inner
        self.events: list[tuple[str, int]] = []
        self.jobs: list[dict] = []

    def job_keys(self, morphs):
        return self.inner.job_keys(morphs)

    def submit(self, morphs, keys):
        job = len(self.jobs)
        self.jobs.append(
            {
                "components": (np.asarray(morphs.comp_type) > 0).sum(axis=1),
                "keys": np.asarray(jax.random.key_data(keys)),
            }
        )
        self.events.append(("submit", job))
        pending = self.inner.submit(morphs, keys)
        events = self.events

        class Wrapped:
            build_seconds = pending.build_seconds
            dispatch_seconds = pending.dispatch_seconds
            wait_seconds = pending.wait_seconds
            wait = staticmethod(pending.wait)
            progress = staticmethod(pending.progress)
            cancel = staticmethod(pending.cancel)

            def result(self):
                if ("result", job) not in events:
                    events.append(("result", job))
                return pending.result()

        return Wrapped()


class Unstable(SyntheticEvaluator):
    """Flags designs whose chassis fill is above a threshold as unstable (score 0)."""

    def __init__(self, cfg, threshold: float):
        super().__init__(cfg)
        self.threshold = threshold

    def submit(self, morphs, keys):
        pending = super().submit(morphs, keys)
        r = pending._result
        bad = np.asarray(r.score) > self.threshold
        pending._result = r.replace(
            score=np.where(bad, 0.0, np.asarray(r.score)).astype(np.float32), unstable=bad
        )
        return pending
