"""`amtlog fit-clutch` through click's CliRunner: JSON, tables, --out round trip, bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from amtlog.cli import cli
from amtlog.config import PAPER_COEFFICIENTS, ClutchCurve, load_clutch
from amtlog.errors import AmtlogError, ExitCode
from amtlog.simulate import SimConfig, bed_toml, simulate, write_csv

PAPER = ClutchCurve()


def write_points(path: Path, noise_nm: float = 0.0, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    x = np.array([PAPER.position_mm(t) for t in np.linspace(50.0, 400.0, 8)])
    y = PAPER.torque_nm(x) + rng.normal(0.0, noise_nm, x.size)
    rows = "".join(f"{float(a)!r},{float(b)!r}\n" for a, b in zip(x, y, strict=True))
    path.write_text("clutch_position,clutch_torque\n" + rows)
    return path


def run(args: list[str]) -> tuple[int, str, BaseException | None]:
    res = CliRunner().invoke(cli, args)
    return res.exit_code, res.output, res.exception


def test_points_json_known_answer(tmp_path: Path) -> None:
    pts = write_points(tmp_path / "p.csv")
    code, out, _ = run(["fit-clutch", str(pts), "--kiss-point-mm", "10", "--json"])
    assert code == 0
    doc = json.loads(out)
    assert set(doc) == {
        "coefficients",
        "kiss_point_mm",
        "kiss_point_ci95_mm",
        "wear_offset_mm",
        "rmse_nm",
        "points",
        "warnings",
    }
    np.testing.assert_allclose(doc["coefficients"], PAPER_COEFFICIENTS, rtol=1e-8)
    assert doc["kiss_point_ci95_mm"] is None
    assert doc["points"] == 8


def test_points_free_kiss_friction_and_out_round_trip(tmp_path: Path) -> None:
    pts = write_points(tmp_path / "p.csv", noise_nm=1.0, seed=4)
    out = tmp_path / "res" / "clutch.toml"
    code, text, _ = run(["fit-clutch", str(pts), "--friction", "0.25", "--json", "--out", str(out)])
    assert code == 0, text
    doc = json.loads(text)
    lo, hi = doc["kiss_point_ci95_mm"]
    assert lo < doc["kiss_point_mm"] < hi
    np.testing.assert_allclose(doc["k_coefficients"], np.array(doc["coefficients"]) / 0.25)
    c = load_clutch(out)
    np.testing.assert_allclose(c.coefficients, doc["coefficients"], rtol=1e-5)
    assert c.engage_mm == pytest.approx(doc["kiss_point_mm"], abs=1e-4)
    png = out.with_suffix(".png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_points_table_and_plot_elsewhere(tmp_path: Path) -> None:
    pts = write_points(tmp_path / "p.csv", noise_nm=1.0)
    plot = tmp_path / "fig.png"
    code, text, _ = run(["fit-clutch", str(pts), "--kiss-point-mm", "10", "--plot", str(plot)])
    assert code == 0
    assert "kiss point (mm)" in text and "mu'*K1" in text
    assert plot.exists()


@pytest.mark.parametrize(
    ("body", "exit_code", "match"),
    [
        ("clutch_position,clutch_torque\n11,50\n12,150\n", ExitCode.FIT_FAILED, "need at least"),
        (
            "clutch_position,clutch_torque\n11,300\n11.5,250\n12,200\n12.5,100\n13,50\n",
            ExitCode.FIT_FAILED,
            "does not rise",
        ),
        ("position,torque\n11,50\n", ExitCode.MISSING_CHANNEL, "clutch_position"),
        ("clutch_position,clutch_torque\n11,abc\n12,x\n", ExitCode.BAD_INPUT, "not numeric"),
    ],
)
def test_bad_points_give_one_line_errors(
    tmp_path: Path, body: str, exit_code: ExitCode, match: str
) -> None:
    p = tmp_path / "bad.csv"
    p.write_text(body)
    _, _, exc = run(["fit-clutch", str(p), "--kiss-point-mm", "10"])
    assert isinstance(exc, AmtlogError)
    assert exc.exit_code == exit_code
    assert match in exc.message and "\n" not in exc.message


def test_missing_file_and_usage(tmp_path: Path) -> None:
    _, _, exc = run(["fit-clutch", str(tmp_path / "nope.csv")])
    assert isinstance(exc, AmtlogError) and exc.exit_code == ExitCode.NOT_FOUND
    code, _, _ = run(["fit-clutch"])
    assert code == 2
    code, _, _ = run(["fit-clutch", "--kiss-test", str(tmp_path / "x.csv")])
    assert code == 2  # --bed is required


@pytest.fixture(scope="module")
def kiss_files(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    """A recording with two kiss-point tests (wear 0.25 mm), its bed, and the bed with the
    input inertia."""
    d = tmp_path_factory.mktemp("kiss")
    cfg = SimConfig(startups=(), kiss_tests=2, clutch=ClutchCurve(wear_offset_mm=0.25), seed=2)
    rec = d / "kiss.csv"
    write_csv(simulate(cfg), rec)
    bed = d / "bed.toml"
    bed.write_text(bed_toml(cfg, input_inertia=False))
    with_j = d / "bed_j.toml"
    with_j.write_text(bed_toml(cfg, input_inertia=True))
    return rec, bed, with_j


def test_kiss_test_recording(tmp_path: Path, kiss_files: tuple[Path, Path, Path]) -> None:
    rec, bed, _ = kiss_files
    out = tmp_path / "clutch.toml"
    code, text, exc = run(
        [
            "fit-clutch",
            "--kiss-test",
            str(rec),
            "--bed",
            str(bed),
            "--input-inertia-kgm2",
            "0.135",
            "--json",
            "--out",
            str(out),
        ]
    )
    assert code == 0, (text, exc)
    doc = json.loads(text[text.index("{") :])
    assert doc["points"] == 2
    assert abs(doc["wear_offset_mm"] - 0.25) < 0.03
    c = load_clutch(out)
    assert c.kiss_point_mm == pytest.approx(10.0)
    assert c.wear_offset_mm == pytest.approx(doc["wear_offset_mm"], abs=1e-5)


def test_kiss_test_takes_the_input_inertia_from_the_bed(
    kiss_files: tuple[Path, Path, Path],
) -> None:
    rec, bed, with_j = kiss_files
    code, text, exc = run(["fit-clutch", "--kiss-test", str(rec), "--bed", str(with_j), "--json"])
    assert code == 0, (text, exc)
    doc = json.loads(text[text.index("{") :])
    assert not any("inertia not given" in w for w in doc["warnings"])
    assert abs(doc["wear_offset_mm"] - 0.25) < 0.03
    assert all(t["inertia_kgm2"] == pytest.approx(0.135) for t in doc["tests"])
    # the bed without it: the shaft-turns fallback, with its warning
    code, text, _ = run(["fit-clutch", str(rec), "--bed", str(bed), "--json"])
    assert code == 0
    doc = json.loads(text[text.index("{") :])
    assert any("inertia not given" in w for w in doc["warnings"])
    _, _, exc = run(
        ["fit-clutch", "--kiss-test", str(rec), "--bed", str(with_j), "--input-inertia-kgm2", "0"]
    )
    assert isinstance(exc, AmtlogError) and exc.exit_code == ExitCode.CONFIG


@pytest.mark.parametrize(
    ("command", "option"),
    [
        (["fit-clutch", "points.csv"], "--friction"),
        (["fit-clutch", "points.csv"], "--kiss-point-mm"),
        (["simulate", "out.mcap"], "--clock-offset-ms"),
        (["simulate", "out.mcap"], "--stribeck-frac"),
        (["simulate", "out.mcap"], "--speed-filter-ms"),
    ],
)
@pytest.mark.parametrize("value", ["nan", "inf"])
def test_a_float_option_that_is_no_finite_number_is_a_usage_error(
    tmp_path: Path, command: list[str], option: str, value: str
) -> None:
    # fit-clutch's and simulate's float options let nan through (report's did not)
    args = [command[0], str(tmp_path / command[1]), option, value]
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 2, r.output
    assert option in r.output and "finite" in r.output
    assert not (tmp_path / command[1]).exists()
