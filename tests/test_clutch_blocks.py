"""fit-clutch reads its recordings in blocks (issue 13, item 3: a 24 h recording was killed
at 384 MiB loading it whole): the kiss-point tests, the clutch_torque points and so the fit
are those of the whole recording in memory, whatever the blocks' length."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from amtlog import clutch
from amtlog.cli import cli
from amtlog.clutch import blocks as cb
from amtlog.config import Bed, ClutchCurve
from amtlog.io.ingest import load_recording
from amtlog.recording import Recording
from amtlog.results import Limits, clutch_recordings_document
from amtlog.simulate import (
    SimConfig,
    Simulation,
    StartupSpec,
    bed_toml,
    simulate,
    to_recording,
    write_mcap,
)
from amtlog.windows import blocks_of

BED = Bed(input_inertia_kgm2=0.135, limits=Limits(max_wear_offset_mm=1.0))


@pytest.fixture(scope="module")
def sim() -> Simulation:
    """Two kiss-point tests, then four start-ups (one aborted), clutch_torque measured."""
    cfg = SimConfig(
        startups=(
            StartupSpec(1, 1285.2, 1.0),
            StartupSpec(3, 1000.0, 0.8),
            StartupSpec(1, 1285.2, 1.0, abort_after_s=2.9),
            StartupSpec(1, 700.0, 1.5),
        ),
        clutch=ClutchCurve(wear_offset_mm=0.3),
        kiss_tests=2,
        clutch_torque=True,
        seed=7,
    )
    return simulate(cfg)


@pytest.fixture(scope="module")
def rec(sim: Simulation) -> Recording:
    return to_recording(sim, path="worn")


def _same_evidence(a: cb.ClutchEvidence, b: cb.ClutchEvidence) -> None:
    assert (a.path, a.duration_s, a.channels, a.torque_points) == (
        b.path,
        b.duration_s,
        b.channels,
        b.torque_points,
    )
    # run_open says whether a run reached the end of what was read: a block's, there
    assert [replace(s, run_open=False) for s in a.startups] == [
        replace(s, run_open=False) for s in b.startups
    ]
    assert len(a.kiss_windows) == len(b.kiss_windows)
    for u, v in zip(a.kiss_windows, b.kiss_windows, strict=True):
        assert (u.t_from_s, u.t_to_s) == (v.t_from_s, v.t_to_s)
        for f in ("position_t", "position_v", "speed_t", "speed_v"):
            assert np.array_equal(getattr(u, f), getattr(v, f)), f
    assert (a.torque is None) == (b.torque is None)
    if a.torque is not None and b.torque is not None:
        assert [s.index for s in a.torque] == [s.index for s in b.torque]
        for p, q in zip(a.torque, b.torque, strict=True):
            assert np.array_equal(p.position_mm, q.position_mm)
            assert np.array_equal(p.torque_nm, q.torque_nm)


@pytest.mark.parametrize("mode", ["slipping", "half-engagement"])
@pytest.mark.parametrize("block_s", [0.7, 2.5, 9.0, 31.0, 1e6])
def test_blocks_give_the_whole_recordings_evidence(
    rec: Recording, mode: str, block_s: float
) -> None:
    whole = cb.evidence_of(rec, BED, mode, True)
    assert len(whole.kiss_windows) == 2 and whole.torque and len(whole.startups) == 4
    assert whole.duration_s > 10 * 2.5  # several blocks
    got = cb.evidence_from_blocks(blocks_of(rec.streams, block_s), rec.path, BED, mode)
    _same_evidence(got, whole)
    a = clutch.fit_recordings([rec], BED, torque_points=mode)
    b = clutch.fit_recordings([got], BED, torque_points=mode)
    assert clutch_recordings_document(a) == clutch_recordings_document(b)
    for x, y in zip(a.recordings, b.recordings, strict=True):
        assert np.array_equal(x.torque_position_mm, y.torque_position_mm)
        assert np.array_equal(x.torque_nm, y.torque_nm)


def test_the_grid_is_kiss_test_windows_own() -> None:
    """The grid made a stretch at a time is np.arange's, float for float."""
    f = cb._KissFinder()
    for t0 in (0.0, 0.013, 1.7e-3, 12345.678, 3.3):
        f.t0, f.delta = t0, (t0 + cb.GRID_STEP_S) - t0
        want = np.arange(t0, t0 + 500.0, cb.GRID_STEP_S)
        parts = [f._grid(a, min(a + 777, want.size)) for a in range(0, want.size, 777)]
        assert np.array_equal(np.concatenate(parts), want)


def test_without_clutch_torque_or_kiss_test(rec: Recording) -> None:
    """A recording without clutch_torque: no samples taken; one cut before the tests: no
    kiss-point window (the fit then says so, as for the whole recording)."""
    from amtlog.recording import Stream

    streams = {k: s for k, s in rec.streams.items() if k != "clutch_torque"}
    got = cb.evidence_from_blocks(blocks_of(streams, 3.0), "plain", BED)
    assert got.torque is None and len(got.kiss_windows) == 2
    short = {k: Stream(s.t[s.t < 1.0], s.v[s.t < 1.0]) for k, s in streams.items()}
    got = cb.evidence_from_blocks(blocks_of(short, 0.3), "short", BED)
    assert got.kiss_windows == () and got.startups == ()


def test_cli_reads_in_blocks_and_gives_the_whole_files_fit(
    tmp_path: Path, sim: Simulation, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "worn.mcap"
    write_mcap(sim, path)
    bed = tmp_path / "bed.toml"
    bed.write_text(bed_toml(sim.config, extra="max_wear_offset_mm = 1.0\n"))
    args = ["fit-clutch", str(path), "--bed", str(bed), "--json"]
    monkeypatch.setattr(cb, "BLOCK_S", 4.0)
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 0, (res.output, res.exception)
    got = json.loads(res.output[res.output.index("{") :])
    from amtlog.config import load_bed

    cfg = load_bed(bed)
    whole = clutch_recordings_document(clutch.fit_recordings([load_recording(path, cfg)], cfg))
    assert got == json.loads(json.dumps(whole))
