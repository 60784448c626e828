"""benchmarks/mismatch.py's bookkeeping: what counts as flagged and as silent wrong, and that
one simulated recording goes through the estimator the way the CLI runs it."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"


@pytest.fixture(scope="module")
def mismatch() -> ModuleType:
    sys.path.insert(0, str(BENCH))
    try:
        spec = importlib.util.spec_from_file_location("mismatch", BENCH / "mismatch.py")
        assert spec is not None and spec.loader is not None
        mod = importlib.util.module_from_spec(spec)
        sys.modules["mismatch"] = mod  # its dataclasses look their module up
        spec.loader.exec_module(mod)
        return mod
    finally:
        sys.path.remove(str(BENCH))


def row(j: float, t: float, j_cover: bool, t_cover: bool, flagged: bool) -> dict[str, Any]:
    return {
        "found": True,
        "status": "ok",
        "model_mismatch": flagged,
        "flagged": flagged,
        "j_err_pct": j,
        "t_err_pct": t,
        "j_cover": j_cover,
        "t_cover": t_cover,
    }


def test_silent_wrong_needs_all_three(mismatch: ModuleType) -> None:
    rows = [
        row(5.0, 0.1, False, True, False),  # silent wrong: off, interval misses, no flag
        row(5.0, 0.1, False, True, True),  # flagged: not silent
        row(5.0, 0.1, True, True, False),  # the interval holds the truth: honest
        row(2.0, 0.1, False, False, False),  # within 3 %: not wrong
        row(0.1, -4.0, True, False, False),  # the load torque silent wrong
    ]
    s = mismatch.summarise(None, rows)
    assert s["silent_wrong"] == 2
    assert s["flag_rate_pct"] == 20.0
    assert s["j_coverage_pct"] == 40.0
    assert s["within_3pct_pct"] == 20.0
    assert s["j_max_pct"] == 5.0 and s["t_max_pct"] == 4.0


def test_truth_per_departure_is_explicit(mismatch: ModuleType) -> None:
    st = {
        "inertia_kgm2": 100.0,
        "load_torque_nm": 1000.0,
        "inertia_gear_side_kgm2": 20.0,
        "inertia_load_side_kgm2": 80.0,
        "static_load_nm": 1200.0,
        "load_at_lockup_nm": 1150.0,
    }
    assert mismatch.truth_of("compliance", st) == (100.0, 1000.0)
    assert mismatch.truth_of("stribeck", st) == (100.0, 1000.0)  # running, not static
    assert mismatch.truth_of("viscous", st) == (100.0, 1000.0)  # T0, not at lock-up


def test_one_recording_through_the_cli_path(mismatch: ModuleType, tmp_path: Path) -> None:
    from amtlog.simulate import SimConfig, StartupSpec, simulate

    sim = simulate(SimConfig(startups=(StartupSpec(1, 1285.2), StartupSpec(3, 1000.0)), seed=5))
    rows = mismatch.startup_rows(sim, "clean", tmp_path)
    assert len(rows) == 2
    for r in rows:
        assert r["status"] == "ok" and not r["flagged"]
        assert abs(r["j_err_pct"]) < 1 and abs(r["t_err_pct"]) < 1
        assert abs(r["paper_t_err_pct"]) > 5  # the paper's recipe, as the docs say
