"""The start-up table as plain text: the same cells as the rich table, aligned."""

from __future__ import annotations

from pathlib import Path

from amtlog.config import load_bed
from amtlog.estimate import RecordingEstimate
from amtlog.pipeline import estimate_file
from amtlog.tables import COLUMNS, startup_rows, startups_text


def test_plain_table_has_every_cell_aligned_under_its_heading(samples: Path) -> None:
    est = estimate_file(str(samples / "new_clutch.mcap"), load_bed(samples / "bed.toml"), "joint")
    lines = startups_text([est]).splitlines()
    assert lines[0] == "Start-ups" and "inertia (kg·m²)" in lines[1] and len(lines) == 3 + 3
    rows = startup_rows([est])
    head = lines[1]
    for k, (name, just) in enumerate(COLUMNS):
        if just == "right":  # right-aligned cells end where their heading ends
            end = head.index(name) + len(name)
            for line, row in zip(lines[3:], rows, strict=True):
                assert line[:end].endswith(row[k]), (name, line)


def test_plain_table_says_when_there_is_nothing() -> None:
    text = startups_text([RecordingEstimate("x.mcap", "joint", (), ())])
    assert text.splitlines()[-1] == "no start-up found"
