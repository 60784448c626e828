"""Reading recordings and writing outputs.

- :mod:`amtlog.io.ingest`: a recording (MCAP, MDF4, Parquet, CSV) -> one canonical
  :class:`~amtlog.recording.Recording` (whole, or in blocks);
- :mod:`amtlog.io.mcap_read`: the fast, damage-tolerant reader of JSON-encoded MCAP files;
- :mod:`amtlog.io.fileio`: atomic writes and JSON text;
- :mod:`amtlog.io.mcap_decode`: protobuf and ROS 2 CDR channels of an MCAP file, read beside
  the JSON ones (:mod:`amtlog.io.protobuf`, :mod:`amtlog.io.cdr`);
- :mod:`amtlog.io.detect`: the format of a file from its first bytes;
- :mod:`amtlog.io.tabular`: CSV as other tools write it, Parquet and MDF4 as tables.

docs/architecture.md places the package in the pipeline.
"""

# the first (and last) 8 bytes of an MCAP file (https://mcap.dev/spec): what tells one from a CSV
MCAP_MAGIC = b"\x89MCAP0\r\n"
