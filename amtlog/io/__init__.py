"""Reading recordings and writing outputs.

- :mod:`amtlog.io.ingest`: a CSV or MCAP recording -> one canonical
  :class:`~amtlog.recording.Recording` (whole, or in blocks);
- :mod:`amtlog.io.mcap_read`: the fast, damage-tolerant reader of JSON-encoded MCAP files;
- :mod:`amtlog.io.fileio`: atomic writes and JSON text.

docs/architecture.md places the package in the pipeline.
"""
