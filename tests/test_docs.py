"""The documented formats against the code (sqlite-utils' tests/test_docs.py is the model).

Every field the code writes into the estimate and fit-clutch documents is described in
docs/json.md and docs/clutch.md, every exit code in docs/exit-codes.md, and nothing is
described there that the code does not write.  A failure names what is missing where.
"""

from __future__ import annotations

import json
import re
from dataclasses import asdict
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from amtlog import results
from amtlog.clutch import fit_points
from amtlog.config import Bed, ClutchCurve, Conveyor
from amtlog.errors import ExitCode
from amtlog.estimate import RecordingEstimate, StartupEstimate

DOCS = Path(__file__).resolve().parent.parent / "docs"


def section(doc: str, heading: str) -> str:
    """The text of the ``## heading...`` section of docs/``doc`` (to the next ``## ``)."""
    text = (DOCS / doc).read_text(encoding="utf-8")
    start = text.index(f"\n## {heading}")
    end = text.find("\n## ", start + 1)
    return text[start : None if end < 0 else end]


def table(text: str) -> dict[str, str]:
    """name -> the rest of its row, for each name in the first cell of a markdown table
    (a cell may name several: ``a, b``), header and rule left out."""
    rows: dict[str, str] = {}
    lines = [ln for ln in text.splitlines() if ln.startswith("|")]
    for ln in lines[2:]:
        first, rest = ln.strip("|").split("|", 1)
        for name in first.split(","):
            rows[name.strip().strip("`")] = rest
    return rows


def example(text: str) -> Any:
    """The section's ```json example, parsed."""
    m = re.search(r"```json\n(.*?)```", text, re.S)
    assert m, "no ```json example"
    return json.loads(m.group(1))


def estimate_document() -> dict[str, Any]:
    st = StartupEstimate(
        index=0, gear=1, status=results.STATUS_OK, method="joint", t_start_s=0.5,
        t_half_engagement_s=3.5, t_lockup_s=4.9,
    )  # fmt: skip
    rec = RecordingEstimate("run.mcap", "joint", (st,), ())
    bed = Bed(conveyor=Conveyor(reducer_ratio=20.0, pulley_diameter_m=1.0))
    return results.estimate_document([rec], bed, None, [("bad.mcap", ValueError("bad"))])


def test_json_md_describes_every_field_of_the_estimate_document() -> None:
    doc = estimate_document()
    rec = doc["recordings"][0]
    written = set(doc) | set(rec) | set(results.STARTUP_FIELDS)
    documented = set(table(section("json.md", "`amtlog estimate --json`")))
    assert not written - documented, f"docs/json.md lacks rows for {sorted(written - documented)}"
    assert not documented - written, f"docs/json.md documents {sorted(documented - written)}"


def test_json_md_example_has_the_documents_shape() -> None:
    doc = estimate_document()
    ex = example(section("json.md", "`amtlog estimate --json`"))

    def same(where: str, got: Any, want: Any) -> None:
        assert list(got) == list(want), f"docs/json.md example, {where}: {list(got)}"

    same("top level", ex, doc)
    same("bed", ex["bed"], doc["bed"])
    same("bed.limits", ex["bed"]["limits"], results.BED_LIMIT_KEYS)
    same("bed.conveyor", ex["bed"]["conveyor"], doc["bed"]["conveyor"])
    same("bed.clutch", ex["bed"]["clutch"], asdict(ClutchCurve()))
    same("a recording", ex["recordings"][0], doc["recordings"][0])
    same("a start-up", ex["recordings"][0]["startups"][0], results.STARTUP_FIELDS)
    same("failed", ex["failed"][0], doc["failed"][0])
    assert ex["format"] == results.ESTIMATE_FORMAT_ID


def test_json_md_lists_every_status() -> None:
    row = table(section("json.md", "`amtlog estimate --json`"))["status"]
    assert set(re.findall(r"`(\w+)`", row)) == set(results.STATUSES)


def _clutch_documents() -> list[dict[str, Any]]:
    x = np.linspace(11.0, 13.0, 6)
    y = ClutchCurve().torque_nm(x)
    points = results.clutch_points_document(fit_points(x, y, friction=0.25), 0.0)
    fit = fit_points(x, y)
    # the recordings document from stand-ins with the attributes it reads: a real one takes a
    # simulated week of recordings (tests/test_clutch_recordings.py checks its numbers)
    kiss = SimpleNamespace(
        t_kiss_s=1.0, kiss_point_mm=10.1, kiss_point_ci95_mm=(10.0, 10.2), wear_offset_mm=0.1,
        onset_mm=10.2, first_reading_mm=10.3, ramp_mm_s=0.5, drag_nm=0.4, inertia_kgm2=0.13,
        rmse_rpm=2.0,
    )  # fmt: skip
    rec = SimpleNamespace(
        path="a.mcap", t_offset_s=0.0, duration_s=60.0, startup_offset=0, startups=2,
        kiss_tests=SimpleNamespace(tests=(kiss,), startups_before=(0,)), torque_fit=fit,
        torque_startups=(0, 1),
    )  # fmt: skip
    wear = SimpleNamespace(
        path="a.mcap", source="kiss-test", t_s=1.0, startups=0, kiss_point_mm=10.1,
        kiss_point_ci95_mm=(10.0, 10.2), wear_offset_mm=0.1,
    )  # fmt: skip
    trend = SimpleNamespace(
        points=2, offset_mm_per_s=1e-6, offset_at_t0_mm=0.1, offset_mm_per_startup=None,
        offset_at_start0_mm=None, limit_mm=None, t_limit_s=None, startups_limit=None,
    )  # fmt: skip
    res: Any = SimpleNamespace(
        curve=ClutchCurve(), kiss_point_mm=10.1, kiss_point_ci95_mm=(10.0, 10.2),
        wear_offset_mm=0.1, fit=fit, recordings=(rec,), wear=(wear,), trend=trend,
        torque_points="slipping", warnings=(), source="kiss-test",
    )  # fmt: skip
    return [points, results.clutch_recordings_document(res)]


def test_clutch_md_describes_every_field_of_the_fit_clutch_documents() -> None:
    rows = table(section("clutch.md", "Outputs"))
    points, recs = _clutch_documents()
    written = set(points) | set(recs)
    assert not written - set(rows), f"docs/clutch.md lacks rows for {sorted(written - set(rows))}"
    assert not set(rows) - written, f"docs/clutch.md documents {sorted(set(rows) - written)}"
    for key in ("tests", "recordings", "wear", "trend"):
        inner = recs[key][0] if isinstance(recs[key], list) else recs[key]
        if key == "recordings":
            inner = {**inner, **inner["torque_fit"]}
        named = set(re.findall(r"\w+", rows[key]))
        missing = set(inner) - named
        assert not missing, f"docs/clutch.md, row {key!r}, does not name {sorted(missing)}"


def test_exit_codes_md_has_every_exit_code_and_no_other() -> None:
    text = (DOCS / "exit-codes.md").read_text(encoding="utf-8")
    rows = re.findall(r"^\|\s*(\d+)\s*\|\s*(\w+)\s*\|", text, re.M)
    documented = {(int(code), name) for code, name in rows}
    want = {(int(c), c.name) for c in ExitCode} | {(130, "interrupted")}
    assert documented == want, f"docs/exit-codes.md: {documented ^ want}"


@pytest.mark.parametrize("name", ["json.md", "clutch.md", "exit-codes.md"])
def test_docs_name_the_module_that_owns_the_format(name: str) -> None:
    text = (DOCS / name).read_text(encoding="utf-8")
    owner = "amtlog/errors.py" if name == "exit-codes.md" else "amtlog/results.py"
    assert owner in text, f"docs/{name} does not say that {owner} owns the format"
