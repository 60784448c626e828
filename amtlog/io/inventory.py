"""What a file holds, without a bed file: topics or channel groups, encodings, schemas,
fields with their types, counts and rates (``amtlog info``), and a bed-file template whose
``[channels]`` tables map the fields it recognises (``amtlog info FILE --bed-template``).

Works on any MCAP (with or without the AMT channels), MDF4, CSV or Parquet file.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, cast

import numpy as np

from amtlog import units
from amtlog.config import Bed
from amtlog.errors import BadInput

_FIRST_MESSAGES = 200_000
_TIME_NAME = re.compile(
    r"^(?:t|time|timestamps?|stamp|zeit)(?:[_ ]\[?(s|ms|us|ns)\]?)?$", re.I
)  # messages read at most to find a sample of each JSON topic


@dataclass(frozen=True)
class Field:
    """One numeric field: where it is (topic + path, or a column / MDF channel name)."""

    topic: str | None  # MCAP topic; None for a column or an MDF channel
    path: str  # field path, column or channel name
    type: str
    unit: str | None = None
    count: int | None = None
    rate_hz: float | None = None


def _rate(count: int | None, span_s: float | None) -> float | None:
    if not count or count < 2 or not span_s or span_s <= 0:
        return None
    return round((count - 1) / span_s, 3)


def inventory(path: str | Path, bed: Bed | None = None) -> dict[str, Any]:
    """A JSON-able description of the file's contents (see docs/recordings.md)."""
    from amtlog.io.detect import format_of

    p = Path(path)
    bed = Bed() if bed is None else bed
    try:
        fmt = format_of(p)
        if fmt == "mcap":
            doc = _mcap(p)
        elif fmt == "mdf":
            doc = _mdf(p)
        elif fmt == "parquet":
            doc = _parquet(p, bed)
        else:
            doc = _csv(p, bed)
    except OSError as exc:  # no such file, no permission: as the recording reader says it
        raise BadInput(f"{p}: cannot read: {exc.strerror or exc}") from None
    return {"format": fmt, **doc}


def fields_of(doc: dict[str, Any]) -> list[Field]:
    """Every numeric field of an inventory document (MCAP topics or table channel groups)."""
    out = []
    for t in doc.get("topics", []):
        for f in t.get("fields", []):
            out.append(Field(t["topic"], f["name"], f["type"], None, t["messages"], t["rate_hz"]))
    for g in doc.get("groups", []):
        for c in g["channels"]:
            out.append(Field(None, c["name"], c["type"], c["unit"], g["samples"], g["rate_hz"]))
    for c in doc.get("columns", []):
        if c["type"] != "text":
            out.append(Field(None, c["name"], c["type"], c.get("unit"), doc.get("rows"), None))
    return out


# --- MCAP ---------------------------------------------------------------------------------


def _json_leaves(d: Any, prefix: str = "") -> list[tuple[str, str]]:
    out: list[tuple[str, str]] = []
    if isinstance(d, dict):
        for k, v in d.items():
            out.extend(_json_leaves(v, f"{prefix}{k}."))
    elif isinstance(d, bool):
        out.append((prefix[:-1], "boolean"))
    elif isinstance(d, int | float):
        out.append((prefix[:-1], "number"))
    return out


def _jsonschema_leaves(s: Any, prefix: str = "") -> list[tuple[str, str]]:
    out: list[tuple[str, str]] = []
    if not isinstance(s, dict):
        return out
    props = s.get("properties")
    if isinstance(props, dict):
        for k, v in props.items():
            out.extend(_jsonschema_leaves(v, f"{prefix}{k}."))
    elif s.get("type") in ("number", "integer", "boolean") and prefix:
        out.append((prefix[:-1], str(s["type"])))
    return out


class _Capped:
    """A file whose reads never ask for more than is left in it: the official reader reads a
    record's declared length at once, and a damaged length (2^60) would be allocated."""

    def __init__(self, f: Any) -> None:
        self._f = f
        f.seek(0, 2)
        self._size = f.tell()
        f.seek(0)

    def read(self, n: int = -1) -> bytes:
        left = max(self._size - self._f.tell(), 0)
        return bytes(self._f.read(left if n is None or n < 0 else min(n, left)))

    def seek(self, offset: int, whence: int = 0) -> int:
        return int(self._f.seek(offset, whence))

    def tell(self) -> int:
        return int(self._f.tell())

    def seekable(self) -> bool:
        return True

    def readable(self) -> bool:
        return True


def _mcap(p: Path) -> dict[str, Any]:  # noqa: C901 (one pass over summary and records: a branch per record kind)
    from mcap.exceptions import McapError
    from mcap.reader import NonSeekingReader, make_reader

    from amtlog.io.mcap.decode import READ_ENCODINGS, make_decoder
    from amtlog.io.mcap.summary import SchemaRecord

    try:
        with p.open("rb") as raw:
            f = cast("IO[bytes]", _Capped(raw))
            reader = make_reader(f)
            summary = reader.get_summary()
            counts: dict[int, int] = {}
            start = end = None
            samples: dict[int, bytes] = {}
            schemas: dict[int, Any] = {}
            channels: dict[int, Any] = {}
            if summary is not None:
                schemas, channels = dict(summary.schemas), dict(summary.channels)
                if summary.statistics is not None:
                    counts = dict(summary.statistics.channel_message_counts)
                    start = summary.statistics.message_start_time
                    end = summary.statistics.message_end_time
            need_counts = summary is None or summary.statistics is None
            json_ids = {c for c, ch in channels.items() if ch.message_encoding == "json"}
            # a summary need not repeat the channels or schemas (they are then only in the
            # data): the file is read for them, in its own order (the official seeking reader
            # takes a message's channel and schema from the summary: KeyError)
            unlisted = summary is not None and (
                not channels
                or any(c not in channels for c in counts)
                or any(ch.schema_id and ch.schema_id not in schemas for ch in channels.values())
                or (
                    summary.statistics is not None
                    and summary.statistics.channel_count > len(channels)
                )
            )
            if need_counts or json_ids or unlisted:
                f.seek(0)
                scan = (
                    NonSeekingReader(f).iter_messages()
                    if unlisted
                    else make_reader(f).iter_messages()
                )
                for n, (schema, ch, msg) in enumerate(scan, start=1):
                    channels.setdefault(ch.id, ch)
                    if schema is not None:
                        schemas.setdefault(schema.id, schema)
                    if ch.message_encoding == "json" and ch.id not in samples:
                        samples[ch.id] = msg.data
                    if need_counts:
                        counts[ch.id] = counts.get(ch.id, 0) + 1
                        start = msg.log_time if start is None else min(start, msg.log_time)
                        end = msg.log_time if end is None else max(end, msg.log_time)
                    elif n >= _FIRST_MESSAGES or (
                        all(
                            c in samples
                            for c, chn in channels.items()
                            if chn.message_encoding == "json"
                        )
                        and all(c in channels for c in counts)
                    ):
                        break
    except (McapError, OSError, ValueError, KeyError) as exc:
        first = (str(exc).splitlines() or [type(exc).__name__])[0]
        raise BadInput(f"{p}: cannot list its contents ({first})") from None
    except Exception as exc:
        # the official reader on a damaged file raises what its parts raise (struct.error,
        # IndexError, zstd's ZstdError, lz4's RuntimeError): each means the same, damage
        first = (str(exc).splitlines() or [""])[0]
        why = f"{type(exc).__name__}: {first}" if first else type(exc).__name__
        raise BadInput(f"{p}: cannot list its contents ({why})") from None
    span = None if start is None or end is None else (end - start) / 1e9
    topics = []
    for cid, ch in sorted(channels.items(), key=lambda kv: kv[1].topic):
        sch = schemas.get(ch.schema_id)
        fields: list[tuple[str, str]] = []
        note = None
        if ch.message_encoding == "json":
            if cid in samples:
                try:
                    fields = _json_leaves(json.loads(samples[cid]))
                except ValueError:
                    note = "its first message is not JSON"
            elif sch is not None and sch.encoding == "jsonschema":
                try:
                    fields = _jsonschema_leaves(json.loads(sch.data))
                except ValueError:
                    note = "its JSON schema does not parse"
        elif ch.message_encoding in READ_ENCODINGS:
            rec = None if sch is None else SchemaRecord(sch.id, sch.name, sch.encoding, sch.data)
            try:
                fields = list(make_decoder(ch.message_encoding, rec).fields.items())
            except Exception as exc:  # the reason is the note: any schema amtlog cannot read
                note = str(exc).splitlines()[0]
        else:
            note = f"message encoding {ch.message_encoding!r} is not one amtlog reads"
        topics.append(
            {
                "topic": ch.topic,
                "message_encoding": ch.message_encoding,
                "schema": None if sch is None else sch.name,
                "schema_encoding": None if sch is None else sch.encoding,
                "messages": counts.get(cid, 0),
                "rate_hz": _rate(counts.get(cid, 0), span),
                "fields": [{"name": a, "type": b} for a, b in fields],
                **({"note": note} if note else {}),
            }
        )
    return {
        "duration_s": span,
        "messages": sum(counts.values()),
        "topics": topics,
    }


# --- MDF4, CSV, Parquet -------------------------------------------------------------------


def _mdf(p: Path) -> dict[str, Any]:
    from amtlog.io.tabular import open_mdf

    mdf = open_mdf(p)
    groups = []
    try:
        for gi, grp in enumerate(mdf.groups):
            chans = []
            t = np.asarray(mdf.get_master(gi), dtype=np.float64)
            for ci, ch in enumerate(grp.channels):
                if ci == getattr(grp, "master_index", -1) or getattr(ch, "channel_type", 0) == 2:
                    continue
                sig = mdf.get(group=gi, index=ci, raw=False)
                kind = np.asarray(sig.samples).dtype
                chans.append(
                    {
                        "name": ch.name,
                        "unit": str(sig.unit) if sig.unit else None,
                        "type": str(kind) if kind.kind in "biuf" else "text",
                    }
                )
            span = float(t[-1] - t[0]) if t.size > 1 else None
            comment = str(getattr(grp.channel_group, "comment", "") or "")
            groups.append(
                {
                    "group": gi,
                    "comment": comment,
                    "samples": int(t.size),
                    "rate_hz": _rate(int(t.size), span),
                    "channels": chans,
                }
            )
    except Exception as exc:  # a damaged block asammdf opened but cannot read
        why = (str(exc).splitlines() or [type(exc).__name__])[0]
        raise BadInput(f"{p}: cannot list its contents ({type(exc).__name__}: {why})") from None
    finally:
        mdf.close()
    return {"groups": groups}


def _csv(p: Path, bed: Bed) -> dict[str, Any]:
    import polars as pl

    from amtlog.io.tabular import csv_layout, time_factor

    layout = csv_layout(p, bed)
    if layout.time_column is None:  # t_ms, stamp, Zeit ...: a time column by its name
        layout = _named_time(p, bed, layout)
    try:
        rows = (
            pl.scan_csv(
                p, separator=layout.separator, infer_schema=False, truncate_ragged_lines=True
            )
            .select(pl.len())
            .collect()
            .item()
        )
    except (pl.exceptions.PolarsError, OSError):
        rows = None
    if rows is not None and layout.units_row:
        rows -= 1
    cols = []
    with p.open("rb") as f:
        text = f.read(64 * 1024).decode("utf-8-sig", "replace")
    from amtlog.io.tabular import _is_number, _split

    lines = [ln.rstrip("\r") for ln in text.split("\n") if ln.strip()][1 + layout.units_row : 21]
    body = [_split(ln, layout.separator) for ln in lines]
    for k, name in enumerate(layout.header):
        vals = [r[k] for r in body if k < len(r) and r[k]]
        numeric = bool(vals) and all(_is_number(v, layout.decimal_comma) for v in vals)
        cols.append(
            {"name": name, "type": "number" if numeric else "text", "unit": layout.units.get(name)}
        )
    rate = None
    time_unit = layout.time_unit
    if layout.time_column is not None and len(layout.first_times) > 1:
        factor, time_unit, _note = time_factor(
            p, layout.time_column, np.asarray(layout.first_times), layout.time_unit, bed
        )
        steps = np.diff(np.asarray(layout.first_times)) * factor
        steps = steps[steps > 0]
        if steps.size:
            rate = round(1.0 / float(np.median(steps)), 3)
    return {
        "separator": layout.separator,
        "decimal": "," if layout.decimal_comma else ".",
        "units_row": layout.units_row,
        "rows": rows,
        "time_column": layout.time_column,
        "time_unit": time_unit,
        "rate_hz": rate,
        "columns": cols,
    }


def _named_time(p: Path, bed: Bed, layout: Any) -> Any:
    """The layout of a CSV read with the column whose name says time as its time column, so
    that its unit is told from the header or its steps (as ``estimate`` will)."""
    from dataclasses import replace

    from amtlog.config import ChannelMap
    from amtlog.io.tabular import csv_layout

    for name in layout.header:
        m = _TIME_NAME.match(name)
        if m:
            cm = ChannelMap(units.TIME, column=name, unit=m.group(1) and m.group(1).lower())
            try:
                return csv_layout(p, replace(bed, channels={**bed.channels, units.TIME: cm}))
            except BadInput:
                return layout
    return layout


def _parquet(p: Path, bed: Bed) -> dict[str, Any]:
    import polars as pl

    from amtlog.io.tabular import TIME_NAMES, sole_temporal

    try:
        schema = pl.read_parquet_schema(p)
        rows = pl.scan_parquet(p).select(pl.len()).collect().item()
    except (pl.exceptions.PolarsError, OSError) as exc:
        raise BadInput(f"{p}: not a readable Parquet file ({str(exc).splitlines()[0]})") from None
    cols = [
        {
            "name": n,
            "type": str(t) if (t.is_numeric() or t.is_temporal()) else "text",
            "unit": None,
        }
        for n, t in schema.items()
    ]
    tmap = bed.channels.get(units.TIME)
    time_col = tmap.column if tmap is not None and tmap.column else None
    time_col = time_col or next((n for n in TIME_NAMES if n in schema), None)
    time_col = time_col or sole_temporal(dict(schema))
    return {"rows": rows, "time_column": time_col, "columns": cols}


# --- a bed-file template ------------------------------------------------------------------

_ALIASES: dict[str, tuple[str, ...]] = {  # with the names German test beds use
    units.MOTOR_SPEED: (
        "motor_speed",
        "motor_rpm",
        "engine_speed",
        "n_motor",
        "motorspeed",
        "n_mot",
        "motordrehzahl",
    ),
    units.INPUT_SPEED: (
        "input_speed",
        "input_shaft_speed",
        "n_input",
        "inputspeed",
        "n_in",
        "n_ein",
        "eingangsdrehzahl",
    ),
    units.OUTPUT_SPEED: (
        "output_speed",
        "output_shaft_speed",
        "n_output",
        "outputspeed",
        "n_out",
        "n_aus",
        "ausgangsdrehzahl",
    ),
    units.CLUTCH_POSITION: (
        "clutch_position",
        "clutch_pos",
        "clutch_travel",
        "clutch",
        "x_clutch",
        "kupplungsweg",
    ),
    units.GEAR: ("gear", "gear_engaged", "current_gear", "gang"),
    units.CLUTCH_TORQUE: ("clutch_torque",),
    units.OUTPUT_TORQUE: ("output_torque",),
}


def _names(f: Field) -> list[str]:
    """What a field may be called: its path's last part, and the last part of its topic
    when the field is a wrapper's (``data``, ``value``)."""
    leaf = f.path.split(".")[-1].lower()
    out = [leaf, f.path.lower().replace(".", "_")]
    if f.topic is not None:
        last = f.topic.rstrip("/").split("/")[-1].lower()
        out.append(f"{last}_{leaf}")  # /tcu/clutch actuator.position -> clutch_position
        if leaf in ("data", "value", "x"):  # a wrapper's or a Vector3's one value
            out.append(last)
    return out


def recognise(fields: list[Field]) -> dict[str, Field]:
    """canonical channel -> the field that looks like it (the most samples on a tie)."""
    chosen: dict[str, Field] = {}
    for ch in units.CHANNELS:
        cands = [f for f in fields if any(n in _ALIASES[ch.name] for n in _names(f))]
        if cands:
            chosen[ch.name] = max(cands, key=lambda f: (f.count or 0, f.path))
    return chosen


def bed_template(path: str | Path, doc: dict[str, Any]) -> str:
    """A bed file (TOML text) for the file described by ``doc`` (:func:`inventory`)."""
    fields = fields_of(doc)
    chosen = recognise(fields)
    mcap = doc["format"] == "mcap"
    out = [
        f"# bed file for {path} (written by amtlog info --bed-template)",
        "# [channels] below map what was recognised; check each, and map the rest by hand.",
        "# The test bed's own tables ([transmission], [clutch], [sensors], [sampling],",
        "# [conveyor], [limits]) are described in docs/bed-file.md; samples/bed.toml is one.",
        "",
    ]
    time_col = doc.get("time_column")
    odd_unit = doc.get("time_unit") not in (None, "s")
    if not mcap and time_col is None:  # t_ms, timestamp_ns, stamp ...: a time column by name
        for c in doc.get("columns", []):
            m = _TIME_NAME.match(c["name"])
            if m and c["type"] != "text":
                time_col, unit = c["name"], (m.group(1) or c.get("unit") or "s").lower()
                odd_unit = unit != "s"
                doc = {**doc, "time_column": time_col, "time_unit": unit}
                break
    if not mcap and time_col and (time_col != units.TIME or odd_unit):
        out += ["[channels.time]", f'column = "{time_col}"']
        if odd_unit:
            out.append(f'unit = "{doc["time_unit"]}"')
        out.append("")
    if doc["format"] == "csv" and (doc.get("separator") != "," or doc.get("decimal") != "."):
        sep = doc["separator"].replace("\t", "\\t")
        out += ["[csv]", f'separator = "{sep}"', f'decimal = "{doc["decimal"]}"', ""]
    for ch in units.CHANNELS:
        f = chosen.get(ch.name)
        if f is None:
            need = "required" if ch.required else "optional"
            out += [f"# [channels.{ch.name}]  ({need}, {ch.description}, {ch.unit}): not found"]
            out += ['# topic = "..."', '# field = "..."'] if mcap else ['# column = "..."']
            out.append("")
            continue
        out.append(f"[channels.{ch.name}]")
        if mcap:
            out += [f'topic = "{f.topic}"', f'field = "{f.path}"']
        else:
            out.append(f'column = "{f.path}"')
        known = units.UNIT_FACTORS.get(f.unit or "", ("",))[0] == ch.unit
        if f.unit and f.unit != ch.unit and known:
            out.append(f'unit = "{f.unit}"  # as the file says; amtlog reads {ch.unit}')
        elif f.unit and f.unit != ch.unit:  # not a unit of the channel amtlog knows: ask
            these = sorted(u for u, (c, _f) in units.UNIT_FACTORS.items() if c == ch.unit)
            out.append(
                f'# unit = "{ch.unit}"  # the file says {f.unit!r}, not a unit of {ch.name}'
                f" amtlog knows: say which of {', '.join(these)} it is"
            )
        else:
            out.append(f'# unit = "{ch.unit}"  # the default; say so if the file uses another')
        out.append("")
    used = {(f.topic, f.path) for f in chosen.values()}
    rest = [f for f in fields if (f.topic, f.path) not in used and f.path != time_col]
    if rest:
        out.append("# other numeric fields in the file:")
        for f in rest:
            where = f"{f.topic} {f.path}" if f.topic else f.path
            extra = f", {f.unit}" if f.unit else ""
            out.append(f"#   {where} ({f.type}{extra})")
    return "\n".join(out).rstrip() + "\n"
