"""``amtlog info``'s description of a recording in memory that does not grow with its length.

The recording is read block by block (:func:`amtlog.io.ingest.described_blocks`); each
channel's sampling is summed up as the blocks pass (:class:`IntervalStats`) and the start-ups
are found on the same blocks (:func:`amtlog.windows.startup_windows`), so nothing of the
recording is held but a block and the statistics.  The numbers are those of the whole-file
description (:func:`amtlog.align.gap_stats` on every sample, docs/recordings.md):

- sample counts, the longest gap and the count of gaps are exact;
- the median sampling interval (the rate is its inverse) is exact while the intervals take
  at most :data:`EXACT_VALUES` distinct values (a logger on a clock: a few dozen), and
  otherwise comes from a histogram of the intervals in bins of relative width
  :data:`BIN_REL` (the rate then within 0.01 % of the exact one).  The gaps, intervals
  longer than 3 median intervals, are counted exactly from the long intervals themselves,
  which are kept (there are few; at most :data:`MAX_LONG` are, beyond that the count comes
  from the histogram and is exact up to intervals within 0.01 % of the threshold).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from amtlog.align import GAP_PERIODS, GapStats
from amtlog.config import Bed
from amtlog.recording import ChannelInfo, StreamBlock

EXACT_VALUES = 4096  # distinct intervals counted exactly before the histogram takes over
BIN_REL = 1e-4  # relative width of a histogram bin
MAX_LONG = 1_000_000  # long intervals kept exactly (8 MB)
_LOG_STEP = math.log1p(BIN_REL)


@dataclass
class IntervalStats:
    """The sampling of one channel, fed its sample times block by block (:meth:`add`)."""

    event: bool = False  # published only when it changes (the gear): no gaps counted
    samples: int = 0
    last_t: float | None = None
    exact: dict[float, int] | None = field(default_factory=dict)  # interval -> count
    bins: dict[int, int] = field(default_factory=dict)  # log bin -> count (once inexact)
    # intervals above the keep threshold, exactly: the gaps are among them
    long: list[NDArray[np.float64]] = field(default_factory=list)
    n_long: int = 0
    keep_above: float | None = None  # fixed by the first intervals seen

    def add(self, t: NDArray[np.float64]) -> None:
        """The next samples' times (s, ordered, after every earlier one)."""
        if t.size == 0:
            return
        self.samples += int(t.size)
        d = np.diff(t) if self.last_t is None else np.diff(t, prepend=self.last_t)
        self.last_t = float(t[-1])
        if d.size == 0:
            return
        if self.keep_above is None:
            # a third of the gap threshold of these first intervals: the whole file's median
            # interval would have to be a ninth of theirs for a gap to be missed (then the
            # histogram's count is used)
            self.keep_above = GAP_PERIODS * float(np.median(d)) / 3.0
        big = d[d > self.keep_above]
        if big.size and self.n_long + big.size <= MAX_LONG:
            self.long.append(big.copy())
        self.n_long += int(big.size)
        if self.exact is not None:
            vals, counts = np.unique(d, return_counts=True)
            for v, c in zip(vals.tolist(), counts.tolist(), strict=True):
                self.exact[v] = self.exact.get(v, 0) + c
            if len(self.exact) > EXACT_VALUES:
                self._to_bins()
        else:
            self._bin(d)

    def _to_bins(self) -> None:
        assert self.exact is not None
        vals = np.fromiter(self.exact.keys(), dtype=np.float64, count=len(self.exact))
        counts = np.fromiter(self.exact.values(), dtype=np.int64, count=len(self.exact))
        self.exact = None
        self._bin(vals, counts)

    def _bin(self, d: NDArray[np.float64], counts: NDArray[np.int64] | None = None) -> None:
        with np.errstate(divide="ignore"):
            k = np.where(d > 0, np.floor(np.log(np.maximum(d, 1e-300)) / _LOG_STEP), -(2**62))
        keys, inv = np.unique(k.astype(np.int64), return_inverse=True)
        sums = np.bincount(inv, weights=counts, minlength=keys.size)
        for key, c in zip(keys.tolist(), sums.tolist(), strict=True):
            self.bins[key] = self.bins.get(key, 0) + round(c)

    def _median(self) -> float:
        """The median interval, as ``np.median`` gives it (the mean of the two middle ones)."""
        if self.exact is not None:
            items = sorted(self.exact.items())
            vals = np.array([v for v, _ in items])
            cum = np.cumsum([c for _, c in items])
            n = int(cum[-1])
            lo = vals[int(np.searchsorted(cum, (n - 1) // 2, side="right"))]
            hi = vals[int(np.searchsorted(cum, n // 2, side="right"))]
            return float((lo + hi) / 2.0)
        items = sorted(self.bins.items())
        cum = np.cumsum([c for _, c in items])
        key = items[int(np.searchsorted(cum, (int(cum[-1]) - 1) // 2, side="right"))][0]
        if key == -(2**62):
            return 0.0
        return float(math.exp((key + 0.5) * _LOG_STEP))

    def stats(self) -> GapStats:
        """What :func:`amtlog.align.gap_stats` gives on all the samples."""
        n = self.samples
        if n < 2:
            return GapStats(n, 0.0, 0, 0.0)
        period = self._median()
        rate = 1.0 / period if period > 0 else 0.0
        if self.event or period <= 0:
            return GapStats(n, rate, 0, 0.0)
        limit = GAP_PERIODS * period
        if self.keep_above is not None and limit >= self.keep_above and self.n_long <= MAX_LONG:
            big = np.concatenate(self.long) if self.long else np.empty(0)
            gaps = big[big > limit]
            return GapStats(n, rate, int(gaps.size), float(gaps.max()) if gaps.size else 0.0)
        return self._gaps_from_bins(n, rate, limit)

    def _gaps_from_bins(self, n: int, rate: float, limit: float) -> GapStats:
        if self.exact is not None:
            over = [(v, c) for v, c in self.exact.items() if v > limit]
            longest = max((v for v, _ in over), default=0.0)
            return GapStats(n, rate, sum(c for _, c in over), longest)
        first = math.floor(math.log(limit) / _LOG_STEP)
        over_bins = [(k, c) for k, c in self.bins.items() if k >= first]
        longest = max((math.exp((k + 1) * _LOG_STEP) for k, _ in over_bins), default=0.0)
        return GapStats(n, rate, sum(c for _, c in over_bins), longest)


@dataclass(frozen=True)
class StreamedRecording:
    """What ``amtlog info`` says of a recording read in blocks (its fields are those of
    :class:`amtlog.recording.Recording` that the description uses)."""

    path: str
    format: str
    dt_s: float
    rows: int
    duration_s: float
    channels: tuple[ChannelInfo, ...]
    message_counts: dict[str, int]
    warnings: tuple[str, ...]
    # per start-up: index, gear, t_start_s, t_lockup_s, status
    startups: tuple[tuple[int, int, float, float | None, str], ...]


def describe_streamed(path: str | Path, bed: Bed) -> StreamedRecording | None:
    """``path`` described block by block, or None where it has no block reader (it is read
    whole then, by :func:`amtlog.io.ingest.load_recording`)."""
    from amtlog import align
    from amtlog.io.ingest import EVENT_CHANNELS, described_blocks
    from amtlog.windows import startup_windows

    got = described_blocks(path, bed)
    if got is None:
        return None
    stats = {n: IntervalStats(event=n in EVENT_CHANNELS) for n in got.sources}
    ends: list[float] = []
    warnings: list[str] = []

    def watched() -> Iterator[StreamBlock]:
        for b in got.blocks:
            for name, s in b.streams.items():
                if name in stats:
                    stats[name].add(s.t)
            yield b

    startups = tuple(
        (int(w.startup.index), int(w.startup.gear), float(w.startup.t_start_s),
         None if w.startup.t_lockup_s is None else float(w.startup.t_lockup_s),
         str(w.startup.status))
        for w in startup_windows(watched(), bed, str(path), warnings)
    )  # fmt: skip
    ends = [st.last_t for st in stats.values() if st.last_t is not None]
    rows = align._grid_size(max(ends) if ends else 0.0, bed.dt_s)
    infos = []
    for name, (source, unit) in got.sources.items():
        g = stats[name].stats()
        infos.append(ChannelInfo(name, source, unit, g.samples, g.rate_hz, g.gaps, g.longest_gap_s))
    return StreamedRecording(
        path=str(path),
        format=got.format,
        dt_s=bed.dt_s,
        rows=rows,
        duration_s=float(rows - 1) * bed.dt_s if rows else 0.0,
        channels=tuple(infos),
        message_counts=got.message_counts,
        warnings=tuple(warnings),
        startups=startups,
    )
