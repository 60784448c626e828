"""Report stage on hand-made estimate documents: checks, fusion, loading errors, renderers."""

from __future__ import annotations

import csv
import io
import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import pytest

from amtlog import report as rpt
from amtlog import results
from amtlog.errors import BadInput, ExitCode, InputNotFound


def startup(index: int, gear: int = 1, **over: Any) -> dict[str, Any]:
    """One start-up as `amtlog estimate --json` writes it."""
    d: dict[str, Any] = {
        "index": index,
        "gear": gear,
        "t_start_s": 0.5 + 10 * index,
        "t_half_engagement_s": 3.5 + 10 * index,
        "t_breakaway_s": 3.0 + 10 * index,
        "t_lockup_s": 4.9 + 10 * index,
        "clutch_position_half_mm": 12.25,
        "clutch_torque_half_nm": 148.9,
        "clutch_position_breakaway_mm": 11.8,
        "load_torque_nm": 1288.0,
        "load_torque_ci95_nm": [1282.0, 1294.0],
        "load_torque_half_engagement_nm": 1913.3,
        "inertia_kgm2": 167.0,
        "inertia_ci95_kgm2": [166.0, 168.0],
        "inertia_paper_rls_kgm2": 66.9,
        "observations": 224,
        "observations_paper": 75,
        "start_time_s": 4.4,
        "max_belt_accel_m_s2": 0.2,
        "method": "joint",
        "status": "ok",
        "warnings": [],
    }
    d.update(over)
    return d


def document(startups: list[dict[str, Any]], **limits: float) -> dict[str, Any]:
    lim: dict[str, float | None] = {
        "max_belt_accel_m_s2": None,
        "max_start_time_s": None,
        "max_wear_offset_mm": None,
        "inertia_nominal_kgm2": None,
        "tolerance_pct": None,
    }
    lim.update(limits)
    return {
        "amtlog_version": "0.1.0",
        "format": "amtlog.estimate/1",
        "bed": {"path": "bed.toml", "limits": lim, "conveyor": None, "clutch": {}},
        "clutch": None,
        "recordings": [
            {"path": "run.mcap", "method": "joint", "warnings": [], "startups": startups}
        ],
        "failed": [],
    }


def write(tmp_path: Path, doc: Any, name: str = "run.json") -> Path:
    p = tmp_path / name
    p.write_text(doc if isinstance(doc, str) else json.dumps(doc), encoding="utf-8")
    return p


def make(tmp_path: Path, doc: dict[str, Any], flags: results.Limits | None = None) -> rpt.Report:
    return rpt.build_report([results.load_result(write(tmp_path, doc))], flags or results.Limits())


# --- fusion and trend: known answers --------------------------------------------------------


def test_fuse_equal_weights_is_the_mean_with_sqrt2_smaller_interval() -> None:
    f = rpt.fuse([10.0, 10.5], [1.96, 1.96])
    assert f is not None
    assert f.value == pytest.approx(10.25)
    # consistent estimates (chi2/dof 0.125 < 1): the interval sqrt(2) smaller than each
    assert f.ci95[1] - f.value == pytest.approx(1.96 / math.sqrt(2))
    assert f.chi2_per_dof == pytest.approx(0.125)


def test_fuse_widens_by_the_birge_ratio_when_estimates_disagree() -> None:
    # sigma 1 each, values 1 apart from the mean: chi2 = 2 over 1 dof, so the fused interval is
    # sqrt(2) wider than the one the intervals alone would give
    f = rpt.fuse([10.0, 12.0], [1.96, 1.96])
    assert f is not None
    assert f.chi2_per_dof == pytest.approx(2.0)
    assert f.ci95[1] - f.value == pytest.approx(1.96 / math.sqrt(2) * math.sqrt(2))


def test_fuse_weights_by_inverse_variance() -> None:
    # sigmas 1 and 2: weights 4:1 (in 1/sigma^2); 1.5 apart, within their intervals
    f = rpt.fuse([100.0, 101.5], [1.96, 2 * 1.96])
    assert f is not None
    assert f.value == pytest.approx((100.0 * 1 + 101.5 * 0.25) / 1.25)
    assert f.chi2_per_dof is not None and f.chi2_per_dof < 1
    assert f.ci95[1] - f.value == pytest.approx(1.96 / math.sqrt(1.25))


def test_slope_of_a_line_and_too_few_points() -> None:
    assert rpt.slope([5.0, 7.0, 9.0, 11.0]) == pytest.approx(2.0)
    assert rpt.slope([1.0, 2.0]) is None


# --- limits and checks ----------------------------------------------------------------------


def test_flags_override_the_bed_limits_and_quality_has_defaults() -> None:
    lim = results.effective_limits(
        {"max_belt_accel_m_s2": 0.3, "max_start_time_s": 6.0},
        results.Limits(max_start_time_s=4.0),
    )
    assert lim.max_belt_accel_m_s2 == 0.3
    assert lim.max_start_time_s == 4.0
    assert lim.inertia_nominal_kgm2 is None
    assert lim.max_ci_width_pct == results.DEFAULT_MAX_CI_WIDTH_PCT
    assert lim.min_observations == results.DEFAULT_MIN_OBSERVATIONS


def test_checks_pass_fail_and_not_checked(tmp_path: Path) -> None:
    doc = document([startup(0), startup(1, max_belt_accel_m_s2=0.35)], max_belt_accel_m_s2=0.3)
    rep = make(tmp_path, doc)
    ok, fast = rep.rows
    assert ok.check(rpt.CHECK_BELT).outcome == rpt.PASS
    assert fast.check(rpt.CHECK_BELT).outcome == rpt.FAIL
    assert fast.check(rpt.CHECK_BELT).detail == "peak belt acceleration 0.35 m/s² > limit 0.3 m/s²"
    assert ok.check(rpt.CHECK_START_TIME).outcome == rpt.NOT_CHECKED
    assert ok.check(rpt.CHECK_INERTIA).outcome == rpt.NOT_CHECKED
    assert ok.check(rpt.CHECK_QUALITY).outcome == rpt.PASS
    assert rep.failed_checks == 1
    assert rep.exit_code == ExitCode.CHECK_FAILED


def test_tolerance_check_numbers(tmp_path: Path) -> None:
    flags = results.Limits(inertia_nominal_kgm2=160.0, tolerance_pct=4.0, load_nominal_nm=1290.0)
    rep = make(tmp_path, document([startup(0)]), flags)
    (r,) = rep.rows
    j = r.check(rpt.CHECK_INERTIA)
    assert j.outcome == rpt.FAIL
    assert "+4.38% from nominal 160 kg·m²" in j.detail
    assert r.check(rpt.CHECK_LOAD).outcome == rpt.PASS


def test_nominal_without_tolerance_is_not_checked(tmp_path: Path) -> None:
    rep = make(tmp_path, document([startup(0)]), results.Limits(inertia_nominal_kgm2=160.0))
    c = rep.rows[0].check(rpt.CHECK_INERTIA)
    assert c.outcome == rpt.NOT_CHECKED
    assert "no tolerance" in c.detail


def test_status_not_ok_fails_quality_and_other_checks_are_not_checked(tmp_path: Path) -> None:
    bad = startup(0, status="no_lockup", load_torque_nm=None, inertia_kgm2=None,
                  start_time_s=None, max_belt_accel_m_s2=None)  # fmt: skip
    rep = make(tmp_path, document([bad], max_belt_accel_m_s2=0.3))
    (r,) = rep.rows
    assert r.check(rpt.CHECK_QUALITY).outcome == rpt.FAIL
    assert r.check(rpt.CHECK_QUALITY).detail == "estimate status no_lockup (not ok)"
    assert r.check(rpt.CHECK_BELT).outcome == rpt.NOT_CHECKED
    assert "status no_lockup" in r.check(rpt.CHECK_BELT).detail


def test_quality_fails_on_wide_interval_and_few_observations(tmp_path: Path) -> None:
    wide = startup(0, inertia_ci95_kgm2=[160.0, 174.0], observations=8)  # 14/167 = 8.4 %
    rep = make(tmp_path, document([wide]))
    c = rep.rows[0].check(rpt.CHECK_QUALITY)
    assert c.outcome == rpt.FAIL
    assert "inertia 95% interval 8.38% of value > 5%" in c.detail
    assert "8 observations < 10" in c.detail
    loose = make(
        tmp_path, document([wide]), results.Limits(max_ci_width_pct=10, min_observations=5)
    )
    assert loose.rows[0].check(rpt.CHECK_QUALITY).outcome == rpt.PASS


def test_per_gear_summary_fuses_inertia(tmp_path: Path) -> None:
    doc = document(
        [
            startup(0, inertia_kgm2=166.0, inertia_ci95_kgm2=[165.02, 166.98]),
            startup(1, inertia_kgm2=168.0, inertia_ci95_kgm2=[167.02, 168.98]),
            startup(2, gear=3, inertia_kgm2=148.0),
        ]
    )
    g1, g3 = make(tmp_path, doc).gears
    assert (g1.gear, g1.startups, g3.gear, g3.startups) == (1, 2, 3, 1)
    assert g1.inertia_fused is not None
    assert g1.inertia_fused.value == pytest.approx(167.0)
    assert g1.inertia_std_kgm2 == pytest.approx(math.sqrt(2.0))


# --- loading --------------------------------------------------------------------------------


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InputNotFound, match=r"nope\.json"):
        results.load_result(tmp_path / "nope.json")


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("not json at all", "not an amtlog estimate result (not JSON"),
        ({"hello": 1}, 'not an amtlog estimate result (no "format" field)'),
        ({"format": "other.tool/1"}, "not an amtlog estimate result (format 'other.tool/1')"),
        (
            {"format": "amtlog.estimate/2", "amtlog_version": "9.0"},
            "format amtlog.estimate/2 (written by amtlog 9.0) is not supported",
        ),
        ({"format": "amtlog.estimate/1"}, '"recordings" is missing'),
    ],
)
def test_not_an_estimate_result(tmp_path: Path, content: Any, message: str) -> None:
    p = write(tmp_path, content, "bad.json")
    with pytest.raises(BadInput) as err:
        results.load_result(p)
    assert str(p) in err.value.message
    assert message in err.value.message
    assert "\n" not in err.value.message


def test_minor_version_is_read(tmp_path: Path) -> None:
    doc = document([startup(0)])
    doc["format"] = "amtlog.estimate/1.3"
    assert len(make(tmp_path, doc).rows) == 1


def test_folder_without_estimate_json(tmp_path: Path) -> None:
    with pytest.raises(BadInput, match=r"no estimate\.json"):
        results.load_result(tmp_path)


def test_mix_of_good_and_bad_is_partial(tmp_path: Path) -> None:
    good = write(tmp_path, document([startup(0)]))
    bad = write(tmp_path, "{", "bad.json")
    rep, text = rpt.run([good, bad])
    assert rep.exit_code == ExitCode.PARTIAL
    assert len(rep.rows) == 1
    assert "## Unreadable results" in text
    assert "bad.json" in text


def test_none_good_raises_naming_all(tmp_path: Path) -> None:
    a = write(tmp_path, "{", "a.json")
    b = write(tmp_path, "[]", "b.json")
    with pytest.raises(BadInput, match="none of the 2 results") as err:
        rpt.run([a, b])
    assert "a.json" in err.value.message and "b.json" in err.value.message


def test_estimate_failures_make_the_report_partial(tmp_path: Path) -> None:
    doc = document([startup(0)])
    doc["failed"] = [{"path": "broken.mcap", "error": "broken.mcap: not an MCAP file"}]
    rep = make(tmp_path, doc)
    assert rep.exit_code == ExitCode.PARTIAL
    assert "broken.mcap: not an MCAP file" in rpt.render_markdown(rep)


# --- renderers ------------------------------------------------------------------------------


def test_markdown_rows_as_text(tmp_path: Path) -> None:
    doc = document([startup(0), startup(1, max_belt_accel_m_s2=0.35)], max_belt_accel_m_s2=0.3)
    md = rpt.render_markdown(make(tmp_path, doc))
    lines = md.splitlines()
    assert lines[2] == (
        "**FAIL: 2 start-ups in 1 recording from 1 result, 2 estimated ok, "
        "1 with a failed check (1 failed check)**"
    )
    assert (
        "| run.mcap | 0 | 0.50 | 1 | 1288.0 | [1282.0, 1294.0] | 1913.3 | 167.00 "
        "| [166.00, 168.00] | 66.90 | 224 | 4.90 | 4.40 | 0.200 | – | ok |"
    ) in lines
    assert "| run.mcap | 1 | 1 | **FAIL** | – | – | – | pass | **FAIL** |" in lines
    assert "- run.mcap #1 (gear 1): peak belt acceleration 0.35 m/s² " \
        "> limit 0.3 m/s²" in lines  # fmt: skip
    assert "| 1 | 2 | 2 | 1288.0 | 0.0 | 167.00 | 0.00 | 167.00 |" in md


def test_markdown_escapes_pipes(tmp_path: Path) -> None:
    doc = document([startup(0, warnings=["a|b"])])
    assert "- a\\|b" in rpt.render_markdown(make(tmp_path, doc))


def test_junit_counts(tmp_path: Path) -> None:
    doc = document([startup(0), startup(1, max_belt_accel_m_s2=0.35)], max_belt_accel_m_s2=0.3)
    root = ET.fromstring(rpt.render_junit(make(tmp_path, doc)))
    assert root.get("tests") == str(2 * len(rpt.CHECKS))
    assert root.get("failures") == "1"
    (fail,) = root.iter("failure")
    assert fail.get("message") == "peak belt acceleration 0.35 m/s² > limit 0.3 m/s²"
    assert root.get("skipped") == str(2 * 3)


def test_csv_and_json(tmp_path: Path) -> None:
    rep = make(tmp_path, document([startup(0)], max_belt_accel_m_s2=0.1))
    rows = list(csv.DictReader(io.StringIO(rpt.render_csv(rep))))
    assert rows[0]["inertia_ci95_hi_kgm2"] == "168.0"
    assert rows[0]["check_belt_accel"] == "fail"
    assert rows[0]["check_start_time"] == "not checked"
    assert rows[0]["outcome"] == "fail"
    doc = json.loads(rpt.render_json(rep))
    assert doc["format"] == rpt.REPORT_FORMAT
    assert doc["exit_code"] == 1
    assert doc["counts"]["checks_failed"] == 1
    assert doc["startups"][0]["checks"][0]["limit"] == 0.1
    assert doc["gears"][0]["inertia_fused_kgm2"] == pytest.approx(167.0)


def test_html_without_observations_says_so(tmp_path: Path) -> None:
    page = rpt.render_html(make(tmp_path, document([startup(0)])))
    assert page.startswith("<!DOCTYPE html>")
    assert "no observations.parquet beside the results, so no figures per start-up" in page
    # the summary figures need only the results; a start-up's own figure needs observations
    assert page.count("<img") == 2 and 'alt="summary-1-per-gear"' in page


def test_flagged_figures_are_capped_and_take_each_kind_in_turn(tmp_path: Path) -> None:
    from amtlog.report.plots import MAX_FLAGGED_FIGURES, flagged, selected

    starts = [startup(k, max_belt_accel_m_s2=0.35) for k in range(25)]  # above the limit
    starts += [startup(25 + k, status="no_lockup") for k in range(3)]
    starts += [startup(28 + k, warnings=["rejected 3 samples"]) for k in range(2)]
    starts += [startup(30 + k) for k in range(10)]  # nothing to say
    rep = make(tmp_path, document(starts, max_belt_accel_m_s2=0.3))
    assert len(flagged(rep.rows)) == 30
    got = [r.index for r in selected(rep.rows, "flagged")]
    assert len(got) == MAX_FLAGGED_FIGURES == 12
    # every start-up of the rarer kinds, the most common kind filling the rest, in order
    assert got == sorted(got) and {25, 26, 27, 28, 29} <= set(got)
    assert [k for k in got if k < 25] == list(range(7))
    assert [r.index for r in selected(rep.rows, "all")] == list(range(40))
    assert selected(rep.rows, "none") == []
    page = rpt.render_html(rep)
    assert "Figures for 12 of the 30 start-ups (of 40) that failed a check" in page


def test_html_opens_with_the_summary_figures(tmp_path: Path) -> None:
    page = rpt.render_html(make(tmp_path, document([startup(0), startup(1, gear=2)])))
    assert page.index("All start-ups at a glance") < page.index("<h2>Start-ups</h2>")
    assert page.index('alt="summary-1-per-gear"') < page.index('alt="summary-2-checks"')
