"""The MCAP repository's own conformance files (tests/data/conformance/, MIT licence; see its
README.md): every writer option of the official writer -- chunked or not, with or without
message, chunk, attachment and metadata indexes, statistics, summary offsets, repeated
schemas and channels -- on files without the AMT channels.  ``amtlog info`` describes each
as the file's own record list says (topics, message counts); ``estimate`` refuses each with
the missing-channel error (exit 6) naming the file; neither prints a traceback or exits 70."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
from test_formats import amtlog_cli as _amtlog

CONFORMANCE = Path(__file__).resolve().parent / "data" / "conformance"
MANIFEST: dict[str, dict[str, object]] = json.loads((CONFORMANCE / "manifest.json").read_text())[
    "files"
]
BED = Path(__file__).resolve().parent.parent / "samples" / "bed.toml"


def test_the_files_are_the_official_bytes() -> None:
    """Each file is the one in the MCAP repository (its Git LFS sha256), and each is listed."""
    assert sorted(p.name for p in CONFORMANCE.glob("*.mcap")) == sorted(MANIFEST)
    for name, m in MANIFEST.items():
        assert hashlib.sha256((CONFORMANCE / name).read_bytes()).hexdigest() == m["sha256"]
    features = {f for m in MANIFEST.values() for f in m["features"]}  # type: ignore[attr-defined]
    assert features == {"ch", "chx", "mx", "st", "sum", "rch", "rsh", "ax", "mdx"}


@pytest.mark.parametrize("name", sorted(MANIFEST))
def test_info_and_estimate_on_a_conformance_file(
    name: str, capsys: pytest.CaptureFixture[str]
) -> None:
    p = CONFORMANCE / name
    code, out, err = _amtlog(["info", str(p), "--json"], capsys)
    assert code == 6, err  # described, and without the channels amtlog needs
    assert "Traceback" not in err and "internal error" not in err
    doc = json.loads(out)["files"][0]
    assert doc["format"] == "mcap"
    got = {t["topic"]: t["messages"] for t in doc["contents"]["topics"]}
    assert got == MANIFEST[name]["topics"]
    for t in doc["contents"]["topics"]:  # the encoding is "a" or "text": said, not guessed
        assert t["fields"] == [] and "is not one amtlog reads" in t["note"]
    code, out, err = _amtlog(["estimate", str(p), "--bed", str(BED)], capsys)
    assert code == 6, err
    first = err.splitlines()[0]
    assert first.startswith(f"amtlog: error: {p}: required channels motor_speed, input_speed")
    where = "topics: example" if MANIFEST[name]["topics"] else "the file has no topic"
    assert where in first
