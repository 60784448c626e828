"""One simulated recording written by other tools' official writers (tests of issue 12).

Each function writes the data of :func:`amtlog.simulate.mcap_messages` (the JSON MCAP's
multi-rate layout: speeds at 100 Hz, clutch 3 ms out of phase, gear on change) with another
writer, so a reader of that format can be checked against the JSON original:

- protobuf MCAP (mcap-protobuf-support): one custom message per topic, or
  ``google.protobuf.DoubleValue`` / ``Int32Value`` per channel;
- ROS 2 MCAP (mcap-ros2-support): custom msgs (one with a nested ``std_msgs/Header``), or
  ``std_msgs/msg/Float64`` / ``Int32`` per channel; an IDL-schema variant (hand-encoded CDR:
  the official writer has no IDL);
- MDF4 (asammdf): one channel group per rate;
- Parquet (polars) and CSV variants as other tools write them.

The bed-file mapping each layout needs is returned beside it (TOML text of ``[channels]``).
"""

from __future__ import annotations

import json
import struct
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from amtlog import units
from amtlog.simulate import (
    EPOCH_NS,
    TOPIC_CLUTCH,
    TOPIC_GEAR,
    TOPIC_SPEEDS,
    TOPIC_TORQUE,
    Simulation,
    mcap_messages,
)

_FIELDS = {
    TOPIC_SPEEDS: (units.MOTOR_SPEED, units.INPUT_SPEED, units.OUTPUT_SPEED),
    TOPIC_CLUTCH: (units.CLUTCH_POSITION,),
    TOPIC_GEAR: (units.GEAR,),
    TOPIC_TORQUE: (units.CLUTCH_TORQUE, units.OUTPUT_TORQUE),
}


def decoded(sim: Simulation) -> list[tuple[str, int, dict[str, float]]]:
    """The JSON MCAP's messages as (topic, log_time_ns, {field: value})."""
    return [(topic, t, json.loads(data)) for topic, t, data in mcap_messages(sim)]


def channel_map(per_channel: dict[str, tuple[str | None, str]]) -> str:
    """``[channels.NAME] topic/field`` tables (TOML) from {name: (topic, field)}."""
    out = []
    for name, (topic, fld) in per_channel.items():
        out.append(f"[channels.{name}]")
        if topic is not None:
            out.append(f'topic = "{topic}"')
        out.append(f'field = "{fld}"')
    return "\n".join(out) + "\n"


# --- protobuf -----------------------------------------------------------------------------


def _proto_classes() -> dict[str, Any]:
    """Message classes of a custom ``amt.*`` package, built from a FileDescriptorProto."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    fd = descriptor_pb2.FileDescriptorProto(name="amt.proto", package="amt", syntax="proto3")
    dbl = descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE
    i32 = descriptor_pb2.FieldDescriptorProto.TYPE_INT32
    msg_t = descriptor_pb2.FieldDescriptorProto.TYPE_MESSAGE
    opt = descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL

    def message(name: str, fields: list[tuple[str, int, str | None]]) -> None:
        m = fd.message_type.add(name=name)
        for i, (fname, ftype, tname) in enumerate(fields, start=1):
            f = m.field.add(name=fname, number=i, type=ftype, label=opt)
            if tname:
                f.type_name = tname

    message("Stamp", [("frame", descriptor_pb2.FieldDescriptorProto.TYPE_STRING, None)])
    message("Speeds", [(n, dbl, None) for n in _FIELDS[TOPIC_SPEEDS]])
    # nested: the field path is "actuator.position"
    message("Actuator", [("position", dbl, None)])
    message("Clutch", [("stamp", msg_t, ".amt.Stamp"), ("actuator", msg_t, ".amt.Actuator")])
    message("Gear", [("gear", i32, None)])
    message("Torque", [(n, dbl, None) for n in _FIELDS[TOPIC_TORQUE]])
    pool = descriptor_pool.DescriptorPool()
    pool.Add(fd)
    return {
        n: message_factory.GetMessageClass(pool.FindMessageTypeByName(f"amt.{n}"))
        for n in ("Speeds", "Clutch", "Gear", "Torque")
    }


def write_protobuf_custom(sim: Simulation, path: Path) -> str:
    """One custom message per topic (the clutch position nested); returns the mapping."""
    from mcap_protobuf.writer import Writer

    cls = _proto_classes()
    with path.open("wb") as f, Writer(f) as w:
        for topic, t, fields in decoded(sim):
            if topic == TOPIC_CLUTCH:
                msg = cls["Clutch"]()
                msg.stamp.frame = "clutch"
                msg.actuator.position = fields[units.CLUTCH_POSITION]
            else:
                name = {TOPIC_SPEEDS: "Speeds", TOPIC_GEAR: "Gear", TOPIC_TORQUE: "Torque"}[topic]
                msg = cls[name](**fields)
            w.write_message(topic, msg, log_time=t, publish_time=t)
    return channel_map({units.CLUTCH_POSITION: (TOPIC_CLUTCH, "actuator.position")})


def _per_channel(sim: Simulation) -> list[tuple[str, str, int, float]]:
    """(channel name, topic /amt/NAME, log_time_ns, value): one topic per channel."""
    out = []
    for _topic, t, fields in decoded(sim):
        for name, v in fields.items():
            out.append((name, f"/amt/{name}", t, v))
    return out


def per_channel_map(sim: Simulation, fld: str) -> str:
    names = [n for fs in _FIELDS.values() for n in fs if n in sim.samples]
    return channel_map({n: (f"/amt/{n}", fld) for n in names})


def write_protobuf_wrappers(sim: Simulation, path: Path) -> str:
    """``google.protobuf.DoubleValue`` per channel (``Int32Value`` for the gear)."""
    from google.protobuf.wrappers_pb2 import DoubleValue, Int32Value
    from mcap_protobuf.writer import Writer

    with path.open("wb") as f, Writer(f) as w:
        for name, topic, t, v in _per_channel(sim):
            msg = Int32Value(value=int(v)) if name == units.GEAR else DoubleValue(value=v)
            w.write_message(topic, msg, log_time=t, publish_time=t)
    return per_channel_map(sim, "value")


# --- ROS 2 --------------------------------------------------------------------------------

_HEADER_MSG = """std_msgs/Header header
float64 position
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
"""


def write_ros2_custom(sim: Simulation, path: Path) -> str:
    """Custom msgs: ``amt_msgs/msg/Speeds`` flat, ``amt_msgs/msg/Clutch`` with a Header."""
    from mcap_ros2.writer import Writer

    with path.open("wb") as f:
        w = Writer(f)
        speeds = w.register_msgdef(
            "amt_msgs/msg/Speeds",
            "\n".join(f"float64 {n}" for n in _FIELDS[TOPIC_SPEEDS]),
        )
        clutch = w.register_msgdef("amt_msgs/msg/Clutch", _HEADER_MSG)
        gear = w.register_msgdef("amt_msgs/msg/Gear", "uint8 padding\nint32 gear")
        torque = w.register_msgdef(
            "amt_msgs/msg/Torque", "\n".join(f"float64 {n}" for n in _FIELDS[TOPIC_TORQUE])
        )
        seq: dict[str, int] = {}
        for topic, t, fields in decoded(sim):
            if topic == TOPIC_CLUTCH:
                sec, nsec = divmod(t, 10**9)
                msg: dict[str, Any] = {
                    "header": {"stamp": {"sec": sec, "nanosec": nsec}, "frame_id": "clutch"},
                    "position": fields[units.CLUTCH_POSITION],
                }
                schema = clutch
            elif topic == TOPIC_GEAR:
                msg, schema = {"padding": 7, "gear": int(fields[units.GEAR])}, gear
            else:
                msg, schema = fields, speeds if topic == TOPIC_SPEEDS else torque
            s = seq.get(topic, 0)
            seq[topic] = s + 1
            w.write_message(topic, schema, msg, log_time=t, publish_time=t, sequence=s)
        w.finish()
    return channel_map({units.CLUTCH_POSITION: (TOPIC_CLUTCH, "position")})


def write_ros2_std(sim: Simulation, path: Path) -> str:
    """``std_msgs/msg/Float64`` per channel, ``std_msgs/msg/Int32`` for the gear."""
    from mcap_ros2.writer import Writer

    with path.open("wb") as f:
        w = Writer(f)
        f64 = w.register_msgdef("std_msgs/msg/Float64", "float64 data")
        i32 = w.register_msgdef("std_msgs/msg/Int32", "int32 data")
        for name, topic, t, v in _per_channel(sim):
            if name == units.GEAR:
                w.write_message(topic, i32, {"data": int(v)}, log_time=t, publish_time=t)
            else:
                w.write_message(topic, f64, {"data": v}, log_time=t, publish_time=t)
        w.finish()
    return per_channel_map(sim, "data")


_IDL = """module amt_msgs {
  module msg {
    struct Speeds {
      string label;
      double motor_speed;
      double input_speed;
      double output_speed;
    };
    struct Scalar {
      int8 kind;
      double value;
    };
  };
};
"""


def write_ros2_idl(sim: Simulation, path: Path) -> str:
    """ROS 2 CDR with ``ros2idl`` schemas, encoded by hand (no official IDL writer exists):
    speeds with a leading string, the other channels as ``Scalar`` per channel."""
    from mcap.writer import Writer

    def cdr(parts: list[tuple[str, Any]]) -> bytes:
        out = bytearray(b"\x00\x01\x00\x00")  # CDR little endian
        for kind, v in parts:
            if kind == "string":
                b = v.encode() + b"\x00"
                out += b"\x00" * (-(len(out) - 4) % 4) + struct.pack("<I", len(b)) + b
            elif kind == "int8":
                out += struct.pack("<b", v)
            else:
                out += b"\x00" * (-(len(out) - 4) % 8) + struct.pack("<d", v)
        return bytes(out)

    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="amtlog tests")
        sp = w.register_schema("amt_msgs/msg/Speeds", "ros2idl", _IDL.encode())
        sc = w.register_schema("amt_msgs/msg/Scalar", "ros2idl", _IDL.encode())
        ids: dict[str, int] = {}
        for topic, t, fields in decoded(sim):
            items = [(topic, fields)] if topic == TOPIC_SPEEDS else []
            items += [(f"/amt/{n}", {n: v}) for n, v in fields.items()] if not items else []
            for tp, fl in items:
                if tp not in ids:
                    ids[tp] = w.register_channel(tp, "cdr", sp if tp == TOPIC_SPEEDS else sc)
                if tp == TOPIC_SPEEDS:
                    data = cdr([("string", "tcu")] + [("double", fl[n]) for n in fl])
                else:
                    data = cdr([("int8", 3), ("double", next(iter(fl.values())))])
                w.add_message(ids[tp], log_time=t, data=data, publish_time=t)
        w.finish()
    names = [n for fs in list(_FIELDS.values())[1:] for n in fs if n in sim.samples]
    return channel_map({n: (f"/amt/{n}", "value") for n in names})


def write_mixed(sim: Simulation, path: Path) -> str:
    """JSON topics, the clutch on one CDR topic (``std_msgs/msg/Float64``)."""
    from mcap.writer import Writer

    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="", library="amtlog tests")
        js = w.register_schema("amt", "jsonschema", b"{}")
        f64 = w.register_schema("std_msgs/msg/Float64", "ros2msg", b"float64 data")
        ids: dict[str, int] = {}
        for topic, t, data in mcap_messages(sim):
            if topic not in ids:
                cdr = topic == TOPIC_CLUTCH
                ids[topic] = w.register_channel(topic, "cdr" if cdr else "json", f64 if cdr else js)
            if topic == TOPIC_CLUTCH:
                v = json.loads(data)[units.CLUTCH_POSITION]
                data = b"\x00\x01\x00\x00" + struct.pack("<d", v)
            w.add_message(ids[topic], log_time=t, data=data, publish_time=t)
        w.finish()
    return channel_map({units.CLUTCH_POSITION: (TOPIC_CLUTCH, "data")})


# --- MDF4, Parquet, CSV -------------------------------------------------------------------


def _rates(sim: Simulation) -> dict[str, tuple[np.ndarray, dict[str, np.ndarray]]]:
    """Per topic: time (s from the first message) and the values of its fields."""
    by: dict[str, tuple[list[float], dict[str, list[float]]]] = {}
    for topic, t, fields in decoded(sim):
        ts, vs = by.setdefault(topic, ([], {n: [] for n in fields}))
        ts.append((t - EPOCH_NS) / 1e9)
        for n, v in fields.items():
            vs[n].append(v)
    return {
        tp: (np.array(ts), {n: np.array(v) for n, v in vs.items()}) for tp, (ts, vs) in by.items()
    }


# a test bed's MDF4 as Vector / ETAS tools name it: speeds in 1/min, the clutch travel in m,
# the gear with unit "-" (name, unit, factor from the canonical unit)
VECTOR_NAMES: dict[str, tuple[str, str, float]] = {
    units.MOTOR_SPEED: ("n_mot", "1/min", 1.0),
    units.INPUT_SPEED: ("n_in", "1/min", 1.0),
    units.OUTPUT_SPEED: ("n_out", "1/min", 1.0),
    units.CLUTCH_POSITION: ("x_clutch", "m", 1e-3),
    units.GEAR: ("gear", "-", 1.0),
}


def write_mdf(sim: Simulation, path: Path, vector: bool = False) -> str:
    """MDF4 (asammdf), one channel group per topic: speeds at 100 Hz, the clutch out of
    phase, the gear on change; channel names as the canonical ones (``vector``: as
    :data:`VECTOR_NAMES`, and the bed mapping they need is returned)."""
    from asammdf import MDF, Signal

    def named(n: str) -> tuple[str, str, float]:
        return VECTOR_NAMES[n] if vector else (n, units.CHANNEL_BY_NAME[n].unit, 1.0)

    mdf = MDF(version="4.10")
    for topic, (t, vs) in _rates(sim).items():
        sigs = [
            Signal(
                samples=v.astype(np.int32) if n == units.GEAR else v * named(n)[2],
                timestamps=t,
                name=named(n)[0],
                unit=named(n)[1],
            )
            for n, v in vs.items()
        ]
        mdf.append(sigs, comment=topic)
    # asammdf adds ".mf4" to a name without it: save so, then take the name asked for
    target = path if path.suffix.lower() in (".mf4", ".mdf") else path.with_name(path.name + ".mf4")
    mdf.save(target, overwrite=True)
    mdf.close()
    if target != path:
        target.rename(path)
    if not vector:
        return ""
    return "".join(
        f'[channels.{n}]\ncolumn = "{name}"\n'
        for n, (name, _u, _f) in VECTOR_NAMES.items()
        if name != n
    )


def csv_frame(sim: Simulation) -> dict[str, np.ndarray]:
    """The columns :func:`amtlog.simulate.write_csv` writes (time in s)."""
    import polars as pl

    from amtlog.simulate import write_csv

    tmp = Path(__file__).parent / ".csv_frame.tmp.csv"
    write_csv(sim, tmp)
    df = pl.read_csv(tmp)
    tmp.unlink()
    return {c: df[c].to_numpy() for c in df.columns}


def write_parquet(sim: Simulation, path: Path) -> str:
    import polars as pl

    pl.DataFrame(csv_frame(sim)).write_parquet(path)
    return ""


def _fmt(v: Any, comma: bool) -> str:
    if isinstance(v, np.integer):
        return str(int(v))
    s = repr(float(v)) if not float(v).is_integer() else str(int(v))
    return s.replace(".", ",") if comma else s


def write_csv_variant(sim: Simulation, path: Path, variant: str) -> str:
    """The CSV of :func:`amtlog.simulate.write_csv` as other tools write it; returns the bed
    mapping it needs (TOML; empty when none)."""
    cols = csv_frame(sim)
    names = list(cols)
    sep, comma, nl, bom = ",", False, "\n", ""
    header = list(names)
    extra: list[str] = []
    time: np.ndarray = np.asarray(cols[units.TIME], dtype=np.float64)
    ns = EPOCH_NS + np.round(time * 1e9).astype(np.int64)  # exact: integer nanoseconds
    mapping = ""
    unit_of = {n: units.CHANNEL_BY_NAME[n].unit for n in names if n != units.TIME}
    unit_of[units.TIME] = "s"
    if variant == "asammdf":  # asammdf's export: the time column is "timestamps"
        header[0] = "timestamps"
        mapping = '[channels.time]\ncolumn = "timestamps"\n'
    elif variant == "semicolon":
        sep, comma = ";", True
    elif variant == "tab":
        sep = "\t"
    elif variant == "bracket_units":
        header = [f"{n} [{unit_of[n]}]" for n in names]
    elif variant == "units_row":
        extra = [sep.join(unit_of[n] for n in names)]
    elif variant == "bom_crlf":
        bom, nl = "\ufeff", "\r\n"
    elif variant in ("ms", "us", "ns"):
        time = np.round(time * {"ms": 1e3, "us": 1e6, "ns": 1e9}[variant]).astype(np.int64)
        header[0] = f"t_{variant}"
        mapping = f'[channels.time]\ncolumn = "t_{variant}"\nunit = "{variant}"\n'
    elif variant == "ms_unmapped":  # the trap: a ms time column read as seconds
        time = np.round(time * 1e3)
    elif variant == "epoch_ns":
        time = ns
        header[0] = "stamp"
        mapping = '[channels.time]\ncolumn = "stamp"\nunit = "ns"\n'
    elif variant == "epoch_ns_unmapped":
        time = ns
    elif variant == "daq":  # docs/recordings.md's DAQ CSV: German names, a units row, ms
        sep, comma = ";", True
        time = np.round(time * 1e3).astype(np.int64)
        header = [DAQ_NAMES[n][0] for n in names]
        extra = [sep.join(DAQ_NAMES[n][1] for n in names)]
        mapping = '[channels.time]\ncolumn = "Zeit"\nunit = "ms"\n' + "".join(
            f'[channels.{n}]\ncolumn = "{DAQ_NAMES[n][0]}"\n' for n in names[1:]
        )
    else:
        raise ValueError(variant)
    rows = [sep.join(header), *extra]
    data = [time] + [cols[n] for n in names[1:]]
    for i in range(time.size):
        rows.append(sep.join(_fmt(a[i], comma) for a in data))
    path.write_bytes((bom + nl.join(rows) + nl).encode())
    return mapping


# the DAQ CSV of docs/recordings.md: column and unit for each of simulate.write_csv's columns
DAQ_NAMES: dict[str, tuple[str, str]] = {
    units.TIME: ("Zeit", "ms"),
    units.MOTOR_SPEED: ("Motordrehzahl", "1/min"),
    units.INPUT_SPEED: ("n_ein", "1/min"),
    units.OUTPUT_SPEED: ("n_aus", "1/min"),
    units.CLUTCH_POSITION: ("Kupplungsweg", "mm"),
    units.GEAR: ("Gang", "-"),
}

CSV_VARIANTS = (
    "asammdf",
    "semicolon",
    "tab",
    "bracket_units",
    "units_row",
    "bom_crlf",
    "ms",
    "us",
    "ns",
    "epoch_ns",
    "daq",
)


def write_foxglove(sim: Simulation, path: Path) -> str:
    """The Foxglove SDK: JSON channels with a JSON schema for the speeds, the gear and the
    torques, and the SDK's built-in ``foxglove.Vector3`` (protobuf) for the clutch
    position (its ``x``)."""
    import warnings

    import foxglove
    from foxglove.channels import Vector3Channel

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        from foxglove.messages import Vector3

    ctx = foxglove.Context()
    chans: dict[str, Any] = {}
    with foxglove.open_mcap(path, allow_overwrite=True, context=ctx) as w:
        for topic, t, fields in decoded(sim):
            if topic == TOPIC_CLUTCH:
                if topic not in chans:
                    chans[topic] = Vector3Channel(topic, context=ctx)
                msg = Vector3(x=fields[units.CLUTCH_POSITION], y=0.0, z=0.0)
                chans[topic].log(msg, log_time=t)
                continue
            if topic not in chans:
                schema = {"type": "object", "properties": {n: {"type": "number"} for n in fields}}
                chans[topic] = foxglove.Channel(topic, schema=schema, context=ctx)
            chans[topic].log(fields, log_time=t)
        w.close()
    return channel_map({units.CLUTCH_POSITION: (TOPIC_CLUTCH, "x")})


MCAP_WRITERS: dict[str, Callable[[Simulation, Path], str]] = {
    "foxglove": write_foxglove,
    "protobuf_custom": write_protobuf_custom,
    "protobuf_wrappers": write_protobuf_wrappers,
    "ros2_custom": write_ros2_custom,
    "ros2_std": write_ros2_std,
    "ros2_idl": write_ros2_idl,
    "mixed": write_mixed,
}
