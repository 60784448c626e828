"""MCAP recordings, read fast and tolerant of damage; one module per job, imports going down:

- :mod:`~amtlog.io.mcap.summary`: the record framing, the footer and the summary section
  (statistics, channels, schemas, chunk indexes checked against the records);
- :mod:`~amtlog.io.mcap.chunks`: the data section's record walk, chunks decompressed and
  their messages located with numpy;
- :mod:`~amtlog.io.mcap.decode`: payloads to numeric columns (JSON in bulk by polars;
  protobuf and ROS 2 CDR by schema);
- :mod:`~amtlog.io.mcap.reader`: :func:`~amtlog.io.mcap.reader.read_fields`, the JSON reader
  (chunks -> batches -> samples per topic and field), and the parts every reader here is
  composed of (channels, fields, notes, the batch parser, the store of values, the walk);
- :mod:`~amtlog.io.mcap.decoded`: the same with protobuf and CDR channels;
- :mod:`~amtlog.io.mcap.plan`: which pieces to read and which topic holds each field, before
  any value (from the summary where it can, else one pass);
- :mod:`~amtlog.io.mcap.pieces`: a plan's pieces read in any order;
- :mod:`~amtlog.io.mcap.recording`: the bed's channels, read whole or in blocks (what
  :mod:`amtlog.io.ingest` calls).

Nothing is imported here: a CSV run does not load the MCAP reader.
"""
