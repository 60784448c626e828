"""Clutch stage: the torque–displacement curve of eq. (1), the kiss point, and wear.

Three estimators, all pure functions over numpy arrays returning frozen dataclasses:

- :func:`fit_points` -- least squares of eq. (1) through calibration points (the paper's
  section 4.1), with the kiss point fixed or fitted (separable least squares).
- :func:`find_kiss_point` -- the kiss point from a neutral-gear test with the clutch closing
  slowly (the paper's Figure 3), corrected for the tone wheel's lag and the shaft's drag.
- :func:`fit_wear_trend` -- a linear trend of the wear offset against time and start-up count,
  and when it reaches a limit.

Positions are in mm, torques in N*m, times in s, input-shaft speed readings in rpm (the
canonical unit of :data:`amtlog.units.INPUT_SPEED`).  The method is written up in
docs/clutch.md.

The modules: :mod:`~amtlog.clutch.curve` (eq. (1) from points or clutch_torque samples),
:mod:`~amtlog.clutch.kiss` (kiss-point tests), :mod:`~amtlog.clutch.wear` (the trend),
:mod:`~amtlog.clutch.recordings` (several recordings: the clutch now, its wear),
:mod:`~amtlog.clutch.blocks` (what the fit uses of a recording, read in blocks),
:mod:`~amtlog.clutch.io` (calibration-point files), :mod:`~amtlog.clutch.plots` (figures).
Their public names are re-exported here.
"""

from __future__ import annotations

from amtlog.clutch.curve import (
    SLIP_LOCK_MARGIN_S,
    SLIP_MIN_TORQUE_NM,
    TORQUE_POINTS,
    ClutchFit,
    clutch_torque_points,
    curve_band,
    fit_clutch_torque,
    fit_points,
)
from amtlog.clutch.io import POSITION_COLUMN, TORQUE_COLUMN, is_points_file, read_points
from amtlog.clutch.kiss import (
    MAX_RAMP_MM_S,
    MIN_RAMP_MM_S,
    MIN_RAMP_S,
    KissPoint,
    KissTests,
    find_kiss_point,
    find_kiss_tests,
    kiss_test_windows,
)
from amtlog.clutch.plots import plot_fit, plot_wear
from amtlog.clutch.recordings import RecordingClutch, RecordingsFit, WearPoint, fit_recordings
from amtlog.clutch.wear import WearTrend, fit_wear_trend

__all__ = [
    "MAX_RAMP_MM_S",
    "MIN_RAMP_MM_S",
    "MIN_RAMP_S",
    "POSITION_COLUMN",
    "SLIP_LOCK_MARGIN_S",
    "SLIP_MIN_TORQUE_NM",
    "TORQUE_COLUMN",
    "TORQUE_POINTS",
    "ClutchFit",
    "KissPoint",
    "KissTests",
    "RecordingClutch",
    "RecordingsFit",
    "WearPoint",
    "WearTrend",
    "clutch_torque_points",
    "curve_band",
    "find_kiss_point",
    "find_kiss_tests",
    "fit_clutch_torque",
    "fit_points",
    "fit_recordings",
    "fit_wear_trend",
    "is_points_file",
    "kiss_test_windows",
    "plot_fit",
    "plot_wear",
    "read_points",
]
