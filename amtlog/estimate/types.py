"""What the estimators give per start-up and per recording."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import polars as pl

from amtlog.results import StartupRecord, recording_json


@dataclass(frozen=True)
class StartupEstimate(StartupRecord):
    """One start-up's result: the documented record (:class:`amtlog.results.StartupRecord`,
    its fields and their order) and what only the ``--out`` files carry.

    ``history`` is the recursive form of the estimate (observations.parquet), ``trace`` the
    aligned signals around the start-up (traces.parquet); both with ``detail`` only.
    ``alternatives`` are for the recording's own checks and are not written.
    """

    history: pl.DataFrame | None = field(default=None, repr=False, compare=False)
    trace: pl.DataFrame | None = field(default=None, repr=False, compare=False)
    # the start-up's result if its recording shows a clutch lag: the models without a lag
    # ruled out (amtlog.estimate.checks.lags_agree chooses; no history)
    alternatives: tuple[StartupEstimate, ...] = field(default=(), repr=False, compare=False)

    def to_json(self) -> dict[str, Any]:
        """The documented JSON object (:class:`amtlog.results.StartupRecord`)."""
        return StartupRecord.of(self).to_json()


@dataclass(frozen=True)
class RecordingEstimate:
    """Every start-up of one recording, and the recording's own warnings."""

    path: str
    method: str
    startups: tuple[StartupEstimate, ...]
    warnings: tuple[str, ...]

    def to_json(self) -> dict[str, Any]:
        """The documented JSON object (:func:`amtlog.results.recording_json`)."""
        return recording_json(self)
