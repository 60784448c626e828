"""Every value is checked where it enters: one absurd time, value, key or record in an input
ends in one line naming the file (a warning, or an error with its documented exit code),
never an internal error, a hang or a grid allocated from the absurd value (issue 17).

The cases are those a fuzz campaign found; each runs through the real CLI (``main``).
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
from pathlib import Path

import pytest
from inputs import (
    BED,
    CSV,
    MCAP,
    Mutation,
    bed_with,
    csv_lines,
    csv_with,
    rewrite_mcap,
    set_field,
    set_log_time,
)

from amtlog.align import MAX_GRID_STEPS
from amtlog.cli import main
from amtlog.errors import ExitCode


def _changed(m: Mutation, i: int, topic: str, lt: int, data: bytes) -> bytes:
    """The message's bytes after ``m`` (unchanged where ``m`` leaves it)."""
    got = m(i, topic, lt, data)
    return data if got is None else got[1]


def amtlog(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as e:
        main(args)
    out = capsys.readouterr()
    code = e.value.code
    return (code if isinstance(code, int) else 0), out.out, out.err


def lines_of(err: str) -> list[str]:
    """The message lines on stderr (an error's hint, indented under it, left out)."""
    got = [line for line in err.strip().splitlines() if not line.startswith("  ")]
    for line in got:
        assert line.startswith(("amtlog: warning: ", "amtlog: error: ")), line
    return got


def estimate(
    path: Path, capsys: pytest.CaptureFixture[str], bed: Path = BED
) -> tuple[int, dict, str]:  # type: ignore[type-arg]
    code, out, err = amtlog(["estimate", str(path), "--bed", str(bed), "--json"], capsys)
    assert "Traceback" not in err and "internal error" not in err
    return code, (json.loads(out) if out.strip() else {}), err


# --- times ------------------------------------------------------------------------------------


@pytest.mark.parametrize("t", ["1e8", "1e17", "1e300", "-1e300"])
def test_one_absurd_csv_time_is_dropped_naming_the_line(
    t: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    f = csv_with(tmp_path / "t.csv", 501, "time", t)
    code, doc, err = estimate(f, capsys)
    assert code == 0
    # the start-ups all survive: the rows after the absurd one are not dropped with it
    assert len(doc["recordings"][0]["startups"]) == 3
    if not t.startswith("-"):
        (note,) = [w for w in lines_of(err) if "line 501" in w]
        assert str(f) in note and f"{MAX_GRID_STEPS} steps" in note


def test_absurd_csv_time_in_info_does_not_allocate_a_grid(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    f = csv_with(tmp_path / "t.csv", 501, "time", "1e8")
    code, out, _err = amtlog(["info", str(f), "--bed", str(BED), "--json"], capsys)
    assert code == 0
    assert json.loads(out)["files"][0]["duration_s"] < 40


@pytest.mark.parametrize("lt", [2**63 - 1, 2**64 - 1, 2**63])
def test_absurd_log_time_is_dropped(
    lt: int, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    f = rewrite_mcap(tmp_path / "lt.mcap", set_log_time(800, lt))
    code, doc, err = estimate(f, capsys)
    assert code == 0 and len(doc["recordings"][0]["startups"]) == 3
    assert any("dropped 1 samples more than" in w and str(f) in w for w in lines_of(err))
    code, out, err = amtlog(["info", str(f), "--bed", str(BED), "--json"], capsys)
    assert code == 0 and json.loads(out)["files"][0]["duration_s"] < 40


def test_hang_and_memory_in_a_subprocess(tmp_path: Path) -> None:
    """The cases that hung (1e300: a loop whose step stopped changing) or allocated 74 GiB
    (1e8), in a process limited to 2 GiB of address space and 60 s."""
    for t in ("1e300", "1e8"):
        f = csv_with(tmp_path / f"t{t}.csv", 501, "time", t)

        def limit() -> None:
            resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))

        r = subprocess.run(
            [sys.executable, "-m", "amtlog", "estimate", str(f), "--bed", str(BED)],
            capture_output=True,
            text=True,
            timeout=60,
            preexec_fn=limit,
        )
        assert r.returncode == 0, r.stderr


# --- values -----------------------------------------------------------------------------------


@pytest.mark.parametrize("value", ['"abc"', '""', "{}", "[]", "true", "1e400"])
def test_non_numeric_payload_value_is_skipped(
    value: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # a message that is not JSON at all as well: the batch then takes the per-line parser
    bad_json = set_field(900, "clutch_position", "}")
    # one mutation for the whole file: it counts the messages it has seen
    motor = set_field(800, "motor_speed", value)
    f = rewrite_mcap(
        tmp_path / "v.mcap", lambda i, t, lt, d: bad_json(i, t, lt, _changed(motor, i, t, lt, d))
    )
    code, doc, err = estimate(f, capsys)
    assert code == 0 and len(doc["recordings"][0]["startups"]) == 3, err
    (note,) = [w for w in lines_of(err) if "not finite numbers" in w]
    assert str(f) in note and "topic /tcu/speeds field motor_speed: 1 values" in note
    assert "messages are not valid JSON" in err  # the line that is no JSON, apart


@pytest.mark.parametrize("command", ["estimate", "info"])
@pytest.mark.parametrize("value", ['"abc"', "[]", "NaN", "null"])
def test_non_numeric_payload_values_are_counted(
    command: str, value: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Every 7th input_speed junk: the warning counts exactly those, for the file, topic
    and field, whether the file is read in blocks (estimate) or whole (info); a JSON null is
    an absent value, not junk."""
    done = [0]

    def every_7th(i: int, topic: str, lt: int, data: bytes) -> tuple[int, bytes] | None:
        obj = json.loads(data)
        if "input_speed" not in obj or i % 7:
            return lt, data
        done[0] += 1
        obj["input_speed"] = "@@"
        return lt, json.dumps(obj).replace('"@@"', value).encode()

    f = rewrite_mcap(tmp_path / "v.mcap", every_7th)
    code, _out, err = amtlog([command, str(f), "--bed", str(BED), "--json"], capsys)
    assert code == 0, err
    notes = [w for w in lines_of(err) if "not finite numbers" in w]
    if value == "null":
        assert not notes
        return
    (note,) = notes
    assert done[0] > 100
    assert f"{f}: topic /tcu/speeds field input_speed: {done[0]} values" in note, note


def test_csv_gear_beyond_integers_drops_the_row(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    f = csv_with(tmp_path / "g.csv", 501, "gear", "1e20")
    code, doc, err = estimate(f, capsys)
    assert code == 0 and len(doc["recordings"][0]["startups"]) == 3
    assert any("line 501" in w and str(f) in w for w in lines_of(err))


def test_mcap_gear_beyond_integers_is_dropped(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    f = rewrite_mcap(tmp_path / "g.mcap", set_field(2, "gear", "1e20"))
    code, _doc, err = estimate(f, capsys)
    assert code == 0
    (note,) = [w for w in lines_of(err) if "channel gear" in w]
    assert str(f) in note and "1e+20" in note


# --- the bed and clutch files ---------------------------------------------------------------


@pytest.mark.parametrize(
    ("table", "key", "value", "said"),
    [
        ("limits", "max_start_time_s", "inf", "limits.max_start_time_s: must be a finite"),
        ("limits", "max_start_time_s", "nan", "limits.max_start_time_s: must be a finite"),
        ("limits", "max_start_time_s", "-3.0", "must be > 0"),
        ("clutch", "kiss_point_mm", "nan", "clutch.kiss_point_mm: must be a finite"),
        ("clutch", "wear_offset_mm", "-inf", "clutch.wear_offset_mm: must be a finite"),
        ("clutch", "coefficients", "[-17.2, 21.0, 0.28]", "must rise"),
        ("clutch", "coefficients", "[1, nan, 0.28]", "finite"),
        ("clutch", "kiss_point_mm", "true", "expected a number"),
        ("sensors", "output_teeth", "9223372036854775807", "integer from 1 to"),
        ("sensors", "output_teeth", "60.0", "integer from 1 to"),
        ("sensors", "input_teeth", "true", "integer from 1 to"),
        ("sampling", "dt_s", "inf", "sampling.dt_s"),
        ("sampling", "dt_s", "1e-300", "sampling.dt_s"),
        ("transmission", "ratios", '{ "1" = inf }', "transmission.ratios"),
        ("transmission", "ratios", '{ "99999999999999999999" = 3.0 }', "beyond any gear"),
        ("transmission", "efficiency", '{ "1" = nan }', "transmission.efficiency"),
        ("transmission", "input_inertia_kgm2", "-0.1", "input_inertia_kgm2"),
        ("conveyor", "pulley_diameter_m", "inf", "conveyor.pulley_diameter_m"),
        ("channels.gear", "field", "true", "channels.gear.field must be a non-empty string"),
        ("channels.motor_speed", "topic", "5", "channels.motor_speed.topic"),
    ],
)
def test_bad_bed_values_are_refused_with_key_and_line(
    table: str, key: str, value: str, said: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bed = bed_with(tmp_path / "bed.toml", table, key, value)
    code, _doc, err = estimate(MCAP, capsys, bed)
    (line,) = lines_of(err)
    assert code == ExitCode.CONFIG, err
    assert said in line and line.startswith(f"amtlog: error: {bed}:")
    lineno = int(line.split(":")[3])  # "amtlog: error: PATH:LINE: ..."
    assert key.split(".")[0] in bed.read_text().splitlines()[lineno - 1] or table in line


@pytest.mark.parametrize("text", ["clutch = 5\n", "clutch = [1, 2]\n", 'clutch = "x"\n'])
def test_clutch_file_that_is_not_a_table(
    text: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    c = tmp_path / "clutch.toml"
    c.write_text(text)
    code, _out, err = amtlog(["estimate", str(MCAP), "--bed", str(BED), "--clutch", str(c)], capsys)
    (line,) = lines_of(err)
    assert code == ExitCode.CONFIG and f"{c}:1:" in line


def test_clutch_file_values(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    c = tmp_path / "clutch.toml"
    c.write_text("[clutch]\ncoefficients = [17.2, 21.0, 0.28]\nkiss_point_mm = inf\n")
    code, _out, err = amtlog(["estimate", str(MCAP), "--bed", str(BED), "--clutch", str(c)], capsys)
    (line,) = lines_of(err)
    assert code == ExitCode.CONFIG and f"{c}:3: clutch.kiss_point_mm" in line


# --- records and text -------------------------------------------------------------------------


def _summary_channel_bytes(data: bytes) -> list[int]:
    """Byte positions of the topic names in the summary section's Channel records."""
    import struct

    size = len(data)
    summary_start, offset_start, _crc = struct.unpack_from("<QQI", data, size - 8 - 20)
    out: list[int] = []
    off = summary_start
    while off < offset_start:
        op, ln = struct.unpack_from("<BQ", data, off)
        if op == 0x04:
            (n,) = struct.unpack_from("<I", data, off + 13)
            out.extend(range(off + 17, off + 17 + n))
        off += 9 + ln
    return out


def test_corrupted_summary_channel_record(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = MCAP.read_bytes()
    positions = _summary_channel_bytes(data)
    assert positions
    for pos in positions[::3]:
        bad = bytearray(data)
        bad[pos] = 0
        f = tmp_path / "s.mcap"
        f.write_bytes(bytes(bad))
        code, doc, err = estimate(f, capsys)
        assert code in (0, ExitCode.MISSING_CHANNEL), err
        if code == 0:
            assert len(doc["recordings"][0]["startups"]) == 3
        else:
            (line,) = lines_of(err)
            assert str(f) in line


def test_cr_only_csv_is_one_short_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "cr.csv"
    f.write_text("\r".join(csv_lines(CSV)) + "\r")
    code, _doc, err = estimate(f, capsys)
    (line,) = lines_of(err)
    assert code == ExitCode.BAD_INPUT and str(f) in line and "bare CR" in line
    assert len(line) < 200


def test_message_with_control_characters_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    f = tmp_path / "h.csv"
    lines = csv_lines(CSV)
    f.write_text("ti\x1bme," + lines[0].split(",", 1)[1] + "\n" + "\n".join(lines[1:]) + "\n")
    code, _doc, err = estimate(f, capsys)
    (line,) = lines_of(err)
    assert code == ExitCode.MISSING_CHANNEL and str(f) in line and "ti\\x1bme" in line
    assert "\x1b" not in err
