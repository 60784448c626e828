"""amtlog.results: the one JSON form of a start-up, written and read back."""

from __future__ import annotations

import json
from dataclasses import fields, replace
from pathlib import Path

import pytest

from amtlog import results
from amtlog.config import Bed, load_bed
from amtlog.errors import BadInput
from amtlog.estimate import RecordingEstimate, StartupEstimate
from amtlog.results import STARTUP_FIELDS, StartupRecord

# --out files only, and the alternatives for the recording's checks: never in the JSON
DETAIL_FIELDS = {"history", "trace", "alternatives"}


def test_the_json_form_has_every_field_of_the_estimators_result() -> None:
    est = {f.name for f in fields(StartupEstimate)} - DETAIL_FIELDS
    rec = set(STARTUP_FIELDS)
    assert not est - rec, f"StartupEstimate fields missing from results.StartupRecord: {est - rec}"
    assert not rec - est, f"results.StartupRecord fields StartupEstimate lacks: {rec - est}"


def _estimate() -> StartupEstimate:
    return StartupEstimate(
        index=3,
        gear=2,
        status=results.STATUS_OK,
        method="joint",
        t_start_s=1.5,
        t_half_engagement_s=4.25,
        t_lockup_s=6.0,
        load_torque_nm=1200.0,
        load_torque_ci95_nm=(1190.0, 1210.0),
        inertia_kgm2=float("nan"),  # not computable: written as null
        observations=40,
        breakaway_constrained=False,
        warnings=("one", "two"),
    )


def test_a_startup_is_written_in_field_order_and_read_back() -> None:
    rec = StartupRecord.of(_estimate())
    d = json.loads(json.dumps(rec.to_json()))
    assert list(d) == list(STARTUP_FIELDS)
    assert d["inertia_kgm2"] is None
    assert d["load_torque_ci95_nm"] == [1190.0, 1210.0]
    assert d["warnings"] == ["one", "two"]
    back = StartupRecord.from_json(d)
    assert back == replace(rec, inertia_kgm2=None)


def test_reading_is_tolerant_of_missing_and_wrong_values() -> None:
    got = StartupRecord.from_json(
        {"index": 0, "gear": 1, "status": "aborted", "load_torque_ci95_nm": [1.0], "warnings": 3}
    )
    assert (got.index, got.gear, got.status) == (0, 1, "aborted")
    assert got.t_start_s is None and got.load_torque_ci95_nm is None
    assert got.observations == 0 and got.warnings == () and got.method is None


def test_startup_table_splits_each_interval_and_keeps_every_field() -> None:
    cols = [n for n, _ in results.startup_table_columns()]
    assert cols[:5] == ["recording", "index", "gear", "status", "method"]
    assert len(cols) == len(set(cols))
    for n in STARTUP_FIELDS:
        if "_ci95_" in n:
            assert n not in cols
            stem, _, unit = n.rpartition("_ci95_")
            lo, hi = cols.index(f"{stem}_ci95_lo_{unit}"), cols.index(f"{stem}_ci95_hi_{unit}")
            assert hi == lo + 1
        else:
            assert n in cols
    row = results.startup_table_row("run.mcap", StartupRecord.of(_estimate()))
    assert set(row) == set(cols)
    assert row["load_torque_ci95_lo_nm"] == 1190.0 and row["inertia_ci95_hi_kgm2"] is None
    assert row["warnings"] == "one; two" and row["recording"] == "run.mcap"


def test_estimate_document_is_what_the_report_reads(tmp_path: Path, samples: Path) -> None:
    bed = load_bed(samples / "bed.toml")
    est = RecordingEstimate("run.mcap", "joint", (_estimate(),), ("a warning",))
    doc = results.estimate_document([est], bed, None, [("bad.csv", ValueError("broken"))])
    assert doc["format"] == results.ESTIMATE_FORMAT_ID
    assert set(doc["bed"]["limits"]) == set(results.BED_LIMIT_KEYS)
    p = tmp_path / "run.json"
    p.write_text(json.dumps(doc))
    rs = results.load_result(p)
    (path, s), *rest = list(rs.startups())
    assert not rest and path == "run.mcap"
    assert s == StartupRecord.from_json(StartupRecord.of(_estimate()).to_json())
    assert rs.estimate_failures == [("bad.csv", "broken")]
    assert rs.bed_limits["max_belt_accel_m_s2"] == bed.limits.max_belt_accel_m_s2


def test_report_limits_take_the_bed_then_the_flags() -> None:
    lim = results.effective_limits(
        {"max_belt_accel_m_s2": 0.3, "max_wear_offset_mm": 1.0, "tolerance_pct": "x"},
        results.Limits(max_start_time_s=4.0, max_ci_width_pct=2.0),
    )
    assert lim.max_belt_accel_m_s2 == 0.3 and lim.max_start_time_s == 4.0
    assert lim.tolerance_pct is None  # not a number in the file: not checked
    assert lim.max_wear_offset_mm is None  # the report does not check wear
    assert lim.max_ci_width_pct == 2.0
    assert lim.min_observations == results.DEFAULT_MIN_OBSERVATIONS
    assert list(results.report_limits_json(lim)) == list(results.REPORT_LIMIT_KEYS)


@pytest.mark.parametrize("fmt", ["amtlog.estimate/2", "other/1", "amtlog.estimate/x"])
def test_another_format_is_refused(fmt: str) -> None:
    doc = results.estimate_document([], Bed(), None, [])
    doc["format"] = fmt
    with pytest.raises(BadInput, match=r"^where\.json: "):
        results.check_estimate_document(doc, "where.json")
