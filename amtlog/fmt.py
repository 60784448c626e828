"""How numbers read in tables and reports: one interval style, rounding that keeps an
interval's ends apart, counted nouns (docs/glossary.md shows the results)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

NONE = "–"  # a value that is not there (no lock-up, no limit)
UNITLESS = "–"  # the unit of a dimensionless quantity (gear, counts), as in "gear (–)"


def num(v: float | None, digits: int) -> str:
    """``v`` with ``digits`` decimals; :data:`NONE` for a missing or non-finite value."""
    if v is None or not math.isfinite(v):
        return NONE
    return f"{v:.{digits}f}"


def interval_digits(lo: float, hi: float, digits: int) -> int:
    """The decimals at which ``[lo, hi]`` shows two different ends: ``digits``, or more when
    the interval is narrower than that rounding (up to 6 extra).

    >>> interval_digits(10.296, 10.302, 1)
    3
    """
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo == hi:
        return digits
    d = digits
    while f"{lo:.{d}f}" == f"{hi:.{d}f}" and d < digits + 6:
        d += 1
    return d


def interval(ci: Sequence[float] | None, digits: int) -> str:
    """``[lo, hi]``, the one interval style of every table and report; its ends rounded
    apart (:func:`interval_digits`); :data:`NONE` when there is none.

    >>> interval((1283.04, 1288.96), 1)
    '[1283.0, 1289.0]'
    >>> interval((10.296, 10.302), 1)
    '[10.296, 10.302]'
    """
    if ci is None or ci[0] is None or ci[1] is None:
        return NONE
    lo, hi = float(ci[0]), float(ci[1])
    d = interval_digits(lo, hi, digits)
    return f"[{lo:.{d}f}, {hi:.{d}f}]"


def plural(n: int, noun: str, many: str | None = None) -> str:
    """``"1 start-up"``, ``"2 start-ups"`` (``many`` for irregular plurals).

    >>> plural(1, "start-up"), plural(0, "start-up"), plural(3, "kiss test", "kiss tests")
    ('1 start-up', '0 start-ups', '3 kiss tests')
    """
    return f"{n} {noun if n == 1 else (many or noun + 's')}"


def model_cell(s: Any) -> str:
    """A start-up's joint load model, its clutch lag, and MISMATCH when it departs from every
    model amtlog fits (its numbers are then not to be trusted): docs/method.md.  ``s`` has
    ``load_model``, ``breakaway_constrained``, ``clutch_lag_s`` and ``model_mismatch``."""
    if s.load_model is None:
        return "–"
    text = str(s.load_model)
    if s.breakaway_constrained is False:
        text += ", static"
    if s.clutch_lag_s is not None:
        text += f", lag {1e3 * s.clutch_lag_s:.0f} ms"
    return text + (" MISMATCH" if s.model_mismatch else "")
