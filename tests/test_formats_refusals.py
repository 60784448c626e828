"""Inputs of the formats work that must be refused in one clear line, or read by their own
rules (issue 12's open list): a damaged MDF4, a FIFO, temporal Parquet time, a string gear
column, a missing protobuf package."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest
import writers as W

from amtlog.errors import BadInput
from amtlog.io.ingest import iter_blocks, load_recording
from amtlog.simulate import SimConfig, Simulation, StartupSpec, simulate

BED = Path(__file__).resolve().parent.parent / "samples" / "bed.toml"


@pytest.fixture(scope="module")
def short_sim() -> Simulation:
    return simulate(SimConfig(startups=(StartupSpec(1, 1000.0),), seed=1))


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    """``python -m amtlog ARGS`` as a shell runs it: what reaches stderr at exit is seen
    (a finalizer's "Exception ignored" comes after the CLI has returned)."""
    return subprocess.run(
        [sys.executable, "-m", "amtlog", *args],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


@pytest.mark.parametrize("damage", ["truncated", "bad_block"])
def test_a_damaged_mdf4_is_one_clean_line(
    damage: str, tmp_path: Path, short_sim: Simulation
) -> None:
    good = tmp_path / "good.mf4"
    W.write_mdf(short_sim, good)
    data = good.read_bytes()
    p = tmp_path / "rec.mf4"
    if damage == "truncated":
        p.write_bytes(data[: len(data) * 2 // 3])
    else:  # a channel group's block id spoiled: asammdf logs an ERROR line of its own
        at = data.index(b"##CG", data.index(b"##CG") + 4)
        p.write_bytes(data[:at] + b"##XG" + data[at + 4 :])
    for cmd in (["info", str(p)], ["estimate", str(p), "--bed", str(BED)]):
        r = _run(*cmd)
        assert r.returncode == 4, r.stderr
        assert "Traceback" not in r.stderr and "Exception ignored" not in r.stderr, r.stderr
        lines = r.stderr.splitlines()
        assert len(lines) == 1, r.stderr
        assert lines[0].startswith(f"amtlog: error: {p}: not a readable MDF file ("), r.stderr


def test_a_fifo_is_refused_not_waited_on(tmp_path: Path) -> None:
    """A FIFO named like a recording (or a bed) would block the first read until a writer
    comes: it is refused, before it is opened, in one line (exit 4)."""
    fifo = tmp_path / "live.csv"
    os.mkfifo(fifo)
    # should anything open it, this writer lets the read end (with the test then failing)
    # instead of hanging the suite
    stop = threading.Event()

    def unblock() -> None:
        if not stop.wait(30):
            with fifo.open("w") as f:
                f.write("")

    threading.Thread(target=unblock, daemon=True).start()
    try:
        for cmd in (
            ["info", str(fifo)],
            ["estimate", str(fifo), "--bed", str(BED)],
            ["estimate", str(tmp_path), "--bed", str(BED)],  # a folder's *.csv too
            ["estimate", str(BED.parent / "new_clutch.csv"), "--bed", str(fifo)],
            ["report", str(fifo)],
        ):
            r = _run(*cmd)
            assert r.returncode == 4, (cmd, r.stderr)
            assert r.stderr.splitlines() == [
                f"amtlog: error: {fifo}: a FIFO (named pipe), not a regular file; amtlog reads"
                " only regular files (copy the stream to a file first)"
            ], cmd
        with pytest.raises(BadInput, match="a FIFO"):
            load_recording(fifo)
        with pytest.raises(BadInput, match="a FIFO"):
            iter_blocks(fifo)
    finally:
        stop.set()


def test_a_device_is_refused() -> None:
    with pytest.raises(BadInput, match=r"/dev/zero: a device, not a regular file"):
        load_recording("/dev/zero")


@pytest.mark.parametrize(
    ("module", "package"),
    [("google.protobuf", "protobuf"), ("mcap_protobuf", "mcap-protobuf-support")],
)
def test_a_missing_protobuf_package_is_named_with_its_install(
    module: str,
    package: str,
    tmp_path: Path,
    short_sim: Simulation,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """Not "required channels not found": the package that cannot be imported, and how to
    install it."""
    import builtins

    from amtlog.cli import main

    p = tmp_path / "pb.mcap"
    bed = tmp_path / "bed.toml"
    bed.write_text(BED.read_text() + "\n" + W.write_protobuf_custom(short_sim, p))
    real = builtins.__import__

    def without(name: str, *args: object, **kw: object) -> object:
        if name == module or name.startswith(module + "."):
            raise ImportError(f"No module named {name!r}", name=name)
        return real(name, *args, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(builtins, "__import__", without)
    with pytest.raises(SystemExit) as exc:
        main(["estimate", str(p), "--bed", str(bed)])
    assert exc.value.code == 4
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith(
        f"amtlog: error: {p}: topics /tcu/clutch, /tcu/gear, /tcu/speeds cannot be read:"
        f" reading protobuf messages needs the package {package}, which cannot be imported"
        f" here (No module named '{module}"
    )
    assert err[0].endswith(f"): pip install {package}")
    assert "not found" not in err[0]
