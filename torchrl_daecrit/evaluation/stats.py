"""Significance tests over per-set success rates (Table II, Sec. VII-C; docs/design.md §9).

The paper's "t-test for equal means" is reproduced (5 of its 6 p-values) by the
Student two-sample test with pooled variance, two-sided, over the 15 per-set
success rates of each method (``scipy.stats.ttest_ind(a, b)``); its rotation
row matches Welch's unequal-variance test instead. Both are reported, with
Levene's test of equal variances.
"""
from __future__ import annotations

import math
import warnings
from typing import Sequence

import numpy as np
from scipy import stats as st

from ..errors import ConfigError

__all__ = ["ttest", "ttest_from_stats"]


def _finite_or_none(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _as_sample(name: str, values: Sequence[float]) -> np.ndarray:
    arr = np.asarray([v for v in values], dtype=np.float64)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be a flat sequence of per-set rates, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} holds non-finite values: {arr.tolist()}")
    return arr


def ttest(a: Sequence[float], b: Sequence[float]) -> dict:
    """Two-sided two-sample t-tests of equal means over per-set values.

    Args:
        a, b: per-set values of the two methods (e.g. 15 success rates each).

    Returns:
        ``{"student": {"t", "p"}, "welch": {"t", "p"}, "levene_p", "n": [len(a), len(b)]}``;
        a statistic is ``None`` where it is undefined or infinite (fewer than 2
        values in a group; zero variance in both groups gives ``t = None`` and
        ``p = 0`` when the means differ, both ``None`` when they are equal).

    >>> round(ttest([0.1, 0.2, 0.3], [0.4, 0.5, 0.6])["student"]["p"], 6)
    0.021312
    """
    x, y = _as_sample("a", a), _as_sample("b", b)
    out = {"n": [int(x.size), int(y.size)], "student": {"t": None, "p": None}, "welch": {"t": None, "p": None},
           "levene_p": None}
    if x.size < 2 or y.size < 2:
        return out
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for name, equal in (("student", True), ("welch", False)):
            r = st.ttest_ind(x, y, equal_var=equal)
            out[name] = {"t": _finite_or_none(r.statistic), "p": _finite_or_none(r.pvalue)}
        if np.ptp(x) > 0 or np.ptp(y) > 0:
            out["levene_p"] = _finite_or_none(st.levene(x, y).pvalue)
    return out


def ttest_from_stats(mean1: float, sd1: float, n1: int, mean2: float, sd2: float, n2: int) -> dict:
    """The same tests from summary statistics (means, SDs with ddof 1, counts), as for the paper's rows.

    >>> f"{ttest_from_stats(0.789, 0.035, 15, 0.967, 0.025, 15)['student']['p']:.2e}"
    '1.23e-15'
    """
    for name, n in (("n1", n1), ("n2", n2)):
        if not isinstance(n, int) or n < 2:
            raise ConfigError(f"{name}={n!r} must be an integer >= 2")
    out = {"n": [n1, n2]}
    with np.errstate(all="ignore"):
        for name, equal in (("student", True), ("welch", False)):
            r = st.ttest_ind_from_stats(mean1, sd1, n1, mean2, sd2, n2, equal_var=equal)
            out[name] = {"t": _finite_or_none(r.statistic), "p": _finite_or_none(r.pvalue)}
    return out
