"""Reading recordings and writing outputs.

- :mod:`amtlog.io.ingest`: the dispatcher: a recording (MCAP, MDF4, Parquet, CSV) -> one
  canonical :class:`~amtlog.recording.Recording` (whole, or in blocks: ``iter_blocks``);
- :mod:`amtlog.io.detect`: the format of a file from its first bytes;
- :mod:`amtlog.io.mcap`: MCAP files (summary, chunks, decode, reader, plan, pieces, and the
  recording reader the dispatcher calls); protobuf and ROS 2 CDR payloads in
  :mod:`amtlog.io.protobuf` and :mod:`amtlog.io.cdr`;
- :mod:`amtlog.io.csv`, :mod:`amtlog.io.parquet`, :mod:`amtlog.io.mdf`: the other formats'
  readers (CSV as other tools write it, Parquet and MDF4 as tables: :mod:`amtlog.io.tabular`);
- :mod:`amtlog.io.raw`: a channel as read, and the checks every reader applies;
- :mod:`amtlog.io.fileio`: atomic writes and JSON text.

docs/architecture.md places the package in the pipeline.
"""

# the first (and last) 8 bytes of an MCAP file (https://mcap.dev/spec): what tells one from a CSV
MCAP_MAGIC = b"\x89MCAP0\r\n"
