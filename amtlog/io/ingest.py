"""Ingest: a recording (MCAP, CSV, Parquet, MDF4) -> one :class:`~amtlog.recording.Recording`.

The dispatcher: the format is told by the file's first bytes (:mod:`amtlog.io.detect`) and
the file goes to its reader (:mod:`amtlog.io.mcap.recording`, :mod:`amtlog.io.csv`,
:mod:`amtlog.io.parquet`, :mod:`amtlog.io.mdf`), read whole (:func:`load_recording`) or in
blocks (:func:`iter_blocks`).  Formats, mappings and what damaged input does are in
docs/recordings.md.  The stage never prints: everything a user should know about the input
goes to ``Recording.warnings``.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from amtlog import align, units
from amtlog.config import Bed
from amtlog.errors import BadInput, InputNotFound
from amtlog.io import csv, mdf, parquet
from amtlog.io.raw import RawChannel, unit_of, whole_blocks
from amtlog.recording import ChannelInfo, Recording, StreamBlock

# the MCAP reader is imported where an MCAP file is read: a CSV run need not pay for it


# channels published only when they change: long intervals between samples are not gaps
EVENT_CHANNELS: tuple[str, ...] = (units.GEAR,)


def load_recording(path: str | Path, bed: Bed | None = None) -> Recording:
    """Read a CSV or MCAP recording into the canonical, aligned recording.

    Parameters
    ----------
    path
        A ``.mcap`` or ``.csv`` file (anything else is sniffed by its first bytes).
    bed
        Test-bed configuration: ``bed.channels`` maps columns / topics / fields and units,
        ``bed.dt_s`` is the grid step.  ``None`` means ``Bed()`` (canonical names, 10 ms).

    Returns
    -------
    Recording
        ``frame`` on the grid ``k * bed.dt_s`` (s); ``streams`` with every channel's native
        samples (time in s from the first mapped sample, canonical units).

    Raises
    ------
    InputNotFound
        ``path`` does not exist.
    BadInput
        Not a readable CSV / MCAP, empty, or no usable rows.
    MissingChannel
        A channel of :data:`amtlog.units.REQUIRED` is absent.
    """
    bed = Bed() if bed is None else bed
    p = Path(path)
    if not p.exists():
        raise InputNotFound(f"{p}: no such file")
    if p.is_dir():
        raise BadInput(f"{p}: is a directory, not a recording")
    try:
        fmt, raws, counts, warnings = _read_any(p, bed)
    except OSError as exc:
        raise BadInput(f"{p}: cannot read: {exc.strerror or exc}") from None
    streams = {r.name: r.stream for r in raws}
    infos = []
    stats: dict[tuple[int, bool], align.GapStats] = {}  # CSV channels share one time array
    for r in raws:
        key = (id(r.stream.t), r.name in EVENT_CHANNELS)
        if key not in stats:
            stats[key] = align.gap_stats(r.stream.t, event=key[1])
        g = stats[key]
        infos.append(
            ChannelInfo(r.name, r.source, r.unit, g.samples, g.rate_hz, g.gaps, g.longest_gap_s)
        )
    return Recording(
        path=str(p),
        format=fmt,
        dt_s=bed.dt_s,
        frame=align.align(streams, bed.dt_s),
        streams=streams,
        channels=tuple(infos),
        message_counts=counts,
        warnings=tuple(warnings),
    )


def _format_of(p: Path) -> str:
    """The format by content (:mod:`amtlog.io.detect`); text not named .csv that is one of
    amtlog's other files (JSON results, a TOML bed) is refused as such."""
    from amtlog.io.detect import format_of

    fmt = format_of(p)
    if fmt == "csv" and p.suffix.lower() != ".csv":
        with p.open("rb") as f:
            not_a_recording(p, f.read(4096))
    return fmt


def _read_any(p: Path, bed: Bed) -> tuple[str, list[RawChannel], dict[str, int], list[str]]:
    """The format (by content) and its channels as read, before alignment."""
    fmt = _format_of(p)
    if fmt == "mcap":
        from amtlog.io.mcap import recording

        raws, counts, warnings = recording.read(p, bed)
        return fmt, raws, counts, warnings
    read = {"csv": csv.read, "parquet": parquet.read}.get(fmt, mdf.read)
    raws, warnings = read(p, bed)
    return fmt, raws, {}, warnings


def not_a_recording(p: Path, head: bytes) -> None:
    """Raise a :class:`BadInput` that says what ``p`` is, when it is one of amtlog's other
    files (a bed or clutch TOML, a result JSON or folder) rather than a recording."""
    import tomllib

    text = head.decode("utf-8", "replace").lstrip()
    if p.suffix.lower() == ".json" or text.startswith("{"):
        raise BadInput(
            f"{p}: a JSON file, not a recording (.mcap or .csv)",
            f"results of `amtlog estimate` are read by `amtlog report {p}`",
        )
    toml_like = p.suffix.lower() == ".toml"
    if not toml_like:
        try:
            toml_like = bool(tomllib.loads(head.decode("utf-8")))
        except (tomllib.TOMLDecodeError, UnicodeDecodeError):
            toml_like = False  # a partial head may not parse: the suffix decides then
    if toml_like:
        raise BadInput(
            f"{p}: a TOML file (a bed or clutch file?), not a recording (.mcap or .csv)",
            f"give a bed file as --bed {p} and the recordings as arguments, e.g.\n"
            f"amtlog estimate run.mcap --bed {p}",
        )


def recording_origin_ns(path: str | Path, bed: Bed | None = None) -> int:
    """The instant (ns, the file's clock) that is t = 0 s of the recording as read: an MCAP
    file's earliest log_time of a mapped channel; 0 for the other formats (their time is
    counted from the first row or sample).  Reads no values of a JSON MCAP (a scan)."""
    bed = Bed() if bed is None else bed
    p = Path(path)
    if _format_of(p) != "mcap":
        return 0
    from amtlog.io.mcap import recording

    if recording.has_decoded_channels(p):
        return recording.read_with_origin(p, bed)[3]
    blocks = recording.McapBlocks(p, bed, 600.0)
    topics = {t for t, _ in blocks.chosen.values()}
    cids = {c for c, ch in blocks.scan.channels.items() if ch.topic in topics}
    firsts = [t for pc in blocks.scan.pieces for c, t in pc.first_ns.items() if c in cids]
    return min(firsts, default=0)


# --- reading in blocks -----------------------------------------------------------------------


def iter_blocks(
    path: str | Path, bed: Bed | None = None, block_s: float = 600.0
) -> Iterator[StreamBlock]:
    """Read a recording in consecutive time blocks, in memory that does not grow with its length.

    The blocks concatenated channel by channel are exactly ``load_recording(path, bed).streams``
    (same channels, samples, time origin); their warnings together are its warnings.

    Parameters
    ----------
    path, bed
        As :func:`load_recording`.
    block_s
        Length of a block (s of recording).  Block edges are at multiples of ``block_s``; a
        stretch without any sample is one block.

    Yields
    ------
    StreamBlock
        Every channel of the recording in every block (possibly without samples).

    Raises
    ------
    InputNotFound, BadInput, MissingChannel
        As :func:`load_recording`.  Raised when called, before any block, except what only
        the whole file shows (a CSV whose rows are all bad, a required CSV column holding no
        number): raised before the first block, since no block can be complete before then.
    """
    if not (block_s > 0 and math.isfinite(block_s)):
        raise ValueError(f"block_s must be a positive number of seconds, not {block_s!r}")
    bed = Bed() if bed is None else bed
    streamed = described_blocks(path, bed, block_s)
    if streamed is not None:
        return streamed.blocks
    p = Path(path)
    try:
        # no streaming reader for this format (yet): read whole, hand out in blocks
        _fmt, raws, _counts, warnings = _read_any(p, bed)
        return whole_blocks(raws, warnings, block_s)
    except OSError as exc:
        raise BadInput(f"{p}: cannot read: {exc.strerror or exc}") from None


@dataclass(frozen=True)
class DescribedBlocks:
    """:func:`iter_blocks`' blocks with what they do not carry, for ``amtlog info``."""

    format: str
    sources: dict[str, tuple[str, str]]  # channel -> (where in the file, its unit there)
    message_counts: dict[str, int]  # by topic (MCAP; empty for CSV)
    blocks: Iterator[StreamBlock]


def described_blocks(
    path: str | Path, bed: Bed | None = None, block_s: float = 600.0
) -> DescribedBlocks | None:
    """As :func:`iter_blocks`, with each channel's source and unit as
    :func:`load_recording`'s ``channels`` give them, for the files read in bounded memory
    (JSON MCAP, plain CSV); None for the others, which are read whole."""
    bed = Bed() if bed is None else bed
    p = Path(path)
    if not p.exists():
        raise InputNotFound(f"{p}: no such file")
    if p.is_dir():
        raise BadInput(f"{p}: is a directory, not a recording")
    try:
        fmt = _format_of(p)
        if fmt == "mcap":
            from amtlog.io.mcap import recording

        if fmt == "mcap" and not recording.has_decoded_channels(p):
            mb = recording.McapBlocks(p, bed, block_s)
            src = {n: (f"{t}/{pa}", unit_of(n, bed, p)[0]) for n, (t, pa) in mb.chosen.items()}
            return DescribedBlocks(fmt, src, dict(mb.scan.message_counts), _guard(p, mb.blocks()))
        if fmt == "csv" and csv.layout_plan(p, bed) is None:
            plan = csv.CsvPlan.of(p, bed)
            src = {n: (c, unit_of(n, bed, p)[0]) for n, c in plan.columns.items()}
            return DescribedBlocks(fmt, src, {}, _guard(p, csv.blocks(p, bed, block_s, plan)))
    except OSError as exc:
        raise BadInput(f"{p}: cannot read: {exc.strerror or exc}") from None
    return None


def _guard(p: Path, blocks: Iterator[StreamBlock]) -> Iterator[StreamBlock]:
    try:
        yield from blocks
    except OSError as exc:
        raise BadInput(f"{p}: cannot read: {exc.strerror or exc}") from None
