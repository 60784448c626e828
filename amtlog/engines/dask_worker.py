"""Imported once by the fork server a ``LocalCluster``'s workers are forked from
(:func:`amtlog.engines.dask.start_fork_server`): what a worker and its tasks import, so that
no worker imports it again.  Importing starts no thread (polars starts its pool on first use),
so the forked workers are safe.  ``amtlog.io.ingest`` loads no format's reader until it reads
one (a CSV run never loads the MCAP reader), so the MCAP reader is imported here by name."""

from __future__ import annotations

import distributed  # noqa: F401
import polars  # noqa: F401

import amtlog.details
import amtlog.io.ingest
import amtlog.io.mcap.recording
import amtlog.pipeline
import amtlog.pywarnings
import amtlog.windows  # noqa: F401 (each binds "amtlog": the last is the one unused)
