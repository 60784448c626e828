"""Tables never cut a number: rendered to fixed widths, every value shown is whole, the
columns left out are named, and piped (plain) output has every column."""

from __future__ import annotations

import doctest
import json
import re
from io import StringIO
from pathlib import Path

import pytest
from click.testing import CliRunner
from rich.console import Console

import amtlog.fmt
from amtlog.cli import cli
from amtlog.config import load_bed
from amtlog.estimate import RecordingEstimate, StartupEstimate
from amtlog.pipeline import estimate_file
from amtlog.tables import (
    STARTUP_COLUMNS,
    WEAR_COLUMNS,
    plain_text,
    rich_tables,
    startup_rows,
    startups_table,
    startups_text,
)

WIDTHS = (80, 120)


@pytest.fixture(scope="module")
def sample_estimate(samples: Path) -> RecordingEstimate:
    return estimate_file(str(samples / "new_clutch.mcap"), load_bed(samples / "bed.toml"), "joint")


def _render(renderable: object, width: int) -> str:
    buf = StringIO()
    Console(file=buf, width=width, soft_wrap=False).print(renderable)
    return buf.getvalue()


def _caption_names(text: str) -> str:
    # the caption may wrap over lines: join them to find the column names it lists
    return " ".join(text.split("not shown:", 1)[1].split()) if "not shown:" in text else ""


def _check_whole(text: str, width: int, results: list[RecordingEstimate]) -> None:
    assert "…" not in text
    assert max(len(line) for line in text.splitlines()) <= width
    dropped = _caption_names(text)
    for (_, s), cells in zip(
        [(r.path, s) for r in results for s in r.startups], startup_rows(results), strict=True
    ):
        for col, cell in zip(STARTUP_COLUMNS, cells, strict=True):
            if col.heading == "recording":
                continue
            if col.heading in dropped:
                assert col.priority > 0, col.heading
                continue
            # the whole value, bounded by what is not part of a number
            pat = r"(?<![\d.\-\[])" + re.escape(cell) + r"(?![\d.\]])"
            assert re.search(pat, text), (width, col.heading, cell, s.index)


@pytest.mark.parametrize("width", WIDTHS)
def test_start_up_table_fits_and_shows_every_value_whole(
    sample_estimate: RecordingEstimate, width: int
) -> None:
    results = [
        sample_estimate,
        RecordingEstimate("other.csv", "joint", sample_estimate.startups, ()),
    ]
    table, needed = startups_table(results, width)
    assert needed <= width
    text = _render(table, width)
    _check_whole(text, width, results)
    assert "Start-ups in new_clutch.mcap" in text and "Start-ups in other.csv" in text
    # what is left out is named, with the way to see it
    if _caption_names(text):
        assert "--wide or --json" in _caption_names(text)
    full = startups_table(results, None)[1]
    assert ("not shown" in text) == (full > width)


def test_wide_table_has_every_column(sample_estimate: RecordingEstimate) -> None:
    table, needed = startups_table([sample_estimate], None)
    text = _render(table, needed)
    assert "not shown" not in text and "paper RLS" in text and "obs" in text
    _check_whole(text, needed, [sample_estimate])


def test_a_terminal_too_narrow_for_a_table_gets_one_block_per_start_up() -> None:
    s = StartupEstimate(
        index=7, gear=2, status="ok", method="joint", t_start_s=1.0, t_half_engagement_s=2.0,
        t_lockup_s=3.0, load_torque_nm=123456.7, load_torque_ci95_nm=(123000.1, 123999.9),
        inertia_kgm2=98765.43, inertia_ci95_kgm2=(98000.0, 99000.0), observations=12,
    )  # fmt: skip
    results = [RecordingEstimate("x.mcap", "joint", (s,), ())]
    for width in (40, 60):
        table, _ = startups_table(results, width)
        text = _render(table, width)
        _check_whole(text, width, results)
        assert "[123000.1, 123999.9]" in text


def test_interval_ends_never_round_to_the_same_number() -> None:
    assert amtlog.fmt.interval((10.2962, 10.3021), 1) == "[10.296, 10.302]"
    assert amtlog.fmt.interval((1283.04, 1288.96), 1) == "[1283.0, 1289.0]"
    assert amtlog.fmt.interval(None, 1) == "–"
    assert doctest.testmod(amtlog.fmt).failed == 0


def test_plain_table_has_every_cell_aligned_under_its_heading(
    sample_estimate: RecordingEstimate,
) -> None:
    lines = startups_text([sample_estimate]).splitlines()
    assert lines[0] == "Start-ups" and "inertia (kg·m²)" in lines[1] and len(lines) == 3 + 3
    rows = startup_rows([sample_estimate])
    head = lines[1]
    for k, col in enumerate(STARTUP_COLUMNS):
        if col.justify == "right":  # right-aligned cells end where their heading ends
            end = head.index(col.heading) + len(col.heading)
            for line, row in zip(lines[3:], rows, strict=True):
                assert line[:end].endswith(row[k]), (col.heading, line)


def test_plain_table_says_when_there_is_nothing() -> None:
    text = startups_text([RecordingEstimate("x.mcap", "joint", (), ())])
    assert text.splitlines()[-1] == "no start-up found"


def test_piped_estimate_has_every_column_whole(samples: Path) -> None:
    res = CliRunner().invoke(
        cli, ["estimate", str(samples / "new_clutch.mcap"), "--bed", str(samples / "bed.toml")]
    )
    assert res.exit_code == 0, res.output
    assert "…" not in res.output
    for col in STARTUP_COLUMNS:
        assert col.heading in res.output.splitlines()[1]


WEAR = [
    {
        "path": "nightly/2026-12-14-long-name-of-a-bed.mcap",
        "source": "kiss-test",
        "t_s": 37.6,
        "startups_before": 1203,
        "kiss_point_mm": 10.2991,
        "kiss_point_ci95_mm": [10.2962, 10.3021],
        "wear_offset_mm": 0.2991,
    },
    {
        "path": "nightly/2026-12-15-long-name-of-a-bed.mcap",
        "source": "clutch_torque",
        "t_s": 86437.6,
        "startups_before": 2406,
        "kiss_point_mm": 10.3512,
        "kiss_point_ci95_mm": None,
        "wear_offset_mm": 0.3512,
    },
]


@pytest.mark.parametrize("width", [*WIDTHS, 60])
def test_wear_table_fits_and_shows_every_value_whole(width: int) -> None:
    tables, f = rich_tables([("wear offset", WEAR)], WEAR_COLUMNS, width, "--json")
    text = _render(tables[0], width)
    assert "…" not in text and f.width <= width
    assert max(len(line) for line in text.splitlines()) <= width
    dropped = _caption_names(text)
    for w in WEAR:
        for col in WEAR_COLUMNS:
            cell = col.cell(w)
            if col.heading in dropped:
                continue
            assert cell in text, (width, col.heading, cell)
    assert "[10.296, 10.302]" in text  # the interval on one line, its ends apart


def test_piped_wear_table_has_every_column() -> None:
    text = plain_text("wear offset", WEAR_COLUMNS, WEAR, "none")
    head = text.splitlines()[1]
    assert all(c.heading in head for c in WEAR_COLUMNS)
    assert "2026-12-14-long-name-of-a-bed.mcap" in text and "[10.296, 10.302]" in text


def test_fit_clutch_piped_output_is_whole(samples: Path) -> None:
    args = ["fit-clutch", str(samples / "worn_clutch.mcap"), "--bed", str(samples / "bed.toml")]
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 0, res.output
    assert "…" not in res.output and "worn_clutch.mcap" in res.output
    doc = json.loads(CliRunner().invoke(cli, [*args, "--json"]).output)
    lo, hi = doc["kiss_point_ci95_mm"]
    assert amtlog.fmt.interval((lo, hi), 3) in res.output
    assert amtlog.fmt.interval((lo, hi), 3) != f"[{lo:.1f}, {hi:.1f}]"


@pytest.mark.parametrize("width", [60, *WIDTHS])
def test_info_channel_table_fits_and_keeps_names_whole(samples: Path, width: int) -> None:
    from amtlog.cli.info_cmd import describe
    from amtlog.config import Bed
    from amtlog.io.ingest import load_recording
    from amtlog.tables import CHANNEL_COLUMNS

    doc = describe(load_recording(samples / "new_clutch.mcap", Bed()), Bed())
    tables, _ = rich_tables([("", doc["channels"])], CHANNEL_COLUMNS, width, "--json")
    text = _render(tables[0], width)
    assert "…" not in text and max(len(line) for line in text.splitlines()) <= width
    dropped = _caption_names(text)
    for c in doc["channels"]:
        for col in CHANNEL_COLUMNS:
            if col.heading not in dropped:
                assert col.cell(c) in text, (width, col.heading)
    assert "clutch_position" in text
