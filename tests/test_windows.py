"""Reading in blocks gives the estimates of the whole recording in memory, start-up for start-up."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np
import pytest

from amtlog import units
from amtlog.config import Bed
from amtlog.estimate import estimate_recording, estimate_window
from amtlog.recording import Recording, Stream
from amtlog.segment import MAX_STARTUP_S, MOTION_LEAD_S, Startup, find_startups
from amtlog.simulate import SimConfig, StartupSpec, simulate, to_recording
from amtlog.windows import blocks_of, startup_windows


@pytest.fixture(scope="module")
def mixed() -> Recording:
    """Four start-ups: ok, aborted, ok in 3rd gear, and one the recording cuts off."""
    cfg = SimConfig(
        startups=(
            StartupSpec(1, 1285.2, 1.0),
            StartupSpec(1, 1285.2, 1.0, abort_after_s=2.9),
            StartupSpec(3, 1000.0, 0.8),
            StartupSpec(1, 700.0, 1.5),
        ),
        seed=11,
    )
    rec = to_recording(simulate(cfg))
    # cut the recording in the middle of the last start-up's slip
    last = find_startups(rec, Bed())[-1]
    assert last.t_lockup_s is not None
    cut = 0.5 * (last.t_start_s + last.t_lockup_s) + 0.5
    streams = {k: Stream(s.t[s.t <= cut], s.v[s.t <= cut]) for k, s in rec.streams.items()}
    return _rebuilt(rec, streams)


def _rebuilt(rec: Recording, streams: dict[str, Stream]) -> Recording:
    from amtlog.align import align

    return Recording(rec.path, rec.format, rec.dt_s, align(streams, rec.dt_s), streams, ())


def _in_blocks(rec: Recording, bed: Bed, block_s: float) -> list[dict[str, object]]:
    wins = startup_windows(blocks_of(rec.streams, block_s), bed, rec.path)
    return [estimate_window(w, bed).to_json() for w in wins]


def _same(a: list[dict[str, object]], b: list[dict[str, object]]) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert x.keys() == y.keys()
        for k in x:
            u, v = x[k], y[k]
            if isinstance(u, float) and isinstance(v, float):
                # residual statistics are sums of differences of nearly equal numbers: a last
                # digit of the estimate moves them by ~1e-10 (they are not estimates)
                tol = 1e-8 if k.startswith("residual_") else 1e-12
                assert math.isclose(u, v, rel_tol=1e-9, abs_tol=tol), (k, u, v)
            elif isinstance(u, list) and u and isinstance(u[0], float):
                assert np.allclose(u, v, rtol=1e-9, atol=1e-12), (k, u, v)  # type: ignore[arg-type]
            else:
                assert u == v, (k, u, v)


@pytest.mark.parametrize("block_s", [0.7, 2.5, 6.0, 17.3, 1e6])
def test_blocks_give_the_whole_recordings_estimates(mixed: Recording, block_s: float) -> None:
    bed = Bed()
    whole = [s.to_json() for s in estimate_recording(mixed, bed).startups]
    assert [s["status"] for s in whole] == ["ok", "aborted", "ok", "incomplete"]
    _same(_in_blocks(mixed, bed, block_s), whole)


def test_a_run_in_gear_for_longer_than_a_block(mixed: Recording) -> None:
    """Gear left engaged from one start-up through the next one's engagement: the run is
    split by the gear change only, and blocks far shorter than the run still agree."""
    gear = mixed.streams[units.GEAR]
    # drop the neutral between the first and the second start-up
    first_zero = int(np.nonzero((gear.v == 0) & (gear.t > 1.0))[0][0])
    keep = np.ones(gear.t.size, dtype=bool)
    keep[first_zero] = False
    streams = dict(mixed.streams)
    streams[units.GEAR] = Stream(gear.t[keep], gear.v[keep])
    rec = _rebuilt(mixed, streams)
    bed = Bed()
    whole = [s.to_json() for s in estimate_recording(rec, bed).startups]
    assert whole[0]["status"] == "ok"
    for block_s in (0.9, 3.1):
        _same(_in_blocks(rec, bed, block_s), whole)


def test_blocks_split_streams_exactly(mixed: Recording) -> None:
    blocks = list(blocks_of(mixed.streams, 3.0))
    assert blocks[-1].final and not any(b.final for b in blocks[:-1])
    for k, s in mixed.streams.items():
        t = np.concatenate([b.streams[k].t for b in blocks])
        assert np.array_equal(t, s.t)
    for a, b in itertools.pairwise(blocks):
        assert a.t_to_s == b.t_from_s


def _run(
    t_end: float, gear_in: float, gear_out: float, turn: float | None, lock: float | None
) -> Recording:
    """Gear engaged from ``gear_in`` to ``gear_out``; the output turns from ``turn`` on (at
    gear-in already when ``turn`` < ``gear_in``; never when None), the input reaching the
    motor's speed at ``lock`` (never when None)."""
    t = np.arange(0.0, t_end, 0.01)
    motor = np.full(t.size, 1500.0)
    if lock is None:
        n_in = np.where(t > (turn if turn is not None else np.inf), 300.0, 0.0)
    else:
        assert turn is not None
        n_in = np.clip((t - turn) / (lock - turn), 0.0, 1.0) * 1500.0
    clutch = np.where(t > (turn if turn is not None else np.inf) - 1.0, 12.0, 0.0)
    streams = {
        units.MOTOR_SPEED: Stream(t, motor),
        units.INPUT_SPEED: Stream(t, n_in),
        units.OUTPUT_SPEED: Stream(t, n_in / 14.28),
        units.CLUTCH_POSITION: Stream(t, clutch),
        units.GEAR: Stream(np.array([0.0, gear_in, gear_out]), np.array([0.0, 1.0, 0.0])),
    }
    if gear_in == 0.0:
        streams[units.GEAR] = Stream(np.array([0.0, gear_out]), np.array([1.0, 0.0]))
    return _rebuilt(Recording("<run>", "csv", 0.01, None, {}, ()), streams)  # type: ignore[arg-type]


def _carried(
    rec: Recording, block_s: float, monkeypatch: pytest.MonkeyPatch
) -> tuple[list[Startup], float]:
    """The start-ups read in blocks (windows only: no estimate), and the longest carry (s)."""
    import amtlog.windows as windows

    spans: list[float] = [0.0]
    tail = windows._tail

    def recorded(streams: dict[str, Stream], t_from: float) -> dict[str, Stream]:
        out = tail(streams, t_from)
        spans.append(max(float(s.t[-1] - s.t[0]) for s in out.values() if s.t.size))
        return out

    monkeypatch.setattr(windows, "_tail", recorded)
    got = [w.startup for w in startup_windows(blocks_of(rec.streams, block_s), Bed(), rec.path)]
    return got, max(spans)


def _same_startups(a: list[Startup], b: list[Startup]) -> None:
    assert [replace(s, run_open=False) for s in a] == [replace(s, run_open=False) for s in b]


@pytest.mark.parametrize(
    ("case", "status", "t_end", "longest"),
    [
        # gear engaged at rest for 23 minutes: only the last MOTION_LEAD_S of it is carried
        ("standing", "no_breakaway", 1399.99, MOTION_LEAD_S),
        # turning from 20 s on, never locking up: aborted MAX_STARTUP_S after it turned
        ("slipping", "aborted", 20.0 + MAX_STARTUP_S, MAX_STARTUP_S),
        # turning already at gear-in: nothing to estimate, over MAX_STARTUP_S after gear-in
        ("turning", "not_from_rest", 10.0 + MAX_STARTUP_S, MAX_STARTUP_S),
    ],
)
def test_a_long_gear_run_is_not_carried_whole(
    case: str, status: str, t_end: float, longest: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    """In gear for over 20 minutes without a lock-up: reading in blocks carries a bounded
    stretch of it (it used to carry the whole run), and gives what memory gives."""
    turn = {"standing": None, "slipping": 20.0, "turning": 5.0}[case]
    rec = _run(1500.0, 10.0, 1400.0, turn, None)
    bed = Bed()
    whole = find_startups(rec, bed)
    assert [s.status for s in whole] == [status]
    assert whole[0].t_start_s == pytest.approx(10.0)
    assert whole[0].t_end_s == pytest.approx(t_end, abs=0.011)
    got, carried = _carried(rec, 100.0, monkeypatch)
    _same_startups(got, whole)
    assert carried < longest + 100.0 + 5.0
    if status == "aborted":
        assert any("still not locked up" in w for w in whole[0].warnings)
    ests = [s.to_json() for s in estimate_recording(rec, bed).startups]
    _same(_in_blocks(rec, bed, 100.0), ests)


def test_a_startup_after_a_long_wait_in_gear(monkeypatch: pytest.MonkeyPatch) -> None:
    """Gear in at 10 s, the clutch closing only at 700 s: one ok start-up from gear-in (not
    cut off by the wait), estimated from its last MOTION_LEAD_S before it turned on; reading
    in blocks carries about that much of the wait, not the wait."""
    rec = _run(800.0, 10.0, 790.0, 700.0, 705.0)
    bed = Bed()
    [st] = find_startups(rec, bed)
    assert st.status == "ok" and st.t_start_s == pytest.approx(10.0)
    assert st.t_lockup_s is not None and 704.9 < st.t_lockup_s < 705.1
    assert st.t_from_s == pytest.approx(st.t_half_engagement_s - MOTION_LEAD_S)  # type: ignore[operator]
    for block_s in (37.0, 100.0, 600.0):
        got, carried = _carried(rec, block_s, monkeypatch)
        _same_startups(got, [st])
        assert carried < MOTION_LEAD_S + block_s + 5.0


@pytest.mark.parametrize("block_s", [7.0, 12.0, 20.0])
def test_a_recording_that_begins_in_gear(block_s: float, monkeypatch: pytest.MonkeyPatch) -> None:
    """In gear from the first row, the start-up not over within the first block: it is the
    recording's, not the rest of a run handed on (it was dropped)."""
    rec = _run(90.0, 0.0, 60.0, 10.0, 40.0)
    whole = find_startups(rec, Bed())
    assert [s.status for s in whole] == ["ok"] and whole[0].t_start_s == 0.0
    got, _ = _carried(rec, block_s, monkeypatch)
    _same_startups(got, whole)
