"""Library warnings reach the user as one amtlog line naming the input, never raw
(issue 17, item 6)."""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import pytest

from amtlog import pipeline
from amtlog.cli import main
from amtlog.pywarnings import install
from amtlog.workers import spawn_pool

SAMPLES = Path(__file__).resolve().parent.parent / "samples"


def _noisy() -> None:
    """What numpy, polars and Python warn about on odd data."""
    with np.errstate(all="warn"):
        np.array([0.0]) / np.array([0.0])  # RuntimeWarning: invalid value
    np.polyfit([1.0, 1.0, 1.0], [1.0, 2.0, 3.0], 2)  # RankWarning
    warnings.warn("polars says\nsomething on two lines", UserWarning, stacklevel=1)
    pl.DataFrame({"a": [1.0]})  # (polars itself: nothing)
    warnings.warn("old", DeprecationWarning, stacklevel=1)


def test_warnings_in_an_estimate_are_amtlog_lines(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    real = pipeline.estimate_file

    def noisy(*a: Any, **k: Any) -> Any:
        _noisy()
        _noisy()  # twice: told once
        return real(*a, **k)

    monkeypatch.setattr(pipeline, "estimate_file", noisy)
    rec = str(SAMPLES / "new_clutch.mcap")
    with pytest.raises(SystemExit) as e:
        main(["estimate", rec, "--bed", str(SAMPLES / "bed.toml"), "--json"])
    out = capsys.readouterr()
    assert e.value.code == 0
    json.loads(out.out)  # stdout is the document only
    lines = out.err.strip().splitlines()
    assert lines, "the warnings were swallowed"
    for line in lines:
        assert line.startswith(f"amtlog: warning: {rec}: "), line
        assert "test_pywarnings.py:" in line  # the line that called the library
    kinds = [line.split(": ")[3] for line in lines]
    assert sorted(kinds) == sorted(set(kinds))  # once each
    assert {"RuntimeWarning", "UserWarning"} <= set(kinds)
    assert any("RankWarning" in k for k in kinds)
    # main() restored the process's warning machinery
    assert warnings.showwarning.__module__ != "amtlog.pywarnings"


def _warn_in_worker() -> str:
    warnings.warn("from a worker", RuntimeWarning, stacklevel=1)
    return "done"


def test_worker_processes_route_warnings_too(capfd: pytest.CaptureFixture[str]) -> None:
    with spawn_pool(1) as pool:
        assert pool.submit(_warn_in_worker).result() == "done"
    err = capfd.readouterr().err
    assert "amtlog: warning: RuntimeWarning: from a worker (test_pywarnings.py:" in err
    assert "warnings.warn(" not in err  # no raw source line under it


def test_install_is_idempotent_and_silences_the_harmless(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with warnings.catch_warnings():
        install()
        install()
        warnings.warn(
            "FigureCanvasAgg is non-interactive, cannot be shown", UserWarning, stacklevel=1
        )
        warnings.warn("x", RuntimeWarning, stacklevel=1)
        warnings.warn("unclosed file", ResourceWarning, stacklevel=1)
    err = capsys.readouterr().err
    assert err.count("amtlog: warning:") == 1 and "non-interactive" not in err


@pytest.mark.parametrize("command", ["estimate", "info"])
def test_a_warning_from_a_library_thread_names_the_input(
    command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """polars warns about a malformed CSV chunk from its own thread ("sys:1"), where the
    reader's context is not seen: the line names the file all the same (a fuzz class)."""
    lines = (SAMPLES / "new_clutch.csv").read_text().splitlines()
    lines[2000] = '"' + lines[2000]  # an open quote
    f = tmp_path / "q.csv"
    f.write_text("\n".join(lines) + "\n")
    with pytest.raises(SystemExit) as e:
        main([command, str(f), "--bed", str(SAMPLES / "bed.toml"), "--json"])
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 0
    (said,) = [ln for ln in err if "CSV malformed" in ln]
    assert said.startswith(f"amtlog: warning: {f}: UserWarning: "), said
