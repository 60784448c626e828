"""``amtlog info``: describe recordings (duration, channels, rates, gaps, message counts), and
what any file holds (topics, schemas, fields; channel groups; columns) without a bed file."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import click

from amtlog.cli._common import echo_json, print_tables, stdout_is_terminal, warn

if TYPE_CHECKING:
    from amtlog.config import Bed
    from amtlog.io.streaminfo import StreamedRecording
    from amtlog.recording import Recording


def _num(x: float) -> float | None:
    """JSON has no NaN / infinity: those become null."""
    return float(x) if math.isfinite(x) else None


def _startups(rec: Recording | StreamedRecording, bed: Bed) -> list[dict[str, Any]]:
    from amtlog.io.streaminfo import StreamedRecording

    if isinstance(rec, StreamedRecording):
        found = list(rec.startups)
    else:
        from amtlog.segment import find_startups

        found = [
            (s.index, s.gear, s.t_start_s, s.t_lockup_s, s.status) for s in find_startups(rec, bed)
        ]
    return [
        {
            "index": int(index),
            "gear": int(gear),
            "t_start_s": _num(t_start),
            "t_lockup_s": None if t_lockup is None else _num(t_lockup),
            "status": str(status),
        }
        for index, gear, t_start, t_lockup, status in found
    ]


def describe(rec: Recording | StreamedRecording, bed: Bed) -> dict[str, Any]:
    """The JSON document of one recording (the schema is in docs/recordings.md), from the
    whole recording or from one read in blocks."""
    from amtlog import units
    from amtlog.io.mcap.summary import read_summary
    from amtlog.io.streaminfo import StreamedRecording

    rows = rec.rows if isinstance(rec, StreamedRecording) else rec.frame.height
    doc: dict[str, Any] = {
        "path": rec.path,
        "format": rec.format,
        "duration_s": _num(rec.duration_s),
        "dt_s": rec.dt_s,
        "rows": rows,
        "channels": [
            {
                "name": c.name,
                "source": c.source,
                "unit": c.unit,
                "canonical_unit": units.CHANNEL_BY_NAME[c.name].unit,
                "samples": c.samples,
                "rate_hz": _num(c.rate_hz),
                "gaps": c.gaps,
                "longest_gap_s": _num(c.longest_gap_s),
            }
            for c in rec.channels
        ],
        "message_counts": dict(rec.message_counts),
        "warnings": list(rec.warnings),
    }
    if rec.format == "mcap":
        s = read_summary(rec.path)
        doc["summary"] = (
            None
            if s is None
            else {
                "message_count": s.message_count,
                "chunk_count": s.chunk_count,
                "compression": list(s.compressions),
                "topics": sorted({c.topic for c in s.channels.values()}),
            }
        )
    doc["startups"] = _startups(rec, bed)
    return doc


def _render_contents(console: Any, c: dict[str, Any]) -> None:
    """The file's own contents (:func:`amtlog.io.inventory.inventory`) as a table; a value too
    long for the terminal folds onto the next line, it is never cut."""
    from rich.table import Table

    table = Table(show_edge=False, pad_edge=False)
    if c["format"] == "mcap":
        for col in ("topic", "encoding", "schema", "messages", "rate (Hz)", "numeric fields"):
            right = col in ("messages", "rate (Hz)")
            table.add_column(col, justify="right" if right else "left", overflow="fold")
        for t in c["topics"]:
            fields = ", ".join(f"{f['name']} ({f['type']})" for f in t["fields"])
            rate = "-" if t["rate_hz"] is None else f"{t['rate_hz']:.1f}"
            schema = f"{t['schema']} ({t['schema_encoding']})" if t["schema"] else "-"
            table.add_row(
                t["topic"],
                t["message_encoding"],
                schema,
                str(t["messages"]),
                rate,
                fields or t.get("note", "-"),
            )
    elif c["format"] == "mdf":
        for col in ("group", "samples", "rate (Hz)", "channels"):
            table.add_column(
                col, justify="left" if col in ("group", "channels") else "right", overflow="fold"
            )
        for g in c["groups"]:
            chans = ", ".join(
                f"{ch['name']} ({ch['unit']})" if ch["unit"] else ch["name"] for ch in g["channels"]
            )
            rate = "-" if g["rate_hz"] is None else f"{g['rate_hz']:.1f}"
            name = f"{g['group']} {g['comment']}".strip()
            table.add_row(name, str(g["samples"]), rate, chans)
    else:
        for col in ("column", "type", "unit"):
            table.add_column(col, overflow="fold")
        for col in c["columns"]:
            table.add_row(col["name"], col["type"], col["unit"] or "-")
    console.print(table)


def _render(docs: list[dict[str, Any]]) -> None:
    from rich.console import Console

    from amtlog.tables import CHANNEL_COLUMNS, FOUND_COLUMNS

    console = Console(width=None if stdout_is_terminal() else 120)
    for doc in docs:
        if "recording_error" in doc:
            console.print(f"[bold]{doc['path']}[/bold]  {doc['format']}: what the file holds")
            _render_contents(console, doc["contents"])
            console.print(f"not a recording amtlog can analyse as it is: {doc['recording_error']}")
            console.print(
                "(amtlog info FILE --bed-template bed.toml writes a bed file to start from)"
            )
            console.print()
            continue
        dur = doc["duration_s"]
        console.print(
            f"[bold]{doc['path']}[/bold]  {doc['format']}, {dur:.3f} s, "
            f"{doc['rows']} rows at {doc['dt_s'] * 1000:g} ms"
        )
        print_tables([("", doc["channels"])], CHANNEL_COLUMNS, "--json")
        if "contents" in doc:
            _render_contents(console, doc["contents"])
        if doc["message_counts"]:
            counts = ", ".join(f"{t}: {n}" for t, n in doc["message_counts"].items())
            console.print(f"messages: {counts}", highlight=False)
        if "startups" in doc:
            st = doc["startups"]
            console.print(f"start-ups: {len(st)}")
            if st:
                print_tables([("", st)], FOUND_COLUMNS, "--json")
        console.print()


@click.command(
    "info",
    epilog="""\b
Examples:
  amtlog info run.mcap                  channels, rates, gaps and start-ups as a table
  amtlog info run.csv --bed bed.toml    with the bed file's column mapping and units
  amtlog info logs/*.mcap --json        one JSON document for all files
  amtlog info logs/                     every recording in a folder
  amtlog info robot.mcap                any MCAP: topics, encodings, schemas, fields, rates
  amtlog info run.mf4 --bed-template bed.toml
                                        a bed file mapping the fields it recognises

\b
The JSON document is {"files": [...], "errors": [...]}; its fields are described in
docs/recordings.md.  Several files: a bad one is reported on stderr and in "errors", the
others are still described, and the exit code is 8 (partial).""",
)
@click.argument("files", nargs=-1, required=True, type=click.Path(), metavar="RECORDINGS...")
@click.option(
    "--bed",
    "bed_path",
    type=click.Path(dir_okay=False),
    help="Test-bed TOML file: channel mapping, units and the grid step.",
)
@click.option("--json", "as_json", is_flag=True, help="Write one JSON document to stdout.")
@click.option(
    "--bed-template",
    "template_path",
    type=click.Path(dir_okay=False),
    metavar="FILE",
    help="Write a bed file whose [channels] tables map the fields recognised in the (one)"
    " recording, with comments for the rest; - writes it to stdout.",
)
def info(  # noqa: C901 (one command: each kind of input and output in order)
    files: tuple[str, ...], bed_path: str | None, as_json: bool, template_path: str | None
) -> int:
    """Describe recordings: duration, each channel's source, unit, rate and gaps, the
    message counts per topic (MCAP), and the start-ups found.

    RECORDINGS are MCAP, MDF4, Parquet or CSV files, folders of them, or globs, as for
    `amtlog estimate`.  A file without the channels amtlog needs (any MCAP, MDF4, CSV or
    Parquet file) is still described: its topics (encodings, schemas, numeric fields with
    their types, message counts and rates), channel groups or columns, and the exit code
    is still that of the missing channel (6); with --bed-template it is 0.  Warnings about
    damaged input (rows dropped, chunks skipped) go to stderr.
    """
    from amtlog.config import Bed, load_bed
    from amtlog.errors import AmtlogError, ExitCode, InputNotFound
    from amtlog.io.ingest import load_recording
    from amtlog.io.streaminfo import describe_streamed
    from amtlog.pipeline import expand_inputs

    bed = load_bed(bed_path) if bed_path else Bed()
    given = files
    files = tuple(expand_inputs(list(given)))
    if not files:
        raise InputNotFound(f"{', '.join(given)}: no .mcap or .csv recording there")
    from amtlog.errors import MissingChannel
    from amtlog.io.inventory import bed_template, inventory

    if template_path is not None and len(files) != 1:
        raise click.UsageError("--bed-template takes one recording")
    if template_path not in (None, "-") and bed_path is not None:
        from pathlib import Path

        if Path(template_path).resolve() == Path(bed_path).resolve():
            from amtlog.errors import BadInput

            raise BadInput(
                f"{template_path}: is the --bed file; the template would overwrite it "
                "(write it to another name)"
            )
    docs: list[dict[str, Any]] = []
    errors: list[AmtlogError] = []
    unanalysable: list[AmtlogError] = []  # described, but without the channels amtlog needs
    contents: dict[str, Any] | None
    from amtlog.pywarnings import now_reading

    for path in files:
        now_reading(str(path))  # a library's warning names the file being read
        try:
            try:
                # in blocks where the format allows: memory bounded however long the file
                rec = describe_streamed(path, bed) or load_recording(path, bed)
            except AmtlogError as exc:  # not analysable as it is: say what it holds
                # (with --bed-template, also a file whose units the template cannot say)
                if isinstance(exc, InputNotFound) or (
                    not isinstance(exc, MissingChannel) and template_path is None
                ):
                    raise
                try:
                    contents = inventory(path, bed)
                except AmtlogError:
                    raise exc from None
                if template_path is not None:
                    _write_template(template_path, bed_template(path, contents), path)
                else:
                    unanalysable.append(exc)
                docs.append(
                    {
                        "path": str(path),
                        "format": contents["format"],
                        "contents": contents,
                        "recording_error": exc.message,
                    }
                )
                continue
            try:
                contents = inventory(path, bed)
            except AmtlogError:
                if template_path is not None:
                    raise
                contents = None  # a damaged file the recording reader still read
            if template_path is not None and contents is not None:
                _write_template(template_path, bed_template(path, contents), path)
        except AmtlogError as exc:
            if len(files) == 1:
                raise
            errors.append(exc)
            continue
        for w in rec.warnings:
            warn(w, str(path))
        doc = describe(rec, bed)
        if contents is not None:
            doc["contents"] = contents
        docs.append(doc)
        del rec  # not held while the next file is read
    for e in errors[0 if docs else 1 :]:
        for line in e.lines():
            click.echo(line, err=True)
    if not docs:
        raise errors[0]  # every file failed: exit with the first one's code
    if template_path == "-":
        pass  # stdout holds the template
    elif as_json:
        echo_json(
            {
                "files": docs,
                "errors": [{"message": e.message, "exit_code": int(e.exit_code)} for e in errors],
            }
        )
    else:
        _render(docs)
    if unanalysable and len(files) == 1:
        for line in unanalysable[0].lines():
            click.echo(line, err=True)
        return int(unanalysable[0].exit_code)
    return int(ExitCode.PARTIAL) if errors or unanalysable else int(ExitCode.OK)


def _write_template(target: str, text: str, source: str) -> None:
    from pathlib import Path

    from amtlog.errors import BadInput, output_error
    from amtlog.io.fileio import atomic_write_text

    if target == "-":
        click.echo(text, nl=False)
        return
    if Path(target).resolve() == Path(source).resolve():
        raise BadInput(f"{target}: is the recording; the template would overwrite it")
    try:
        atomic_write_text(target, text)
    except OSError as exc:
        raise output_error(target, exc) from None
    click.echo(f"amtlog: wrote {target}", err=True)
