"""Several recordings: the clutch as it is now and how it got there (:func:`fit_recordings`),
from their kiss-point tests and clutch_torque channels.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, replace

import numpy as np

from amtlog import units
from amtlog.clutch.blocks import ClutchEvidence, evidence_of
from amtlog.clutch.curve import TORQUE_POINTS, ClutchFit, fit_torque_samples
from amtlog.clutch.kiss import KissTests, kiss_tests_in, require_kiss_channels
from amtlog.clutch.wear import WearTrend, fit_wear_trend
from amtlog.config import Bed, ClutchCurve
from amtlog.errors import FitError
from amtlog.memory import give_back
from amtlog.numerics import FloatArray
from amtlog.recording import Recording


@dataclass(frozen=True)
class WearPoint:
    """One measurement of the kiss point, placed on the recordings' common axes.

    ``t_s`` is recorded time: the time in its recording plus the durations of the recordings
    before it on the command line; ``startups`` is how many start-ups came before it, counted
    the same way.  ``source`` is ``"kiss-test"`` or ``"clutch-torque"`` (a curve fitted to
    the clutch_torque channel with its kiss point free).
    """

    path: str
    source: str
    t_s: float
    startups: int
    kiss_point_mm: float
    kiss_point_ci95_mm: tuple[float, float] | None
    wear_offset_mm: float


@dataclass(frozen=True)
class RecordingClutch:
    """What one recording said about the clutch.

    ``t_offset_s`` / ``startup_offset`` place it after the recordings before it; ``torque_fit``
    is the curve fitted to its clutch_torque points (``torque_position_mm`` /
    ``torque_nm``), with the kiss point fixed at its kiss-point test when it has one.
    """

    path: str
    t_offset_s: float
    duration_s: float
    startup_offset: int
    startups: int
    kiss_tests: KissTests | None
    torque_fit: ClutchFit | None
    torque_position_mm: FloatArray
    torque_nm: FloatArray
    torque_startups: tuple[int, ...]
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class RecordingsFit:
    """Result of :func:`fit_recordings`: the clutch as it is now, and how it got there.

    ``curve`` is the clutch file's content: the new clutch's kiss point, the wear offset of the
    latest wear point and the coefficients of the latest clutch_torque fit (the bed's without
    one).  ``fit`` is that latest clutch_torque fit (None without one); ``wear`` every kiss-point
    measurement in recorded-time order; ``trend`` the linear trend through them (2 or more).
    """

    curve: ClutchCurve
    kiss_point_mm: float
    kiss_point_ci95_mm: tuple[float, float] | None
    wear_offset_mm: float
    fit: ClutchFit | None
    recordings: tuple[RecordingClutch, ...]
    wear: tuple[WearPoint, ...]
    trend: WearTrend | None
    torque_points: str
    warnings: tuple[str, ...] = ()

    @property
    def source(self) -> str:
        """Where the kiss point comes from: ``"kiss-test"`` or ``"clutch-torque"``."""
        return self.wear[-1].source


def _evidence(
    item: Recording | ClutchEvidence, bed: Bed, torque_points: str, use_torque: bool
) -> ClutchEvidence:
    if not isinstance(item, ClutchEvidence):
        return evidence_of(item, bed, torque_points, use_torque)
    if use_torque and item.torque is not None and item.torque_points != torque_points:
        raise ValueError(f"{item.path}: clutch_torque samples taken for {item.torque_points}")
    return item


def fit_recordings(
    recordings: Iterable[Recording | ClutchEvidence],
    bed: Bed,
    *,
    inertia_kgm2: float | None = None,
    torque_points: str = "slipping",
    use_torque: bool = True,
) -> RecordingsFit:
    """Kiss point, wear offset and curve from recordings, in the order given.

    Each recording contributes its kiss-point tests (:func:`find_kiss_tests`, with the input
    inertia ``inertia_kgm2``, default the bed's ``input_inertia_kgm2``) and, with
    ``use_torque`` and a clutch_torque channel, a curve fitted to its
    :func:`clutch_torque_points` (kiss point fixed at the recording's latest kiss-point test
    when it has one, fitted otherwise).  The recordings carry no absolute time, so they are
    taken in the order given and placed end to end: time and start-up count run on across
    them.  A recording with neither is skipped with a warning; none with either is a
    :class:`~amtlog.errors.FitError`.

    ``recordings`` are taken one at a time and not kept: an iterator that reads each file
    as it is asked for holds one recording in memory, however many there are.  A
    :class:`~amtlog.clutch.blocks.ClutchEvidence` (:func:`~amtlog.clutch.blocks.read_evidence`:
    a file read in blocks) is what is used of a recording, and gives the same result.
    """
    if torque_points not in TORQUE_POINTS:
        raise ValueError(f"torque_points must be one of {TORQUE_POINTS}, got {torque_points!r}")
    j_in = inertia_kgm2 if inertia_kgm2 is not None else bed.input_inertia_kgm2
    new = bed.clutch
    warnings: list[str] = []
    reasons: list[str] = []
    out: list[RecordingClutch] = []
    wear: list[WearPoint] = []
    t_off = 0.0
    n_off = 0
    for item in recordings:
        rec = _evidence(item, bed, torque_points, use_torque)
        del item  # not held while the next one is read
        rw: list[str] = []
        starts = rec.startups
        kt: KissTests | None = None
        require_kiss_channels(rec.path, rec.channels)
        try:
            kt = kiss_tests_in(
                rec.path,
                rec.kiss_windows,
                new,
                bed.input_teeth,
                inertia_kgm2=j_in,
                startup_times_s=[s.t_start_s for s in starts],
            )
            rw.extend(kt.warnings)
        except FitError as exc:
            kt_reason = exc.message
        else:
            kt_reason = ""
        fit: ClutchFit | None = None
        x = y = np.empty(0)
        used: tuple[int, ...] = ()
        torque_reason = ""
        if not use_torque:
            pass
        elif rec.torque is None:
            torque_reason = f"{rec.path}: no {units.CLUTCH_TORQUE} channel"
        else:
            kiss = kt.kiss_point_mm if kt is not None else None
            # the start-ups' samples are held by this list alone, which the fit empties once
            # it has the points: a day's 4.5 M slipping samples are not held twice in the fit
            samples = list(rec.torque)
            rec = replace(rec, torque=None)
            give_back()  # what reading the file freed, before the fit's large arrays
            try:
                fit, x, y, used = fit_torque_samples(
                    samples, torque_points, new, kiss, consume=True
                )
                rw.extend(f"{rec.path}: {w}" for w in fit.warnings)
            except FitError as exc:
                torque_reason = f"{rec.path}: clutch_torque fit: {exc.message}"
        if kt is None and fit is None:
            why = "; ".join(r for r in (kt_reason, torque_reason) if r)
            warnings.append(f"{rec.path}: skipped, no kiss-point test and no clutch curve ({why})")
            reasons.append(why)
        else:
            if use_torque and torque_reason:  # a kiss-point test, but no curve from this one
                rw.append(f"{torque_reason}; kiss-point test only")
            warnings.extend(rw)
        if kt is not None:
            for k, before in zip(kt.tests, kt.startups_before, strict=True):
                wear.append(
                    WearPoint(
                        rec.path,
                        "kiss-test",
                        t_off + k.t_kiss_s,
                        n_off + before,
                        k.kiss_point_mm,
                        k.kiss_point_ci95_mm,
                        k.kiss_point_mm - new.kiss_point_mm,
                    )
                )
        elif fit is not None:
            first = next(s for s in starts if s.index == used[0])
            wear.append(
                WearPoint(
                    rec.path,
                    "clutch-torque",
                    t_off + first.t_start_s,
                    n_off + first.index,
                    fit.kiss_point_mm,
                    fit.kiss_point_ci95_mm,
                    fit.kiss_point_mm - new.kiss_point_mm,
                )
            )
        out.append(
            RecordingClutch(
                rec.path,
                t_off,
                rec.duration_s,
                n_off,
                len(starts),
                kt,
                fit,
                x,
                y,
                used,
                tuple(rw),
            )
        )
        t_off += rec.duration_s
        n_off += len(starts)
    if not wear:
        what = "kiss-point test" if not use_torque else "kiss-point test nor clutch_torque channel"
        raise FitError(f"no recording holds a usable {what} ({'; '.join(reasons)})")
    wear.sort(key=lambda w: w.t_s)
    trend = None
    if len({w.t_s for w in wear}) >= 2:
        trend = fit_wear_trend(
            [w.t_s for w in wear],
            [w.wear_offset_mm for w in wear],
            [w.startups for w in wear],
            bed.limits.max_wear_offset_mm,
        )
    fits = [r.torque_fit for r in out if r.torque_fit is not None]
    latest_fit = fits[-1] if fits else None
    now = wear[-1]
    curve = ClutchCurve(
        coefficients=latest_fit.coefficients if latest_fit is not None else new.coefficients,
        kiss_point_mm=new.kiss_point_mm,
        wear_offset_mm=now.wear_offset_mm,
    )
    return RecordingsFit(
        curve=curve,
        kiss_point_mm=now.kiss_point_mm,
        kiss_point_ci95_mm=now.kiss_point_ci95_mm,
        wear_offset_mm=now.wear_offset_mm,
        fit=latest_fit,
        recordings=tuple(out),
        wear=tuple(wear),
        trend=trend,
        torque_points=torque_points,
        warnings=tuple(warnings),
    )
