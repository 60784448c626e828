"""load_recording: CSV and MCAP into the canonical recording, mappings, units, damage, errors."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.writer import Writer

from amtlog import units
from amtlog.config import Bed, ChannelMap
from amtlog.errors import BadInput, InputNotFound, MissingChannel
from amtlog.io.ingest import load_recording

T0 = 1_700_000_000_000_000_000
MS = 1_000_000


def write_mcap(path: Path, topics: dict[str, list[tuple[int, Any]]], **kw: Any) -> Path:
    with path.open("wb") as f:
        w = Writer(f, **kw)
        w.start()
        sid = w.register_schema("msg", "jsonschema", b"{}")
        ids = {t: w.register_channel(t, "json", sid) for t in topics}
        msgs = sorted((lt, t, m) for t, ms in topics.items() for lt, m in ms)
        for lt, t, m in msgs:
            w.add_message(ids[t], lt, json.dumps(m).encode(), lt)
        w.finish()
    return path


def multirate(n: int = 300, t0: int = T0) -> dict[str, list[tuple[int, Any]]]:
    """Speeds at 100 Hz, clutch 100 Hz 3 ms later, gear only when it changes."""
    sp = [
        (
            t0 + i * 10 * MS,
            {"motor_speed": 1480.0 + i, "input_speed": float(i // 4 * 4), "output_speed": i / 10},
        )
        for i in range(n)
    ]
    cl = [(t0 + i * 10 * MS + 3 * MS, {"clutch_position": 0.02 * i}) for i in range(n)]
    gear = [(t0 + 5 * MS, {"gear": 0}), (t0 + 1000 * MS, {"gear": 1})]
    return {"/tcu/speeds": sp, "/tcu/clutch": cl, "/tcu/gear": gear}


CSV_HEADER = "time,motor_speed,input_speed,output_speed,clutch_position,gear\n"


def write_csv(path: Path, rows: list[str], header: str = CSV_HEADER) -> Path:
    path.write_text(header + "".join(r + "\n" for r in rows))
    return path


def good_rows(n: int, t0: float = 0.0) -> list[str]:
    return [
        f"{t0 + i * 0.01:.2f},{1000 + i},{i},{i / 2},{i * 0.1:.1f},{1 if i > 5 else 0}"
        for i in range(n)
    ]


# --- MCAP ------------------------------------------------------------------------------------


def test_mcap_multirate_default_mapping(tmp_path: Path) -> None:
    rec = load_recording(write_mcap(tmp_path / "r.mcap", multirate()))
    f = rec.frame
    assert rec.format == "mcap"
    assert f.columns == [
        "time",
        "motor_speed",
        "input_speed",
        "output_speed",
        "clutch_position",
        "gear",
    ]
    assert f.height == 300
    # time from the first mapped message (the speeds at t0)
    assert rec.streams["clutch_position"].t[0] == pytest.approx(0.003, abs=1e-12)
    # native streams keep the exact update instants
    np.testing.assert_allclose(rec.streams["gear"].t, [0.005, 1.0])
    # held gear: before its first sample it takes the first value; the change at 1.0 s is not
    # moved: row 100 (t = 1.00 s) already shows it, row 99 does not
    g = f["gear"].to_numpy()
    assert g[99] == 0 and g[100] == 1
    # 3 ms phase: x = 0.02 * (t - 0.003) / 0.01 interpolated onto the grid
    x = f["clutch_position"].to_numpy()
    t = f["time"].to_numpy()
    np.testing.assert_allclose(x[1:-1], 2.0 * (t[1:-1] - 0.003), atol=1e-9)
    info = {c.name: c for c in rec.channels}
    assert info["motor_speed"].source == "/tcu/speeds/motor_speed"
    assert info["clutch_position"].rate_hz == pytest.approx(100.0)
    assert info["motor_speed"].unit == "rpm"
    assert rec.message_counts == {"/tcu/speeds": 300, "/tcu/clutch": 300, "/tcu/gear": 2}
    assert rec.warnings == ()


def test_mcap_mapping_nested_field_and_units(tmp_path: Path) -> None:
    topics = multirate()
    # output speed moved to a nested field in rad/s, clutch position in m
    topics["/daq"] = [
        (lt, {"shaft": {"n_out": m["output_speed"] * math.pi / 30.0}})
        for lt, m in topics["/tcu/speeds"]
    ]
    topics["/tcu/clutch"] = [
        (lt, {"x": m["clutch_position"] / 1000.0}) for lt, m in topics["/tcu/clutch"]
    ]
    bed = Bed(
        channels={
            "output_speed": ChannelMap(
                "output_speed", topic="/daq", field="shaft.n_out", unit="rad/s"
            ),
            "clutch_position": ChannelMap("clutch_position", field="x", unit="m"),
        }
    )
    rec = load_recording(write_mcap(tmp_path / "r.mcap", topics), bed)
    np.testing.assert_allclose(rec.streams["output_speed"].v, np.arange(300) / 10, atol=1e-9)
    np.testing.assert_allclose(rec.streams["clutch_position"].v, 0.02 * np.arange(300), atol=1e-9)
    info = {c.name: c for c in rec.channels}
    assert info["output_speed"].source == "/daq/shaft.n_out"
    assert info["output_speed"].unit == "rad/s"
    assert info["clutch_position"].unit == "m"


def test_mcap_field_on_two_topics_warns(tmp_path: Path) -> None:
    topics = multirate()
    topics["/other"] = [(T0 + 7, {"gear": 3})]
    rec = load_recording(write_mcap(tmp_path / "r.mcap", topics))
    assert any("gear" in w and "/tcu/gear" in w and "/other" in w for w in rec.warnings)
    assert {c.name: c.source for c in rec.channels}["gear"] == "/tcu/gear/gear"


def test_mcap_missing_required_channel(tmp_path: Path) -> None:
    topics = multirate()
    del topics["/tcu/gear"]
    p = write_mcap(tmp_path / "r.mcap", topics)
    with pytest.raises(MissingChannel, match=r"r\.mcap: required channel gear not found") as e:
        load_recording(p)
    assert "\n" not in e.value.message


def test_mcap_mapped_topic_absent(tmp_path: Path) -> None:
    p = write_mcap(tmp_path / "r.mcap", multirate())
    bed = Bed(channels={"gear": ChannelMap("gear", topic="/nope")})
    with pytest.raises(MissingChannel, match=r"gear.*topic /nope is not in the file"):
        load_recording(p, bed)


def test_mcap_truncated_keeps_what_is_complete(tmp_path: Path) -> None:
    full = write_mcap(tmp_path / "full.mcap", multirate(3000), chunk_size=30_000)
    cut = tmp_path / "cut.mcap"
    blob = full.read_bytes()
    cut.write_bytes(blob[: int(len(blob) * 0.7)])
    rec = load_recording(cut)
    assert any("truncated" in w for w in rec.warnings)
    whole = load_recording(full)
    n = rec.frame.height
    assert 0 < n < whole.frame.height
    # what was kept is exactly the start of the full recording (the last row may still be
    # interpolating towards a sample that was lost)
    assert rec.frame.head(n - 1).equals(whole.frame.head(n - 1))


def test_not_mcap_named_mcap(tmp_path: Path) -> None:
    p = tmp_path / "fake.mcap"
    p.write_bytes(b"hello, world\n" * 10)
    with pytest.raises(BadInput, match=r"fake\.mcap: not an MCAP file"):
        load_recording(p)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InputNotFound, match=r"nothere\.mcap: no such file"):
        load_recording(tmp_path / "nothere.mcap")


@settings(
    max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(shift=st.integers(-(10**15), 10**15))
def test_time_shift_of_all_log_times_changes_nothing(tmp_path: Path, shift: int) -> None:
    a = load_recording(write_mcap(tmp_path / "a.mcap", multirate(120)))
    b = load_recording(write_mcap(tmp_path / "b.mcap", multirate(120, T0 + shift)))
    assert a.frame.equals(b.frame)
    for name, sa in a.streams.items():
        np.testing.assert_array_equal(sa.t, b.streams[name].t)


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(st.lists(st.floats(0, 3000, allow_nan=False), min_size=2, max_size=20))
def test_unit_round_trip_rad_s(tmp_path: Path, rpm: list[float]) -> None:
    rows = [
        f"{i * 0.01:.2f},{r * math.pi / 30.0!r},0,0,0,0"  # motor speed written in rad/s
        for i, r in enumerate(rpm)
    ]
    p = write_csv(tmp_path / "u.csv", rows)
    bed = Bed(channels={"motor_speed": ChannelMap("motor_speed", unit="rad/s")})
    rec = load_recording(p, bed)
    np.testing.assert_allclose(rec.streams["motor_speed"].v, rpm, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(
        units.rpm_to_rad_s(rec.streams["motor_speed"].v), np.array(rpm) * math.pi / 30
    )


# --- CSV -------------------------------------------------------------------------------------


def test_csv_default_columns_and_relative_time(tmp_path: Path) -> None:
    rec = load_recording(write_csv(tmp_path / "r.csv", good_rows(50, t0=100.0)))
    assert rec.format == "csv"
    assert rec.frame.height == 50
    assert rec.frame["time"][0] == 0.0
    assert rec.frame["gear"].to_list()[:7] == [0, 0, 0, 0, 0, 0, 1]
    assert {c.name: c.source for c in rec.channels}["gear"] == "gear"
    assert rec.message_counts == {}
    assert rec.warnings == ()


def test_csv_column_mapping_and_units(tmp_path: Path) -> None:
    header = "time,motor_speed,input_speed,n_o,x_m,gear,T_c\n"
    rows = [f"{i * 0.01:.2f},1000,0,{i * math.pi / 30.0!r},{i / 1000},1,{i}" for i in range(20)]
    bed = Bed(
        channels={
            "output_speed": ChannelMap("output_speed", column="n_o", unit="rad/s"),
            "clutch_position": ChannelMap("clutch_position", column="x_m", unit="m"),
            "clutch_torque": ChannelMap("clutch_torque", column="T_c"),
        }
    )
    p = write_csv(tmp_path / "r.csv", rows, header=header)
    rec = load_recording(p, bed)
    np.testing.assert_allclose(rec.streams["output_speed"].v, np.arange(20), atol=1e-9)
    np.testing.assert_allclose(rec.streams["clutch_position"].v, np.arange(20), atol=1e-9)
    assert "clutch_torque" in rec.frame.columns
    assert {c.name: c.source for c in rec.channels}["output_speed"] == "n_o"


def test_csv_garbage_and_nan_rows_are_dropped_with_warning(tmp_path: Path) -> None:
    rows = good_rows(20)
    rows[4] = "0.04,abc,4,2,0.4,0"
    rows[9] = "0.09,NaN,9,4.5,0.9,1"
    rows[12] = "0.12,,12,6,1.2,1"
    rec = load_recording(write_csv(tmp_path / "r.csv", rows))
    (w,) = rec.warnings
    assert "dropped 3 rows" in w and "line 6" in w and "r.csv" in w  # row 4 is on line 6
    assert "(column 'motor_speed': 3)" in w  # the channel and its count
    assert rec.streams["motor_speed"].v.size == 17
    assert rec.frame.height == 20  # the grid still covers the whole time span


def test_csv_time_backwards_is_reported_and_dropped(tmp_path: Path) -> None:
    rows = good_rows(10)
    rows.insert(6, "0.02,1,1,1,1,1")  # goes back to 0.02 s after 0.05 s
    rec = load_recording(write_csv(tmp_path / "r.csv", rows))
    (w,) = rec.warnings
    assert "time runs backwards at line 8" in w
    assert "t = 0.02 s after 0.05 s" in w and "dropped 1 rows" in w
    assert np.all(np.diff(rec.streams["gear"].t) > 0)


def test_csv_empty(tmp_path: Path) -> None:
    p = tmp_path / "e.csv"
    p.write_text("")
    with pytest.raises(BadInput, match=r"e\.csv: empty CSV"):
        load_recording(p)


def test_csv_header_only(tmp_path: Path) -> None:
    with pytest.raises(BadInput, match=r"h\.csv: no data rows"):
        load_recording(write_csv(tmp_path / "h.csv", []))


def test_csv_all_rows_bad(tmp_path: Path) -> None:
    with pytest.raises(BadInput, match=r"b\.csv: no usable data rows"):
        load_recording(write_csv(tmp_path / "b.csv", ["x,y,z,w,v,u", "a,b,c,d,e,f"]))


def test_csv_missing_required_column(tmp_path: Path) -> None:
    header = "time,motor_speed,input_speed,output_speed,gear\n"
    p = write_csv(tmp_path / "m.csv", ["0,1,2,3,1"], header=header)
    with pytest.raises(MissingChannel, match=r"m\.csv: required channel clutch_position not found"):
        load_recording(p)


def test_csv_empty_optional_column_is_ignored(tmp_path: Path) -> None:
    header = CSV_HEADER.strip() + ",output_torque\n"
    rec = load_recording(
        write_csv(tmp_path / "o.csv", [r + "," for r in good_rows(5)], header=header)
    )
    assert "output_torque" not in rec.frame.columns
    assert any("output_torque" in w for w in rec.warnings)


def test_format_is_told_by_the_mcap_magic_without_the_mcap_reader() -> None:
    import subprocess
    import sys

    from mcap.writer import MCAP0_MAGIC

    from amtlog.io import MCAP_MAGIC

    assert MCAP_MAGIC == MCAP0_MAGIC  # the official writer's
    # a CSV run does not import the MCAP reader (its import is a fixed cost of every run)
    code = (
        "import sys, amtlog.io.ingest, amtlog.pipeline;"
        " print([m for m in sys.modules if m.startswith('amtlog.io.mcap')])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
