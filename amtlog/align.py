"""Multi-rate alignment onto one analysis grid, and the gap statistics ``amtlog info`` shows.

Rules (docs/recordings.md, "Alignment"):

- the grid is ``t_k = k * dt_s`` for ``k = 0, 1, ...`` up to the last sample of any channel;
- a channel of kind ``"held"`` in :data:`amtlog.units.CHANNELS` (tone-wheel speeds, gear) takes
  the last sample at or before ``t_k``.  Before its first sample gear takes that first value
  (the gear was engaged before the logger started), the speeds take 0 (no edge seen yet);
- a channel of kind ``"interp"`` is interpolated linearly between the samples around ``t_k``
  and held at its first / last value outside them.

No signal is shifted in time: a held value appears at the first grid time at or after the
sample that carried it, never before.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import polars as pl
from numpy.typing import NDArray

from amtlog import units
from amtlog.recording import Stream

# log_time has ns resolution: a sample and a grid time within 1 ns are the same instant
# (k * dt_s is not exact in binary floating point).
TIME_TOLERANCE_S = 1e-9
GAP_PERIODS = 3.0  # an interval longer than this many median periods is a gap
# A recording spans at most this many grid steps from its first sample (46.6 h at 10 ms):
# the grid and a block spanning a gap are allocated from the times, so one absurd time (a
# CSV time of 1e8 s, a log_time of 2^63 - 1 ns) must never reach them.  Later samples are
# dropped by the readers with a warning (docs/recordings.md, "Damaged input").
MAX_GRID_STEPS = 2**24
# gear is an integer: a sample beyond this is a sensor error code, not a gear
MAX_GEAR = 2**31 - 1


def max_span_s(dt_s: float) -> float:
    """The longest time (s) after its first sample that a recording may reach on grid ``dt_s``."""
    return MAX_GRID_STEPS * dt_s


def grid(t_end_s: float, dt_s: float) -> NDArray[np.float64]:
    """The analysis grid ``k * dt_s`` (s), from 0 up to and including ``t_end_s``."""
    if not dt_s > 0:
        raise ValueError(f"dt_s must be > 0, got {dt_s}")
    return np.arange(_grid_size(t_end_s, dt_s), dtype=np.float64) * dt_s


def _grid_size(t_end_s: float, dt_s: float) -> int:
    if not (np.isfinite(t_end_s) and t_end_s <= max_span_s(dt_s) * (1 + 1e-9)):
        # the readers drop such samples: reaching here is a bug, not a 5 TiB allocation
        raise ValueError(f"grid end {t_end_s!r} s is beyond {max_span_s(dt_s):.6g} s")
    return int(np.floor(max(t_end_s, 0.0) / dt_s + TIME_TOLERANCE_S / dt_s)) + 1


def first_index(t_s: float, dt_s: float) -> int:
    """Index of the first grid point at or after ``t_s`` (within the time tolerance)."""
    return int(np.ceil(t_s / dt_s - TIME_TOLERANCE_S / dt_s))


def hold(stream: Stream, t: NDArray[np.float64], before: float) -> NDArray[np.float64]:
    """Value of the last sample at or before each ``t`` (``before`` where there is none)."""
    if stream.t.size == 0:
        return np.full(t.shape, before, dtype=np.float64)
    idx = np.searchsorted(stream.t, t + TIME_TOLERANCE_S, side="right") - 1
    out = stream.v[np.clip(idx, 0, None)].astype(np.float64, copy=True)
    out[idx < 0] = before
    return out


def interpolate(stream: Stream, t: NDArray[np.float64]) -> NDArray[np.float64]:
    """Linear interpolation at ``t``, held at the first / last sample outside them."""
    if stream.t.size == 0:
        return np.full(t.shape, np.nan, dtype=np.float64)
    return np.asarray(np.interp(t, stream.t, stream.v), dtype=np.float64)


def _grid_offset(ts: NDArray[np.float64], t: NDArray[np.float64]) -> int | None:
    """Where the grid ``t`` begins in the sample times ``ts``, if it is a run of them (a CSV
    recorded on the grid, a block of one with the carry's samples before it); else None."""
    if ts.size < t.size:
        return None
    i0 = int(np.searchsorted(ts, t[0] - TIME_TOLERANCE_S)) if t.size else 0
    i1 = i0 + t.size
    seg = ts[i0:i1]
    ok = seg.size == t.size and bool(np.all(np.abs(seg - t) <= TIME_TOLERANCE_S))
    # a repeated last instant: a held channel takes the later sample (hold() does it)
    if ok and i1 < ts.size and t.size and ts[i1] <= t[-1] + TIME_TOLERANCE_S:
        return None
    return i0 if ok else None


def align(
    streams: Mapping[str, Stream],
    dt_s: float,
    t_from_s: float | None = None,
    t_to_s: float | None = None,
) -> pl.DataFrame:
    """Align native streams onto one grid of step ``dt_s`` (s).

    ``t_from_s`` / ``t_to_s`` restrict the grid to the points ``k * dt_s`` in
    ``[t_from_s, t_to_s)`` (a block of a longer recording: the values are those the whole
    recording's grid has there, provided ``streams`` reach one sample beyond both ends).

    Parameters
    ----------
    streams
        Canonical channel name -> native samples (time in s from the recording's start,
        ordered, values in canonical units).
    dt_s
        Grid step (s).

    Returns
    -------
    polars.DataFrame
        Columns ``time`` then the canonical channels present, in the order of
        :data:`amtlog.units.CHANNELS`; float64 except ``gear`` (Int64).

    Examples
    --------
    A held channel (the gear) keeps its last sample until the next one; the grid ends at the
    last sample:

    >>> import numpy as np
    >>> s = Stream(np.array([0.0, 0.015, 0.03]), np.array([1.0, 2.0, 2.0]))
    >>> frame = align({"gear": s}, 0.01)
    >>> frame["time"].to_list(), frame["gear"].to_list()
    ([0.0, 0.01, 0.02, 0.03], [1, 1, 2, 2])
    """
    ends = [float(s.t[-1]) for s in streams.values() if s.t.size]
    if t_from_s is None and t_to_s is None:
        t = grid(max(ends) if ends else 0.0, dt_s)
    else:
        # the points k * dt_s of the whole grid (the same floats: k is exact in float64)
        lo = 0 if t_from_s is None else max(0, first_index(t_from_s, dt_s))
        if t_to_s is None:
            hi = _grid_size(max(ends) if ends else 0.0, dt_s)
        else:
            hi = first_index(t_to_s, dt_s)
        if hi - lo > MAX_GRID_STEPS + 1:
            raise ValueError(f"block [{t_from_s!r}, {t_to_s!r}) s is beyond {MAX_GRID_STEPS} steps")
        t = np.arange(lo, max(hi, lo), dtype=np.float64) * dt_s
    cols: dict[str, pl.Series] = {units.TIME: pl.Series(units.TIME, t, dtype=pl.Float64)}
    on_grid: dict[int, int | None] = {}  # channels of a CSV share one time array: check once
    for ch in units.CHANNELS:
        if ch.name not in streams:
            continue
        s = streams[ch.name]
        if id(s.t) not in on_grid:
            on_grid[id(s.t)] = _grid_offset(s.t, t)
        i0 = on_grid[id(s.t)]
        if i0 is not None:
            # sampled on the grid already: nothing to do
            v = s.v[i0 : i0 + t.size].astype(np.float64, copy=False)
        elif ch.kind == "held":
            first = float(s.v[0]) if s.v.size else 0.0
            v = hold(s, t, first if ch.name == units.GEAR else 0.0)
        else:
            v = interpolate(s, t)
        if ch.name == units.GEAR:
            cols[ch.name] = pl.Series(ch.name, np.rint(v), dtype=pl.Float64).cast(pl.Int64)
        else:
            cols[ch.name] = pl.Series(ch.name, v, dtype=pl.Float64)
    return pl.DataFrame(list(cols.values()))


@dataclass(frozen=True)
class GapStats:
    """Sampling of one channel: sample count, rate, and the gaps longer than ``GAP_PERIODS``
    periods."""

    samples: int
    rate_hz: float  # 1 / median period; 0 for fewer than two samples
    gaps: int  # intervals longer than GAP_PERIODS median periods
    longest_gap_s: float  # the longest such interval, 0 when there is none


def gap_stats(t: NDArray[np.float64], *, event: bool = False) -> GapStats:
    """Rate and dropouts of a channel sampled at times ``t`` (s, ordered).

    ``event=True`` for a channel published only when it changes (gear): its long intervals
    are expected, so no gaps are counted.
    """
    n = int(t.size)
    if n < 2:
        return GapStats(n, 0.0, 0, 0.0)
    d = np.diff(t)
    period = float(np.median(d))
    rate = 1.0 / period if period > 0 else 0.0
    if event or period <= 0:
        return GapStats(n, rate, 0, 0.0)
    long = d[d > GAP_PERIODS * period]
    return GapStats(n, rate, int(long.size), float(long.max()) if long.size else 0.0)
