"""The report's cross-gear consistency check (issue 11 item 5): known answers first, then a
clutch curve that is off in a simulated recording, through estimate and report."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import pytest
from click.testing import CliRunner

from amtlog.cli import cli
from amtlog.report.crossgear import Z_LIMIT, cross_gear, transmission_of

RATIOS = {1: 14.28, 2: 10.62, 3: 7.87}
J_OUT, J_IN = 140.0, 0.135


@dataclass(frozen=True)
class Row:
    gear: int
    inertia_kgm2: float | None
    inertia_ci95_kgm2: tuple[float, float] | None
    status: str = "ok"
    model_mismatch: bool | None = False


def _rows(scale: float = 1.0, sd: float = 0.2) -> list[Row]:
    out = []
    for g, i in RATIOS.items():
        j = scale * (J_OUT + J_IN * i * i)
        out += [Row(g, j, (j - 1.96 * sd, j + 1.96 * sd)) for _ in range(2)]
    return out


def test_consistent_gears_pass_and_the_split_is_recovered() -> None:
    c = cross_gear("r.json", _rows(), RATIOS, J_IN)
    assert c.passed and len(c.pairs) == 3
    assert all(abs(p.z) < 1e-6 for p in c.pairs)
    assert c.free_fit is not None and c.free_fit.input_ci95_kgm2 is not None
    assert c.free_fit.output_kgm2 == pytest.approx(J_OUT, rel=1e-9)
    assert c.free_fit.input_kgm2 == pytest.approx(J_IN, rel=1e-9)
    assert c.fixed_fit is not None and c.fixed_fit.output_kgm2 == pytest.approx(J_OUT)


def test_a_clutch_curve_ten_percent_off_fails_and_names_the_suspects() -> None:
    c = cross_gear("r.json", _rows(scale=1.1), RATIOS, J_IN)
    assert not c.passed
    worst = max(c.pairs, key=lambda p: abs(p.z))
    assert abs(worst.z) > Z_LIMIT
    assert "clutch curve" in worst.detail() and "efficiency" in worst.detail()


def test_flagged_or_failed_start_ups_do_not_count_and_no_input_inertia_is_no_check() -> None:
    rows = [*_rows(), Row(1, 500.0, (499.0, 501.0), model_mismatch=True)]
    rows.append(Row(2, None, None, status="fit_failed"))
    assert cross_gear("r.json", rows, RATIOS, J_IN).passed
    c = cross_gear("r.json", _rows(scale=1.1), RATIOS, None)
    assert c.pairs == () and "input_inertia_kgm2" in c.note


def test_the_transmission_is_read_from_the_documents_bed() -> None:
    bed = {"transmission": {"ratios": {"1": 14.28, "x": 1}, "input_inertia_kgm2": 0.135}}
    assert transmission_of(bed) == ({1: 14.28}, 0.135)
    assert transmission_of({"transmission": {"input_inertia_kgm2": True}}) == ({}, None)
    assert transmission_of(None) == ({}, None)


def _run(*args: str) -> tuple[int, str]:
    r = CliRunner().invoke(cli, list(args), catch_exceptions=False)
    return r.exit_code, r.stdout


@pytest.mark.parametrize(
    ("departure", "fails"),
    [([], False), (["--clutch-scale", "1.10"], True), (["--kiss-offset-mm", "0.15"], True)],
)
def test_report_fails_a_recording_made_with_the_clutch_curve_off(
    tmp_path: Path, departure: list[str], fails: bool
) -> None:
    rec, bed, res = tmp_path / "r.mcap", tmp_path / "bed.toml", tmp_path / "r.json"
    code, _ = _run(
        "simulate", str(rec), "--startups", "6", "--gears", "1,3", "--seed", "3",
        "--bed-out", str(bed), *departure,
    )  # fmt: skip
    assert code == 0
    code, out = _run("estimate", str(rec), "--bed", str(bed), "--json")
    assert code == 0
    res.write_text(out)
    code, out = _run("report", str(res), "--format", "json")
    doc = json.loads(out)
    (cg,) = doc["cross_gear"]
    assert [p["outcome"] for p in cg["pairs"]] == ["fail" if fails else "pass"]
    assert code == (1 if fails else 0)
    code, xml = _run("report", str(res), "--format", "junit")
    assert ("cross_gear" in xml) and (("<failure" in xml) == fails)
