"""The paper's statistics (docs/paper.md §6): mean | std over replicates, the two-sided
Mann-Whitney U test and Cliff's delta, with the paper's markers."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
from scipy import stats

__all__ = [
    "ALPHA",
    "LARGE",
    "Comparison",
    "cliffs_delta",
    "compare",
    "mean_std",
    "min_p_value",
]

ALPHA = 0.001  # the paper's significance level
LARGE = 0.5  # |Cliff's delta| at or above this is a large effect (the paper's marker)


def cliffs_delta(a: Sequence[float], b: Sequence[float]) -> float:
    """(#{a_i > b_j} - #{a_i < b_j}) / (n_a n_b): +1 when every a beats every b."""
    x, y = np.asarray(a, float)[:, None], np.asarray(b, float)[None, :]
    if x.size == 0 or y.size == 0:
        return math.nan
    return float(((x > y).sum() - (x < y).sum()) / (x.size * y.size))


def mean_std(values: Sequence[float]) -> tuple[float, float]:
    """Mean and sample standard deviation (ddof 1; 0 for a single value)."""
    v = np.asarray(values, float)
    if v.size == 0:
        return math.nan, math.nan
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0


def min_p_value(n_a: int, n_b: int) -> float:
    """The smallest two-sided p-value an exact Mann-Whitney test can give at these sizes
    (every a above every b): 2 / C(n_a + n_b, n_a)."""
    if n_a < 1 or n_b < 1:
        return 1.0
    return min(1.0, 2.0 / math.comb(n_a + n_b, n_a))


@dataclasses.dataclass(frozen=True)
class Comparison:
    """Two groups compared: U (of ``a``), the two-sided p-value, Cliff's delta, sizes."""

    u: float
    p: float
    delta: float
    n_a: int
    n_b: int

    @property
    def significant(self) -> bool:
        return self.p < ALPHA

    @property
    def large(self) -> bool:
        return abs(self.delta) >= LARGE

    @property
    def testable(self) -> bool:
        """Whether a p-value below the paper's level is possible at these sizes."""
        return min_p_value(self.n_a, self.n_b) < ALPHA

    def markers(self) -> str:
        """The paper's markers: ``*`` for p < 0.001, ``L`` for a large effect."""
        return ("*" if self.significant else "") + ("L" if self.large else "")


def compare(a: Sequence[float], b: Sequence[float]) -> Comparison:
    """The two-sided Mann-Whitney U test of ``a`` against ``b`` (scipy's, exact for small
    samples without ties) and Cliff's delta."""
    a, b = list(map(float, a)), list(map(float, b))
    if len(a) == 0 or len(b) == 0:
        return Comparison(math.nan, math.nan, math.nan, len(a), len(b))
    if len(set(a + b)) == 1:  # all equal: no evidence either way (scipy would warn)
        return Comparison(len(a) * len(b) / 2, 1.0, 0.0, len(a), len(b))
    res = stats.mannwhitneyu(a, b, alternative="two-sided")
    return Comparison(float(res.statistic), float(res.pvalue), cliffs_delta(a, b), len(a), len(b))
