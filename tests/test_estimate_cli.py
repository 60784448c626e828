"""`amtlog estimate` end to end: golden outputs, files, JSON shape, bad input."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import polars as pl
import pytest
from click.testing import CliRunner

from amtlog.cli import cli, main
from amtlog.errors import ExitCode


def run(*args: str) -> Any:
    return CliRunner().invoke(cli, list(args), catch_exceptions=False)


def _close(a: Any, b: Any, path: str = "") -> None:
    if isinstance(a, dict):
        assert set(a) == set(b), path
        for k in a:
            _close(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _close(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and isinstance(b, float):
        assert math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-9), f"{path}: {a} != {b}"
    else:
        assert a == b, path


@pytest.mark.parametrize(
    ("recording", "golden", "extra"),
    [
        ("new_clutch.mcap", "new_clutch.estimate.json", []),
        ("new_clutch.mcap", "new_clutch.paper.json", ["--method", "paper"]),
        ("worn_clutch.mcap", "worn_clutch.estimate.json", []),
    ],
)
def test_golden(
    samples: Path, recording: str, golden: str, extra: list[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(samples.parent)
    r = run("estimate", f"samples/{recording}", "--bed", "samples/bed.toml", "--json", *extra)
    assert r.exit_code == 0, r.output
    got = json.loads(r.stdout)
    want = json.loads((samples / "golden" / golden).read_text())
    got.pop("amtlog_version")
    want.pop("amtlog_version")
    _close(got, want)


def test_json_shape_and_truth(samples: Path) -> None:
    r = run(
        "estimate", str(samples / "new_clutch.mcap"), "--bed", str(samples / "bed.toml"), "--json"
    )
    doc = json.loads(r.stdout)
    truth = json.loads((samples / "new_clutch.truth.json").read_text())["startups"]
    (rec,) = doc["recordings"]
    assert len(rec["startups"]) == len(truth) == 3
    for s, tr in zip(rec["startups"], truth, strict=True):
        for key in (
            "index", "gear", "t_start_s", "t_half_engagement_s", "t_lockup_s",
            "clutch_position_half_mm", "clutch_torque_half_nm", "load_torque_nm",
            "load_torque_ci95_nm", "load_torque_half_engagement_nm", "inertia_kgm2",
            "inertia_ci95_kgm2", "inertia_paper_rls_kgm2", "observations",
            "max_belt_accel_m_s2", "status", "warnings",
        ):  # fmt: skip
            assert key in s
        lo, hi = s["inertia_ci95_kgm2"]
        assert lo < s["inertia_kgm2"] < hi
        assert abs(s["inertia_kgm2"] / tr["inertia_kgm2"] - 1) < 0.02
        assert abs(s["load_torque_nm"] / tr["load_torque_nm"] - 1) < 0.02


def test_csv_and_mcap_agree(samples: Path) -> None:
    a = json.loads(
        run(
            "estimate",
            str(samples / "new_clutch.mcap"),
            "--bed",
            str(samples / "bed.toml"),
            "--json",
        ).stdout
    )
    b = json.loads(
        run(
            "estimate",
            str(samples / "new_clutch.csv"),
            "--bed",
            str(samples / "bed.toml"),
            "--json",
        ).stdout
    )
    for x, y in zip(a["recordings"][0]["startups"], b["recordings"][0]["startups"], strict=True):
        assert x["inertia_kgm2"] == pytest.approx(y["inertia_kgm2"], rel=0.01)
        assert x["load_torque_nm"] == pytest.approx(y["load_torque_nm"], rel=0.01)


def test_out_dir_files(samples: Path, tmp_path: Path) -> None:
    out = tmp_path / "res"
    r = run(
        "estimate",
        str(samples / "new_clutch.mcap"),
        "--bed",
        str(samples / "bed.toml"),
        "--out",
        str(out),
    )
    assert r.exit_code == 0
    st = pl.read_parquet(out / "startups.parquet")
    assert (
        st.height == 3 and "inertia_kgm2" in st.columns and "load_torque_ci95_lo_nm" in st.columns
    )
    assert pl.read_csv(out / "startups.csv").height == 3
    obs = pl.read_parquet(out / "observations.parquet")
    assert set(obs["method"].unique()) == {"joint", "paper"}
    assert json.loads((out / "estimate.json").read_text())["recordings"][0]["startups"]
    assert not list(out.glob(".*.tmp"))


def test_clutch_override(samples: Path, tmp_path: Path) -> None:
    clutch = tmp_path / "clutch.toml"
    clutch.write_text(
        "[clutch]\ncoefficients = [17.2431, 21.0131, 0.2839]\n"
        "kiss_point_mm = 10.0\nwear_offset_mm = 0.3\n"
    )
    r = run(
        "estimate",
        str(samples / "worn_clutch.mcap"),
        "--bed",
        str(samples / "bed.toml"),
        "--clutch",
        str(clutch),
        "--json",
    )
    truth = json.loads((samples / "worn_clutch.truth.json").read_text())["startups"]
    for s, tr in zip(json.loads(r.stdout)["recordings"][0]["startups"], truth, strict=True):
        assert abs(s["inertia_kgm2"] / tr["inertia_kgm2"] - 1) < 0.02


def _main(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    with pytest.raises(SystemExit) as e:
        main(args)
    err = capsys.readouterr().err
    return int(e.value.code or 0), err


def test_missing_file_one_line(samples: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, err = _main(
        ["estimate", "/nonexistent/run.mcap", "--bed", str(samples / "bed.toml")], capsys
    )
    assert code == ExitCode.NOT_FOUND
    assert "/nonexistent/run.mcap" in err and "Traceback" not in err


def test_not_mcap(samples: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "fake.mcap"
    bad.write_text("this is not an mcap file\n")
    code, err = _main(["estimate", str(bad), "--bed", str(samples / "bed.toml")], capsys)
    assert code == ExitCode.BAD_INPUT
    assert str(bad) in err and "Traceback" not in err


def test_bad_bed(tmp_path: Path, samples: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bed = tmp_path / "bed.toml"
    bed.write_text("[clutch]\nkiss = 1\n")
    code, err = _main(["estimate", str(samples / "new_clutch.mcap"), "--bed", str(bed)], capsys)
    assert code == ExitCode.CONFIG and "kiss" in err and len(err.strip().splitlines()) == 1


def test_good_and_bad_files_partial(
    samples: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x00" * 100)
    good = tmp_path / "good.mcap"
    shutil.copy(samples / "new_clutch.mcap", good)
    with pytest.raises(SystemExit) as e:
        main(["estimate", str(good), str(bad), "--bed", str(samples / "bed.toml"), "--json"])
    out = capsys.readouterr()
    assert e.value.code == ExitCode.PARTIAL
    doc = json.loads(out.out)
    assert len(doc["recordings"]) == 1 and doc["failed"][0]["path"] == str(bad)


def test_inputs_never_written(samples: Path, tmp_path: Path) -> None:
    src = tmp_path / "estimate.json"
    shutil.copy(samples / "new_clutch.mcap", tmp_path / "run.mcap")
    src.write_text("{}")
    r = CliRunner().invoke(
        cli,
        [
            "estimate",
            str(tmp_path / "run.mcap"),
            str(src),
            "--bed",
            str(samples / "bed.toml"),
            "--out",
            str(tmp_path),
        ],
    )
    assert src.read_text() == "{}"
    assert r.exit_code != 0


def test_version_and_help() -> None:
    from amtlog import __version__
    from amtlog.estimate import BACKEND

    assert BACKEND in ("C", "numpy")
    assert run("--version").output == f"amtlog {__version__} (joint fit in {BACKEND})\n"
    # the kernel is chosen once, at import: the variable speaks to a new process
    env = {**os.environ, "AMTLOG_PURE_PYTHON": "1"}
    got = subprocess.run(
        [sys.executable, "-m", "amtlog", "-V"], env=env, capture_output=True, text=True
    )
    assert got.stdout.endswith("(joint fit in numpy)\n"), got.stderr
    h = run("estimate", "--help").output
    assert "Examples" in h and "--bed" in h


def test_many_files_jobs_and_folder(
    samples: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for i in range(2):
        shutil.copy(samples / "new_clutch.mcap", tmp_path / f"r{i}.mcap")
    (tmp_path / "broken.mcap").write_text("not mcap")
    with pytest.raises(SystemExit) as e:
        main(
            ["estimate", str(tmp_path), "--bed", str(samples / "bed.toml"), "--json", "--jobs", "2"]
        )
    out = capsys.readouterr()
    assert e.value.code == ExitCode.PARTIAL
    doc = json.loads(out.out)
    paths = [r["path"] for r in doc["recordings"]]
    assert paths == sorted(paths) and len(paths) == 2  # input order kept
    a, b = (r["startups"] for r in doc["recordings"])
    assert [s["inertia_kgm2"] for s in a] == [s["inertia_kgm2"] for s in b]
    assert "broken.mcap" in out.err


def test_traces_written_for_figures(samples: Path, tmp_path: Path) -> None:
    out = tmp_path / "res"
    run(
        "estimate",
        str(samples / "new_clutch.mcap"),
        "--bed",
        str(samples / "bed.toml"),
        "--out",
        str(out),
    )
    tr = pl.read_parquet(out / "traces.parquet")
    assert set(tr["startup"].unique()) == {0, 1, 2}
    one = tr.filter(pl.col("startup") == 0)
    # from before gear-in to after lock-up: the output starts at rest and ends turning
    assert one["output_speed_rpm"][0] == 0.0 and one["output_speed_rpm"][-1] > 90
    assert {"motor_speed_rpm", "input_speed_rpm", "clutch_position_mm", "gear"} <= set(tr.columns)


def test_single_bad_file_one_error_line(
    tmp_path: Path, samples: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    code, err = _main(["estimate", str(empty), "--bed", str(samples / "bed.toml")], capsys)
    assert code == ExitCode.BAD_INPUT
    lines = err.strip().splitlines()
    assert lines == [f"amtlog: error: {empty}: empty CSV (no header row)"]


def test_missing_channel_named(
    tmp_path: Path, samples: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = (samples / "new_clutch.csv").read_text().splitlines()
    cols = src[0].split(",")
    keep = [i for i, c in enumerate(cols) if c != "gear"]
    p = tmp_path / "nogear.csv"
    p.write_text("\n".join(",".join(r.split(",")[i] for i in keep) for r in src) + "\n")
    code, err = _main(["estimate", str(p), "--bed", str(samples / "bed.toml")], capsys)
    assert code == ExitCode.MISSING_CHANNEL
    assert "gear" in err and str(p) in err and "Traceback" not in err


def test_unwritable_out_is_one_line_and_code_9(
    samples: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")  # a file where the output folder's parent should be
    out = blocker / "results"
    args = ["estimate", str(samples / "new_clutch.mcap"), "--bed", str(samples / "bed.toml")]
    code, err = _main([*args, "--out", str(out)], capsys)
    assert code == ExitCode.OUTPUT and str(out) in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
