"""Worker processes for jobs spread over the cores (files to estimate, figures to draw)."""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor


def spawn_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of ``workers`` spawned (not forked) processes."""
    import multiprocessing

    from amtlog.pywarnings import install

    # spawn, not fork: polars and the MCAP reader run threads, and a forked child of a
    # threaded process can deadlock on a lock some thread held at fork time
    # a worker prints library warnings as the CLI does: one amtlog line each
    return ProcessPoolExecutor(
        max_workers=workers, mp_context=multiprocessing.get_context("spawn"), initializer=install
    )
