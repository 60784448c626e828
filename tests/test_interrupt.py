"""Ctrl-C: `amtlog: aborted`, exit 130, no traceback, no worker left, no partial output.

Each run is a real process in its own session, and SIGINT goes to its whole process group,
as a terminal's Ctrl-C does (the workers get it too).  It is sent once the workers run.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from amtlog.cli import main

AMTLOG = [sys.executable, "-m", "amtlog"]
pytestmark = pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads /proc for children")


def _children(pid: int) -> set[int]:
    out = set()
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                ppid = int(Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            if ppid == pid:
                out.add(int(d))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


def _interrupt_when_working(args: list[str], cwd: Path, workers: int) -> tuple[int, str, set[int]]:
    """Run amtlog, wait until ``workers`` worker processes (besides multiprocessing's
    resource tracker) run, then a little more, and send SIGINT to the process group."""
    p = subprocess.Popen(
        [*AMTLOG, *args], cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True, start_new_session=True,
    )  # fmt: skip
    seen: set[int] = set()
    for _ in range(1200):  # up to 60 s for the workers to start
        seen |= _children(p.pid)
        if len(seen) >= workers + 1 or p.poll() is not None:
            break
        time.sleep(0.05)
    assert p.poll() is None, p.communicate()
    time.sleep(0.5)
    seen |= _children(p.pid)
    os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=120)
    return p.returncode, err, seen


def _gone(pids: set[int]) -> set[int]:
    for _ in range(100):  # the resource tracker leaves once its parent has
        left = {q for q in pids if _alive(q)}
        if not left:
            return set()
        time.sleep(0.05)
    return left


@pytest.fixture(scope="module")
def night(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Six recordings and one `estimate --out` folder of 48 start-ups."""
    d = tmp_path_factory.mktemp("night")
    with pytest.raises(SystemExit) as e:
        main(["simulate", str(d / "a.mcap"), "--startups", "6", "--gears", "1,2,3", "--seed", "1",
              "--tile", "8", "--bed-out", str(d / "bed.toml")])  # fmt: skip
    assert e.value.code == 0
    for k in range(5):
        shutil.copy(d / "a.mcap", d / f"b{k}.mcap")
    with pytest.raises(SystemExit) as e:
        main(["estimate", str(d / "a.mcap"), "--bed", str(d / "bed.toml"), "-o", str(d / "res")])
    assert e.value.code == 0
    return d


def _files(d: Path) -> set[str]:
    return {str(p.relative_to(d)) for p in d.rglob("*")}


def test_ctrl_c_in_report_plots(night: Path) -> None:
    before = _files(night)
    code, err, pids = _interrupt_when_working(
        ["report", "res", "--plots", "figs", "--figures", "all", "-j", "2"], night, 2
    )
    assert code == 130, err
    assert "amtlog: aborted" in err and "Traceback" not in err and "Error" not in err
    assert _files(night) == before  # no figure folder, no temporary one
    assert _gone(pids) == set()


def test_ctrl_c_in_estimate_out(night: Path) -> None:
    before = _files(night)
    recs = [f"b{k}.mcap" for k in range(5)]
    code, err, pids = _interrupt_when_working(
        ["estimate", *recs, "--bed", "bed.toml", "-o", "out", "-j", "2"], night, 2
    )
    assert code == 130, err
    assert "amtlog: aborted" in err and "Traceback" not in err and "Error" not in err
    # no --out folder, empty or not, and no temporary one; the lock file that keeps two runs
    # from one folder (amtlog/io/outdir.py) stays, as it does after every run
    assert _files(night) - before <= {".out.amtlog-lock"}
    assert _gone(pids) == set()


def test_a_ctrl_c_swallowed_by_a_finalizer_is_raised_again(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from types import SimpleNamespace

    from amtlog.cli import _unraisable

    before = signal.getsignal(signal.SIGINT)
    try:
        with pytest.raises(KeyboardInterrupt):  # noqa: PT012 (the signal lands a bytecode later)
            _unraisable(SimpleNamespace(exc_type=KeyboardInterrupt, exc_value=KeyboardInterrupt()))
            for _ in range(1000):  # the signal is handled at the next bytecode
                time.sleep(0.001)
    finally:
        signal.signal(signal.SIGINT, before)
    assert "Exception ignored" not in capsys.readouterr().err
