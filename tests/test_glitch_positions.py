"""One glitch sample in a start-up's slip leaves its estimate within 1 % of the clean one, or
flags it (issue 17): a 65535 (a sensor's error code), a dropout to 0 or a sign flip, at five
places from just after breakaway to just before lock-up, on each speed channel and on the
clutch position, in both start-ups of a simulated recording whose clean estimates are known.
With glitch rejection turned off the same cases move estimates unflagged: the test can fail.
"""

from __future__ import annotations

import sys
from dataclasses import replace
from functools import cache

import numpy as np
import pytest

from amtlog import outliers, units
from amtlog.config import Bed
from amtlog.estimate import StartupEstimate, estimate_recording, kernels
from amtlog.simulate import SimConfig, Simulation, StartupSpec, simulate, to_recording

STARTS = (StartupSpec(1, 1285.2), StartupSpec(3, 1000.0, ramp_mm_s=0.8))
PLACES = (0.02, 0.25, 0.5, 0.75, 0.98)  # of the slip, breakaway to lock-up
# "sign": the reading negated; "spike": 2000 rpm above it (a value no check of speeds refuses)
VALUES = {"65535": 65535.0, "dropout": 0.0, "sign": -1.0, "spike": 2000.0}
CHANNELS = (units.MOTOR_SPEED, units.INPUT_SPEED, units.OUTPUT_SPEED, units.CLUTCH_POSITION)
TOLERANCE = 0.01


@cache
def _sim() -> Simulation:
    return simulate(SimConfig(startups=STARTS, seed=5))


def _estimates(sim: Simulation) -> list[StartupEstimate]:
    return list(estimate_recording(to_recording(sim), Bed(), detail=False).startups)


@cache
def _clean() -> tuple[StartupEstimate, ...]:
    est = tuple(_estimates(_sim()))
    assert all(e.status == "ok" and not e.model_mismatch for e in est)
    return est


def _glitched(channel: str, value: str, place: float) -> Simulation:
    """The clean simulation with one sample of ``channel`` changed in each start-up's slip,
    at ``place`` of the samples between breakaway and lock-up where the channel reads > 0."""
    sim = _sim()
    v = sim.samples[channel].copy()
    for st in sim.truth["startups"]:
        inside = (sim.t > st["t_breakaway_s"]) & (sim.t < st["t_lockup_s"]) & (v > 0)
        idx = np.flatnonzero(inside)
        assert idx.size > 20
        j = int(idx[round(place * (idx.size - 1))])
        v[j] = {"sign": -v[j], "spike": v[j] + VALUES["spike"]}.get(value, VALUES[value])
    return replace(sim, samples={**sim.samples, channel: v})


def _moved(est: list[StartupEstimate], flagged_too: bool = False) -> list[str]:
    """The start-ups that moved more than TOLERANCE from the clean ones without a flag (or
    with one too)."""
    out = []
    for c, g in zip(_clean(), est, strict=True):
        flagged = g.status != "ok" or bool(g.model_mismatch)
        if flagged and not flagged_too:
            continue
        assert g.inertia_kgm2 is not None and g.load_torque_nm is not None
        assert c.inertia_kgm2 is not None and c.load_torque_nm is not None
        dj = abs(g.inertia_kgm2 / c.inertia_kgm2 - 1)
        dl = abs(g.load_torque_nm / c.load_torque_nm - 1)
        if max(dj, dl) >= TOLERANCE:
            out.append(f"start-up {g.index}: inertia {dj:+.2%}, load {dl:+.2%}, unflagged")
    return out


CASES = [
    (ch, value, place)
    for ch in CHANNELS
    for value in (["65535"] if ch == units.CLUTCH_POSITION else list(VALUES))
    for place in PLACES
]


@pytest.mark.parametrize(("channel", "value"), sorted({(c, v) for c, v, _ in CASES}))
def test_one_glitch_sample_anywhere_in_the_slip(channel: str, value: str) -> None:
    bad = {
        place: moved
        for place in PLACES
        if (moved := _moved(_estimates(_glitched(channel, value, place))))
    }
    assert not bad, bad


def test_without_glitch_rejection_the_same_samples_move_estimates(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The test above can fail: with no sample taken for a glitch, a spike on a tone wheel
    moves estimates by more than 1 % unflagged, and a 65535 moves them too (the plausibility
    check then flags them: a shaft above 20 000 rpm).  (A dropout or a sign flip is no tooth
    edge: the readings leave it out before any glitch test.)  Most spiked start-ups are flagged
    even so, since the load models the data cannot tell apart take their inertia interval to
    zero (checks.uninformative); one place in ten still moves unflagged (it was 3 before)."""
    real = outliers.glitches
    for mod in [m for name, m in sys.modules.items() if name.startswith("amtlog")]:
        if getattr(mod, "glitches", None) is real:
            monkeypatch.setattr(mod, "glitches", lambda v, *a, **k: np.zeros(len(v), bool))
    # and the C glitch test, where it runs (the estimators call it through the kernel)
    monkeypatch.setattr(kernels.KERNEL, "glitches", lambda v, *a: np.zeros(len(v), bool))
    wheels = (units.INPUT_SPEED, units.OUTPUT_SPEED)
    silent = [
        (channel, value, place)
        for channel in wheels
        for value in ("spike",)
        for place in PLACES
        if _moved(_estimates(_glitched(channel, value, place)))
    ]
    assert len(silent) >= 1, silent
    moved = [
        (channel, place)
        for channel in wheels
        for place in PLACES
        if _moved(_estimates(_glitched(channel, "65535", place)), flagged_too=True)
    ]
    assert len(moved) == 2 * len(PLACES), moved
