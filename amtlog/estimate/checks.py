"""Checks of a start-up's result against what the recording and the bed say: the two tone
wheels after lock-up, physical plausibility, and one clutch-clock lag per recording
(docs/method.md, "Plausibility" and "Model mismatch").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from amtlog import units
from amtlog.config import Bed
from amtlog.estimate.joint import JointResult
from amtlog.estimate.readings import Readings
from amtlog.estimate.types import StartupEstimate
from amtlog.recording import Recording
from amtlog.results import STATUS_OK
from amtlog.segment import Startup

WHEEL_AGREEMENT = 0.01  # locked in gear, the two tone wheels must agree within 1 %


LOCKED_AFTER_S = 0.3  # readings this long after lock-up on are of locked shafts


def wheels_disagree(r: Readings, st: Startup) -> str:
    """After lock-up, in gear, the input wheel's readings divided by i_g must match the output
    wheel's: a wheel with the wrong tooth count or scale, or a wrong ratio, shows here ("" when
    they agree or there are too few readings to tell)."""
    assert st.t_lockup_s is not None
    t0, t1 = st.t_lockup_s + LOCKED_AFTER_S, st.t_end_s - 0.1
    sel = (r.t_sample_s >= t0) & (r.t_sample_s <= t1)
    code = r.table[5][sel]
    v = r.speed_rad_s[sel]
    out, inp = v[code == 0], v[code == 1]
    if out.size < 5 or inp.size < 5:
        return ""
    rel = float(np.median(inp) / np.median(out) - 1.0)
    if abs(rel) <= WHEEL_AGREEMENT:
        return ""
    return (
        f"locked in gear, the input tone wheel reads {100 * rel:+.1f} % against the output's "
        "(a tooth count, a sensor scale or the gear ratio is off); the fit mixes the two"
    )


# physically sane bounds of a result (docs/method.md, "Plausibility")
INERTIA_RANGE_KGM2 = (1e-3, 1e6)


MAX_SHAFT_SPEED_RPM = 20000.0


def implausible(
    j: JointResult, rec: Recording, st: Startup, bed: Bed, ratio: float, eta: float
) -> str:
    """Why a joint result cannot be physically right ("" when it can): the checks of
    docs/method.md, "Plausibility"."""
    return implausible_values(
        Quantities(j.inertia_kgm2, j.load_torque_nm, j.inertia_ci95_kgm2, j.load_torque_ci95_nm),
        j.rejected_samples, rec, st, bed, ratio, eta,
    )  # fmt: skip


@dataclass(frozen=True)
class Quantities:
    """An estimator's inertia (kg*m^2) and load torque (N*m), with their 95 % intervals where
    it gives them (the paper's recipe does not)."""

    inertia_kgm2: float
    load_torque_nm: float
    inertia_ci95_kgm2: tuple[float, float] | None = None
    load_torque_ci95_nm: tuple[float, float] | None = None


def implausible_values(
    q: Quantities, rejected: int, rec: Recording, st: Startup, bed: Bed, ratio: float, eta: float
) -> str:
    """Why an estimate cannot be physically right ("" when it can), for either estimator;
    ``rejected`` glitch samples were left out of its fit."""
    ci_j = q.inertia_ci95_kgm2 or (q.inertia_kgm2, q.inertia_kgm2)
    ci_l = q.load_torque_ci95_nm or (q.load_torque_nm, q.load_torque_nm)
    if not all(math.isfinite(v) for v in (q.inertia_kgm2, q.load_torque_nm, *ci_j, *ci_l)):
        return "not finite"
    lo, hi = INERTIA_RANGE_KGM2
    if not lo <= q.inertia_kgm2 <= hi:
        return f"inertia {q.inertia_kgm2:.4g} kg*m^2 outside [{lo:g}, {hi:g}]"
    if bed.input_inertia_kgm2 is not None and ci_j[1] < bed.input_inertia_kgm2 * ratio**2:
        return (
            f"inertia {q.inertia_kgm2:.4g} kg*m^2 below the transmission's own "
            f"(input_inertia_kgm2 * i^2 = {bed.input_inertia_kgm2 * ratio**2:.4g})"
        )
    assert st.t_lockup_s is not None
    xs = rec.streams[units.CLUTCH_POSITION].between(st.t_start_s, st.t_lockup_s)
    peak = eta * ratio * float(np.max(bed.clutch.torque_nm(xs.v), initial=0.0))
    if not -0.05 * peak <= q.load_torque_nm <= 1.05 * peak:
        return (
            f"load torque {q.load_torque_nm:.4g} N*m outside what the drive reached "
            f"(0 to {peak:.4g} N*m)"
        )
    for name in (units.OUTPUT_SPEED, units.INPUT_SPEED):
        s = rec.streams.get(name)
        if s is not None:
            top = float(np.max(np.abs(s.between(st.t_start_s, st.t_lockup_s).v), initial=0.0))
            if top > MAX_SHAFT_SPEED_RPM and rejected == 0:
                return f"{name} reaches {top:.4g} rpm (above {MAX_SHAFT_SPEED_RPM:g})"
    if not (ci_j[0] <= q.inertia_kgm2 <= ci_j[1] and ci_l[0] <= q.load_torque_nm <= ci_l[1]):
        return "the interval does not contain the estimate"
    return ""


# readings of one wheel that share a timestamp with the one before: this many in a start-up
# (a clean log has none) say the logger stamped messages alike
STAMPED_ALIKE_MIN = 2


def stamped_alike(r: Readings, st: Startup) -> str:
    """Speed readings stamped with the time of the one before ("" when there are fewer than
    :data:`STAMPED_ALIKE_MIN` on either wheel in the start-up): a logger that batches messages
    stamps a batch with one time, which moves readings by a sample period and more.  An outside
    trial: 1-10 % of the speed messages batched so, with the clutch topic 5-60 ms off, hid the
    offset from the lag model (found on 23 of 112 start-ups, against 145 of 147 unbatched), and
    61 of 400 start-ups were up to 10.6 % off with intervals missing the truth, unflagged."""
    assert st.t_lockup_s is not None
    sel = r.t_sample_s <= st.t_lockup_s
    out = []
    for code, name in enumerate(("output", "input")):
        t = r.t_sample_s[sel & (r.table[5] == code)]
        alike = int(np.sum(np.diff(t) <= 0))
        if alike >= STAMPED_ALIKE_MIN:
            out.append(
                f"{alike} of {t.size} {name} speed readings carry the timestamp of the one "
                "before (a logger that batches messages stamps them alike): their timing is off "
                "by a sample period or more"
            )
    return "; ".join(out)


def uninformative(q: Quantities) -> str:
    """Why an estimate's interval says the data could not pin it down ("" when it does not):
    an inertia interval that reaches zero.  Rivals the data cannot tell from the chosen model
    widen it so (an outside trial: a Stribeck rival of +2.4e4 N*m excess took J's interval to
    [-7047, +13950] %), and such a start-up printed ok, unflagged."""
    ci = q.inertia_ci95_kgm2
    if ci is None or ci[0] > 0:
        return ""
    return (
        f"the data cannot pin the inertia down: its 95 % interval [{ci[0]:.4g}, {ci[1]:.4g}] "
        "kg*m^2 reaches zero (models it cannot tell apart give such different numbers)"
    )


# a tone wheel's reading changes only when a tooth passes: where its tooth period is this many
# sample periods or more, a raw reading holds for as long; one that changes at (nearly) every
# sample there has been filtered or resampled on its way to the log
SMOOTH_MIN_PERIODS = 3.0
SMOOTH_RATIO = 0.5  # updates this much closer than the tooth period (median) are not a wheel's
SMOOTH_MIN_READINGS = 10


def smoothed_speeds(r: Readings, st: Startup) -> str:
    """Speed readings that change more often than their tone wheel can ("" when they do not,
    or too few readings show it): a TCU's filter, or a resampling onto a common time grid,
    smooths the wheel's steps and delays them by up to a tooth period, which the readings model
    (the mean speed over the last tooth period, docs/method.md) does not hold (a 10-20 ms
    first-order filter put J 3.6-6.6 % off with intervals of +-1-2 %, unflagged, in an outside
    trial).  Judged over the slip, per wheel, where the tooth period is at least
    :data:`SMOOTH_MIN_PERIODS` sample periods."""
    assert st.t_lockup_s is not None
    sel = r.t_sample_s <= st.t_lockup_s
    out = []
    for code, name in enumerate(("output", "input")):
        mine = sel & (r.table[5] == code)
        t, tooth, spread = r.t_sample_s[mine], r.window_s[mine], r.latency_s[mine]
        if t.size < SMOOTH_MIN_READINGS + 1:
            continue
        gap = np.diff(t)
        slow = tooth[1:] >= SMOOTH_MIN_PERIODS * spread[1:]
        if int(slow.sum()) < SMOOTH_MIN_READINGS:
            continue
        ratio = float(np.median(gap[slow] / tooth[1:][slow]))
        if ratio < SMOOTH_RATIO:
            out.append(
                f"the {name} speed changes every {1e3 * float(np.median(gap[slow])):.3g} ms "
                f"where its tone wheel can change only every "
                f"{1e3 * float(np.median(tooth[1:][slow])):.3g} ms (a tooth period): it has "
                "been filtered or resampled before logging, which delays it"
            )
    return "; ".join(out)


# start-ups' clutch lags further apart than this (in sigmas) disagree.  At 3, a start-up that
# took part of a +20-30 ms offset for a Stribeck load or static friction sat at z 2.7-2.8 with
# J 4.5-13 % off, unflagged (an outside trial); genuine lags of one offset stay within 2.5 but
# for about 1 in 80
LAG_AGREEMENT_Z = 2.5


def _judged(ests: list[StartupEstimate]) -> list[StartupEstimate]:
    """The start-ups a recording's checks judge: ok, with a load model."""
    return [e for e in ests if e.status == STATUS_OK and e.load_model is not None]


def _flagged(e: StartupEstimate, why: str) -> StartupEstimate:
    """``e`` with a model mismatch and its warning saying ``why``."""
    return replace(
        e,
        model_mismatch=True,
        warnings=(*e.warnings, f"model mismatch: start-up {e.index}: {why}"),
    )


def _friction(e: StartupEstimate) -> bool:
    """Does ``e``'s load model have a friction law (a Stribeck load, or static friction)?"""
    return e.load_model == "stribeck" or e.breakaway_constrained is False


def _friction_name(e: StartupEstimate) -> str:
    return "Stribeck load" if e.load_model == "stribeck" else "static friction"


# an alternative is taken on the recording's word only where its lag agrees this well (closer
# than the LAG_AGREEMENT_Z that flags): one 2.1 sigma off, taken, was 3.01 % off unflagged
ADOPT_LAG_Z = 2.0


def _lag_sd(e: StartupEstimate) -> float:
    """A lag's standard deviation from its 95 % interval (at least 1 ms)."""
    assert e.clutch_lag_ci95_s is not None
    return max((e.clutch_lag_ci95_s[1] - e.clutch_lag_ci95_s[0]) / 3.92, 1e-3)


@dataclass(frozen=True)
class _Lags:
    """The clutch lags of a recording's start-ups, for the checks that judge one start-up's
    lag against the others' (:func:`with_recording_lag`, :func:`lags_agree`)."""

    ok: list[StartupEstimate]  # ok, with a load model
    lagged: list[StartupEstimate]  # of those, the ones with a lag and its interval
    plain: list[StartupEstimate]  # of those, the ones without a lag and not flagged
    weights: dict[int, float]  # 1 / sd^2 of each lagged start-up's lag, by index

    @staticmethod
    def of(ests: list[StartupEstimate]) -> _Lags:
        """The lags of ``ests``."""
        ok = _judged(ests)
        lagged = [e for e in ok if e.clutch_lag_s is not None and e.clutch_lag_ci95_s is not None]
        plain = [e for e in ok if e.clutch_lag_s is None and not e.model_mismatch]
        return _Lags(ok, lagged, plain, {e.index: _lag_sd(e) ** -2 for e in lagged})

    @property
    def offset(self) -> bool:
        """Does the recording show a clock offset: two start-ups or more with a lag, and more
        than fit without one?"""
        return len(self.lagged) >= 2 and len(self.lagged) > len(self.plain)

    def _total(self) -> float:
        return sum(self.weights[e.index] * (e.clutch_lag_s or 0.0) for e in self.lagged)

    def mean_s(self) -> float:
        """The lagged start-ups' weighted mean lag."""
        return self._total() / sum(self.weights.values())

    def others(self, e: StartupEstimate) -> tuple[float, float]:
        """The weighted mean lag of the lagged start-ups other than ``e``, and its sd (a
        start-up in its own mean pulls it closer: a Stribeck excess took a +20 ms offset for
        30 ms, z 2.7 with itself, 3.3 without)."""
        own = self.weights.get(e.index, 0.0)
        rest_w = sum(self.weights.values()) - own
        return (self._total() - own * (e.clutch_lag_s or 0.0)) / rest_w, rest_w**-0.5

    def z(self, lag_s: float, sd_s: float, e: StartupEstimate) -> float:
        """How far a lag (sd ``sd_s``) lies from the others' (:meth:`others`), in sigmas."""
        rest, rest_sd = self.others(e)
        return (lag_s - rest) / math.hypot(sd_s, rest_sd)


def with_recording_lag(ests: list[StartupEstimate]) -> list[StartupEstimate]:
    """Where most of a recording's start-ups show a clutch lag, the recording has a clock
    offset and the models without a lag are ruled out for all its start-ups: each start-up
    whose chosen model has no lag, or a lag that disagrees with the other start-ups', takes its
    alternative with a lag (:attr:`StartupEstimate.alternatives`) that agrees with theirs.
    Its flag stays: a Stribeck excess common to a recording's start-ups can pass for a clock
    offset (an outside trial).  Measured (benchmarks/mismatch.py, seed 11, clutch topic 20 ms
    late): 4 start-ups chose a Stribeck load without the lag, 12-24 % off (flagged)."""
    lags = _Lags.of(ests)
    if not lags.offset:
        return ests
    return [_agreeing(e, lags) if e.status == STATUS_OK and e.alternatives else e for e in ests]


def _agreeing(e: StartupEstimate, lags: _Lags) -> StartupEstimate:
    """``e``, or, where it has no lag or one that disagrees with the other start-ups', its
    first alternative whose lag agrees with theirs (:func:`with_recording_lag`)."""
    # a start-up with a lag of its own keeps it unless it disagrees with the others' (a
    # Stribeck load took half of a 50 ms offset for friction: J 22-27 % off, flagged)
    lag = e.clutch_lag_s
    disagrees = lag is not None and abs(lags.z(lag, _lag_sd(e), e)) > LAG_AGREEMENT_Z
    if lag is not None and not disagrees:
        return e
    rest, _ = lags.others(e)
    for a in e.alternatives:
        if a.clutch_lag_s is None or a.clutch_lag_ci95_s is None:
            continue
        if abs(lags.z(a.clutch_lag_s, _lag_sd(a), e)) > ADOPT_LAG_Z:
            continue
        notes = [
            *a.warnings,
            f"start-up {e.index}: {len(lags.lagged)} of {len(lags.ok)} start-ups show a clutch "
            f"clock lag of {1e3 * rest:.0f} ms, a clock offset of the recording: the models "
            "without a lag are ruled out here too",
        ]
        if disagrees:
            notes.append(
                f"model mismatch: start-up {e.index}: its own fit's clutch lag "
                f"{1e3 * (lag or 0.0):.0f} ms disagreed with the recording's; these are its "
                "numbers at an agreeing lag"
            )
        elif e.model_mismatch and not a.model_mismatch:
            # the recording's word changes the numbers, never clears a flag: a Stribeck excess
            # common to its start-ups can pass for a clock offset (an outside trial: one taken
            # so, 10 % off, went unflagged)
            notes.append(
                f"model mismatch: start-up {e.index}: its own fit without a clutch lag was "
                "flagged; the lag may stand for a friction law instead"
            )
        return replace(
            a,
            warnings=tuple(notes),
            model_mismatch=a.model_mismatch or e.model_mismatch or disagrees,
            history=e.history,
            trace=e.trace,
        )
    return e


def lags_agree(ests: list[StartupEstimate]) -> list[StartupEstimate]:
    """A clock offset between topics is the recording's, not a start-up's: every start-up of the
    recording must show it alike.  A start-up whose clutch lag stands alone (the others fit
    without one) or disagrees with the others' is flagged: the lag model then stood in for
    something else (static or Stribeck friction, a poorly excited start-up).  Where most
    start-ups show a lag, one that fits a friction law instead is flagged too: the friction
    may stand in for the lag."""
    lags = _Lags.of(ests)
    ok, lagged, plain = lags.ok, lags.lagged, lags.plain
    if len(ok) < 2 or not lagged:
        return ests
    mean = lags.mean_s()
    # the recording shows a clock offset: a start-up that fits a friction law instead (a
    # Stribeck excess fading within 0.5 rad/s, or the free static-friction fit) may be placing
    # its breakaway as the lag would (an offset of +20-50 ms chose a Stribeck load with J
    # 30-74 % off, unflagged, in benchmarks/mismatch.py at seed 21)
    ok_idx = {e.index for e in ok}
    shown = f"{len(lagged)} of {len(ok)} start-ups show a clutch clock lag of {1e3 * mean:.0f} ms"
    # half the start-ups or more show a lag: one fitted without (the recording's check found no
    # lagged alternative that agrees) is as suspect as the lagged ones are where they are few.
    # Two of four lagged, the two plain unflagged: one was J 9.8 % off (an outside trial).  One
    # lagged start-up against one plain counts too: the lagged one is flagged ("only 1 of 3"),
    # and the plain one was the wrong one, J 17.4 % off, unflagged (a second trial, low loads)
    many = len(lagged) >= 1 and len(lagged) >= len(plain)
    # where the lagged start-ups mostly fit no friction law, one that fits a friction law with
    # its lag may have taken part of the offset for friction (static friction +15 % with a
    # +30 ms offset: Stribeck with a lag of 23 ms, z -1.9, J 6.8 % off, unflagged)
    plain_lagged = sum(1 for e in lagged if not _friction(e))
    mostly_plain = lags.offset and 2 * plain_lagged > len(lagged)
    # where as many lagged start-ups disagree with the others as agree (two at least), their
    # mean is no clock offset to agree with: the Stribeck load with a clutch 30 ms early gave
    # lags of -30, -76, -40 and -34 ms, three flagged, and the -40 ms one J 4.8 % off with an
    # interval missing the truth, unflagged (benchmarks/mismatch.py, seed 11)
    zs = (
        {e.index: lags.z(e.clutch_lag_s or 0.0, _lag_sd(e), e) for e in lagged}
        if len(lagged) > 1
        else {}
    )
    disagreeing = sum(1 for z in zs.values() if abs(z) > LAG_AGREEMENT_Z)
    muddled = disagreeing if disagreeing >= 2 and 2 * disagreeing >= len(lagged) else 0
    out = []
    for e in ests:
        why = ""
        friction = _friction(e)
        if lags.offset and e.index in ok_idx and e.clutch_lag_s is None and friction:
            why = f"{shown}; the {_friction_name(e)} fitted here may stand in for it"
        elif many and e.index in ok_idx and e.clutch_lag_s is None:
            why = f"{shown}; its fit has none, so the lag or its absence is wrong"
        elif mostly_plain and e.index in lags.weights and friction:
            why = (
                f"{plain_lagged} of {len(lagged)} start-ups with a clutch lag fit no friction "
                f"law; the {_friction_name(e)} fitted here may stand in for part of the lag"
            )
        elif e.index in lags.weights and len(plain) >= len(lagged):
            why = (
                f"only {len(lagged)} of {len(ok)} start-ups need a clutch lag; a clock offset "
                "between the topics would show in all of them"
            )
        elif e.index in lags.weights and len(lagged) > 1:
            lag, z = e.clutch_lag_s or 0.0, zs[e.index]
            if abs(z) > LAG_AGREEMENT_Z:
                why = (
                    f"its clutch lag {1e3 * lag:.0f} ms disagrees with the other start-ups' "
                    f"({1e3 * lags.others(e)[0]:.0f} ms, z = {z:+.1f})"
                )
            elif muddled:
                why = (
                    f"{muddled} of {len(lagged)} start-ups' clutch lags disagree with the "
                    "others': no one clock offset holds for the recording, so this lag, which "
                    "agrees with their mean, is not borne out either"
                )
        out.append(_flagged(e, why) if why else e)
    return out


def friction_shared(ests: list[StartupEstimate]) -> list[StartupEstimate]:
    """A friction law is the conveyor's, not a start-up's: where two start-ups or more, and at
    least half of a recording's, fit one (a Stribeck load, or static friction), one fitted
    without is flagged, since a fast-fading excess can leave no trace in its own residuals.
    Found in benchmarks/mismatch.py's row of a 10 % excess fading by 1 rad/s: three start-ups
    (seeds 11 and 23) passed the score test (1.8 for one) with the constant load J 11.6-11.9 %
    off and +-1.4-2.3 %, unflagged, where two or three of the four start-ups of their recording
    fitted a friction law; the Stribeck profile of one held J from 118 to 169 kg*m^2 (the
    truth 155).  Clean start-ups fit a friction law rarely (none of 320 chose a Stribeck load
    at seed 11), so two in one recording are rarer still."""
    ok = _judged(ests)
    rubbing = [e for e in ok if _friction(e)]
    if len(rubbing) < 2 or 2 * len(rubbing) < len(ok):
        return ests
    ok_idx = {e.index for e in ok}
    why = (
        f"{len(rubbing)} of {len(ok)} start-ups fit a friction law (static or Stribeck); "
        "this start-up's fit has none, and an excess fading fast can leave its residuals white"
    )
    return [_flagged(e, why) if e.index in ok_idx and not _friction(e) else e for e in ests]
