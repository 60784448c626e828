"""Which format a file is in, from its first bytes, not from its name.

MCAP starts with ``\\x89MCAP0\\r\\n``, MDF4 (and MDF3) with ``MDF     `` (an ``ID`` block),
Parquet with ``PAR1``; a file of text (UTF-8, with or without a byte-order mark) is read
as CSV.  Anything else is refused with the list of formats amtlog reads, and so is a file
named ``.mcap``, ``.mf4`` or ``.parquet`` whose bytes are not that format (a damaged or
mislabelled file is not read as CSV).
"""

from __future__ import annotations

import stat
from pathlib import Path

from amtlog.errors import BadInput
from amtlog.io import MCAP_MAGIC

MDF_MAGIC = b"MDF     "
PARQUET_MAGIC = b"PAR1"
FORMATS = ("mcap", "mdf", "parquet", "csv")
READS = "MCAP (JSON, protobuf or ROS 2 CDR messages), MDF4, Parquet or CSV"

_SNIFF = 4096
_NAMED = {".mcap": "an MCAP", ".mf4": "an MDF4", ".mdf": "an MDF", ".parquet": "a Parquet"}


def refuse_non_regular(p: Path) -> None:
    """BadInput for a path that is not a regular file (a FIFO, a socket, a device): reading
    one would wait for a writer, or never end (``/dev/zero``).  A symlink to a file is a
    file."""
    try:
        mode = p.stat().st_mode
    except OSError:
        return  # the reader says what is wrong (no such file, no permission)
    if stat.S_ISREG(mode) or stat.S_ISDIR(mode):
        return
    what = (
        "a FIFO (named pipe)"
        if stat.S_ISFIFO(mode)
        else "a socket"
        if stat.S_ISSOCK(mode)
        else "a device"
        if stat.S_ISCHR(mode) or stat.S_ISBLK(mode)
        else "not a regular file"
    )
    raise BadInput(
        f"{p}: {what}, not a regular file; amtlog reads only regular files"
        " (copy the stream to a file first)"
    )


def format_of(p: Path) -> str:
    """``"mcap"``, ``"mdf"``, ``"parquet"`` or ``"csv"``; BadInput for anything else
    (and for a FIFO, socket or device: :func:`refuse_non_regular`)."""
    refuse_non_regular(p)
    with p.open("rb") as f:
        head = f.read(_SNIFF)
    if head.startswith(MCAP_MAGIC):
        return "mcap"
    if head.startswith(MDF_MAGIC):
        return "mdf"
    if head.startswith(PARQUET_MAGIC):
        return "parquet"
    named = _NAMED.get(p.suffix.lower())
    if named is not None:  # a binary format by name whose bytes are not that format
        raise BadInput(
            f"{p}: not {named} file (first bytes {head[:8].hex(' ') or 'none'});"
            f" amtlog reads {READS}"
        )
    if not head:
        return "csv"  # the CSV reader says "empty"
    if b"\x00" not in head:
        return "csv"  # text (the CSV reader says if it is not UTF-8)
    what = "a ZIP archive" if head.startswith(b"PK\x03\x04") else "not a recording"
    if head.startswith(b"\x89HDF"):
        what = "an HDF5 file"
    raise BadInput(f"{p}: {what} (first bytes {head[:8].hex(' ')}); amtlog reads {READS}")
