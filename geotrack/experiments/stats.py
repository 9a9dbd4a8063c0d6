"""Confidence intervals of the closed-loop evaluation: means and paired differences.

Both use Student's t distribution on the per-run values (two-sided, level
``1 - alpha``): a mean ``m`` of ``n`` values with sample standard deviation
``s`` has the interval ``m ± t_{1 - alpha/2, n-1} s / sqrt(n)``. A paired
difference is the same interval on the ``n`` per-run differences ``a_i - b_i``
of two strategies flown on the same target motion — the pairing removes the
run-to-run variation both strategies share (the map region, the target's
route), which dominates the spread of each strategy's own values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import cast

import numpy as np
from scipy import stats

from geotrack.outputs.atomic import jsonable

#: What the intervals are, as written into metrics.json and summary.md.
CI_METHOD = "Student t on the per-run values (paired differences for differences), two-sided"


@dataclass(frozen=True)
class Interval:
    """A mean and its confidence interval.

    Attributes
    ----------
    mean : float
        Sample mean.
    low, high : float
        Interval bounds (NaN with fewer than two values).
    n : int
        Number of values.
    sd : float
        Sample standard deviation (ddof 1; NaN with fewer than two values).
    level : float
        Confidence level (e.g. 0.95).
    """

    mean: float
    low: float
    high: float
    n: int
    sd: float
    level: float

    def to_dict(self) -> dict:
        """JSON-ready form (NaN as None: :func:`~geotrack.outputs.atomic.jsonable`)."""
        doc = {"mean": self.mean, "ci_low": self.low, "ci_high": self.high, "n": self.n,
               "sd": self.sd, "level": self.level}  # fmt: skip
        return cast("dict", jsonable(doc))

    @property
    def above_zero(self) -> bool:
        """Whether the whole interval lies above zero."""
        return bool(self.low > 0)


def mean_interval(values: np.ndarray, level: float = 0.95) -> Interval:
    """The mean of ``values`` with its Student t confidence interval.

    Parameters
    ----------
    values : array (n,)
        Per-run values.
    level : float
        Confidence level in (0, 1).

    Returns
    -------
    Interval
    """
    v = np.asarray(values, dtype=float)
    n = len(v)
    mean = float(v.mean()) if n else math.nan
    if n < 2:
        return Interval(mean, math.nan, math.nan, n, math.nan, level)
    sd = float(v.std(ddof=1))
    half = float(stats.t.ppf(0.5 + level / 2.0, n - 1)) * sd / math.sqrt(n)
    return Interval(mean, mean - half, mean + half, n, sd, level)


def paired_difference(a: np.ndarray, b: np.ndarray, level: float = 0.95) -> Interval:
    """Mean of the paired differences ``a - b`` with its confidence interval.

    Parameters
    ----------
    a, b : array (n,)
        Per-run values of two strategies, run ``i`` of both on the same target motion.

    level : float
        Confidence level in (0, 1).

    Returns
    -------
    Interval

    Raises
    ------
    ValueError
        When ``a`` and ``b`` differ in length.
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape:
        raise ValueError(f"paired values need equal lengths, got {a.shape} and {b.shape}")
    return mean_interval(a - b, level)
