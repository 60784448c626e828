from __future__ import annotations

from pathlib import Path

import pytest

from amtlog.config import Bed
from amtlog.simulate import SimConfig, Simulation, StartupSpec, simulate, to_recording

SAMPLES = Path(__file__).resolve().parent.parent / "samples"


def pytest_report_header() -> str:
    """Which joint-fit backend this run tests (`make test` runs the suite on each)."""
    from amtlog.estimate import kernels

    return f"amtlog joint fit: {'C (amtlog._jointfit)' if kernels.BACKEND == 'C' else 'numpy'}"


@pytest.fixture(scope="session")
def samples() -> Path:
    return SAMPLES


@pytest.fixture(scope="session")
def two_gear_sim() -> Simulation:
    """1st and 3rd gear at the paper's load, new clutch, 60/40 teeth."""
    cfg = SimConfig(startups=(StartupSpec(1, 1285.2, 1.0), StartupSpec(3, 1000.0, 0.8)), seed=5)
    return simulate(cfg)


@pytest.fixture(scope="session")
def default_bed() -> Bed:
    return Bed()


def recording_of(sim: Simulation):  # type: ignore[no-untyped-def]
    return to_recording(sim)
