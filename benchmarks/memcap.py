"""Whole processes under a memory cap, for the memory benchmarks (bench_report, bench_memory).

:func:`run_capped` runs a command in a cgroup-v1 memory group limited to ``cap_mib`` (swap
included) and gives its wall time, the peak RSS of the process itself (GNU time's ``%M``, its
children not included), its exit code (137: killed at the cap) and the group's peak
(``memory.max_usage_in_bytes``: every process of the command, worker processes included, and
the page cache of the files it read).  The group is removed once the command has ended; give
each benchmark run its own name (:func:`unique_group`): two runs at once in one group would
share its cap and its peak.  Where no cgroup can be made, the command runs under
``RLIMIT_AS`` instead, which is weaker (polars' allocator reserves address space far beyond
what it uses, so a command may fail under it while fitting in the memory), and says so.
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass
from pathlib import Path

CGROUPS = Path("/sys/fs/cgroup/memory")


@dataclass(frozen=True)
class Run:
    wall_s: float
    peak_mib: float  # the process's own max RSS
    exit_code: int
    group_peak_mib: float | None  # the cgroup's peak (children and page cache too)
    how: str  # "cgroup" or "RLIMIT_AS" or "none"


def unique_group(base: str) -> str:
    """A cgroup name of this process's own: ``base`` and the pid."""
    return f"{base}-{os.getpid()}"


def _group(name: str, cap_mib: int) -> Path | None:
    g = CGROUPS / name
    try:
        g.mkdir(exist_ok=True)
        # the swap limit can only be set at or above the memory one: lift it first
        for f in ("memory.memsw.limit_in_bytes", "memory.limit_in_bytes"):
            if (g / f).exists():
                (g / f).write_text("-1")
        for f in ("memory.limit_in_bytes", "memory.memsw.limit_in_bytes"):
            if (g / f).exists():
                (g / f).write_text(str(cap_mib * 2**20))
        for f in ("memory.max_usage_in_bytes", "memory.memsw.max_usage_in_bytes"):
            if (g / f).exists():
                (g / f).write_text("0")  # reset the peak
    except OSError:
        return None
    return g


def run_capped(cmd: list[str], cap_mib: int | None, group: str, stdout: Path | None = None) -> Run:
    """``cmd`` under a cap of ``cap_mib`` (None: no cap), timed by GNU time."""
    from bench_scale import _gnu_time

    g = _group(group, cap_mib) if cap_mib else None
    prefix: tuple[str, ...] = ()
    how = "none"
    if g is not None:
        prefix = ("bash", "-c", f'echo $$ > {g / "cgroup.procs"}; exec "$@"', "bash")
        how = "cgroup"
    elif cap_mib:
        prefix = ("prlimit", f"--as={cap_mib * 2**20}")
        how = "RLIMIT_AS"
    wall, peak, code, _cpu = _gnu_time(cmd, stdout, prefix)
    group_peak = None
    if g is not None:
        try:
            group_peak = int((g / "memory.max_usage_in_bytes").read_text()) / 2**20
        except (OSError, ValueError):
            group_peak = None
        with contextlib.suppress(OSError):
            g.rmdir()  # empty once the command ended (a cgroup-v1 group is removed by rmdir)
    return Run(wall, peak, code, group_peak, how)
