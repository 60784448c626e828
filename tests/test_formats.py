"""Recordings written by other tools' official writers give the start-ups of the originals
(issue 12): protobuf and ROS 2 MCAP, MDF4, Parquet and CSV as other tools write it."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest
import writers as W

from amtlog import units
from amtlog.config import Bed, parse_bed
from amtlog.errors import BadInput, MissingChannel
from amtlog.io.ingest import iter_blocks, load_recording
from amtlog.pipeline import estimate_file
from amtlog.recording import Stream
from amtlog.simulate import Simulation, write_csv, write_mcap

BED_TOML = (Path(__file__).resolve().parent.parent / "samples" / "bed.toml").read_text()


def bed_with(mapping: str) -> Bed:
    text = BED_TOML + "\n" + mapping
    return parse_bed(tomllib.loads(text), text, "bed.toml")


@pytest.fixture(scope="module")
def originals(
    tmp_path_factory: pytest.TempPathFactory, two_gear_sim: Simulation
) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("originals")
    write_mcap(two_gear_sim, d / "rec.mcap")
    write_csv(two_gear_sim, d / "rec.csv")
    return {"mcap": d / "rec.mcap", "csv": d / "rec.csv"}


def _startups(path: Path, bed: Bed) -> list[tuple[str, int, float, float]]:
    r = estimate_file(str(path), bed, "joint", detail=False)
    out = []
    for s in r.startups:
        assert s.load_torque_nm is not None and s.inertia_kgm2 is not None
        out.append((s.status, s.gear, s.load_torque_nm, s.inertia_kgm2))
    return out


def _same(got: list[tuple[str, int, float, float]], ref: list[tuple[str, int, float, float]]):  # type: ignore[no-untyped-def]
    assert [g[:2] for g in got] == [r[:2] for r in ref]
    assert all(r[0] == "ok" for r in ref)
    for g, r in zip(got, ref, strict=True):
        assert g[2] == pytest.approx(r[2], rel=1e-3)  # load torque within 0.1 %
        assert g[3] == pytest.approx(r[3], rel=1e-3)  # inertia within 0.1 %


def _streams_equal(a: dict[str, Stream], b: dict[str, Stream]) -> None:
    assert set(a) == set(b)
    for k in a:
        np.testing.assert_allclose(a[k].t, b[k].t, rtol=0, atol=1e-6, err_msg=k)
        np.testing.assert_allclose(a[k].v, b[k].v, rtol=1e-12, err_msg=k)


@pytest.mark.parametrize("writer", sorted(W.MCAP_WRITERS))
def test_mcap_encodings_match_json(
    writer: str, tmp_path: Path, two_gear_sim: Simulation, originals: dict[str, Path]
) -> None:
    p = tmp_path / f"{writer}.mcap"
    bed = bed_with(W.MCAP_WRITERS[writer](two_gear_sim, p))
    ref = load_recording(originals["mcap"], bed_with(""))
    rec = load_recording(p, bed)
    assert not rec.warnings
    _streams_equal(rec.streams, ref.streams)
    # the block reader (what estimate uses) hands out the same samples
    blocks = list(iter_blocks(p, bed, block_s=5.0))
    assert len(blocks) > 2 and blocks[-1].final
    for name, s in rec.streams.items():
        t = np.concatenate([b.streams[name].t for b in blocks])
        np.testing.assert_array_equal(t, s.t)
    _same(_startups(p, bed), _startups(originals["mcap"], bed_with("")))


def test_mdf4_multirate_matches_json(
    tmp_path: Path, two_gear_sim: Simulation, originals: dict[str, Path]
) -> None:
    p = tmp_path / "rec.mf4"
    W.write_mdf(two_gear_sim, p)
    rec = load_recording(p, bed_with(""))
    assert rec.format == "mdf"
    _streams_equal(rec.streams, load_recording(originals["mcap"]).streams)
    _same(_startups(p, bed_with("")), _startups(originals["mcap"], bed_with("")))


@pytest.mark.parametrize("variant", ["parquet", *W.CSV_VARIANTS])
def test_tables_match_csv(
    variant: str, tmp_path: Path, two_gear_sim: Simulation, originals: dict[str, Path]
) -> None:
    # no name says the format: detection is by content
    p = tmp_path / f"recording_{variant}.dat"
    if variant == "parquet":
        mapping = W.write_parquet(two_gear_sim, p)
    else:
        mapping = W.write_csv_variant(two_gear_sim, p, variant)
    bed = bed_with(mapping)
    rec = load_recording(p, bed)
    assert rec.format == ("parquet" if variant == "parquet" else "csv")
    assert not rec.warnings, rec.warnings
    ref = load_recording(originals["csv"], bed_with(""))
    for k, s in ref.streams.items():
        np.testing.assert_allclose(rec.streams[k].t, s.t, atol=1e-6, err_msg=k)
        np.testing.assert_allclose(rec.streams[k].v, s.v, rtol=1e-12, err_msg=k)
    _same(_startups(p, bed), _startups(originals["csv"], bed_with("")))


@pytest.mark.parametrize(("variant", "unit"), [("ms_unmapped", "ms"), ("epoch_ns_unmapped", "ns")])
def test_time_not_in_seconds_is_read_in_its_unit_with_a_warning(
    variant: str, unit: str, tmp_path: Path, two_gear_sim: Simulation, originals: dict[str, Path]
) -> None:
    p = tmp_path / "rec.csv"
    W.write_csv_variant(two_gear_sim, p, variant)
    rec = load_recording(p, bed_with(""))
    assert len(rec.warnings) == 1
    assert f'read it as {unit} (say so with [channels.time] unit = "{unit}")' in rec.warnings[0]
    assert rec.duration_s == pytest.approx(load_recording(originals["csv"]).duration_s)
    _same(_startups(p, bed_with("")), _startups(originals["csv"], bed_with("")))


def test_csv_unit_in_header_is_checked_and_converted(tmp_path: Path) -> None:
    rows = ["time [s],motor_speed [rad/s],input_speed,output_speed,clutch_position [m],gear"]
    rows += [f"{k * 0.01},{100.0},0,0,{0.007},0" for k in range(50)]
    p = tmp_path / "units.csv"
    p.write_text("\n".join(rows) + "\n")
    rec = load_recording(p)
    assert rec.streams[units.MOTOR_SPEED].v[0] == pytest.approx(100.0 * 30 / np.pi)
    assert rec.streams[units.CLUTCH_POSITION].v[0] == pytest.approx(7.0)
    p.write_text(p.read_text().replace("motor_speed [rad/s]", "motor_speed [V]"))
    with pytest.raises(BadInput, match=r"channel motor_speed: the file gives the unit 'V'"):
        load_recording(p)


def test_unsupported_encoding_names_topic_and_encoding(tmp_path: Path) -> None:
    from mcap.writer import Writer

    p = tmp_path / "cbor.mcap"
    with p.open("wb") as f:
        w = Writer(f)
        w.start()
        cid = w.register_channel("/tcu/speeds", "cbor", 0)
        w.add_message(cid, log_time=1, data=b"\xa0", publish_time=1)
        w.finish()
    with pytest.raises(MissingChannel, match=r"/tcu/speeds: message encoding 'cbor'"):
        load_recording(p)
    bed = bed_with('[channels.motor_speed]\ntopic = "/tcu/speeds"\n')
    with pytest.raises(MissingChannel, match=r"topic /tcu/speeds cannot be read: message encod"):
        load_recording(p, bed)
    with pytest.raises(MissingChannel, match=r"topic /tcu/speeds cannot be read"):
        iter_blocks(p, bed)


def test_unknown_format_names_the_formats_read(tmp_path: Path) -> None:
    p = tmp_path / "rec.bin"
    p.write_bytes(b"\x00\x01\x02\x03" * 100)
    with pytest.raises(
        BadInput, match=r"not a recording .*amtlog reads MCAP .*MDF4, Parquet or CSV"
    ):
        load_recording(p)


@pytest.mark.parametrize(
    ("suffix", "says"), [(".mf4", "an MDF4"), (".parquet", "a Parquet"), (".mcap", "an MCAP")]
)
def test_a_text_file_named_as_a_binary_format_is_refused(
    suffix: str, says: str, tmp_path: Path
) -> None:
    p = tmp_path / f"rec{suffix}"
    p.write_text("time,motor_speed\n0,1\n")
    with pytest.raises(BadInput, match=rf"rec\{suffix}: not {says} file \(first bytes"):
        load_recording(p)


def amtlog_cli(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """Exit code, stdout and stderr of ``amtlog ARGS`` (errors mapped as the shell sees)."""
    from amtlog.cli import main

    try:
        main(args)
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def _amtlog(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    """Exit code and stdout + stderr of ``amtlog ARGS``."""
    code, out, err = amtlog_cli(args, capsys)
    return code, out + err


def test_a_folder_without_recordings_is_not_found(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bed = Path(__file__).resolve().parent.parent / "samples" / "bed.toml"
    (tmp_path / "empty").mkdir()
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "notes.txt").write_text("hello\n")
    for folder, says in ((tmp_path / "empty", "(it is empty)"), (junk, "it holds notes.txt")):
        code, out = _amtlog(["estimate", str(folder), "--bed", str(bed)], capsys)
        assert code == 3, out
        assert "no recording in this folder" in out and says in out


def test_report_on_results_without_recordings_fails(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import json

    from amtlog.simulate import SimConfig, StartupSpec, simulate

    rec = tmp_path / "rec.csv"
    write_csv(simulate(SimConfig(startups=(StartupSpec(1, 1000.0),), seed=1)), rec)
    out = tmp_path / "out"
    bed = Path(__file__).resolve().parent.parent / "samples" / "bed.toml"
    code, text = _amtlog(["estimate", str(rec), "--bed", str(bed), "--out", str(out)], capsys)
    assert code == 0, text
    doc = json.loads((out / "estimate.json").read_text())
    doc["recordings"] = []
    (out / "estimate.json").write_text(json.dumps(doc))
    code, text = _amtlog(["report", str(out / "estimate.json")], capsys)
    assert code == 3, text
    assert "FAIL" in text and "nothing analysed" in text


@pytest.fixture(scope="module")
def reference_startups(
    originals: dict[str, Path],
) -> dict[str, list[tuple[str, int, float, float]]]:
    return {k: _startups(p, bed_with("")) for k, p in originals.items()}


TEMPLATE_LAYOUTS = [
    *sorted(W.MCAP_WRITERS),
    "mdf",
    "mdf_vector",
    "parquet",
    "parquet_datetime",
    *(f"csv_{v}" for v in W.CSV_VARIANTS),
    "csv_ms_unmapped",
    "csv_epoch_ns_unmapped",
]


def _write_layout(layout: str, sim: Simulation, p: Path) -> None:
    if layout in W.MCAP_WRITERS:
        W.MCAP_WRITERS[layout](sim, p)
    elif layout.startswith("mdf"):
        W.write_mdf(sim, p, vector=layout == "mdf_vector")
    elif layout == "parquet":
        W.write_parquet(sim, p)
    elif layout == "parquet_datetime":
        import polars as pl

        frame = pl.DataFrame(W.csv_frame(sim))
        stamp = (pl.col("time") * 1e6).round().cast(pl.Int64) + 1_765_800_000_000_000
        frame.with_columns(stamp.cast(pl.Datetime("us")).alias("timestamp")).drop(
            "time"
        ).write_parquet(p)
    else:
        W.write_csv_variant(sim, p, layout.removeprefix("csv_"))


@pytest.mark.parametrize("layout", TEMPLATE_LAYOUTS)
def test_info_describes_any_file_and_its_bed_template_maps_it(
    layout: str,
    tmp_path: Path,
    two_gear_sim: Simulation,
    reference_startups: dict[str, list[tuple[str, int, float, float]]],
    capsys: pytest.CaptureFixture[str],
) -> None:
    """``info`` needs no bed; the template it writes, added to the bed's own tables, is
    accepted by ``estimate --bed`` on the same file, which then finds the start-ups of the
    original (every layout the suite builds: MCAP by each writer, MDF4 with canonical and
    Vector-style names and units, Parquet, every CSV variant)."""
    import json

    p = tmp_path / f"rec_{layout}"
    _write_layout(layout, two_gear_sim, p)
    code, out = _amtlog(["info", str(p), "--json"], capsys)
    assert code in (0, 6), out  # 6: the canonical names are not all there
    doc = json.loads(out[: out.rindex("}") + 1])["files"][0]
    c = doc["contents"]
    if layout in W.MCAP_WRITERS:
        topics = {t["topic"]: t for t in c["topics"]}
        assert all(t["messages"] > 0 and t["fields"] for t in topics.values())
        assert any(t["rate_hz"] == pytest.approx(100.0, rel=1e-3) for t in topics.values())
    elif layout.startswith("mdf"):
        assert len(c["groups"]) >= 3  # one per rate
    else:
        assert len(c["columns"]) == 6
    template = tmp_path / "template.toml"
    code, out = _amtlog(["info", str(p), "--bed-template", str(template)], capsys)
    assert code == 0, out
    bed = tmp_path / "bed.toml"
    bed.write_text(BED_TOML + "\n" + template.read_text())
    code, out, err = amtlog_cli(["estimate", str(p), "--bed", str(bed), "--json"], capsys)
    assert code == 0, err
    assert "warning" not in err, err  # the template says the time unit the steps show
    got = [
        (s["status"], s["gear"], s["load_torque_nm"], s["inertia_kgm2"])
        for s in json.loads(out)["recordings"][0]["startups"]
    ]
    ref = "csv" if layout.startswith(("csv", "parquet")) else "mcap"
    _same(got, reference_startups[ref])


def test_the_docs_mappings_for_asammdf_and_a_daq_csv(
    tmp_path: Path,
    two_gear_sim: Simulation,
    reference_startups: dict[str, list[tuple[str, int, float, float]]],
) -> None:
    """The bed-file lines docs/recordings.md shows for an MDF4 named as Vector tools do and
    for a DAQ's CSV are the ones these files need."""
    doc = (Path(__file__).resolve().parent.parent / "docs" / "recordings.md").read_text()

    def block(marker: str) -> list[str]:
        lines = []
        for line in doc[doc.index(marker) :].splitlines():
            if not line.startswith("    "):
                break
            lines.append(line[4:])
        return lines

    mdf = tmp_path / "vector.mf4"
    W.write_mdf(two_gear_sim, mdf, vector=True)
    lines = block('    [channels.motor_speed]\n    column = "n_mot"')
    assert not any(line.startswith("unit") for line in lines)  # the file's units are used
    _same(_startups(mdf, bed_with("\n".join(lines))), reference_startups["mcap"])
    daq = tmp_path / "daq.csv"
    W.write_csv_variant(two_gear_sim, daq, "daq")
    lines = block('    [channels.time]\n    column = "Zeit"')
    _same(_startups(daq, bed_with("\n".join(lines))), reference_startups["csv"])
    assert "Zeit;Motordrehzahl;n_ein;n_aus;Kupplungsweg;Gang\n    ms;1/min;1/min;1/min;mm;-" in doc
    assert daq.read_text().startswith(
        "Zeit;Motordrehzahl;n_ein;n_aus;Kupplungsweg;Gang\nms;1/min;1/min;1/min;mm;-\n"
    )


def test_info_on_a_file_without_the_amt_channels(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A robot's MCAP (a Twist on a ROS 2 topic) is described, with nested fields."""
    from mcap_ros2.writer import Writer

    p = tmp_path / "robot.mcap"
    twist = (
        "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n" + "=" * 40 + "\n"
        "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
    )
    with p.open("wb") as f:
        w = Writer(f)
        s = w.register_msgdef("geometry_msgs/msg/Twist", twist)
        for k in range(20):
            v = {"x": k * 0.1, "y": 0.0, "z": 0.0}
            w.write_message("/cmd_vel", s, {"linear": v, "angular": v}, log_time=k * 10**8)
        w.finish()
    code, out = _amtlog(["info", str(p)], capsys)
    assert code == 6, out  # described, and still not a recording amtlog can analyse
    assert "/cmd_vel" in out and "linear.x (float64)" in out and "10.0" in out
    assert "required channels" in out


@pytest.mark.parametrize("layout", ["json", "ros2_std"])
def test_estimates_mcap_round_trips_through_the_official_reader(
    layout: str,
    tmp_path: Path,
    two_gear_sim: Simulation,
    originals: dict[str, Path],
    capsys: pytest.CaptureFixture[str],
) -> None:
    """estimates.mcap holds every start-up, its events and every observation of the
    estimate, on the recording's log_time base, as estimate.json and observations.parquet."""
    import json

    import polars as pl

    from amtlog.io.estimates_mcap import (
        TOPIC_ESTIMATE,
        TOPIC_EVENT,
        TOPIC_STARTUP,
        read_estimates_mcap,
    )
    from amtlog.simulate import EPOCH_NS

    if layout == "json":
        rec, mapping = originals["mcap"], ""
    else:
        rec = tmp_path / "rec.mcap"
        mapping = W.write_ros2_std(two_gear_sim, rec)
    bed = tmp_path / "bed.toml"
    bed.write_text(BED_TOML + "\n" + mapping)
    out = tmp_path / "out"
    code, text = _amtlog(["estimate", str(rec), "--bed", str(bed), "--out", str(out)], capsys)
    assert code == 0, text
    doc = json.loads((out / "estimate.json").read_text())
    startups = doc["recordings"][0]["startups"]
    got = read_estimates_mcap(out / "estimates.mcap")
    assert [m["index"] for _t, m in got[TOPIC_STARTUP]] == [s["index"] for s in startups]
    for (t, m), s in zip(got[TOPIC_STARTUP], startups, strict=True):
        assert m["recording"] == str(rec)
        assert m["load_torque_nm"] == s["load_torque_nm"]
        assert m["inertia_kgm2"] == s["inertia_kgm2"]
        assert m["load_torque_ci95_nm"] == s["load_torque_ci95_nm"]
        # the recording's own clock: its first sample is EPOCH_NS
        assert t == EPOCH_NS + round(s["t_start_s"] * 1e9)
    events = {(m["startup"], m["event"]): (t, m["t_s"]) for t, m in got[TOPIC_EVENT]}
    for s in startups:
        assert events[(s["index"], "start")][1] == s["t_start_s"]
        assert events[(s["index"], "lockup")][1] == s["t_lockup_s"]
    obs = pl.read_parquet(out / "observations.parquet")
    est = got[TOPIC_ESTIMATE]
    assert len(est) == obs.height > 0
    # in the file's order (by time), the same rows as observations.parquet (NaN: null)
    est_sorted = sorted((m for _t, m in est), key=lambda m: (m["startup"], m["observation"]))
    rows = sorted(obs.iter_rows(named=True), key=lambda r: (r["startup"], r["observation"]))
    for m, row in zip(est_sorted, rows, strict=True):
        for field, col in (("inertia_kgm2", "inertia_rls_kgm2"), ("load_torque_hi_nm",) * 2):
            want = row[col]
            assert m[field] == (None if want is None or want != want else want)
    times = [t for topic in got.values() for t, _m in topic]
    assert min(times) >= EPOCH_NS


@pytest.mark.parametrize(
    ("toml", "match"),
    [
        ('[channels.time]\nunit = "min"\n', r"bed\.toml:2: time unit 'min'"),
        ('[csv]\nseparator = ":"\n', r"bed\.toml:2: csv\.separator ':'"),
        ('[csv]\ndecimal = ";"\n', r"bed\.toml:2: csv\.decimal ';'"),
        ('[csv]\nquote = "x"\n', r"unknown key 'quote' in \[csv\]"),
    ],
)
def test_new_bed_keys_are_checked(toml: str, match: str) -> None:
    from amtlog.errors import ConfigError

    with pytest.raises(ConfigError, match=match):
        parse_bed(tomllib.loads(toml), toml, "bed.toml")


def test_csv_table_of_the_bed_overrides_detection(tmp_path: Path) -> None:
    # one column only: nothing to detect the separator from, so the bed says it
    p = tmp_path / "r.csv"
    rows = ["time|motor_speed|input_speed|output_speed|clutch_position|gear"]
    rows += [f"{k / 100:.2f}|1500|0|0|7|0".replace(".", ",") for k in range(30)]
    p.write_text("\n".join(rows) + "\n")
    rec = load_recording(p, bed_with('[csv]\nseparator = "|"\ndecimal = ","\n'))
    assert rec.streams[units.MOTOR_SPEED].t[-1] == pytest.approx(0.29)


def test_mdf_without_asammdf_names_the_extra(
    tmp_path: Path, two_gear_sim: Simulation, monkeypatch: pytest.MonkeyPatch
) -> None:
    import builtins

    p = tmp_path / "rec.mf4"
    W.write_mdf(two_gear_sim, p)
    real = builtins.__import__

    def no_asammdf(name: str, *args: object, **kw: object) -> object:
        if name == "asammdf" or name.startswith("asammdf."):
            raise ImportError("No module named 'asammdf'")
        return real(name, *args, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(builtins, "__import__", no_asammdf)
    with pytest.raises(BadInput, match=r"pip install 'amtlog\[mdf\]'"):
        load_recording(p)


def test_a_bad_protobuf_payload_is_skipped_with_a_warning(
    tmp_path: Path, two_gear_sim: Simulation
) -> None:
    from mcap.reader import make_reader
    from mcap.writer import Writer

    src = tmp_path / "pb.mcap"
    mapping = W.write_protobuf_custom(two_gear_sim, src)
    out = tmp_path / "pb_bad.mcap"
    with src.open("rb") as f, out.open("wb") as g:
        r = make_reader(f)
        w = Writer(g)
        w.start()
        ids: dict[int, int] = {}
        sids: dict[int, int] = {}
        speeds = 0
        for schema, ch, m in r.iter_messages():
            assert schema is not None
            speeds += ch.topic == "/tcu/speeds"
            if schema.id not in sids:
                sids[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if ch.id not in ids:
                ids[ch.id] = w.register_channel(ch.topic, ch.message_encoding, sids[schema.id])
            data = b"\xff\xff\xff" if speeds == 10 and ch.topic == "/tcu/speeds" else m.data
            w.add_message(ids[ch.id], log_time=m.log_time, data=data, publish_time=m.log_time)
        w.finish()
    rec = load_recording(out, bed_with(mapping))
    assert any("/tcu/speeds: 1 messages do not decode; skipped them" in w for w in rec.warnings)
    assert rec.streams[units.MOTOR_SPEED].t.size == two_gear_sim.t.size - 1


@pytest.mark.parametrize(
    ("kind", "bed_unit"),
    [("ns", "s"), ("us", None), ("ms", "s"), ("duration_us", "ms"), ("stamp_ns", None)],
)
def test_parquet_temporal_time_is_read_in_its_own_unit(
    kind: str,
    bed_unit: str | None,
    tmp_path: Path,
    two_gear_sim: Simulation,
    originals: dict[str, Path],
) -> None:
    """A Datetime (ns, us, ms) or Duration time column is read by its own unit, whatever
    ``[channels.time] unit`` says (a unit other than s is said not to apply); a column
    named otherwise is the time when it is the only Datetime."""
    import polars as pl

    frame = pl.DataFrame(W.csv_frame(two_gear_sim))
    ns = (pl.col("time") * 1e9).round().cast(pl.Int64)
    name = "stamp" if kind.startswith("stamp") else "time"
    if kind.startswith("duration"):
        t = ns.cast(pl.Duration("ns")).dt.cast_time_unit("us")
    else:
        tu = kind.removeprefix("stamp_")
        epoch = pl.lit(1_765_800_000_000_000_000)  # 2025-12-15 in ns
        t = (epoch + ns).cast(pl.Datetime("ns", "UTC")).dt.cast_time_unit(tu)  # type: ignore[arg-type]
    p = tmp_path / "rec.parquet"
    frame.with_columns(t.alias(name)).drop("time" if name != "time" else []).write_parquet(p)
    mapping = "" if bed_unit is None else f'[channels.time]\nunit = "{bed_unit}"\n'
    rec = load_recording(p, bed_with(mapping))
    if bed_unit in (None, "s"):
        assert not rec.warnings
    else:
        assert rec.warnings == (
            f"{p}: time column 'time' is Duration(time_unit='us'), which carries its own"
            f" unit; [channels.time] unit = {bed_unit!r} does not apply to it",
        )
    ref = load_recording(originals["csv"])
    for k, s in ref.streams.items():
        np.testing.assert_allclose(rec.streams[k].t, s.t, atol=1e-6, err_msg=k)
    _same(_startups(p, bed_with(mapping)), _startups(originals["csv"], bed_with("")))


def test_parquet_text_columns_are_named_as_not_numeric(
    tmp_path: Path, two_gear_sim: Simulation
) -> None:
    import polars as pl

    frame = pl.DataFrame(W.csv_frame(two_gear_sim))
    p = tmp_path / "rec.parquet"
    frame.with_columns(pl.col("gear").cast(pl.String)).write_parquet(p)
    with pytest.raises(
        MissingChannel,
        match=rf"^{p}: column 'gear' \(channel gear\) is there but is not numeric \(String\)",
    ):
        load_recording(p)
    frame.with_columns(pl.col("time").cast(pl.String)).write_parquet(p)
    with pytest.raises(MissingChannel, match=r"column 'time' \(the time\) is there but is not"):
        load_recording(p)
    # mapped by the bed under another name, the same
    frame.rename({"gear": "Gang"}).with_columns(pl.col("Gang").cast(pl.String)).write_parquet(p)
    with pytest.raises(MissingChannel, match=r"column 'Gang' \(channel gear\) is there but"):
        load_recording(p, bed_with('[channels.gear]\ncolumn = "Gang"\n'))
    # an optional channel as text: absent, with a warning
    frame.with_columns(pl.lit("n/a").alias("clutch_torque")).write_parquet(p)
    rec = load_recording(p)
    assert units.CLUTCH_TORQUE not in rec.streams
    assert rec.warnings == (
        f"{p}: column 'clutch_torque' (clutch_torque) is not numeric (String); ignored it",
    )


def test_units_as_mdf_tools_and_daqs_write_them(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``-`` for the gear and ``1/min`` (``rev/min``, ``U/min``) for a speed are accepted in
    a bed; a file unit amtlog does not know is a comment in the template (the bed still
    parses) and estimate asks for it."""
    for ch, unit in (("gear", "-"), ("motor_speed", "1/min"), ("input_speed", "U/min"),
                     ("output_speed", "rev/min")):  # fmt: skip
        bed = bed_with(f'[channels.{ch}]\nunit = "{unit}"\n')
        assert units.to_canonical_factor(ch, bed.channels[ch].unit or "") == 1.0
    rows = ["time,motor_speed [kV],input_speed,output_speed,clutch_position,gear [-]"]
    rows += [f"{k * 0.01:.2f},1500,0,0,7,0" for k in range(50)]
    p = tmp_path / "odd.csv"
    p.write_text("\n".join(rows) + "\n")
    template = tmp_path / "template.toml"
    code, out = _amtlog(["info", str(p), "--bed-template", str(template)], capsys)
    assert code == 0, out
    text = template.read_text()
    assert (
        "# unit = \"rpm\"  # the file says 'kV', not a unit of motor_speed amtlog knows: say"
        " which of 1/min, U/min, rad/s, rev/min, rpm it is"
    ) in text
    assert 'unit = "-"  # as the file says; amtlog reads 1' in text
    bed = bed_with(text)  # parses: no exit 5
    with pytest.raises(BadInput, match=r"channel motor_speed: the file gives the unit 'kV'"):
        load_recording(p, bed)
