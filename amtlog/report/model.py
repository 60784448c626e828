"""The report's model: start-up rows with their checks, fused values and trends per gear, the
sources read, and the report as a whole (its outcome and exit code).  The renderers and the
figures (:mod:`amtlog.report.plots`) read reports through it; it imports none of them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from amtlog.errors import ExitCode
from amtlog.numerics import fuse_inverse_variance
from amtlog.report.crossgear import CrossGear
from amtlog.results import (
    STATUS_OK,
    Limits,
)

if TYPE_CHECKING:
    pass


FORMATS = ("markdown", "html", "csv", "junit", "json")


Z95 = 1.96  # 95% interval half-width / Z95 = standard deviation (normal approximation)


MIN_TREND_POINTS = 3


PASS = "pass"


FAIL = "fail"


NOT_CHECKED = "not checked"


CHECK_BELT = "belt_accel"


CHECK_START_TIME = "start_time"


CHECK_INERTIA = "inertia_nominal"


CHECK_LOAD = "load_nominal"


CHECK_QUALITY = "estimate_quality"


CHECKS: tuple[str, ...] = (CHECK_BELT, CHECK_START_TIME, CHECK_INERTIA, CHECK_LOAD, CHECK_QUALITY)


CHECK_TITLES: dict[str, str] = {
    CHECK_BELT: "peak belt acceleration",
    CHECK_START_TIME: "start time",
    CHECK_INERTIA: "inertia vs nominal",
    CHECK_LOAD: "load torque vs nominal",
    CHECK_QUALITY: "estimate quality",
}


# --- rows and checks --------------------------------------------------------------------------


@dataclass(frozen=True)
class Check:
    """One check of one start-up; ``detail`` is one line with the numbers."""

    name: str
    outcome: str  # PASS, FAIL or NOT_CHECKED
    detail: str
    value: float | None = None
    limit: float | None = None
    unit: str = ""

    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "outcome": self.outcome,
            "value": self.value,
            "limit": self.limit,
            "unit": self.unit,
            "detail": self.detail,
        }


@dataclass(frozen=True)
class StartupRow:
    """One start-up of one recording, with the values a report shows and its checks."""

    source: str
    recording: str
    index: int
    gear: int
    status: str
    method: str | None
    t_start_s: float | None
    t_half_engagement_s: float | None
    t_lockup_s: float | None
    start_time_s: float | None
    load_torque_nm: float | None
    load_torque_ci95_nm: tuple[float, float] | None
    load_torque_half_engagement_nm: float | None
    inertia_kgm2: float | None
    inertia_ci95_kgm2: tuple[float, float] | None
    inertia_paper_rls_kgm2: float | None
    observations: int
    observations_paper: int
    max_belt_accel_m_s2: float | None
    warnings: tuple[str, ...]
    model_mismatch: bool | None = None
    load_model: str | None = None
    breakaway_constrained: bool | None = None
    clutch_lag_s: float | None = None
    residual_chi2_per_dof: float | None = None
    residual_lag1_autocorr: float | None = None
    residual_ljung_box_p: float | None = None
    residual_oscillation_hz: float | None = None
    residual_oscillation_p: float | None = None
    observations_effective: float | None = None
    checks: tuple[Check, ...] = ()
    t_breakaway_s: float | None = None  # the figures mark it

    @property
    def failed(self) -> tuple[Check, ...]:
        return tuple(c for c in self.checks if c.outcome == FAIL)

    @property
    def outcome(self) -> str:
        return FAIL if self.failed else PASS

    def check(self, name: str) -> Check:
        return next(c for c in self.checks if c.name == name)


# --- summary ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Fused:
    """Inverse-variance weighted mean of several estimates, with its 95% interval."""

    value: float
    ci95: tuple[float, float]
    n: int
    chi2_per_dof: float | None  # scatter against the stated intervals; ~1 when consistent


def fuse(values: Sequence[float], half_widths_95: Sequence[float]) -> Fused | None:
    """Inverse-variance fusion; each sigma is the 95% half-width / 1.96, the fused one widened
    by the Birge ratio when the estimates scatter beyond their intervals
    (:func:`amtlog.numerics.fuse_inverse_variance`).

    >>> f = fuse([10.0, 12.0], [1.96, 1.96])
    >>> round(f.value, 6), round(f.ci95[1] - f.value, 6), f.chi2_per_dof
    (11.0, 1.96, 2.0)
    """
    pairs = [(v, h / Z95) for v, h in zip(values, half_widths_95, strict=True) if h > 0]
    if not pairs:
        return None
    mean, sd, chi2 = fuse_inverse_variance([v for v, _ in pairs], [s for _, s in pairs])
    return Fused(mean, (mean - Z95 * sd, mean + Z95 * sd), len(pairs), chi2)


def slope(y: Sequence[float]) -> float | None:
    """Least-squares slope of ``y`` against its order 0, 1, 2, ... (units of y per step)."""
    n = len(y)
    if n < MIN_TREND_POINTS:
        return None
    xm = (n - 1) / 2.0
    ym = sum(y) / n
    sxx = sum((i - xm) ** 2 for i in range(n))
    return sum((i - xm) * (v - ym) for i, v in enumerate(y)) / sxx


def _mean_std(y: Sequence[float]) -> tuple[float | None, float | None]:
    if not y:
        return None, None
    m = sum(y) / len(y)
    if len(y) < 2:
        return m, None
    return m, math.sqrt(sum((v - m) ** 2 for v in y) / (len(y) - 1))


@dataclass(frozen=True)
class GearSummary:
    """One gear's start-ups: counts, fused inertia and load torque, their spread and trend."""

    gear: int
    startups: int
    estimated: int  # start-ups with status ok and both estimates
    load_torque_mean_nm: float | None
    load_torque_std_nm: float | None
    inertia_mean_kgm2: float | None
    inertia_std_kgm2: float | None
    inertia_fused: Fused | None
    load_torque_trend_nm_per_startup: float | None
    inertia_trend_kgm2_per_startup: float | None

    def to_json(self) -> dict[str, Any]:
        f = self.inertia_fused
        return {
            "gear": self.gear,
            "startups": self.startups,
            "estimated": self.estimated,
            "load_torque_mean_nm": self.load_torque_mean_nm,
            "load_torque_std_nm": self.load_torque_std_nm,
            "inertia_mean_kgm2": self.inertia_mean_kgm2,
            "inertia_std_kgm2": self.inertia_std_kgm2,
            "inertia_fused_kgm2": None if f is None else f.value,
            "inertia_fused_ci95_kgm2": None if f is None else list(f.ci95),
            "inertia_fused_chi2_per_dof": None if f is None else f.chi2_per_dof,
            "load_torque_trend_nm_per_startup": self.load_torque_trend_nm_per_startup,
            "inertia_trend_kgm2_per_startup": self.inertia_trend_kgm2_per_startup,
        }


def gear_summaries(rows: Sequence[StartupRow]) -> list[GearSummary]:
    """Per gear: counts, mean/std, inverse-variance fused inertia and trends (in row order)."""
    out = []
    for g in sorted({r.gear for r in rows}):
        rs = [r for r in rows if r.gear == g]
        est = [
            r
            for r in rs
            if r.status == STATUS_OK and r.load_torque_nm is not None and r.inertia_kgm2 is not None
        ]
        loads = [r.load_torque_nm for r in est if r.load_torque_nm is not None]
        js = [r.inertia_kgm2 for r in est if r.inertia_kgm2 is not None]
        lm, ls = _mean_std(loads)
        jm, jsd = _mean_std(js)
        with_ci = [r for r in est if r.inertia_ci95_kgm2 is not None and r.inertia_kgm2 is not None]
        fused = fuse(
            [r.inertia_kgm2 for r in with_ci if r.inertia_kgm2 is not None],
            [(r.inertia_ci95_kgm2[1] - r.inertia_ci95_kgm2[0]) / 2 for r in with_ci
             if r.inertia_ci95_kgm2 is not None],
        )  # fmt: skip
        out.append(
            GearSummary(g, len(rs), len(est), lm, ls, jm, jsd, fused, slope(loads), slope(js))
        )
    return out


# --- the report -------------------------------------------------------------------------------


@dataclass(frozen=True)
class SourceInfo:
    """One results input as the report read it: its limits, version, format and failures."""

    source: str
    limits: Limits
    amtlog_version: str
    estimate_format: str
    recordings: int
    observations_path: str | None
    estimate_failures: tuple[tuple[str, str], ...]


@dataclass(frozen=True)
class Report:
    """Every start-up row with its checks, the sources read and those that could not be; its
    :attr:`exit_code` is what ``amtlog report`` exits with."""

    rows: tuple[StartupRow, ...]
    sources: tuple[SourceInfo, ...]
    unreadable: tuple[tuple[str, str], ...]  # (path, one-line error) of inputs not read
    first_error_code: ExitCode | None = None
    warnings: tuple[str, ...] = ()  # recording-level warnings from the estimates
    cross_gear: tuple[CrossGear, ...] = ()  # one per source (docs/method.md)

    @property
    def failed_rows(self) -> tuple[StartupRow, ...]:
        return tuple(r for r in self.rows if r.failed)

    @property
    def failed_checks(self) -> int:
        return sum(len(r.failed) for r in self.rows) + sum(
            not p.passed for c in self.cross_gear for p in c.pairs
        )

    @property
    def estimate_failures(self) -> tuple[tuple[str, str], ...]:
        return tuple(f for s in self.sources for f in s.estimate_failures)

    @property
    def gears(self) -> list[GearSummary]:
        return gear_summaries(self.rows)

    @property
    def exit_code(self) -> ExitCode:
        """PARTIAL when an input (or a recording the estimate ran on) was unreadable, else
        CHECK_FAILED when a check failed, else OK; with no readable input, the first error's;
        NOT_FOUND when the results hold no recording, or no start-up, at all (nothing was
        analysed: a night whose recordings hold no start-up is no pass)."""
        if not self.sources:
            return self.first_error_code or ExitCode.BAD_INPUT
        if self.unreadable or self.estimate_failures:
            return ExitCode.PARTIAL
        if not any(s.recordings for s in self.sources) or not self.rows:
            return ExitCode.NOT_FOUND
        if self.failed_checks:
            return ExitCode.CHECK_FAILED
        return ExitCode.OK

    @property
    def outcome(self) -> str:
        return PASS if self.exit_code == ExitCode.OK else FAIL


def _g(v: float) -> str:
    """A limit or value in a sentence: up to 4 significant digits, no trailing zeros."""
    return f"{v:.4g}"
