"""The campaign's statistics: a sample's summary and a bootstrap interval of a mean. Pure numpy.

- :func:`describe`: n, mean, sample standard deviation (ddof 1, None below 2 values), and the
  5th/50th/95th percentiles (numpy's default linear interpolation between order statistics).
- :func:`bootstrap_mean_ci`: percentile bootstrap of the mean: ``n_resamples`` resamples of the
  n values with replacement (indices ``rng.integers(0, n, (n_resamples, n))`` from
  ``np.random.default_rng(seed)``), the mean of each, and the (1 - level)/2 and (1 + level)/2
  percentiles of those means. Seeded, so a report repeats exactly.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

N_RESAMPLES = 10_000
LEVEL = 0.95


def describe(values: Sequence[float]) -> dict[str, Any]:
    """Summary of finite ``values`` (others are left out); None fields when there are none."""
    x = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if x.size == 0:
        return {"n": 0, "mean": None, "std": None, "p5": None, "p50": None, "p95": None}
    p5, p50, p95 = np.percentile(x, [5.0, 50.0, 95.0])
    return {
        "n": int(x.size),
        "mean": float(x.mean()),
        "std": float(x.std(ddof=1)) if x.size > 1 else None,
        "p5": float(p5),
        "p50": float(p50),
        "p95": float(p95),
    }


def bootstrap_mean_ci(values: Sequence[float], *, n_resamples: int = N_RESAMPLES,
                      level: float = LEVEL, seed: int = 0) -> tuple[float, float] | None:
    """Percentile-bootstrap ``level`` interval of the mean of ``values``; None below 2 values."""
    if not 0 < level < 1:
        raise ValueError(f"level: {level!r} must be in (0, 1)")
    if n_resamples < 1:
        raise ValueError(f"n_resamples: {n_resamples!r} must be >= 1")
    x = np.asarray(values, dtype=float)
    if x.size < 2:
        return None
    if not np.all(np.isfinite(x)):
        raise ValueError("values: every value must be finite")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, x.size, size=(n_resamples, x.size))
    means = x[idx].mean(axis=1)
    lo, hi = np.percentile(means, [50.0 * (1.0 - level), 50.0 * (1.0 + level)])
    return float(lo), float(hi)


def paired_differences(a: dict[Any, float | None], b: dict[Any, float | None]) -> list[float]:
    """``a[k] - b[k]`` for every key both hold a finite number for, in key order."""
    out = []
    for k in sorted(set(a) & set(b), key=repr):
        x, y = a[k], b[k]
        if x is None or y is None or not (math.isfinite(x) and math.isfinite(y)):
            continue
        out.append(float(x) - float(y))
    return out
