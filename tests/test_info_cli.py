"""`amtlog info`: table, --json document, errors and exit codes, without a shell."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner
from mcap.writer import Writer

from amtlog.cli import cli, main
from amtlog.errors import ExitCode

T0 = 1_700_000_000_000_000_000
MS = 1_000_000


def write_mcap(path: Path, n: int = 300) -> Path:
    with path.open("wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("msg", "jsonschema", b"{}")
        sp = w.register_channel("/tcu/speeds", "json", sid)
        cl = w.register_channel("/tcu/clutch", "json", sid)
        ge = w.register_channel("/tcu/gear", "json", sid)
        w.add_message(ge, T0, json.dumps({"gear": 0}).encode(), T0)
        for i in range(n):
            t = T0 + i * 10 * MS
            msg: dict[str, Any] = {"motor_speed": 1480.0, "input_speed": 0.0, "output_speed": 0.0}
            w.add_message(sp, t, json.dumps(msg).encode(), t)
            w.add_message(cl, t + 3 * MS, json.dumps({"clutch_position": 5.0}).encode(), t + 3 * MS)
        w.finish()
    return path


def write_csv(path: Path) -> Path:
    rows = [f"{i * 0.01:.2f},1480,0,0,5,0" for i in range(100)]
    path.write_text(
        "time,motor_speed,input_speed,output_speed,clutch_position,gear\n" + "\n".join(rows) + "\n"
    )
    return path


def test_json_document(tmp_path: Path) -> None:
    p = write_mcap(tmp_path / "r.mcap")
    r = CliRunner().invoke(cli, ["info", str(p), "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["errors"] == []
    (f,) = doc["files"]
    assert f["format"] == "mcap"
    assert f["duration_s"] == pytest.approx(2.99)
    chans = {c["name"]: c for c in f["channels"]}
    assert chans["clutch_position"]["source"] == "/tcu/clutch/clutch_position"
    assert chans["motor_speed"]["rate_hz"] == pytest.approx(100.0)
    assert chans["gear"]["samples"] == 1
    assert chans["gear"]["rate_hz"] is None or chans["gear"]["rate_hz"] == 0.0
    assert f["message_counts"] == {"/tcu/gear": 1, "/tcu/speeds": 300, "/tcu/clutch": 300}
    assert f["summary"]["message_count"] == 601
    try:
        import amtlog.segment  # noqa: F401
    except ImportError:
        assert "startups" not in f
    else:
        assert isinstance(f["startups"], list)


def test_table_on_csv(tmp_path: Path) -> None:
    p = write_csv(tmp_path / "r.csv")
    r = CliRunner().invoke(cli, ["info", str(p)])
    assert r.exit_code == 0, r.output
    for name in ("motor_speed", "input_speed", "output_speed", "clutch_position", "gear"):
        assert name in r.stdout
    assert "0.990 s" in r.stdout


def test_warnings_go_to_stderr(tmp_path: Path) -> None:
    p = write_csv(tmp_path / "r.csv")
    p.write_text(p.read_text() + "1.00,abc,0,0,5,0\n")
    r = CliRunner().invoke(cli, ["info", str(p), "--json"])
    assert r.exit_code == 0
    assert "dropped 1 rows" in r.stderr
    assert json.loads(r.stdout)["files"][0]["warnings"]


def test_several_files_one_bad_is_partial(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    good = write_mcap(tmp_path / "good.mcap")
    with pytest.raises(SystemExit) as e:
        main(["info", str(good), str(tmp_path / "gone.mcap"), "--json"])
    assert e.value.code == int(ExitCode.PARTIAL)
    out, err = capsys.readouterr()
    doc = json.loads(out)
    assert len(doc["files"]) == 1
    assert doc["errors"][0]["exit_code"] == int(ExitCode.NOT_FOUND)
    assert "gone.mcap" in err


@pytest.mark.parametrize(
    ("content", "name", "code"),
    [
        (None, "missing.mcap", ExitCode.NOT_FOUND),
        (b"not an mcap at all", "fake.mcap", ExitCode.BAD_INPUT),
        (b"", "empty.csv", ExitCode.BAD_INPUT),
        (b"time,motor_speed\n0,1\n", "short.csv", ExitCode.MISSING_CHANNEL),
    ],
)
def test_errors_are_one_line_with_exit_code_and_hints_indented(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: bytes | None, name: str, code: int
) -> None:
    p = tmp_path / name
    if content is not None:
        p.write_bytes(content)
    with pytest.raises(SystemExit) as e:
        main(["info", str(p)])
    assert e.value.code == int(code)
    err = capsys.readouterr().err
    # one line names the file and the fault; what to do about it may follow, indented
    first, *hint = err.splitlines()
    assert first.startswith("amtlog: error: ") and name in first and "Traceback" not in err
    assert all(line.startswith("  ") for line in hint)


def test_help_has_examples() -> None:
    r = CliRunner().invoke(cli, ["info", "--help"])
    assert r.exit_code == 0
    assert "Examples:" in r.output and "amtlog info run.mcap" in r.output


def test_the_contents_table_folds_long_values_instead_of_cutting_them() -> None:
    import io

    from rich.console import Console

    from amtlog.cli.info_cmd import _render_contents

    topic = "/some/very/long/topic/name/for/the/transmission/speeds"
    contents = {
        "format": "mcap",
        "topics": [
            {
                "topic": topic, "message_encoding": "json", "schema": "a.b.Speeds",
                "schema_encoding": "jsonschema", "messages": 100, "rate_hz": 100.0,
                "fields": [{"name": "motor_speed_measured_value", "type": "number"}],
            }
        ],
    }  # fmt: skip
    out = io.StringIO()
    _render_contents(Console(file=out, width=60, color_system=None), contents)
    text = out.getvalue()
    assert "…" not in text
    # every value whole once the folds are undone, column by column
    first_col = "".join(line.split("│")[0].strip() for line in text.splitlines() if "│" in line)
    assert topic in first_col


def test_the_bed_template_never_overwrites_the_bed_it_was_given(
    samples: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import shutil

    from amtlog.cli import main

    bed = tmp_path / "bed.toml"
    shutil.copy(samples / "bed.toml", bed)
    before = bed.read_bytes()
    args = ["info", str(samples / "new_clutch.mcap"), "--bed", str(bed), "--bed-template", str(bed)]
    with pytest.raises(SystemExit) as exc:
        main(args)
    assert exc.value.code == 4
    assert "the template would overwrite it" in capsys.readouterr().err
    assert bed.read_bytes() == before
