"""The fleet results dataset: every night's start-ups in one hive-partitioned Parquet dataset.

``amtlog estimate ... --out DIR --dataset`` adds a run's start-ups to DIR, laid out as

    DIR/_amtlog_dataset.json            the marker: {"format": "amtlog-dataset/1"}
    DIR/bed=<bed>/_bed.json             the bed's summary as the last run used it (limits)
    DIR/bed=<bed>/date=<YYYY-MM-DD>/startups.parquet

``<bed>`` is the bed file's name without ``.toml``; the date is the UTC day the recording
starts (an MCAP's first log time, else the file's modification time).  The rows are those of
startups.parquet (the columns of :func:`amtlog.results.startup_table_columns`) and
:data:`EXTRA_COLUMNS`; a row is keyed by the recording's content hash and the start-up's
index, and a recording estimated again replaces all its rows (wherever they are in the bed's
partitions) instead of adding to them.  Each partition file is replaced atomically, and the
whole update holds a lock on the dataset (runs of the same night do not interleave).

``amtlog fit-clutch RECORDING... --bed BED --dataset DIR`` adds its kiss-point measurements
beside them, in the same partitions and under the same rules (keyed by the recording's content
hash and the measurement's index in it; a recording fitted again replaces its rows):

    DIR/bed=<bed>/date=<YYYY-MM-DD>/clutch.parquet    the columns of :data:`CLUTCH_COLUMNS`
"""

from __future__ import annotations

import datetime as dt
import fcntl
import hashlib
import json
import os
import re
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import polars as pl

from amtlog.errors import BadInput, OutputError

if TYPE_CHECKING:
    from amtlog.clutch.recordings import RecordingsFit
    from amtlog.config import Bed
    from amtlog.estimate import RecordingEstimate

FORMAT = "amtlog-dataset/1"
MARKER = "_amtlog_dataset.json"
BED_FILE = "_bed.json"
PART_FILE = "startups.parquet"
LOCK_FILE = ".amtlog-dataset.lock"
HASH_COLUMN = "content_sha256"
KEY = (HASH_COLUMN, "index")
# the dataset's own columns, after those of startups.parquet (name, kind as in results.py)
EXTRA_COLUMNS: tuple[tuple[str, str], ...] = (
    (HASH_COLUMN, "str"),  # sha256 of the recording's bytes
    ("recording_start_unix_s", "float"),  # the recording's t = 0 s, seconds since 1970 UTC
    ("startup_unix_s", "float"),  # the start-up's t_start_s on that clock
    ("estimated_unix_s", "float"),  # when this row was estimated (wall time)
    ("amtlog_version", "str"),
)
PARTITIONS = ("bed", "date")
CLUTCH_FILE = "clutch.parquet"
# one row per kiss-point measurement of fit-clutch (amtlog.clutch.recordings.WearPoint)
CLUTCH_COLUMNS: tuple[tuple[str, pl.DataType], ...] = (
    ("recording", pl.Utf8()),
    (HASH_COLUMN, pl.Utf8()),
    ("index", pl.Int64()),  # the measurement's place in its recording, from 0
    ("source", pl.Utf8()),  # "kiss-test" or "clutch-torque"
    ("t_s", pl.Float64()),  # time in the recording
    ("startups_before", pl.Int64()),  # start-ups before it in the recording
    ("kiss_point_mm", pl.Float64()),
    ("kiss_point_ci95_low_mm", pl.Float64()),
    ("kiss_point_ci95_high_mm", pl.Float64()),
    ("wear_offset_mm", pl.Float64()),  # found kiss point - the bed's new clutch's
    ("recording_start_unix_s", pl.Float64()),
    ("measured_unix_s", pl.Float64()),  # recording_start_unix_s + t_s
    ("estimated_unix_s", pl.Float64()),
    ("amtlog_version", pl.Utf8()),
)
HASH_CHUNK = 8 << 20


def is_dataset(path: Path) -> bool:
    """Whether ``path`` is a results dataset (holds its marker file)."""
    return (path / MARKER).is_file()


def bed_name(bed: Bed) -> str:
    """The bed's partition value: its file's name without the suffix, made safe for a path."""
    stem = Path(bed.path).stem if bed.path else "bed"
    return re.sub(r"[^A-Za-z0-9._-]", "_", stem) or "bed"


def dataset_schema() -> dict[str, pl.DataType]:
    """The polars schema of a dataset partition: startups.parquet's columns and the extra ones."""
    from amtlog.pipeline import _POLARS_KINDS, startup_schema

    schema = dict(startup_schema())
    schema.update({n: _POLARS_KINDS[k] for n, k in EXTRA_COLUMNS})
    return schema


# --- what identifies a recording ---------------------------------------------------------------


def identify(path: str, bed: Bed) -> tuple[str, float]:
    """(sha256 of the bytes, start in seconds since 1970 UTC) of one recording, read where it
    is (a worker on a cluster; fsspec URLs through their file system)."""
    from amtlog.io.remote import is_url, local_copy

    if is_url(path):
        with local_copy(path) as local:
            return _identify_local(local, bed)
    return _identify_local(path, bed)


def _identify_local(path: str, bed: Bed) -> tuple[str, float]:
    from amtlog.errors import AmtlogError
    from amtlog.io.ingest import recording_origin_ns

    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while chunk := fh.read(HASH_CHUNK):
            h.update(chunk)
    try:
        origin = recording_origin_ns(path, bed) / 1e9
    except (AmtlogError, OSError):
        origin = 0.0
    if origin <= 0.0:  # a format whose time counts from its first row: the file's time
        origin = os.stat(path).st_mtime
    return h.hexdigest(), origin


def identify_all(paths: list[str], bed: Bed, client: Any = None) -> dict[str, tuple[str, float]]:
    """:func:`identify` of each path: on the Dask cluster of ``client`` when given."""
    if client is None:
        return {p: identify(p, bed) for p in paths}
    futures = client.map(identify, paths, bed=bed, pure=False)
    return dict(zip(paths, client.gather(futures), strict=True))


# --- rows ---------------------------------------------------------------------------------------


def dataset_frame(
    results: list[RecordingEstimate], bed: Bed, ids: dict[str, tuple[str, float]]
) -> pl.DataFrame:
    """The rows of a run: startups.parquet's (built by amtlog.results), the extra columns and
    the partition columns ``bed`` and ``date``."""
    from amtlog import __version__
    from amtlog.results import StartupRecord, startup_table_row

    schema = dataset_schema()
    now = time.time()
    name = bed_name(bed)
    rows = []
    for r in results:
        sha, start = ids[r.path]
        date = dt.datetime.fromtimestamp(start, dt.UTC).date().isoformat()
        for s in r.startups:
            row = startup_table_row(r.path, StartupRecord.of(s))
            row[HASH_COLUMN] = sha
            row["recording_start_unix_s"] = start
            t0 = row.get("t_start_s")
            row["startup_unix_s"] = start + (t0 if t0 is not None else 0.0)
            row["estimated_unix_s"] = now
            row["amtlog_version"] = __version__
            rows.append({**{k: row.get(k) for k in schema}, "bed": name, "date": date})
    full = {**schema, "bed": pl.Utf8(), "date": pl.Utf8()}
    return pl.DataFrame(rows, schema=full, orient="row")


def clutch_frame(res: RecordingsFit, bed: Bed, ids: dict[str, tuple[str, float]]) -> pl.DataFrame:
    """The rows of a fit-clutch run (:data:`CLUTCH_COLUMNS` and ``bed``, ``date``): each
    recording's kiss-point measurements on the calendar (its start, :func:`identify`, plus the
    time in it).  A file given twice on the command line counts once."""
    from amtlog import __version__

    now = time.time()
    name = bed_name(bed)
    rows = []
    seen: set[str] = set()
    for r in res.recordings:
        sha, start = ids[r.path]
        if sha in seen:
            continue
        seen.add(sha)
        date = dt.datetime.fromtimestamp(start, dt.UTC).date().isoformat()
        mine = [
            w
            for w in res.wear
            if w.path == r.path and r.t_offset_s <= w.t_s <= r.t_offset_s + r.duration_s
        ]
        for i, w in enumerate(mine):
            t = w.t_s - r.t_offset_s
            ci = w.kiss_point_ci95_mm
            rows.append(
                {
                    "recording": r.path,
                    HASH_COLUMN: sha,
                    "index": i,
                    "source": w.source,
                    "t_s": t,
                    "startups_before": w.startups - r.startup_offset,
                    "kiss_point_mm": w.kiss_point_mm,
                    "kiss_point_ci95_low_mm": None if ci is None else ci[0],
                    "kiss_point_ci95_high_mm": None if ci is None else ci[1],
                    "wear_offset_mm": w.wear_offset_mm,
                    "recording_start_unix_s": start,
                    "measured_unix_s": start + t,
                    "estimated_unix_s": now,
                    "amtlog_version": __version__,
                    "bed": name,
                    "date": date,
                }
            )
    full = {**dict(CLUTCH_COLUMNS), "bed": pl.Utf8(), "date": pl.Utf8()}
    return pl.DataFrame(rows, schema=full, orient="row")


# --- writing ------------------------------------------------------------------------------------


def open_dataset(folder: Path, create: bool) -> None:
    """Check ``folder`` is a dataset, or (``create``) make it one: a new or empty folder."""
    if is_dataset(folder):
        fmt = json.loads((folder / MARKER).read_text()).get("format")
        if fmt != FORMAT:
            raise BadInput(f"{folder / MARKER}: dataset format {fmt!r}, amtlog reads {FORMAT}")
        return
    if not create:
        raise BadInput(f"{folder}: not an amtlog dataset (no {MARKER})")
    if folder.exists() and any(folder.iterdir()):
        raise BadInput(
            f"{folder}: not empty and not an amtlog dataset; give a new or empty folder to"
            " start a dataset"
        )
    from amtlog.io.fileio import atomic_write_text

    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{folder}: cannot make the dataset folder: {exc}") from None
    atomic_write_text(folder / MARKER, json.dumps({"format": FORMAT}) + "\n")


@contextmanager
def _locked(folder: Path) -> Iterator[None]:
    with open(folder / LOCK_FILE, "a+b") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def partition_files(folder: Path, bed: str | None = None, part_file: str = PART_FILE) -> list[Path]:
    """The partition files of the dataset in ``folder`` (of one bed, or of all), sorted:
    the start-ups' (``startups.parquet``) or, with ``part_file``, fit-clutch's."""
    pattern = f"bed={bed}/date=*/{part_file}" if bed else f"bed=*/date=*/{part_file}"
    return sorted(folder.glob(pattern))


def append(
    folder: Path, frame: pl.DataFrame, bed: str, bed_doc: dict[str, Any], hashes: list[str]
) -> list[Path]:
    """Add ``frame`` (from :func:`dataset_frame`) to the dataset, for the bed named ``bed``
    (:func:`bed_name`) whose summary is ``bed_doc`` (:func:`amtlog.results.bed_summary`):
    the rows there of the recordings ``hashes`` (the run's content hashes, with or without
    start-ups now) are replaced.  Returns the partition files written."""
    sort = ["startup_unix_s", HASH_COLUMN, "index"]
    return _replace(folder, frame, bed, bed_doc, hashes, PART_FILE, dataset_schema(), sort)


def append_clutch(
    folder: Path, frame: pl.DataFrame, bed: str, bed_doc: dict[str, Any], hashes: list[str]
) -> list[Path]:
    """:func:`append` for fit-clutch's rows (from :func:`clutch_frame`), in ``clutch.parquet``."""
    sort = ["measured_unix_s", HASH_COLUMN, "index"]
    schema = dict(CLUTCH_COLUMNS)
    return _replace(folder, frame, bed, bed_doc, hashes, CLUTCH_FILE, schema, sort)


def _replace(
    folder: Path,
    frame: pl.DataFrame,
    bed: str,
    bed_doc: dict[str, Any],
    hashes: list[str],
    part_file: str,
    schema: dict[str, pl.DataType],
    sort: list[str],
) -> list[Path]:
    from amtlog.io.fileio import atomic_write, atomic_write_text, json_text

    kinds = pl.Schema(schema)
    written: list[Path] = []
    with _locked(folder):
        touched: dict[Path, pl.DataFrame] = {}
        for (bed, date), part in frame.partition_by(PARTITIONS, as_dict=True).items():
            target = folder / f"bed={bed}" / f"date={date}" / part_file
            touched[target] = part.select(list(schema))
        (folder / f"bed={bed}").mkdir(exist_ok=True)
        atomic_write_text(folder / f"bed={bed}" / BED_FILE, json_text(bed_doc))
        for name in sorted({*frame["bed"].unique().to_list(), bed}):
            for f in partition_files(folder, name, part_file):
                if (
                    f not in touched
                    and pl.read_parquet(f, columns=[HASH_COLUMN])[HASH_COLUMN].is_in(hashes).any()
                ):
                    touched[f] = pl.DataFrame(schema=schema)
        for target, new in sorted(touched.items()):
            old = pl.read_parquet(target) if target.exists() else pl.DataFrame(schema=schema)
            kept = old.filter(~pl.col(HASH_COLUMN).is_in(hashes))
            rows = pl.concat([kept.select(list(schema)).cast(kinds), new.cast(kinds)])
            rows = rows.sort(sort)
            if rows.height == 0:
                target.unlink()
                continue
            target.parent.mkdir(parents=True, exist_ok=True)
            atomic_write(target, rows.write_parquet)
            written.append(target)
    return written


def scan(folder: Path) -> pl.LazyFrame:
    """The whole dataset, lazily, with its partition columns ``bed`` and ``date``."""
    return pl.scan_parquet(
        str(folder / "bed=*" / "date=*" / PART_FILE),
        hive_partitioning=True,
        hive_schema={"bed": pl.Utf8(), "date": pl.Date()},
    )


def scan_clutch(folder: Path) -> pl.DataFrame:
    """fit-clutch's rows of the whole dataset (:data:`CLUTCH_COLUMNS`, ``bed``, ``date``); an
    empty frame when no fit-clutch run has added to it."""
    if not partition_files(folder, part_file=CLUTCH_FILE):
        full = {**dict(CLUTCH_COLUMNS), "bed": pl.Utf8(), "date": pl.Date()}
        return pl.DataFrame(schema=full)
    return pl.scan_parquet(
        str(folder / "bed=*" / "date=*" / CLUTCH_FILE),
        hive_partitioning=True,
        hive_schema={"bed": pl.Utf8(), "date": pl.Date()},
    ).collect()


def bed_docs(folder: Path) -> dict[str, dict[str, Any]]:
    """Each bed's summary (as :func:`amtlog.results.bed_summary`) by partition value."""
    out = {}
    for f in sorted(folder.glob(f"bed=*/{BED_FILE}")):
        out[f.parent.name.removeprefix("bed=")] = json.loads(f.read_text())
    return out
