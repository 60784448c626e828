"""The soft-start checks of each start-up, and :func:`build_report`: estimate results -> a
:class:`~amtlog.report.model.Report` (docs/report.md lists the checks).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import fields, replace
from typing import TYPE_CHECKING

from amtlog.errors import AmtlogError
from amtlog.fmt import plural
from amtlog.report.crossgear import CrossGear, cross_gear, transmission_of
from amtlog.results import (
    STARTUP_FIELDS,
    STATUS_OK,
    Limits,
    ResultSet,
    StartupRecord,
    effective_limits,
)

if TYPE_CHECKING:
    pass
from amtlog.report.model import (
    CHECK_BELT,
    CHECK_INERTIA,
    CHECK_LOAD,
    CHECK_QUALITY,
    CHECK_START_TIME,
    FAIL,
    NOT_CHECKED,
    PASS,
    Check,
    Report,
    SourceInfo,
    StartupRow,
    _g,
)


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
