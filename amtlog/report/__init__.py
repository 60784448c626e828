"""Reports over `amtlog estimate` results: start-up rows, soft-start checks, summary, renderers.

The stage is pure: :func:`load_results` reads result files into :class:`ResultSet` values,
:func:`build_report` turns them into a :class:`Report` (rows with their checks, a summary per
gear), and ``render_*`` turn a report into markdown, JUnit XML, CSV, JSON or HTML text.
:func:`run` does all three for the CLI.  docs/report.md describes the checks and formats.

Only the standard library is imported here at module level, so ``amtlog report --help`` stays
fast; polars (for observations.parquet) and matplotlib (for the HTML figures) load on use.
"""

from __future__ import annotations

import csv
import html
import io
import math
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from amtlog import __version__
from amtlog.errors import AmtlogError, BadInput, ExitCode
from amtlog.fmt import interval, plural
from amtlog.io.fileio import json_text
from amtlog.report.crossgear import CHECK_CROSS_GEAR, CrossGear, cross_gear, transmission_of
from amtlog.results import (
    REPORT_FORMAT,
    STARTUP_FIELDS,
    STATUS_OK,
    Limits,
    ResultSet,
    StartupRecord,
    effective_limits,
    load_results,
    report_limits_json,
)

if TYPE_CHECKING:
    from amtlog.progress import Progress
    from amtlog.report.plots import Figures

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


def _row(source: str, recording: str, s: StartupRecord) -> StartupRow:
    return StartupRow(
        source=source,
        recording=recording,
        **{f.name: getattr(s, f.name) for f in fields(StartupRow) if f.name in STARTUP_FIELDS},
    )


def _upper_check(
    name: str, value: float | None, limit: float | None, unit: str, what: str, missing: str
) -> Check:
    if limit is None:
        return Check(name, NOT_CHECKED, f"no limit set for {what}", value, None, unit)
    if value is None:
        return Check(name, NOT_CHECKED, f"{what}: {missing}", None, limit, unit)
    ok = value <= limit
    op = "<=" if ok else ">"
    return Check(
        name,
        PASS if ok else FAIL,
        f"{what} {_g(value)} {unit} {op} limit {_g(limit)} {unit}",
        value,
        limit,
        unit,
    )


def _tolerance_check(
    name: str,
    value: float | None,
    nominal: float | None,
    tol_pct: float | None,
    unit: str,
    what: str,
) -> Check:
    if nominal is None:
        return Check(name, NOT_CHECKED, f"no nominal {what} set", value, None, unit)
    if tol_pct is None:
        return Check(name, NOT_CHECKED, f"nominal {what} set but no tolerance", value, None, unit)
    if value is None:
        return Check(name, NOT_CHECKED, f"{what}: not estimated", None, nominal, unit)
    dev_pct = 100.0 * (value - nominal) / nominal
    ok = abs(dev_pct) <= tol_pct
    op = "within" if ok else "outside"
    return Check(
        name,
        PASS if ok else FAIL,
        f"{what} {_g(value)} {unit} is {dev_pct:+.2f}% from nominal {_g(nominal)} {unit}, "
        f"{op} ±{_g(tol_pct)}%",
        value,
        nominal,
        unit,
    )


def _width_pct(value: float | None, ci: tuple[float, float] | None) -> float | None:
    if value is None or ci is None or value == 0:
        return None
    return 100.0 * (ci[1] - ci[0]) / abs(value)


def _quality_check(r: StartupRow, lim: Limits) -> Check:
    if r.status != STATUS_OK:
        return Check(CHECK_QUALITY, FAIL, f"estimate status {r.status} (not ok)", None, None, "")
    if r.model_mismatch:
        cause = next((w for w in r.warnings if w.startswith("model mismatch:")), "")
        return Check(
            CHECK_QUALITY, FAIL,
            "model mismatch: the start-up departs from every load model amtlog fits, so its "
            "numbers are not to be trusted whatever their interval"
            + (f" ({cause.removeprefix('model mismatch: ')})" if cause else ""),
            None, None, "",
        )  # fmt: skip
    problems: list[str] = []
    notes: list[str] = []
    worst: float | None = None
    if lim.max_ci_width_pct is not None:
        for what, v, ci in (
            ("load torque", r.load_torque_nm, r.load_torque_ci95_nm),
            ("inertia", r.inertia_kgm2, r.inertia_ci95_kgm2),
        ):
            w = _width_pct(v, ci)
            if w is None:
                notes.append(f"{what}: no interval")
                continue
            worst = w if worst is None else max(worst, w)
            text = f"{what} 95% interval {w:.2f}% of value"
            if w > lim.max_ci_width_pct:
                problems.append(f"{text} > {_g(lim.max_ci_width_pct)}%")
            else:
                notes.append(f"{text} <= {_g(lim.max_ci_width_pct)}%")
    if lim.min_observations is not None:
        text = plural(r.observations, "observation")
        if r.observations < lim.min_observations:
            problems.append(f"{text} < {lim.min_observations}")
        else:
            notes.append(f"{text} >= {lim.min_observations}")
    if problems:
        return Check(CHECK_QUALITY, FAIL, "; ".join(problems + notes), worst,
                     lim.max_ci_width_pct, "%")  # fmt: skip
    if not notes:
        return Check(CHECK_QUALITY, NOT_CHECKED, "no quality limit set", worst, None, "%")
    return Check(CHECK_QUALITY, PASS, "; ".join(notes), worst, lim.max_ci_width_pct, "%")


def check_row(r: StartupRow, lim: Limits) -> StartupRow:
    """``r`` with its checks against ``lim`` (see docs/report.md for each rule)."""
    not_ok = f"not estimated (status {r.status})"
    checks = (
        _upper_check(
            CHECK_BELT,
            r.max_belt_accel_m_s2,
            lim.max_belt_accel_m_s2,
            "m/s²",
            "peak belt acceleration",
            not_ok if r.status != STATUS_OK else "no belt speed (the bed has no [conveyor])",
        ),
        _upper_check(
            CHECK_START_TIME, r.start_time_s, lim.max_start_time_s, "s", "start time", not_ok
        ),
        _tolerance_check(
            CHECK_INERTIA,
            r.inertia_kgm2,
            lim.inertia_nominal_kgm2,
            lim.tolerance_pct,
            "kg·m²",
            "inertia",
        ),
        _tolerance_check(
            CHECK_LOAD,
            r.load_torque_nm,
            lim.load_nominal_nm,
            lim.tolerance_pct,
            "N·m",
            "load torque",
        ),
        _quality_check(r, lim),
    )
    return replace(r, checks=checks)


# --- summary ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Fused:
    """Inverse-variance weighted mean of several estimates, with its 95% interval."""

    value: float
    ci95: tuple[float, float]
    n: int
    chi2_per_dof: float | None  # scatter against the stated intervals; ~1 when consistent


def fuse(values: Sequence[float], half_widths_95: Sequence[float]) -> Fused | None:
    """Inverse-variance fusion; each sigma is the 95% half-width / 1.96.

    >>> f = fuse([10.0, 12.0], [1.96, 1.96])
    >>> round(f.value, 6), round(f.ci95[1] - f.value, 6)
    (11.0, 1.385929)
    """
    pairs = [(v, h / Z95) for v, h in zip(values, half_widths_95, strict=True) if h > 0]
    if not pairs:
        return None
    w = [1.0 / s**2 for _, s in pairs]
    sw = sum(w)
    mean = sum(wi * v for wi, (v, _) in zip(w, pairs, strict=True)) / sw
    sd = 1.0 / math.sqrt(sw)
    chi2 = None
    if len(pairs) > 1:
        chi2 = sum(wi * (v - mean) ** 2 for wi, (v, _) in zip(w, pairs, strict=True))
        chi2 /= len(pairs) - 1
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
    source: str
    limits: Limits
    amtlog_version: str
    estimate_format: str
    recordings: int
    observations_path: str | None
    estimate_failures: tuple[tuple[str, str], ...]


@dataclass(frozen=True)
class Report:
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
        NOT_FOUND when the results hold no recording at all (nothing was analysed)."""
        if not self.sources:
            return self.first_error_code or ExitCode.BAD_INPUT
        if self.unreadable or self.estimate_failures:
            return ExitCode.PARTIAL
        if not any(s.recordings for s in self.sources):
            return ExitCode.NOT_FOUND
        if self.failed_checks:
            return ExitCode.CHECK_FAILED
        return ExitCode.OK

    @property
    def outcome(self) -> str:
        return PASS if self.exit_code == ExitCode.OK else FAIL


def build_report(
    results: Sequence[ResultSet],
    flags: Limits = Limits(),
    unreadable: Sequence[tuple[str, AmtlogError]] = (),
) -> Report:
    """Rows with their checks for every start-up of ``results``, in the order given."""
    rows: list[StartupRow] = []
    sources: list[SourceInfo] = []
    warnings: list[str] = []
    cross: list[CrossGear] = []
    for rs in results:
        lim = effective_limits(rs.bed_limits, flags)
        first = len(rows)
        for rec in rs.recordings:
            name = str(rec.get("path", "?"))
            warnings.extend(str(w) for w in rec.get("warnings") or [])
            for s in rec["startups"]:
                rows.append(check_row(_row(rs.source, name, StartupRecord.from_json(s)), lim))
        ratios, j_in = transmission_of(rs.doc.get("bed"))
        cross.append(cross_gear(rs.source, rows[first:], ratios, j_in))
        sources.append(
            SourceInfo(
                source=rs.source,
                limits=lim,
                amtlog_version=str(rs.doc.get("amtlog_version", "?")),
                estimate_format=str(rs.doc.get("format")),
                recordings=len(rs.recordings),
                observations_path=rs.observations_path,
                estimate_failures=tuple(rs.estimate_failures),
            )
        )
    return Report(
        rows=tuple(rows),
        sources=tuple(sources),
        unreadable=tuple((p, e.message) for p, e in unreadable),
        first_error_code=unreadable[0][1].exit_code if unreadable else None,
        warnings=tuple(warnings),
        cross_gear=tuple(cross),
    )


# --- formatting helpers -----------------------------------------------------------------------


def _n(n: int, noun: str) -> str:
    return plural(n, noun)


def _g(v: float) -> str:
    """A limit or value in a sentence: up to 4 significant digits, no trailing zeros."""
    return f"{v:.4g}"


def _f(v: float | None, digits: int) -> str:
    return "–" if v is None else f"{v:.{digits}f}"


def _ci(ci: tuple[float, float] | None, digits: int) -> str:
    return interval(ci, digits)  # the ends rounded apart


def display_names(rows: Sequence[StartupRow]) -> dict[str, str]:
    """Recording path -> short name: the file name unless two recordings share it."""
    paths = sorted({r.recording for r in rows})
    names = [Path(p).name for p in paths]
    return {p: (n if names.count(n) == 1 else p) for p, n in zip(paths, names, strict=True)}


_SYMBOL = {PASS: "pass", FAIL: "**FAIL**", NOT_CHECKED: "–"}


def _md(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _md_table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(_md(h) for h in header) + " |"]
    lines.append("|" + "|".join("---" for _ in header) + "|")
    lines += ["| " + " | ".join(_md(c) for c in row) + " |" for row in rows]
    return lines


STARTUP_HEADER = (
    "recording", "#", "t start (s)", "gear", "load (N·m)", "load 95% (N·m)", "paper eq. 2 (N·m)",
    "inertia (kg·m²)", "inertia 95% (kg·m²)", "paper RLS (kg·m²)", "obs", "t lock-up (s)",
    "start time (s)", "belt acc (m/s²)", "status",
)  # fmt: skip


def _startup_cells(r: StartupRow, names: Mapping[str, str]) -> list[str]:
    return [
        names[r.recording], str(r.index), _f(r.t_start_s, 2), str(r.gear),
        _f(r.load_torque_nm, 1), _ci(r.load_torque_ci95_nm, 1),
        _f(r.load_torque_half_engagement_nm, 1), _f(r.inertia_kgm2, 2),
        _ci(r.inertia_ci95_kgm2, 2), _f(r.inertia_paper_rls_kgm2, 2), str(r.observations),
        _f(r.t_lockup_s, 2), _f(r.start_time_s, 2), _f(r.max_belt_accel_m_s2, 3), r.status,
    ]  # fmt: skip


LIMITS_HEADER = (
    "results", "max belt acc (m/s²)", "max start time (s)", "inertia nominal (kg·m²)",
    "load nominal (N·m)", "tolerance (%)", "max 95% width (%)", "min observations",
)  # fmt: skip


def _limit_cells(s: SourceInfo) -> list[str]:
    lim = s.limits

    def c(v: float | None) -> str:
        return "not checked" if v is None else _g(v)

    return [
        s.source, c(lim.max_belt_accel_m_s2), c(lim.max_start_time_s),
        c(lim.inertia_nominal_kgm2), c(lim.load_nominal_nm), c(lim.tolerance_pct),
        c(lim.max_ci_width_pct), c(lim.min_observations),
    ]  # fmt: skip


GEAR_HEADER = (
    "gear", "start-ups", "estimated", "load mean (N·m)", "load std (N·m)", "inertia mean (kg·m²)",
    "inertia std (kg·m²)", "inertia fused (kg·m²)", "fused 95% (kg·m²)", "χ²/dof",
    "load trend (N·m/start-up)", "inertia trend (kg·m²/start-up)",
)  # fmt: skip


def _gear_cells(g: GearSummary) -> list[str]:
    f = g.inertia_fused
    return [
        str(g.gear), str(g.startups), str(g.estimated), _f(g.load_torque_mean_nm, 1),
        _f(g.load_torque_std_nm, 1), _f(g.inertia_mean_kgm2, 2), _f(g.inertia_std_kgm2, 2),
        _f(None if f is None else f.value, 2), _ci(None if f is None else f.ci95, 2),
        _f(None if f is None else f.chi2_per_dof, 2),
        _f(g.load_torque_trend_nm_per_startup, 2), _f(g.inertia_trend_kgm2_per_startup, 3),
    ]  # fmt: skip


def headline(rep: Report) -> str:
    n = len(rep.rows)
    ok = sum(r.status == STATUS_OK for r in rep.rows)
    recs = sum(s.recordings for s in rep.sources)
    parts = [
        f"{_n(n, 'start-up')} in {_n(recs, 'recording')} from {_n(len(rep.sources), 'result')}",
        f"{ok} estimated ok",
        f"{len(rep.failed_rows)} with a failed check ({_n(rep.failed_checks, 'failed check')})",
    ]
    if rep.unreadable:
        parts.append(f"{_n(len(rep.unreadable), 'unreadable result')}")
    if rep.estimate_failures:
        n_bad = len(rep.estimate_failures)
        parts.append(f"{_n(n_bad, 'recording')} the estimate could not read")
    if not recs and not rep.estimate_failures:
        parts.append("nothing analysed: the results hold no recording")
    return ("PASS" if rep.outcome == PASS else "FAIL") + ": " + ", ".join(parts)


# --- markdown ---------------------------------------------------------------------------------


def render_markdown(rep: Report) -> str:
    """GitHub-flavoured markdown, fit for a CI job summary."""
    names = display_names(rep.rows)
    out = ["# amtlog report", "", f"**{headline(rep)}**", ""]
    out += _markdown_problems(rep)
    out += ["## Start-ups", ""]
    out += _md_table(STARTUP_HEADER, (_startup_cells(r, names) for r in rep.rows))
    out += ["", "## Checks", ""]
    out += _md_table(
        ["recording", "#", "gear", *(CHECK_TITLES[c] for c in CHECKS), "result"],
        (
            [names[r.recording], str(r.index), str(r.gear)]
            + [_SYMBOL[r.check(c).outcome] for c in CHECKS]
            + [_SYMBOL[r.outcome]]
            for r in rep.rows
        ),
    )
    out += ["", "pass: the check holds; **FAIL**: it does not; –: not checked (no limit).", ""]
    if rep.failed_rows:
        out += ["### Failed checks", ""]
        for r in rep.failed_rows:
            for c in r.failed:
                out.append(
                    f"- {_md(names[r.recording])} #{r.index} (gear {r.gear}): {_md(c.detail)}"
                )
        out.append("")
    out += ["## Summary per gear", ""]
    out += _md_table(GEAR_HEADER, (_gear_cells(g) for g in rep.gears))
    out += _markdown_cross_gear(rep)
    out += [
        "",
        "Fused: inverse-variance weighted mean (σ = 95% half-width / 1.96); χ²/dof near 1 "
        "means the start-ups agree within their intervals. Trends: least-squares slope over "
        f"start-up order, from {MIN_TREND_POINTS} start-ups.",
        "",
        "## Limits",
        "",
    ]
    out += _md_table(LIMITS_HEADER, (_limit_cells(s) for s in rep.sources))
    ws = _all_warnings(rep)
    if ws:
        out += ["", "## Warnings", ""] + [f"- {_md(w)}" for w in ws]
    out += ["", f"_amtlog {__version__}, {REPORT_FORMAT}_", ""]
    return "\n".join(out)


def cross_gear_lines(rep: Report) -> list[str]:
    """The cross-gear consistency as plain lines (markdown and HTML put them in a list)."""
    lines: list[str] = []
    for c in rep.cross_gear:
        head = f"{c.source}: " if len(rep.cross_gear) > 1 else ""
        if c.note:
            lines.append(f"{head}not checked: {c.note}")
        for p in c.pairs:
            lines.append(f"{head}{'pass' if p.passed else 'FAIL'}: {p.detail()}")
        for fit in (c.free_fit, c.fixed_fit):
            if fit is None:
                continue
            j_in = (
                f"J_in {fit.input_kgm2:.4g} kg·m² (the bed's)"
                if fit.input_ci95_kgm2 is None
                else f"J_in {fit.input_kgm2:.4g} kg·m² {_ci(fit.input_ci95_kgm2, 3)}"
            )
            lines.append(
                f"{head}fit over {len(c.gears)} gears: J_out {fit.output_kgm2:.4g} kg·m² "
                f"{_ci(fit.output_ci95_kgm2, 2)}, {j_in}"
            )
    return lines


def _markdown_cross_gear(rep: Report) -> list[str]:
    lines = cross_gear_lines(rep)
    if not lines:
        return []
    return [
        "",
        "## Cross-gear consistency",
        "",
        *(f"- {_md(x)}" for x in lines),
        "",
        "J_eq(g) = J_out + J_in·i_g²: the fused inertias of two gears must differ by "
        "J_in·(i_a² − i_b²) (docs/method.md).",
    ]


def _markdown_problems(rep: Report) -> list[str]:
    out: list[str] = []
    if rep.unreadable:
        out += ["## Unreadable results", ""]
        out += [f"- {_md(msg)}" for _, msg in rep.unreadable] + [""]
    if rep.estimate_failures:
        out += ["## Recordings the estimate could not read", ""]
        out += [f"- {_md(msg)}" for _, msg in rep.estimate_failures] + [""]
    return out


def _all_warnings(rep: Report) -> list[str]:
    ws = list(rep.warnings)
    for r in rep.rows:
        ws += [w for w in r.warnings if w not in ws]
    return ws


# --- JSON and CSV -----------------------------------------------------------------------------


def _row_json(r: StartupRow) -> dict[str, Any]:
    return {
        "source": r.source,
        "recording": r.recording,
        "index": r.index,
        "gear": r.gear,
        "status": r.status,
        "method": r.method,
        "t_start_s": r.t_start_s,
        "t_half_engagement_s": r.t_half_engagement_s,
        "t_lockup_s": r.t_lockup_s,
        "start_time_s": r.start_time_s,
        "load_torque_nm": r.load_torque_nm,
        "load_torque_ci95_nm": None
        if r.load_torque_ci95_nm is None
        else list(r.load_torque_ci95_nm),
        "load_torque_half_engagement_nm": r.load_torque_half_engagement_nm,
        "inertia_kgm2": r.inertia_kgm2,
        "inertia_ci95_kgm2": None if r.inertia_ci95_kgm2 is None else list(r.inertia_ci95_kgm2),
        "inertia_paper_rls_kgm2": r.inertia_paper_rls_kgm2,
        "observations": r.observations,
        "observations_paper": r.observations_paper,
        "max_belt_accel_m_s2": r.max_belt_accel_m_s2,
        "warnings": list(r.warnings),
        "outcome": r.outcome,
        "checks": [c.to_json() for c in r.checks],
    }


def report_document(rep: Report) -> dict[str, Any]:
    """The JSON document (format ``amtlog.report/1``, described in docs/report.md)."""
    n_ok = sum(r.status == STATUS_OK for r in rep.rows)
    return {
        "format": REPORT_FORMAT,
        "amtlog_version": __version__,
        "outcome": rep.outcome,
        "exit_code": int(rep.exit_code),
        "counts": {
            "results": len(rep.sources),
            "recordings": sum(s.recordings for s in rep.sources),
            "startups": len(rep.rows),
            "ok": n_ok,
            "startups_failed": len(rep.failed_rows),
            "checks_failed": rep.failed_checks,
            "checks_passed": sum(c.outcome == PASS for r in rep.rows for c in r.checks),
            "checks_not_checked": sum(c.outcome == NOT_CHECKED for r in rep.rows for c in r.checks),
            "unreadable": len(rep.unreadable),
        },
        "sources": [
            {
                "source": s.source,
                "amtlog_version": s.amtlog_version,
                "format": s.estimate_format,
                "recordings": s.recordings,
                "observations": s.observations_path,
                "limits": report_limits_json(s.limits),
            }
            for s in rep.sources
        ],
        "startups": [_row_json(r) for r in rep.rows],
        "gears": [g.to_json() for g in rep.gears],
        "cross_gear": [c.to_json() for c in rep.cross_gear],
        "warnings": _all_warnings(rep),
        "unreadable": [{"path": p, "error": m} for p, m in rep.unreadable],
        "estimate_failures": [{"path": p, "error": m} for p, m in rep.estimate_failures],
    }


def render_json(rep: Report) -> str:
    return json_text(report_document(rep))


CSV_COLUMNS = (
    "source", "recording", "startup", "gear", "status", "method", "t_start_s",
    "t_half_engagement_s", "t_lockup_s", "start_time_s", "load_torque_nm",
    "load_torque_ci95_lo_nm", "load_torque_ci95_hi_nm", "load_torque_half_engagement_nm",
    "inertia_kgm2", "inertia_ci95_lo_kgm2", "inertia_ci95_hi_kgm2", "inertia_paper_rls_kgm2",
    "observations", "observations_paper", "max_belt_accel_m_s2",
    *(f"check_{c}" for c in CHECKS), "outcome", "failures", "warnings",
)  # fmt: skip


def render_csv(rep: Report) -> str:
    """One row per start-up; values in SI units (column names say which), empty when missing."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)

    def v(x: float | None) -> str:
        return "" if x is None else repr(x)

    for r in rep.rows:
        lci = r.load_torque_ci95_nm or (None, None)
        jci = r.inertia_ci95_kgm2 or (None, None)
        w.writerow(
            [
                r.source,
                r.recording,
                r.index,
                r.gear,
                r.status,
                r.method or "",
                v(r.t_start_s),
                v(r.t_half_engagement_s),
                v(r.t_lockup_s),
                v(r.start_time_s),
                v(r.load_torque_nm),
                v(lci[0]),
                v(lci[1]),
                v(r.load_torque_half_engagement_nm),
                v(r.inertia_kgm2),
                v(jci[0]),
                v(jci[1]),
                v(r.inertia_paper_rls_kgm2),
                r.observations,
                r.observations_paper,
                v(r.max_belt_accel_m_s2),
                *(r.check(c).outcome for c in CHECKS),
                r.outcome,
                "; ".join(f"{c.name}: {c.detail}" for c in r.failed),
                "; ".join(r.warnings),
            ]
        )
    return buf.getvalue()


# --- JUnit ------------------------------------------------------------------------------------


def render_junit(rep: Report) -> str:
    """JUnit XML: a suite per recording, a test case per start-up and check.

    A failed check is a ``<failure>`` whose message carries the numbers; a check without a
    limit is ``<skipped>``; an unreadable input is an ``<error>`` in the suite "inputs".
    """
    root = ET.Element("testsuites", name="amtlog report")
    names = display_names(rep.rows)
    totals = {"tests": 0, "failures": 0, "errors": 0, "skipped": 0}
    by_rec: dict[str, list[StartupRow]] = {}
    for r in rep.rows:
        by_rec.setdefault(r.recording, []).append(r)
    for rec, rows in by_rec.items():
        suite = ET.SubElement(root, "testsuite", name=names[rec])
        counts = {"tests": 0, "failures": 0, "errors": 0, "skipped": 0}
        for r in rows:
            # dots in a classname make a package tree in CI viewers: keep the file name whole
            cls = f"amtlog.report.{names[rec].replace('.', '_')}.startup{r.index}"
            for c in r.checks:
                tc = ET.SubElement(
                    suite, "testcase", classname=cls, name=f"{c.name} (gear {r.gear})", time="0"
                )
                counts["tests"] += 1
                if c.outcome == FAIL:
                    counts["failures"] += 1
                    el = ET.SubElement(tc, "failure", message=c.detail, type=c.name)
                    el.text = (
                        f"{rec} start-up {r.index} (gear {r.gear}, t = {_f(r.t_start_s, 2)} s): "
                        f"{c.detail}"
                    )
                elif c.outcome == NOT_CHECKED:
                    counts["skipped"] += 1
                    ET.SubElement(tc, "skipped", message=c.detail)
            if r.warnings:
                out = ET.SubElement(suite, "system-out")
                out.text = "\n".join(r.warnings)
        _set_counts(suite, counts, totals)
    pairs = [(cg, p) for cg in rep.cross_gear for p in cg.pairs]
    if pairs:
        suite = ET.SubElement(root, "testsuite", name="cross-gear consistency")
        counts = {"tests": 0, "failures": 0, "errors": 0, "skipped": 0}
        for cg, p in pairs:
            tc = ET.SubElement(
                suite, "testcase", classname="amtlog.report.cross_gear",
                name=f"{CHECK_CROSS_GEAR} (gears {p.gear_a} and {p.gear_b})", time="0",
            )  # fmt: skip
            counts["tests"] += 1
            if not p.passed:
                counts["failures"] += 1
                el = ET.SubElement(tc, "failure", message=p.detail(), type=CHECK_CROSS_GEAR)
                el.text = f"{cg.source}: {p.detail()}"
        _set_counts(suite, counts, totals)
    problems = list(rep.unreadable) + list(rep.estimate_failures)
    if problems:
        suite = ET.SubElement(root, "testsuite", name="inputs")
        counts = {"tests": 0, "failures": 0, "errors": 0, "skipped": 0}
        for path, msg in problems:
            tc = ET.SubElement(suite, "testcase", classname="amtlog.report.inputs", name=path)
            ET.SubElement(tc, "error", message=msg, type="unreadable")
            counts["tests"] += 1
            counts["errors"] += 1
        _set_counts(suite, counts, totals)
    for k, n in totals.items():
        root.set(k, str(n))
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, "unicode") + "\n"


def _set_counts(el: ET.Element, counts: dict[str, int], totals: dict[str, int]) -> None:
    for k, n in counts.items():
        el.set(k, str(n))
        totals[k] += n


# --- HTML -------------------------------------------------------------------------------------

_CSS = """
body{font-family:system-ui,sans-serif;margin:1.5em;color:#222}
table{border-collapse:collapse;margin:.5em 0 1.5em;font-size:.85em}
th,td{border:1px solid #ccc;padding:.2em .5em;text-align:right}
th{background:#f3f3f3}td:first-child,th:first-child{text-align:left}
.pass{color:#1a7f37}.fail{color:#cf222e;font-weight:bold}.nc{color:#888}
.headline{font-size:1.1em;padding:.4em .6em;border-radius:4px}
.headline.pass{background:#dafbe1}.headline.fail{background:#ffebe9}
figure{margin:0 0 2em}img{max-width:100%}
"""
_CLASS = {PASS: "pass", FAIL: "fail", NOT_CHECKED: "nc"}


def _html_table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> list[str]:
    """Cells are escaped here, except those given as ``("<raw>", html)`` tuples."""
    out = ["<table>", "<tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in header) + "</tr>"]
    for row in rows:
        out.append("<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>")
    out.append("</table>")
    return out


def _esc_all(cells: Sequence[str]) -> list[str]:
    return [html.escape(c) for c in cells]


def _outcome_cell(outcome: str, title: str = "") -> str:
    t = f' title="{html.escape(title)}"' if title else ""
    label = "FAIL" if outcome == FAIL else outcome
    return f'<span class="{_CLASS[outcome]}"{t}>{html.escape(label)}</span>'


def render_html(rep: Report, figs: Figures | None = None) -> str:
    """One self-contained HTML file: the tables and, per start-up, the paper's figures drawn
    from observations.parquet (``figs``, drawn here as PNG when not given), embedded as
    base64 data URIs."""
    if figs is None:
        from amtlog.report.plots import draw_figures

        figs = draw_figures(rep)
    names = display_names(rep.rows)
    cls = "pass" if rep.outcome == PASS else "fail"
    out = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8"><title>amtlog report</title>',
        f"<style>{_CSS}</style></head><body>",
        "<h1>amtlog report</h1>",
        f'<p class="headline {cls}">{html.escape(headline(rep))}</p>',
    ]
    if rep.unreadable:
        out.append("<h2>Unreadable results</h2><ul>")
        out += [f"<li>{html.escape(m)}</li>" for _, m in rep.unreadable]
        out.append("</ul>")
    if rep.estimate_failures:
        out.append("<h2>Recordings the estimate could not read</h2><ul>")
        out += [f"<li>{html.escape(m)}</li>" for _, m in rep.estimate_failures]
        out.append("</ul>")
    out.append("<h2>Start-ups</h2>")
    out += _html_table(STARTUP_HEADER, (_esc_all(_startup_cells(r, names)) for r in rep.rows))
    out.append("<h2>Checks</h2>")
    out += _html_table(
        ["recording", "#", "gear", *(CHECK_TITLES[c] for c in CHECKS), "result"],
        (
            _esc_all([names[r.recording], str(r.index), str(r.gear)])
            + [_outcome_cell(r.check(c).outcome, r.check(c).detail) for c in CHECKS]
            + [_outcome_cell(r.outcome)]
            for r in rep.rows
        ),
    )
    if rep.failed_rows:
        out.append("<h3>Failed checks</h3><ul>")
        for r in rep.failed_rows:
            for c in r.failed:
                out.append(
                    f"<li>{html.escape(names[r.recording])} #{r.index} (gear {r.gear}): "
                    f"{html.escape(c.detail)}</li>"
                )
        out.append("</ul>")
    out.append("<h2>Summary per gear</h2>")
    out += _html_table(GEAR_HEADER, (_esc_all(_gear_cells(g)) for g in rep.gears))
    cg = cross_gear_lines(rep)
    if cg:
        out.append("<h2>Cross-gear consistency</h2><ul>")
        out += [f"<li>{html.escape(x)}</li>" for x in cg]
        out.append("</ul>")
    out.append("<h2>Limits</h2>")
    out += _html_table(LIMITS_HEADER, (_esc_all(_limit_cells(s)) for s in rep.sources))
    ws = _all_warnings(rep)
    if ws:
        out.append("<h2>Warnings</h2><ul>")
        out += [f"<li>{html.escape(w)}</li>" for w in ws]
        out.append("</ul>")
    out.append("<h2>Figures per start-up</h2>")
    out += _html_figures(rep, names, figs)
    out.append(f"<p><small>amtlog {html.escape(__version__)}, {REPORT_FORMAT}</small></p>")
    out.append("</body></html>")
    return "\n".join(out) + "\n"


def _html_figures(rep: Report, names: Mapping[str, str], figs: Figures) -> list[str]:
    import base64

    out: list[str] = []
    mime = "image/svg+xml" if figs.fmt == "svg" else "image/png"
    for src in rep.sources:
        if src.source in figs.notes:
            out.append(f"<p>{html.escape(figs.notes[src.source])}.</p>")
        for r in (r for r in rep.rows if r.source == src.source):
            data = figs.images.get((src.source, r.recording, r.index))
            if data is None:
                continue
            title = f"{names[r.recording]} start-up {r.index} (gear {r.gear})"
            b64 = base64.b64encode(data).decode("ascii")
            out.append(
                f'<figure><img alt="{html.escape(title)}" src="data:{mime};base64,{b64}">'
                f"<figcaption>{html.escape(title)}: (a) observed speeds, cf. Figs. 5/9; "
                "(b) momentum observations, Figs. 6/10; (c) RLS convergence of the inertia, "
                "Figs. 7/11; (d) estimation accuracy, Figs. 8/12.</figcaption></figure>"
            )
    return out


# --- everything, for the CLI ------------------------------------------------------------------


def render(rep: Report, fmt: str, figs: Figures | None = None) -> str:
    if fmt == "markdown":
        return render_markdown(rep)
    if fmt == "html":
        return render_html(rep, figs)
    if fmt == "csv":
        return render_csv(rep)
    if fmt == "junit":
        return render_junit(rep)
    if fmt == "json":
        return render_json(rep)
    raise ValueError(f"format must be one of {FORMATS}, got {fmt!r}")


def run(
    inputs: Sequence[str | Path], fmt: str = "markdown", flags: Limits = Limits(),
    plot_format: str = "png", plots_dir: str | Path | None = None, jobs: int = 1,
    progress: Progress | None = None,
) -> tuple[Report, str]:  # fmt: skip
    """Load, check and render (and write the figures into ``plots_dir``; they are drawn
    ``jobs`` at a time, ``progress.step`` as each is done).  With no readable input, raises
    the error (the only one's, or a BadInput naming them all)."""
    good, bad = load_results(inputs)
    if not good:
        if len(bad) == 1:
            raise bad[0][1]
        raise BadInput(
            f"none of the {len(bad)} results could be read: " + "; ".join(e.message for _, e in bad)
        )
    rep = build_report(good, flags, bad)
    figs = None
    if fmt == "html" or plots_dir is not None:
        from amtlog.report.plots import draw_figures, write_plots

        figs = draw_figures(rep, plot_format, jobs, progress)
        if plots_dir is not None:
            write_plots(figs, plots_dir)
    return rep, render(rep, fmt, figs)
