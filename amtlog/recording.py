"""The canonical recording: what ingest hands to every later stage.

``frame`` is the aligned table (one row per grid step of ``dt_s``; columns named in
:mod:`amtlog.units`, in canonical units).  ``streams`` keeps each channel's native samples,
so the instants at which a tone-wheel speed actually updated stay recoverable: the aligned
grid holds those values, it does not move them in time.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np
import polars as pl
from numpy.typing import NDArray


def column(frame: pl.DataFrame, name: str, fill: float = 0.0) -> NDArray[np.float64]:
    """A frame column as float64 numpy, nulls as ``fill`` (Series.fill_null would run a whole
    query, about a millisecond, even when there is no null)."""
    s = frame[name]
    if s.null_count():
        s = s.fill_null(fill)
    return np.asarray(s.to_numpy(), dtype=np.float64)


@dataclass(frozen=True)
class Stream:
    """One channel's native samples: times (s from the recording's start) and values."""

    t: NDArray[np.float64]
    v: NDArray[np.float64]
    # the sampling period of the stream this one was cut from (a window's own few samples
    # would give a noisier median, and recomputing it per start-up costs)
    period_hint_s: float | None = field(default=None, compare=False, repr=False)

    def updates(self) -> Stream:
        """The samples at which the value changed (the first sample always counts)."""
        if self.v.size == 0:
            return self
        keep = np.empty(self.v.size, dtype=bool)
        keep[0] = True
        keep[1:] = self.v[1:] != self.v[:-1]
        return Stream(self.t[keep], self.v[keep])

    def span(self, t0: float, t1: float) -> tuple[int, int]:
        """The index range [i0, i1) of the samples with t0 <= t <= t1."""
        return (
            int(np.searchsorted(self.t, t0, side="left")),
            int(np.searchsorted(self.t, t1, side="right")),
        )

    def between(self, t0: float, t1: float, span: tuple[int, int] | None = None) -> Stream:
        """The samples with t0 <= t <= t1 (views, no copy); ``span`` is their index range
        when it is known already (:meth:`span`)."""
        i0, i1 = self.span(t0, t1) if span is None else span
        return Stream(self.t[i0:i1], self.v[i0:i1], self.period_s)

    @cached_property
    def period_s(self) -> float:
        """Median sampling period (s); nan for fewer than two samples.  A window's is the
        period of the stream it was cut from."""
        if self.period_hint_s is not None:
            return self.period_hint_s
        if self.t.size < 2:
            return float("nan")
        return float(np.median(np.diff(self.t)))


@dataclass(frozen=True)
class StreamBlock:
    """A consecutive piece of a recording's native streams, for reading a recording in
    bounded memory (:func:`amtlog.io.ingest.iter_blocks`).

    ``streams`` hold the samples with ``t_from_s <= t < t_to_s`` (``final``: up to the end),
    with the names, units and time origin of :func:`amtlog.io.ingest.load_recording`; the blocks
    of a recording concatenated are its streams, sample for sample.
    """

    streams: dict[str, Stream]
    t_from_s: float
    t_to_s: float
    final: bool
    warnings: tuple[str, ...] = ()  # about input read since the previous block


@dataclass(frozen=True)
class ChannelInfo:
    """Where a channel came from and what it looked like, for ``amtlog info``."""

    name: str
    source: str  # "topic/field" for MCAP, "column" for CSV
    unit: str  # unit in the file (converted to the canonical unit on ingest)
    samples: int
    rate_hz: float
    gaps: int  # intervals longer than 3 periods
    longest_gap_s: float


@dataclass(frozen=True)
class Recording:
    """One recording in canonical form: native streams per channel, the aligned frame, channel
    info, message counts and warnings."""

    path: str
    format: str  # "mcap" | "csv"
    dt_s: float
    frame: pl.DataFrame
    streams: dict[str, Stream]
    channels: tuple[ChannelInfo, ...]
    message_counts: dict[str, int] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()

    @property
    def duration_s(self) -> float:
        t = self.frame["time"]
        return float(t[-1]) if len(t) else 0.0

    def has(self, name: str) -> bool:
        return name in self.streams

    def window(self, t0: float, t1: float) -> Recording:
        """The part of the recording in [t0, t1]: frame rows and native samples (views).

        Per start-up work on a long recording costs then the start-up's length, not the
        recording's.
        """
        t = self.frame["time"].to_numpy()
        i0 = int(np.searchsorted(t, t0, side="left"))
        i1 = int(np.searchsorted(t, t1, side="right"))
        # streams that share one time array (a CSV's) share its search too
        spans: dict[int, tuple[int, int]] = {}
        streams = {}
        for k, s in self.streams.items():
            if id(s.t) not in spans:
                spans[id(s.t)] = s.span(t0, t1)
            streams[k] = s.between(t0, t1, spans[id(s.t)])
        return replace(self, frame=self.frame.slice(i0, max(i1 - i0, 0)), streams=streams)
