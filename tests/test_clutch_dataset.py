"""fit-clutch's kiss-point measurements in the fleet dataset, and the wear offset's trend in
`amtlog report DATASET` (issue 14, item 5)."""

from __future__ import annotations

import datetime as dt
import json
from pathlib import Path

import polars as pl
import pytest
from click.testing import CliRunner

import amtlog.simulate as sim_mod
from amtlog.cli import cli
from amtlog.config import ClutchCurve
from amtlog.errors import AmtlogError, ExitCode
from amtlog.simulate import SimConfig, StartupSpec, bed_toml, simulate, write_mcap

RATE_MM_DAY = 0.02  # the simulated clutch wears 0.02 mm a day
DAYS = (0, 3, 6, 9)
FIRST = dt.date(2025, 12, 1)
WEAR0_MM = 0.2
LIMIT_MM = 0.5  # reached at day 15: 6 days after the last night


def _run(*args: str) -> tuple[int, str, str]:
    r = CliRunner().invoke(cli, list(args))
    return r.exit_code, r.stdout, r.stderr


def _fit(root: Path, ds: Path, *files: str) -> None:
    """`amtlog fit-clutch FILES... --bed bed.toml --dataset DS`, which must succeed."""
    code, _, err = _run("fit-clutch", *files, "--bed", str(root / "bed.toml"), "--dataset", str(ds))
    assert code == 0, err


@pytest.fixture(scope="module")
def nights(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[str]]:
    """One recording a night at 02:00 UTC, two kiss-point tests each, the clutch wearing."""
    root = tmp_path_factory.mktemp("wear")
    mp = pytest.MonkeyPatch()
    files = []
    for k, day in enumerate(DAYS):
        date = FIRST + dt.timedelta(days=day)
        t0 = dt.datetime(date.year, date.month, date.day, 2, tzinfo=dt.UTC).timestamp()
        mp.setattr(sim_mod, "EPOCH_NS", int(t0) * 10**9)
        cfg = SimConfig(
            startups=(StartupSpec(1, 1000.0, 1.0),),
            clutch=ClutchCurve(wear_offset_mm=WEAR0_MM + RATE_MM_DAY * day),
            kiss_tests=2,
            seed=10 + k,
        )
        p = root / f"{date.isoformat()}.mcap"
        write_mcap(simulate(cfg), p)
        files.append(str(p))
    mp.undo()
    cfg = SimConfig(startups=(StartupSpec(1, 1000.0, 1.0),))
    (root / "bed.toml").write_text(bed_toml(cfg, extra=f"max_wear_offset_mm = {LIMIT_MM}\n"))
    return root, files


def test_fit_clutch_adds_each_night_and_the_wear_trend_fails_its_limit(
    nights: tuple[Path, list[str]], tmp_path: Path
) -> None:
    from amtlog.dataset import scan_clutch

    root, files = nights
    ds = tmp_path / "fleet"
    for f in files:  # each night on its own
        _fit(root, ds, f)
    parts = sorted(p.relative_to(ds).as_posix() for p in ds.rglob("*.parquet"))
    dates = [(FIRST + dt.timedelta(days=d)).isoformat() for d in DAYS]
    assert parts == [f"bed=bed/date={d}/clutch.parquet" for d in dates]
    rows = scan_clutch(ds)
    assert rows.height == 2 * len(DAYS)
    assert rows.select("content_sha256", "index").is_unique().all()
    assert set(rows["source"]) == {"kiss-test"}
    # each measurement is the simulated wear of its night
    for d, f in zip(DAYS, files, strict=True):
        w = rows.filter(pl.col("recording") == f)["wear_offset_mm"]
        assert w.len() == 2 and (w - (WEAR0_MM + RATE_MM_DAY * d)).abs().max() < 0.01  # type: ignore[operator]

    code, out, err = _run("report", str(ds), "--format", "json")
    assert code == 1, err  # ~0.38 mm rising 0.02 mm a day: 0.5 mm in about 6 days
    doc = json.loads(out)
    assert doc["startups"] == 0 and doc["kiss_point_measurements"] == 8
    assert doc["recordings"] == 4 and doc["nights"] == 4
    (t,) = [t for t in doc["trends"] if t["quantity"] == "wear_offset_mm"]
    lo, hi = t["slope_ci95_per_day"]
    assert lo < RATE_MM_DAY < hi and lo > 0  # the simulated wear rate, within its interval
    assert t["gear"] is None and t["points"] == 8 and t["nights"] == 4
    assert t["limit_low"] is None and t["limit_high"] == LIMIT_MM
    assert 4 < t["days_to_limit"] < 8 and t["status"] == "fail"
    code, out, _ = _run("report", str(ds), "--horizon-days", "3")
    assert code == 0 and "| wear offset (mm) |" in out and "| pass |" in out
    assert "0 start-ups, 8 kiss-point measurements of 4 recordings, 4 nights" in out


def test_fitting_a_night_again_replaces_its_rows(
    nights: tuple[Path, list[str]], tmp_path: Path
) -> None:
    from amtlog.dataset import scan_clutch

    root, files = nights
    ds = tmp_path / "fleet"
    _fit(root, ds, *files[:2])
    before = scan_clutch(ds)
    _fit(root, ds, files[1])
    after = scan_clutch(ds)
    assert after.height == before.height == 4
    again = after.filter(pl.col("recording") == files[1])
    old = before.filter(pl.col("recording") == files[1])
    assert float(again["estimated_unix_s"].min()) > float(old["estimated_unix_s"].max())  # type: ignore[arg-type]
    keep = ["content_sha256", "index", "wear_offset_mm", "measured_unix_s", "date"]
    assert after.select(keep).sort(keep[:2]).equals(before.select(keep).sort(keep[:2]))
    assert not list(ds.rglob("*.tmp*"))


def test_dataset_refusals(nights: tuple[Path, list[str]], tmp_path: Path) -> None:
    root, files = nights
    points = tmp_path / "points.csv"
    points.write_text("clutch_position,clutch_torque\n11,10\n12,40\n13,90\n14,160\n")
    code, _, err = _run("fit-clutch", str(points), "--dataset", str(tmp_path / "ds"))
    assert code == 2 and "--dataset takes RECORDING..." in err
    other = tmp_path / "other"
    other.mkdir()
    (other / "x.txt").write_text("x")
    r = CliRunner().invoke(
        cli, ["fit-clutch", files[0], "--bed", str(root / "bed.toml"), "--dataset", str(other)]
    )
    exc = r.exception
    assert isinstance(exc, AmtlogError) and exc.exit_code == ExitCode.BAD_INPUT
    assert "not empty and not an amtlog dataset" in exc.message
    assert sorted(p.name for p in other.iterdir()) == ["x.txt"]


def test_start_ups_and_kiss_point_measurements_share_a_dataset(
    nights: tuple[Path, list[str]], tmp_path: Path
) -> None:
    root, files = nights
    ds = tmp_path / "fleet"
    _fit(root, ds, *files)
    code, _, err = _run("estimate", *files, "--bed", str(root / "bed.toml"), "-o", str(ds))
    assert code == 0, err  # an --out that is a dataset: its fit-clutch rows are left alone
    _fit(root, ds, files[0])  # and fit-clutch leaves the start-ups alone
    assert len(list(ds.rglob("startups.parquet"))) == len(list(ds.rglob("clutch.parquet"))) == 4
    code, out, err = _run("report", str(ds), "--format", "json")
    doc = json.loads(out)
    assert doc["startups"] == 4 and doc["kiss_point_measurements"] == 8 and doc["recordings"] == 4
    kinds = sorted(t["quantity"] for t in doc["trends"])
    assert kinds == ["inertia_kgm2", "load_torque_nm", "wear_offset_mm"]
    (t,) = [t for t in doc["trends"] if t["quantity"] == "wear_offset_mm"]
    assert t["points"] == 8 and t["status"] == "fail" and code == 1


def test_a_load_rising_with_the_wear_is_warned_about(
    nights: tuple[Path, list[str]], tmp_path: Path
) -> None:
    """The nights' clutch wears while the bed's curve is the new clutch's: the load estimated
    with that curve rises with the wear offset, and the report says why and what to run."""
    root, files = nights
    ds = tmp_path / "fleet"
    _fit(root, ds, *files)
    code, _, err = _run("estimate", *files, "--bed", str(root / "bed.toml"), "-o", str(ds))
    assert code == 0, err
    code, out, _ = _run("report", str(ds), "--format", "json")
    doc = json.loads(out)
    (load,) = [t for t in doc["trends"] if t["quantity"] == "load_torque_nm"]
    assert load["slope_ci95_per_day"][0] > 0
    (warning,) = doc["warnings"]
    assert warning.startswith("bed bed: the load torque (gear 1) rises with the wear offset")
    assert "--clutch CLUTCH.toml" in warning
    code, out, _ = _run("report", str(ds))
    assert f"Warning: {warning}" in out
