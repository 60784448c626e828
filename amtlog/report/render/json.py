"""The JSON report (``amtlog.report/1``, docs/report.md)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from amtlog import __version__
from amtlog.io.fileio import json_text
from amtlog.results import (
    REPORT_FORMAT,
    STATUS_OK,
    report_limits_json,
)

if TYPE_CHECKING:
    pass
from amtlog.report.model import NOT_CHECKED, PASS, Report, StartupRow
from amtlog.report.render.common import _all_warnings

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
        "load_model": r.load_model,
        "clutch_lag_s": r.clutch_lag_s,
        "model_mismatch": r.model_mismatch,
        "observations_effective": r.observations_effective,
        "residual_chi2_per_dof": r.residual_chi2_per_dof,
        "residual_lag1_autocorr": r.residual_lag1_autocorr,
        "residual_ljung_box_p": r.residual_ljung_box_p,
        "residual_oscillation_hz": r.residual_oscillation_hz,
        "residual_oscillation_p": r.residual_oscillation_p,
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
    """The report as the ``amtlog.report/1`` JSON document (docs/report.md)."""
    return json_text(report_document(rep))
