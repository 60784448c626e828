"""A results folder is replaced whole: at any moment it is the old folder or the new one
(issue 17, item 4)."""

from __future__ import annotations

import fcntl
import json
import os
import resource
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from amtlog.cli import main
from amtlog.errors import ExitCode
from amtlog.pipeline import OUT_FILES

SAMPLES = Path(__file__).resolve().parent.parent / "samples"
BED = str(SAMPLES / "bed.toml")
NEW = str(SAMPLES / "new_clutch.mcap")
OLD = str(SAMPLES / "worn_clutch.mcap")


def run(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    with pytest.raises(SystemExit) as e:
        main(args)
    code = e.value.code
    return (code if isinstance(code, int) else 0), capsys.readouterr().err


def recording_of(folder: Path) -> str:
    doc = json.loads((folder / "estimate.json").read_text())
    (rec,) = doc["recordings"]
    return str(rec["path"])


def whole(folder: Path) -> str:
    """Which run's folder this is, after checking its files all belong to that run."""
    assert sorted(p.name for p in folder.iterdir() if p.name != "notes.txt") == sorted(OUT_FILES)
    rec = recording_of(folder)
    import polars as pl

    for name in ("startups.csv", "startups.parquet", "observations.parquet", "traces.parquet"):
        df = pl.read_csv(folder / name) if name.endswith(".csv") else pl.read_parquet(folder / name)
        assert set(df["recording"].unique()) == {rec}, name
    return rec


def leftovers(folder: Path) -> list[str]:
    near = [p.name for p in folder.parent.glob(f".{folder.name}.amtlog-*")]
    inside = [p.name for p in folder.glob(".amtlog-*")] if folder.is_dir() else []
    return sorted(n for n in near + inside if not n.endswith("-lock"))


def test_replaced_whole_and_other_files_kept(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "res"
    assert run(["estimate", OLD, "--bed", BED, "--out", str(out)], capsys)[0] == 0
    (out / "notes.txt").write_text("mine")
    (out / "observations.parquet").write_bytes(b"stale")  # would be read with the new ones
    assert run(["estimate", NEW, "--bed", BED, "--out", str(out)], capsys)[0] == 0
    assert whole(out) == NEW
    assert (out / "notes.txt").read_text() == "mine"
    assert leftovers(out) == []


def test_leftovers_of_killed_runs_are_cleaned(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "res"
    assert run(["estimate", OLD, "--bed", BED, "--out", str(out)], capsys)[0] == 0
    (tmp_path / ".res.amtlog-new-dead").mkdir()
    (tmp_path / ".res.amtlog-new-dead" / "startups.csv").write_text("half")
    (out / ".amtlog-parts-x").mkdir()
    (out / ".amtlog-parts-x" / "observations-1.parquet").write_bytes(b"0" * 1000)
    # killed between the two renames of the fallback: the old folder is beside, none in place
    os.rename(out, tmp_path / ".res.amtlog-old-dead")
    code, _err = run(
        ["estimate", str(tmp_path / "missing.mcap"), "--bed", BED, "--out", str(out)], capsys
    )
    assert code == ExitCode.NOT_FOUND
    assert whole(out) == OLD  # put back; the failed run changed nothing else
    assert leftovers(out) == []
    assert run(["estimate", NEW, "--bed", BED, "--out", str(out)], capsys)[0] == 0
    assert whole(out) == NEW and leftovers(out) == []


def test_a_missing_input_writes_no_folder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "res"
    code, _err = run(
        ["estimate", str(tmp_path / "nope.mcap"), "--bed", BED, "--out", str(out)], capsys
    )
    assert code == ExitCode.NOT_FOUND and not out.exists() and leftovers(out) == []


def test_second_run_into_the_same_folder_fails_at_once(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "res"
    with (tmp_path / ".res.amtlog-lock").open("a+b") as lock:
        fcntl.flock(lock.fileno(), fcntl.LOCK_EX)
        lock.write(b"4242")
        lock.flush()
        code, err = run(["estimate", NEW, "--bed", BED, "--out", str(out)], capsys)
    assert code == ExitCode.OUTPUT
    (line,) = err.strip().splitlines()
    assert f"{out}: another amtlog run (pid 4242)" in line
    assert not out.exists()
    assert run(["estimate", NEW, "--bed", BED, "--out", str(out)], capsys)[0] == 0


def _subprocess(args: list[str], err: bool = True, **kw: Any) -> subprocess.Popen[str]:
    p: subprocess.Popen[str] = subprocess.Popen(
        [sys.executable, "-m", "amtlog", *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE if err else subprocess.DEVNULL,
        text=True,
        **kw,
    )
    return p


def test_full_disk_is_exit_9_naming_the_path(tmp_path: Path) -> None:
    """RLIMIT_FSIZE makes every write past 64 KiB fail with EFBIG, as a full disk does with
    ENOSPC: exit 9, one line naming the file, and no folder."""
    out = tmp_path / "res"

    def limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG instead of a kill
        resource.setrlimit(resource.RLIMIT_FSIZE, (64 * 1024, 64 * 1024))

    p = _subprocess(["estimate", NEW, "--bed", BED, "--out", str(out)], preexec_fn=limit)
    _, err = p.communicate(timeout=120)
    assert p.returncode == ExitCode.OUTPUT, err
    (line,) = err.strip().splitlines()
    assert line.startswith("amtlog: error: ") and str(tmp_path) in line and "cannot write" in line
    assert not out.exists() and leftovers(out) == []


def _wait_for(cond: Callable[[], object], timeout: float = 60.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.002)
    return False


@pytest.mark.parametrize("moment", ["started", "building", "built", 0.05, 0.15, 0.3, 0.6])
def test_sigkill_leaves_the_old_folder_or_the_new_one(
    moment: str | float, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "res"
    assert run(["estimate", OLD, "--bed", BED, "--out", str(out)], capsys)[0] == 0
    p = _subprocess(["estimate", NEW, "--bed", BED, "--out", str(out)], err=False)

    def new_dirs() -> list[Path]:
        return list(tmp_path.glob(".res.amtlog-new-*"))

    if moment == "started":
        pass
    elif moment == "building":
        _wait_for(new_dirs)
    elif moment == "built":  # the last file is written: the exchange is next
        _wait_for(
            lambda: any((d / "estimate.json").exists() for d in new_dirs()) or p.poll() is not None
        )
    else:
        _wait_for(new_dirs)
        time.sleep(float(moment))
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=60)
    state = whole(out)
    assert state in (OLD, NEW)
    code, _err = run(["report", str(out)], capsys)
    assert code in (ExitCode.OK, ExitCode.CHECK_FAILED)
    # the next run cleans up what the killed one left
    assert run(["estimate", NEW, "--bed", BED, "--out", str(out)], capsys)[0] == 0
    assert whole(out) == NEW and leftovers(out) == []


# A run killed at an exact step of building and replacing its folder: the wrapper counts the
# calls that move names (os.replace of a file into the new folder, the one exchange, the
# fallback's two renames) and SIGKILLs itself just before or after the n-th one.
_KILLER = r"""
import os, signal, sys
what, n, when, exchange = os.environ["AMTLOG_TEST_KILL_AT"].split(":")
seen = {"replace": 0, "rename": 0, "exchange": 0}

def hook(name, real, ours):
    def f(*a, **k):
        if not ours(*a):
            return real(*a, **k)
        seen[name] += 1
        hit = name == what and seen[name] == int(n)
        if hit and when == "before":
            os.kill(os.getpid(), signal.SIGKILL)
        r = real(*a, **k)
        if hit and when == "after":
            os.kill(os.getpid(), signal.SIGKILL)
        return r
    return f

import amtlog.io.outdir as od
os.replace = hook("replace", os.replace, lambda s, d, *r: ".amtlog-new-" in str(d))
os.rename = hook("rename", os.rename, lambda s, d, *r: True)
od._exchange = hook("exchange", od._exchange if exchange == "x" else (lambda a, b: False),
                    lambda a, b: True)
from amtlog.cli import main
main(sys.argv[1:])
"""


def _exchange_works(tmp_path: Path) -> bool:
    from amtlog.io.outdir import _exchange

    a, b = tmp_path / "xa", tmp_path / "xb"
    a.mkdir()
    b.mkdir()
    return _exchange(a, b)


# (step, the state right after the kill): the folder is the old one until the one exchange
# (or the fallback's second rename), the new one after it; only between the fallback's two
# renames is it missing, and the next run puts the old one back
KILLS = [
    ("replace:1:after:x", OLD),  # the first file of the new folder written (the case)
    ("replace:3:after:x", OLD),
    ("exchange:1:before:x", OLD),  # every file written, the exchange next
    ("exchange:1:after:x", NEW),  # exchanged, the old folder not yet removed
    ("rename:1:after:-", None),  # fallback: the old folder moved aside, the new one not in
    ("rename:2:after:-", NEW),  # fallback: the new folder in, the old one not yet removed
]


@pytest.mark.skipif(
    bool(os.environ.get("AMTLOG_PURE_PYTHON")), reason="the folder's code is the same for both fits"
)
@pytest.mark.parametrize(("step", "state"), KILLS)
def test_killed_at_each_step_the_folder_is_old_or_new(
    step: str, state: str | None, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    if step.endswith(":x") and not _exchange_works(tmp_path):
        pytest.skip("this file system cannot exchange two names")
    out = tmp_path / "res"
    assert run(["estimate", OLD, "--bed", BED, "--out", str(out)], capsys)[0] == 0
    env = {**os.environ, "AMTLOG_TEST_KILL_AT": step}
    p = subprocess.run(
        [sys.executable, "-c", _KILLER, "estimate", NEW, "--bed", BED, "--out", str(out)],
        env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert p.returncode == -signal.SIGKILL, p.stderr  # killed where asked, not finished
    if state is None:
        assert not out.exists() and len(list(tmp_path.glob(".res.amtlog-old-*"))) == 1
    else:
        assert whole(out) == state
        assert run(["report", str(out)], capsys)[0] in (ExitCode.OK, ExitCode.CHECK_FAILED)
    # the next run cleans up what the killed one left (and puts a moved-aside folder back)
    assert run(["estimate", NEW, "--bed", BED, "--out", str(out)], capsys)[0] == 0
    assert whole(out) == NEW and leftovers(out) == []


def test_a_mixed_folder_is_caught(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The check of the kill tests is not blind: one file of another run in a folder (what
    writing the files in place and being killed after the first gives) fails it."""
    a, b = tmp_path / "a", tmp_path / "b"
    assert run(["estimate", OLD, "--bed", BED, "--out", str(a)], capsys)[0] == 0
    assert run(["estimate", NEW, "--bed", BED, "--out", str(b)], capsys)[0] == 0
    assert whole(a) == OLD and whole(b) == NEW
    (a / "observations.parquet").write_bytes((b / "observations.parquet").read_bytes())
    with pytest.raises(AssertionError, match="observations"):
        whole(a)
