"""The commands of README.md and docs/walkthrough.md run as written, so they cannot rot; the
glossary explains every table heading the code prints; troubleshooting covers the errors.

Each ```sh block is split into commands (a line, or a here-document through its EOF) and run
by the shell in one temporary folder holding a copy of samples/, in order; a command ending
in ``# exit N`` must exit N, any other 0, and none may print a traceback.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from amtlog.report import CHECK_TITLES, GEAR_HEADER, LIMITS_HEADER, STARTUP_HEADER
from amtlog.tables import QUANTITY_COLUMNS, STARTUP_COLUMNS, WEAR_COLUMNS, Column, quantity_rows

ROOT = Path(__file__).resolve().parent.parent
EXIT = re.compile(r"#\s*exit\s+(\d+)\s*$")


def sh_commands(markdown: str) -> list[tuple[str, int]]:
    """(command, expected exit code) of every ```sh block, in order."""
    out: list[tuple[str, int]] = []
    for block in re.findall(r"^```sh\n(.*?)^```", markdown, re.M | re.S):
        lines = block.splitlines()
        k = 0
        while k < len(lines):
            line = lines[k]
            k += 1
            if not line.strip() or line.lstrip().startswith("#"):
                continue
            cmd = [line]
            here = re.search(r"<<-?'?(\w+)'?", line)
            if here:
                while k < len(lines):
                    cmd.append(lines[k])
                    k += 1
                    if lines[k - 1].strip() == here.group(1):
                        break
            m = EXIT.search(line)
            out.append(("\n".join(cmd), int(m.group(1)) if m else 0))
    return out


def _run_all(doc: Path, tmp_path: Path) -> None:
    shutil.copytree(ROOT / "samples", tmp_path / "samples")
    env = dict(os.environ)
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    commands = sh_commands(doc.read_text(encoding="utf-8"))
    assert len(commands) >= 5, doc
    for cmd, code in commands:
        r = subprocess.run(
            cmd, shell=True, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600
        )
        assert r.returncode == code, (doc.name, cmd, r.returncode, r.stderr[-2000:])
        assert "Traceback" not in r.stderr, (cmd, r.stderr[-2000:])


def test_sh_blocks_are_split_into_commands() -> None:
    md = "text\n```sh\na --x  # exit 3\n\ncat > f <<'EOF'\n[t]\nk = 1\nEOF\nb\n```\n"
    assert sh_commands(md) == [("a --x  # exit 3", 3), ("cat > f <<'EOF'\n[t]\nk = 1\nEOF", 0),
                               ("b", 0)]  # fmt: skip


@pytest.mark.parametrize("doc", ["README.md", "docs/walkthrough.md"])
def test_documented_commands_run(doc: str, tmp_path: Path) -> None:
    _run_all(ROOT / doc, tmp_path)


def test_walkthrough_ends_at_a_gate(tmp_path: Path) -> None:
    cmds = sh_commands((ROOT / "docs/walkthrough.md").read_text(encoding="utf-8"))
    text = "\n".join(c for c, _ in cmds)
    # from an unknown recording (renamed header), through a bed template, to a failing gate
    assert "amtlog simulate" in text and "--bed-template" in text and "--format junit" in text
    assert any(code == 1 and "amtlog report" in c for c, code in cmds)
    assert any(code == 6 and "amtlog info" in c for c, code in cmds)


def _glossary_headings() -> set[str]:
    text = (ROOT / "docs/glossary.md").read_text(encoding="utf-8")
    return set(re.findall(r"`([^`]+)`", text))


def test_glossary_explains_every_heading() -> None:
    doc = {"coefficients": [1.0, 2.0, 3.0], "kiss_point_mm": 10.0, "kiss_point_ci95_mm": None,
           "wear_offset_mm": 0.0, "rmse_nm": 1.0, "points": 3}  # fmt: skip
    columns: list[Column[Any]] = [*STARTUP_COLUMNS, *WEAR_COLUMNS, *QUANTITY_COLUMNS]
    printed = [c.heading for c in columns]
    printed += [q for q, _ in quantity_rows(doc, "points")[:-1]]
    printed += [*STARTUP_HEADER, *GEAR_HEADER, *LIMITS_HEADER, *CHECK_TITLES.values(), "result"]
    printed += ["channel", "source", "unit", "samples", "rate (Hz)", "gaps", "longest gap (s)"]
    missing = sorted(set(printed) - _glossary_headings())
    assert not missing, f"docs/glossary.md lacks {missing}"


def test_troubleshooting_covers_the_errors() -> None:
    text = (ROOT / "docs/troubleshooting.md").read_text(encoding="utf-8")
    for phrase in (
        "required channels", "[channels.output_speed]", "no 'time' column", "a TOML file",
        "an MCAP recording, not an amtlog estimate result", "Did you mean", "amtlog: aborted",
        "--wide", "too short to mean much", "another amtlog run",
    ):  # fmt: skip
        assert phrase in text, phrase
