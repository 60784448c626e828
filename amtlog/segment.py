"""Segmentation: find every start-up in a recording.

A start-up is a run of samples with a gear engaged (gear != 0) in which the clutch closes from
open, the drive line breaks away from standstill, slips, and locks up (input speed reaches motor
speed) or is aborted.  The half-engagement *event* is the paper's: the first non-zero
output-speed reading.  With tone wheels it comes one to two teeth late; the estimators, not
this module, estimate the true breakaway instant.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from amtlog import units
from amtlog.config import Bed
from amtlog.recording import Recording, column
from amtlog.results import (
    STATUS_ABORTED,
    STATUS_INCOMPLETE,
    STATUS_NO_BREAKAWAY,
    STATUS_NOT_FROM_REST,
    STATUS_OK,
)

# lock-up: input speed within this much of motor speed (the larger of the two), held for
# LOCK_HOLD samples
LOCK_TOL_RPM = 3.0
LOCK_TOL_REL = 0.003
LOCK_HOLD = 5
# a start-up is over this long after lock-up (the conveyor may stay in gear for hours)
POST_LOCKUP_S = 2.0
# and at the latest this long after the output first turned (a start-up that has not locked
# up by then is aborted), or, for one already turning at gear-in, this long after gear-in
MAX_STARTUP_S = 600.0
# a start-up's data begin at most this long before the output first turns: a gear left
# engaged at rest for an hour does not make the start-up an hour long (docs/method.md)
MOTION_LEAD_S = 30.0
# an output reading at or below this is at rest: the tail of a speed filter that smooths the
# readings, or a sensor's noise floor, is not motion (a tone wheel's slowest reading is tens of
# rpm, so an unfiltered recording's events do not move)
REST_RPM = 0.5


@dataclass(frozen=True)
class Startup:
    """One start-up's events (s) and status, as segmentation found them."""

    index: int
    gear: int
    t_start_s: float  # gear engaged
    # gear back to neutral, POST_LOCKUP_S after lock-up, or the end of the recording: the first
    t_end_s: float
    t_half_engagement_s: float | None  # first output-speed signal (the paper's event)
    t_lockup_s: float | None
    status: str
    warnings: tuple[str, ...] = ()
    # the gear run was still engaged at the last row: a later part of the recording may
    # complete it (reading in blocks)
    run_open: bool = False

    @property
    def t_from_s(self) -> float:
        """Where the start-up's data begin: at gear-in, but at most MOTION_LEAD_S before the
        output first turned; for one that never turned, the last MOTION_LEAD_S before its
        end.  Reading in blocks then carries no more than that of a long wait in gear."""
        if self.t_half_engagement_s is not None:
            return max(self.t_start_s, self.t_half_engagement_s - MOTION_LEAD_S)
        if self.status == STATUS_NO_BREAKAWAY:
            return max(self.t_start_s, self.t_end_s - MOTION_LEAD_S)
        return self.t_start_s


def lockup_index(n_in: NDArray[np.float64], n_m: NDArray[np.float64], start: int) -> int | None:
    """First index >= start where input speed stays within tolerance of motor speed."""
    tol = np.maximum(LOCK_TOL_RPM, LOCK_TOL_REL * np.abs(n_m))
    close = (n_m - n_in <= tol) & (n_in > 0)
    close[:start] = False
    if close.size < LOCK_HOLD:
        return None
    held = np.convolve(close.astype(np.int32), np.ones(LOCK_HOLD, dtype=np.int32), "valid")
    hits = np.nonzero(held == LOCK_HOLD)[0]
    return int(hits[0]) if hits.size else None


def find_startups(rec: Recording, bed: Bed, run_began_s: float | None = None) -> list[Startup]:
    """Every start-up of ``rec`` in time order, each with a status (never silently dropped).

    ``run_began_s``: the gear-in instant of a run already engaged at the first row, which
    began before ``rec`` does (a block of a recording: :mod:`amtlog.windows`); the output
    must have been at rest from then to the first row.
    """
    f = rec.frame
    t = f[units.TIME].to_numpy()
    gear = column(f, units.GEAR).astype(np.int64)
    n_out = column(f, units.OUTPUT_SPEED)
    n_in = column(f, units.INPUT_SPEED)
    n_m = column(f, units.MOTOR_SPEED)
    out: list[Startup] = []
    # runs of one engaged gear: a gear change without passing neutral splits runs too
    n = len(t)
    change = np.ones(n + 1, dtype=bool)
    change[1:n] = gear[1:] != gear[:-1]
    bounds = np.nonzero(change)[0].tolist()  # every run of one gear value: [bounds[i], bounds[i+1])
    engaged = (gear[bounds[:-1]] != 0).tolist() if n else []
    for a, b, on in zip(bounds[:-1], bounds[1:], engaged, strict=True):
        if on:
            began = run_began_s if a == 0 else None
            out.append(_one(len(out), a, b, t, gear, n_out, n_in, n_m, n, began))
    return out


def _one(
    k: int,
    a: int,
    b: int,
    t: NDArray[np.float64],
    gear: NDArray[np.int64],
    n_out: NDArray[np.float64],
    n_in: NDArray[np.float64],
    n_m: NDArray[np.float64],
    n: int,
    began: float | None = None,
) -> Startup:
    g = int(gear[a])
    t_start = float(t[a]) if began is None else began
    is_open = bool(b == n)
    warnings: list[str] = []
    if n_out[a] > REST_RPM:
        # nothing to estimate: over MAX_STARTUP_S after gear-in (the run may last hours)
        b = min(b, int(np.searchsorted(t, t_start + MAX_STARTUP_S, side="right")))
        t_end = float(t[b - 1])
        return Startup(
            k,
            g,
            t_start,
            t_end,
            None,
            None,
            STATUS_NOT_FROM_REST,
            (f"output shaft already turning at {t_start:.2f} s when gear {g} was engaged",),
            is_open,
        )
    moving = np.nonzero(n_out[a:b] > REST_RPM)[0]
    if moving.size == 0:
        t_end = float(t[b - 1])
        return Startup(
            k,
            g,
            t_start,
            t_end,
            None,
            None,
            STATUS_NO_BREAKAWAY,
            (f"gear {g} engaged at {t_start:.2f} s but the output shaft never turned",),
            is_open,
        )
    h = a + int(moving[0])
    cut = int(np.searchsorted(t, float(t[h]) + MAX_STARTUP_S, side="right"))
    capped = cut < b
    b = min(b, cut)  # later rows are not this start-up's
    t_end = float(t[b - 1])
    # only this start-up's rows: the cost must not grow with the recording
    rel = lockup_index(n_in[h:b], n_m[h:b], 0)
    lock = None if rel is None else h + rel
    if lock is None:
        status = STATUS_INCOMPLETE if b == n else STATUS_ABORTED
        what = "the recording ends" if b == n else "the start-up ended"
        if capped:
            what = (
                f"{MAX_STARTUP_S:g} s after the output first turned it has still not "
                "locked up; it ended"
            )
        warnings.append(f"start-up at {t_start:.2f} s: {what} before lock-up")
        return Startup(k, g, t_start, t_end, float(t[h]), None, status, tuple(warnings), is_open)
    t_lock = float(t[lock])
    t_end = min(t_end, t_lock + POST_LOCKUP_S)
    return Startup(k, g, t_start, t_end, float(t[h]), t_lock, STATUS_OK, tuple(warnings), is_open)
