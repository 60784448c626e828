"""The fleet dataset (amtlog.dataset), its trends report, and fsspec inputs (issue 14)."""

from __future__ import annotations

import json
from pathlib import Path

import click
import polars as pl
import pytest
from click.testing import CliRunner

import amtlog.simulate as sim_mod
from amtlog.cli import main
from amtlog.simulate import SimConfig, StartupSpec, bed_toml, simulate, write_mcap

DAY_NS = 86_400 * 10**9
NIGHTS = {"2025-12-06": 1000.0, "2025-12-13": 1100.0}  # the load grows 100 N·m in 7 days


@click.command(context_settings={"ignore_unknown_options": True})
@click.argument("args", nargs=-1, type=click.UNPROCESSED)
def _entry(args: tuple[str, ...]) -> None:
    main(list(args))


def _run(*args: str) -> tuple[int, str, str]:
    r = CliRunner().invoke(_entry, list(args))
    return r.exit_code, r.stdout, r.stderr


def _night(folder: Path, day: str, load: float, monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Two recordings starting at 02:00 UTC on ``day``, each a 1st- and a 3rd-gear start-up."""
    import datetime as dt

    t0 = dt.datetime.fromisoformat(day + "T02:00:00+00:00").timestamp()
    folder.mkdir()
    files = []
    for k in range(2):
        monkeypatch.setattr(sim_mod, "EPOCH_NS", int(t0) * 10**9 + k * 3600 * 10**9)
        cfg = SimConfig(
            startups=(StartupSpec(1, load + 5 * k, 1.0), StartupSpec(3, load + 5 * k, 0.8)),
            seed=int(load) + k,
        )
        p = folder / f"rec{k}.mcap"
        write_mcap(simulate(cfg), p)
        files.append(str(p))
    return files


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, list[str]]]:
    mp = pytest.MonkeyPatch()
    root = tmp_path_factory.mktemp("fleet")
    nights = {d: _night(root / d, d, load, mp) for d, load in NIGHTS.items()}
    mp.undo()
    cfg = SimConfig(startups=(StartupSpec(1, 1000.0, 1.0),))
    (root / "bed.toml").write_text(
        bed_toml(cfg, extra="load_nominal_nm = 1050\ntolerance_pct = 10\n")
    )
    return root, nights


def test_two_nights_make_one_dataset_and_a_rerun_replaces_its_rows(
    fleet: tuple[Path, dict[str, list[str]]], tmp_path: Path
) -> None:
    root, nights = fleet
    ds = tmp_path / "ds"
    (n1, f1), (n2, f2) = nights.items()
    code, _, err = _run(
        "estimate", *f1, "--bed", str(root / "bed.toml"), "-o", str(ds), "--dataset", "-j", "1"
    )
    assert code == 0, err
    code, _, err = _run("estimate", *f2, "--bed", str(root / "bed.toml"), "-o", str(ds), "-j", "1")
    assert code == 0, err  # an --out that is a dataset is added to
    parts = sorted(p.relative_to(ds).as_posix() for p in ds.rglob("startups.parquet"))
    assert parts == [f"bed=bed/date={n1}/startups.parquet", f"bed=bed/date={n2}/startups.parquet"]
    from amtlog.dataset import scan
    from amtlog.pipeline import startup_schema

    rows = scan(ds).collect()
    assert rows.height == 8 and set(startup_schema()) <= set(rows.columns)
    assert rows.select("content_sha256", "index").is_unique().all()
    first = rows.filter(pl.col("date") == pl.lit(n1).str.to_date())
    assert sorted(first["recording"].unique()) == sorted(f1)
    # the night's first recording again: its rows are replaced, not added
    before = float(rows.filter(pl.col("recording") == f1[0])["estimated_unix_s"].max())  # type: ignore[arg-type]
    code, _, err = _run("estimate", f1[0], "--bed", str(root / "bed.toml"), "-o", str(ds))
    assert code == 0, err
    again = scan(ds).collect()
    assert again.height == 8
    after = float(again.filter(pl.col("recording") == f1[0])["estimated_unix_s"].min())  # type: ignore[arg-type]
    assert after > before
    assert (
        again.drop("estimated_unix_s")
        .sort("content_sha256", "index")
        .equals(rows.drop("estimated_unix_s").sort("content_sha256", "index"))
    )
    assert not list(ds.rglob("*.tmp*"))


def test_the_trends_report_fails_a_load_trend_crossing_the_limit(
    fleet: tuple[Path, dict[str, list[str]]], tmp_path: Path
) -> None:
    root, nights = fleet
    ds = tmp_path / "ds"
    files = [f for fs in nights.values() for f in fs]
    code, _, err = _run(
        "estimate", *files, "--bed", str(root / "bed.toml"), "-o", str(ds), "--dataset"
    )
    assert code == 0, err
    code, out, err = _run("report", str(ds), "--format", "json")
    assert code == 1, err  # ~14 N·m a day from ~1100: 1155 N·m is crossed in about 4 days
    doc = json.loads(out)
    assert doc["startups"] == 8 and doc["nights"] == 2 and doc["recordings"] == 4
    load = {t["gear"]: t for t in doc["trends"] if t["quantity"] == "load_torque_nm"}
    for t in load.values():
        lo, hi = t["slope_ci95_per_day"]
        assert lo < 100 / 7 < hi and lo > 0  # the simulated slope, within its interval
        assert t["limit_high"] == pytest.approx(1155.0)
        assert 0 < t["days_to_limit"] < 30 and t["status"] == "fail"
    inertia = [t for t in doc["trends"] if t["quantity"] == "inertia_kgm2"]
    assert inertia and all(t["status"] == "not checked" for t in inertia)
    code, out, _ = _run("report", str(ds), "--horizon-days", "1")
    assert code == 0 and "## Trends (horizon 1 days)" in out and "| fail |" not in out
    code, out, _ = _run("report", str(ds), "--horizon-days", "1", "--load-nominal", "1000")
    assert code == 1  # the level is already past 1100 N·m: crossed now


def test_a_folder_that_is_no_dataset_is_not_taken_for_one(
    fleet: tuple[Path, dict[str, list[str]]], tmp_path: Path
) -> None:
    root, nights = fleet
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "notes.txt").write_text("mine")
    f = next(iter(nights.values()))[0]
    code, _, err = _run(
        "estimate", f, "--bed", str(root / "bed.toml"), "-o", str(busy), "--dataset"
    )
    assert code == 4 and "not empty and not an amtlog dataset" in err
    assert (busy / "notes.txt").read_text() == "mine"


def test_fsspec_urls_give_the_results_of_the_files(
    fleet: tuple[Path, dict[str, list[str]]],
) -> None:
    fsspec = pytest.importorskip("fsspec")
    from amtlog.config import load_bed
    from amtlog.pipeline import estimate_files
    from amtlog.results import recording_json

    root, nights = fleet
    bed = load_bed(root / "bed.toml")
    files = next(iter(nights.values()))
    mem = fsspec.filesystem("memory")
    for f in files:
        mem.pipe(f"/night/{Path(f).name}", Path(f).read_bytes())
    ref, _ = estimate_files(files, bed, "joint", jobs=1, detail=False)
    urls, fails = estimate_files(["memory://night/*.mcap"], bed, "joint", jobs=1, detail=False)
    local, _ = estimate_files([f"file://{f}" for f in files], bed, "joint", jobs=1, detail=False)
    assert fails == []
    assert [r.path for r in urls] == [f"memory:///night/{Path(f).name}" for f in files]
    for got in (urls, local):
        assert [recording_json(r)["startups"] for r in got] == [
            recording_json(r)["startups"] for r in ref
        ]
    _, fails = estimate_files(["memory://night/nope.mcap"], bed, "joint", jobs=1)
    assert [str(e) for _, e in fails] == ["memory://night/nope.mcap: no such file"]
