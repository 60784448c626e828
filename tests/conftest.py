from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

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


# (observations, traces, events) of one start-up of an `estimate --out` folder
StartupData = tuple[Any, Any, dict[str, float | None]]


@pytest.fixture(scope="session")
def new_clutch_results(samples: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`amtlog estimate --out` of samples/new_clutch.mcap (three start-ups)."""
    from amtlog.cli import main

    out = tmp_path_factory.mktemp("new_clutch") / "res"
    with pytest.raises(SystemExit) as e:
        main(["estimate", str(samples / "new_clutch.mcap"), "--bed", str(samples / "bed.toml"),
              "-o", str(out)])  # fmt: skip
    assert e.value.code == 0
    return out


@pytest.fixture(scope="session")
def startup_data(new_clutch_results: Path) -> Callable[[int], StartupData]:
    """Start-up ``k`` of :func:`new_clutch_results`: its rows of observations.parquet and
    traces.parquet, and the events its figure marks."""
    import json

    from amtlog.report.plots import read_observations, startup_observations

    res = new_clutch_results
    rec = json.loads((res / "estimate.json").read_text())["recordings"][0]
    obs = read_observations(res / "observations.parquet")
    traces = read_observations(res / "traces.parquet", ("recording", "startup", "t_s"))

    def get(k: int) -> StartupData:
        s = rec["startups"][k]
        events = {x: s[x] for x in ("t_half_engagement_s", "t_breakaway_s", "t_lockup_s")}
        return (startup_observations(obs, rec["path"], k),
                startup_observations(traces, rec["path"], k), events)  # fmt: skip

    return get
