"""The wear trend: a linear trend of the wear offset against time and start-up count, and when it
reaches a limit (:func:`fit_wear_trend`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from amtlog.errors import FitError
from amtlog.numerics import FloatArray

# --- several tests, wear trend --------------------------------------------------------------


@dataclass(frozen=True)
class WearTrend:
    """Linear trend of the wear offset (mm) against time (s) and start-up count.

    ``t_limit_s`` / ``startups_limit`` are when the trend reaches ``limit_mm``; None when there
    is no limit or the offset is not rising.
    """

    points: int
    offset_mm_per_s: float
    offset_at_t0_mm: float
    offset_mm_per_startup: float | None
    offset_at_start0_mm: float | None
    limit_mm: float | None
    t_limit_s: float | None
    startups_limit: float | None


def fit_wear_trend(
    t_s: ArrayLike,
    wear_offset_mm: ArrayLike,
    startups: ArrayLike | None = None,
    max_wear_offset_mm: float | None = None,
) -> WearTrend:
    """Straight lines of wear offset against time and start-up count; when they reach a limit.

    Examples
    --------
    >>> w = fit_wear_trend([0.0, 100.0, 200.0], [0.1, 0.2, 0.3], [0, 10, 20], 0.5)
    >>> round(w.t_limit_s, 6), round(w.startups_limit, 6)
    (400.0, 40.0)
    """
    t = np.asarray(t_s, dtype=np.float64).ravel()
    y = np.asarray(wear_offset_mm, dtype=np.float64).ravel()
    if t.size != y.size:
        raise FitError("wear trend: times and wear offsets differ in length")
    if t.size < 2 or np.unique(t).size < 2:
        raise FitError(f"wear trend: needs kiss-point tests at 2 or more times, got {t.size}")

    def line(u: FloatArray) -> tuple[float, float]:
        slope, icpt = np.polyfit(u, y, 1)
        return float(slope), float(icpt)

    def reach(slope: float, icpt: float) -> float | None:
        if max_wear_offset_mm is None or not slope > 0:
            return None
        return (max_wear_offset_mm - icpt) / slope

    st, it = line(t)
    sn: float | None = None
    iu: float | None = None
    n_lim: float | None = None
    if startups is not None:
        n = np.asarray(startups, dtype=np.float64).ravel()
        if n.size != y.size:
            raise FitError("wear trend: start-up counts and wear offsets differ in length")
        if np.unique(n).size >= 2:
            sn, iu = line(n)
            n_lim = reach(sn, iu)
    return WearTrend(
        points=int(t.size),
        offset_mm_per_s=st,
        offset_at_t0_mm=it,
        offset_mm_per_startup=sn,
        offset_at_start0_mm=iu,
        limit_mm=max_wear_offset_mm,
        t_limit_s=reach(st, it),
        startups_limit=n_lim,
    )
