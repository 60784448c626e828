"""Messages that name the file and say what to do; one option style across the commands."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from amtlog.cli import COMMANDS, cli, main
from amtlog.errors import ExitCode


def _run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as e:
        main(list(args))
    out, err = capsys.readouterr()
    code = e.value.code
    return (code if isinstance(code, int) else 0), out, err


def _error(err: str) -> tuple[str, list[str]]:
    first, *hint = err.splitlines()
    assert first.startswith("amtlog: error: ") and "Traceback" not in err
    assert all(line.startswith("  ") for line in hint)
    return first, [h.strip() for h in hint]


def test_report_given_a_recording_says_to_estimate_it_first(
    samples: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, err = _run(capsys, "report", str(samples / "new_clutch.mcap"))
    assert code == ExitCode.BAD_INPUT and out == ""
    first, hint = _error(err)
    assert "new_clutch.mcap: an MCAP recording, not an amtlog estimate result" in first
    assert any(h.startswith("amtlog estimate ") and "new_clutch.mcap" in h for h in hint)
    code, _, err = _run(capsys, "report", str(samples / "new_clutch.csv"))
    assert code == ExitCode.BAD_INPUT and "a CSV recording" in err


@pytest.mark.parametrize(
    ("name", "head", "kind"),
    [("run.mf4", b"MDF     4.10    ", "an MDF4"), ("run.parquet", b"PAR1\x15\x04", "a Parquet")],
)
def test_report_given_a_binary_recording_says_what_it_is(
    name: str, head: bytes, kind: str, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    # an outside trial: MDF4 and Parquet recordings gave "'utf-8' codec can't decode byte"
    rec = tmp_path / name
    rec.write_bytes(head + bytes(64))
    code, out, err = _run(capsys, "report", str(rec))
    assert code == ExitCode.BAD_INPUT and out == ""
    first, hint = _error(err)
    assert f"{name}: {kind} recording, not an amtlog estimate result" in first
    assert any(h.startswith("amtlog estimate ") for h in hint)


def test_a_bed_file_given_as_a_recording_says_to_pass_it_as_bed(
    samples: Path, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    bed = str(samples / "bed.toml")
    code, _, err = _run(capsys, "estimate", bed, "--bed", bed)
    first, hint = _error(err)
    assert code == ExitCode.BAD_INPUT and "bed.toml: a TOML file" in first
    assert any(f"--bed {bed}" in h for h in hint)
    # whatever its name: the content tells
    other = tmp_path / "bed.txt"
    shutil.copy(bed, other)
    code, _, err = _run(capsys, "info", str(other))
    assert code == ExitCode.BAD_INPUT and "bed.txt: a TOML file" in err


def test_every_missing_csv_channel_at_once_with_the_lines_to_add(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    p = tmp_path / "r.csv"
    p.write_text("time,motor_speed,n_in,n_out\n0,1,2,3\n0.01,1,2,3\n")
    code, _, err = _run(capsys, "info", str(p))
    first, hint = _error(err)
    assert code == ExitCode.MISSING_CHANNEL
    missing = ["input_speed", "output_speed", "clutch_position", "gear"]
    assert f"required channels {', '.join(missing)} not found" in first
    assert "columns: time, motor_speed, n_in, n_out" in first
    for name in missing:
        k = hint.index(f"[channels.{name}]")
        assert hint[k + 1] == 'column = "COLUMN"'


def test_every_missing_mcap_channel_at_once(
    samples: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bed = tmp_path / "bed.toml"
    bed.write_text('[channels.gear]\nfield = "nope"\n[channels.clutch_position]\ntopic = "/x"\n')
    for cmd in ("info", "estimate"):
        code, _, err = _run(capsys, cmd, str(samples / "new_clutch.mcap"), "--bed", str(bed))
        first, hint = _error(err)
        assert code == ExitCode.MISSING_CHANNEL, err
        assert "required channels clutch_position, gear not found" in first
        assert "topic /x is not in the file" in first and "field 'nope'" in first
        assert "topics: /tcu/clutch, /tcu/gear, /tcu/speeds" in first
        assert "[channels.clutch_position]" in hint and "[channels.gear]" in hint
        assert 'field = "FIELD"' in hint


def test_every_batch_warning_names_its_file(
    samples: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # a recording cut before the first lock-up: its start-up's warning must say which file
    lines = (samples / "new_clutch.csv").read_text().splitlines()
    cut = tmp_path / "cut.csv"
    cut.write_text(
        "\n".join([lines[0], *(ln for ln in lines[1:] if float(ln.split(",")[0]) < 4.6)])
    )
    bed = str(samples / "bed.toml")
    code, _, err = _run(
        capsys, "estimate", str(cut), str(samples / "new_clutch.csv"), "--bed", bed, "-j", "1"
    )
    warnings = [ln for ln in err.splitlines() if ln.startswith("amtlog: warning:")]
    assert code == 0 and any("lock-up" in w for w in warnings)
    assert all("cut.csv" in w for w in warnings), warnings


@pytest.mark.parametrize(("typed", "meant"), [("estmate", "estimate"), ("reprot", "report")])
def test_a_mistyped_command_gets_did_you_mean(
    typed: str, meant: str, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, err = _run(capsys, typed)
    assert code == ExitCode.USAGE and f"Did you mean {meant!r}?" in err
    code, _, err = _run(capsys, "zzzz")
    assert code == ExitCode.USAGE and "Did you mean" not in err and "Commands: info" in err


def _commands() -> list[click.Command]:
    ctx = click.Context(cli)
    assert isinstance(cli, click.Group)
    out = []
    for name in COMMANDS:
        cmd = cli.get_command(ctx, name)
        assert cmd is not None
        out.append(cmd)
    return out


def test_one_option_style_across_commands() -> None:
    allowed = {"FILE", "DIR", "PATH", "N", "NUMBER", "LIST", "ADDRESS"}
    for cmd in _commands():
        for p in cmd.params:
            if not isinstance(p, click.Option) or p.is_flag:
                continue
            if isinstance(p.type, click.Choice):
                continue
            assert p.metavar in allowed, (cmd.name, p.name, p.metavar)
            if "--out" in p.opts:
                assert "-o" in p.opts, cmd.name
            if "--jobs" in p.opts:
                assert "-j" in p.opts, cmd.name
        text = CliRunner().invoke(cli, [str(cmd.name), "--help"]).output
        # defaults are shown one way, click's "[default: x]", never "(default ...)"
        assert "(default" not in text and "[default: (" not in text, cmd.name
        assert "INTEGER" not in text and "FLOAT" not in text and "DIRECTORY" not in text


def test_info_takes_a_folder_like_estimate(
    samples: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    shutil.copy(samples / "new_clutch.mcap", tmp_path / "a.mcap")
    shutil.copy(samples / "new_clutch.csv", tmp_path / "b.csv")
    (tmp_path / "notes.txt").write_text("not a recording")
    code, out, _ = _run(capsys, "info", str(tmp_path), "--json")
    assert code == 0
    assert [Path(f) for f in re.findall(r'"path": "([^"]+)"', out)] == [
        tmp_path / "a.mcap",
        tmp_path / "b.csv",
    ]
    empty = tmp_path / "empty"
    empty.mkdir()
    code, _, err = _run(capsys, "info", str(empty))
    assert code == ExitCode.NOT_FOUND and "empty" in err


def test_shell_completion_lists_the_commands() -> None:
    env = {"_AMTLOG_COMPLETE": "bash_complete", "COMP_WORDS": "amtlog es", "COMP_CWORD": "1"}
    r = CliRunner().invoke(cli, [], env=env, prog_name="amtlog", complete_var="_AMTLOG_COMPLETE")
    assert "estimate" in r.output


def test_counts_are_pluralised(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = _run(capsys, "simulate", str(tmp_path / "one.csv"), "--startups", "1")
    assert code == 0 and "1 start-up, 0 kiss tests)" in err


def test_gear_unit_reads_as_a_dash(samples: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, "info", str(samples / "new_clutch.csv"))
    gear = next(line for line in out.splitlines() if line.lstrip().startswith("gear"))
    assert code == 0 and re.split(r"\s{2,}", gear.strip())[2] == "–"  # the unit column


def _wear_doc(t_s: list[float], n: list[int]) -> dict[str, object]:
    from amtlog.clutch import fit_wear_trend

    off = [0.1 + 0.001 * k for k in range(len(t_s))]
    tr = fit_wear_trend(t_s, off, n, max_wear_offset_mm=1.5)
    keys = ("offset_mm_per_s", "offset_mm_per_startup", "limit_mm", "t_limit_s", "startups_limit")
    return {
        "wear": [{"t_s": t, "startups_before": k} for t, k in zip(t_s, n, strict=True)],
        "trend": {k: getattr(tr, k) for k in keys},
    }


def test_wear_trend_per_day_and_per_1000_start_ups_and_warns_when_short() -> None:
    from amtlog.cli.clutch_cmd import trend_lines, trend_span_warning

    short = _wear_doc([4.0, 36.0, 69.0], [0, 2, 4])
    text = "\n".join(trend_lines(short))
    assert "mm per day of recording" in text and "mm per 1,000 start-ups" in text
    assert "per recorded hour" not in text
    warning = trend_span_warning(short)
    assert warning is not None and "65 s of recording and 4 start-ups" in warning
    week = _wear_doc([0.0, 3 * 86400.0, 7 * 86400.0], [0, 900, 2100])
    assert trend_span_warning(week) is None
    assert "days of recording or after" in "\n".join(trend_lines(week))
