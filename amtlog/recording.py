"""The canonical recording: what ingest hands to every later stage.

``frame`` is the aligned table (one row per grid step of ``dt_s``; columns named in
:mod:`amtlog.units`, in canonical units).  ``streams`` keeps each channel's native samples,
so the instants at which a tone-wheel speed actually updated stay recoverable: the aligned
grid holds those values, it does not move them in time.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import polars as pl
from numpy.typing import NDArray


@dataclass(frozen=True)
class Stream:
    """One channel's native samples: times (s from the recording's start) and values."""

    t: NDArray[np.float64]
    v: NDArray[np.float64]

    def updates(self) -> Stream:
        """The samples at which the value changed (the first sample always counts)."""
        if self.v.size == 0:
            return self
        keep = np.empty(self.v.size, dtype=bool)
        keep[0] = True
        keep[1:] = self.v[1:] != self.v[:-1]
        return Stream(self.t[keep], self.v[keep])

    @property
    def period_s(self) -> float:
        """Median sampling period (s); nan for fewer than two samples."""
        if self.t.size < 2:
            return float("nan")
        return float(np.median(np.diff(self.t)))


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
