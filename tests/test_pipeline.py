"""The whole job over files: progress as it goes, and the block size not mattering."""

from __future__ import annotations

from pathlib import Path

import pytest

from amtlog.config import load_bed
from amtlog.pipeline import estimate_file, estimate_files
from amtlog.progress import Progress


class _Seen(Progress):
    def __init__(self) -> None:
        self.steps: list[str] = []
        self.ticks: list[tuple[str, int, float]] = []

    def step(self, name: str) -> None:
        self.steps.append(name)

    def tick(self, name: str, startups: int, t_s: float) -> None:
        self.ticks.append((name, startups, t_s))


def test_progress_ticks_per_startup_and_steps_per_file(samples: Path, tmp_path: Path) -> None:
    bed = load_bed(samples / "bed.toml")
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file")
    files = [str(samples / "new_clutch.mcap"), str(bad)]
    seen = _Seen()
    results, failures = estimate_files(files, bed, "joint", jobs=1, progress=seen, detail=False)
    assert seen.steps == files
    assert [t[1] for t in seen.ticks] == [1, 2, 3]  # the sample's three start-ups, in order
    times = [t[2] for t in seen.ticks]
    assert times == sorted(times) and all(t[0] == files[0] for t in seen.ticks)
    assert len(results) == 1 and [p for p, _ in failures] == [str(bad)]


@pytest.mark.parametrize("name", ["new_clutch.mcap", "new_clutch.csv"])
def test_block_size_does_not_change_the_estimates(samples: Path, name: str) -> None:
    from amtlog.estimate import estimate_recording
    from amtlog.io.ingest import load_recording

    bed = load_bed(samples / "bed.toml")
    path = str(samples / name)
    ref = estimate_file(path, bed, "joint", detail=False).to_json()
    # the whole recording in memory: the CSV's channels share one time array on the grid,
    # which blocks after the first keep (with the carry's samples before it)
    whole = estimate_recording(load_recording(path, bed), bed, detail=False).to_json()
    assert [s["inertia_kgm2"] for s in whole["startups"]] == pytest.approx(
        [s["inertia_kgm2"] for s in ref["startups"]], rel=1e-9
    )
    for block_s in (3.0, 11.0):
        got = estimate_file(path, bed, "joint", detail=False, block_s=block_s).to_json()
        for a, b in zip(got["startups"], ref["startups"], strict=True):
            assert a["status"] == b["status"]
            assert abs(a["inertia_kgm2"] / b["inertia_kgm2"] - 1) < 1e-9
            assert abs(a["load_torque_nm"] / b["load_torque_nm"] - 1) < 1e-9


def test_spilled_details_are_the_same_files_and_leave_nothing(
    samples: Path, tmp_path: Path
) -> None:
    import polars as pl

    from amtlog.details import OBSERVATION_SCHEMA, TRACE_SCHEMA, DetailSpill

    bed = load_bed(samples / "bed.toml")
    path = str(samples / "new_clutch.mcap")
    frames = {}
    for rows in (50, 10**9):  # a part file every few start-ups, or one
        out = tmp_path / f"rows{rows}"
        with DetailSpill(out, rows=rows) as spill:
            est = estimate_file(path, bed, "joint", detail=True, keep=spill.keep)
            assert all(s.history is None and s.trace is None for s in est.startups)
            parts = len(list(spill.folder.iterdir()))
            spill.write(out / "observations.parquet", out / "traces.parquet")
        assert parts == (6 if rows == 50 else 0)  # 3 start-ups x (observations, traces)
        assert sorted(p.name for p in out.iterdir()) == ["observations.parquet", "traces.parquet"]
        frames[rows] = [
            pl.read_parquet(out / n) for n in ("observations.parquet", "traces.parquet")
        ]
    for a, b in zip(frames[50], frames[10**9], strict=True):
        assert a.equals(b) and a.height > 0
    obs, tr = frames[50]
    assert dict(obs.schema) == OBSERVATION_SCHEMA and dict(tr.schema) == TRACE_SCHEMA
    assert set(obs["method"]) == {"joint", "paper"}
    assert obs["startup"].unique().sort().to_list() == [0, 1, 2]


def test_workers_spill_their_own_details_in_input_order(samples: Path, tmp_path: Path) -> None:
    import polars as pl

    from amtlog.details import DetailSpill

    bed = load_bed(samples / "bed.toml")
    files = [str(samples / "new_clutch.mcap"), str(samples / "new_clutch.csv")]
    got = {}
    for jobs in (1, 2):
        out = tmp_path / f"jobs{jobs}"
        with DetailSpill(out) as spill:
            results, failures = estimate_files(files, bed, "joint", jobs=jobs, spill=spill)
            assert not failures and all(s.history is None for r in results for s in r.startups)
            spill.write(out / "observations.parquet", out / "traces.parquet")
        got[jobs] = pl.read_parquet(out / "observations.parquet")
        assert got[jobs]["recording"].unique(maintain_order=True).to_list() == files
        # the workers' part files are gone with the spill's folder
        assert sorted(p.name for p in out.iterdir()) == ["observations.parquet", "traces.parquet"]
    assert got[1].equals(got[2])
