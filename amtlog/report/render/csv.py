"""The CSV report: one row per check of each start-up."""

from __future__ import annotations

import csv
import io
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    pass
from amtlog.report.model import CHECKS, Report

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
