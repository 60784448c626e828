"""Reading in blocks gives the estimates of the whole recording in memory, start-up for start-up."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from amtlog import units
from amtlog.config import Bed
from amtlog.estimate import estimate_recording, estimate_window
from amtlog.recording import Recording, Stream
from amtlog.segment import find_startups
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
                assert math.isclose(u, v, rel_tol=1e-9, abs_tol=1e-12), (k, u, v)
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


@pytest.mark.parametrize(
    ("case", "status"),
    [("standing", "no_breakaway"), ("slipping", "aborted"), ("turning", "not_from_rest")],
)
def test_a_long_gear_run_that_is_no_startup_is_not_carried(
    case: str, status: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """In gear for over 20 minutes without a lock-up: the start-up ends MAX_STARTUP_S after
    gear-in, and reading in blocks carries no more than that (it used to carry the whole run)."""
    import amtlog.windows as windows
    from amtlog.segment import MAX_STARTUP_S

    t = np.arange(0.0, 1500.0, 0.01)
    gear = Stream(np.array([0.0, 10.0, 1400.0]), np.array([0.0, 1.0, 0.0]))
    motor = np.full(t.size, 1500.0)
    turning = {"standing": 0.0, "slipping": 20.0, "turning": 20.0}[case]
    out = np.where(t > (0.0 if case == "turning" else 20.0), turning, 0.0)
    streams = {
        units.MOTOR_SPEED: Stream(t, motor),
        units.INPUT_SPEED: Stream(t, out * 14.28),
        units.OUTPUT_SPEED: Stream(t, out),
        units.CLUTCH_POSITION: Stream(t, np.full(t.size, 12.0)),
        units.GEAR: gear,
    }
    rec = _rebuilt(Recording("<long run>", "csv", 0.01, None, {}, ()), streams)  # type: ignore[arg-type]
    bed = Bed()
    whole = [s.to_json() for s in estimate_recording(rec, bed).startups]
    assert [s["status"] for s in whole] == [status]
    assert whole[0]["t_start_s"] == pytest.approx(10.0)
    spans: list[float] = []
    tail = windows._tail

    def recorded(streams: dict[str, Stream], t_from: float) -> dict[str, Stream]:
        out = tail(streams, t_from)
        spans.append(max(float(s.t[-1] - s.t[0]) for s in out.values() if s.t.size))
        return out

    monkeypatch.setattr(windows, "_tail", recorded)
    _same(_in_blocks(rec, bed, 100.0), whole)
    assert max(spans) < MAX_STARTUP_S + 100.0 + 5.0
    if status == "aborted":
        assert any("still not locked up" in w for w in whole[0]["warnings"])  # type: ignore[attr-defined]
