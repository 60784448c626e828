"""amtlog's joint estimator: load torque and inertia together from the momentum balance over
the slipping phase, the residual diagnostics of the fit, the model-mismatch verdict and the
intervals (docs/method.md, "The joint estimator", "Model mismatch", "Intervals").
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import polars as pl
from numpy.typing import NDArray

from amtlog import diagnostics, units
from amtlog.config import ClutchCurve
from amtlog.estimate import kernels, stribeck
from amtlog.estimate import loadmodel as lm
from amtlog.estimate.core import CoreFit
from amtlog.estimate.readings import (
    GLITCH_SHARE_LIMIT,
    Readings,
    drop_glitch_positions,
    position_noise_levels,
)
from amtlog.numerics import t975, t975_array
from amtlog.recording import Recording
from amtlog.results import STATUS_TOO_FEW
from amtlog.rls import wls_history
from amtlog.segment import Startup

JOINT_N_INIT = 6


MIN_OBSERVATIONS = 6


LOCK_MARGIN_S = 0.02  # drop readings this close to lock-up: slip is ending


# the verdict's tests (docs/method.md, "Model mismatch"): each is set so that clean recordings
# raise it in well under 1 % of start-ups (benchmarks/mismatch.py), the noise model being only
# nearly right
P_WHITE = 1e-4  # Ljung-Box: residuals below this p-value are not white


P_INPUT = 1e-6  # residuals correlated with the drive torque's rate beyond this p-value


P_OSCILLATION = 1e-4  # a periodogram peak beyond this false-alarm probability


MAX_ALTERNATIVES = 3  # lagged models kept for the recording's check (checks.with_recording_lag)
AMBIGUOUS_BIC = 10.0  # models closer than this in BIC cannot be told apart (Kass-Raftery)


LAG_CREDIBLE_S = 0.06  # a clutch lag beyond this is a symptom rather than a clock offset


OSCILLATION_BAND_HZ = (1.5, 15.0)  # first modes of belt drive lines are 2-8 Hz


@dataclass(frozen=True)
class JointResult:
    """One start-up's joint estimate: the chosen load model's numbers with their 95 %
    intervals, its residual diagnostics and model-mismatch verdict (docs/json.md names the
    fields as :class:`amtlog.results.StartupRecord` carries them)."""

    load_torque_nm: float
    load_torque_ci95_nm: tuple[float, float]
    inertia_kgm2: float
    inertia_ci95_kgm2: tuple[float, float]
    t_breakaway_s: float
    clutch_position_breakaway_mm: float
    observations: int
    history: pl.DataFrame | None  # None unless asked for (detail=True)
    constrained: bool = True
    warnings: tuple[str, ...] = ()
    load_model: str = "constant"
    viscous_nms_rad: float | None = None
    viscous_ci95_nms_rad: tuple[float, float] | None = None
    stribeck_excess_nm: float | None = None
    stribeck_excess_ci95_nm: tuple[float, float] | None = None
    stribeck_speed_rad_s: float | None = None
    clutch_lag_s: float | None = None
    clutch_lag_ci95_s: tuple[float, float] | None = None
    residuals: diagnostics.ResidualDiagnostics | None = None
    model_mismatch: bool = False
    rejected_samples: int = 0
    # the result if the recording shows a clutch lag (checks.lags_agree chooses): the models
    # without a lag ruled out; no history
    alternatives: tuple[JointResult, ...] = ()


def joint_fit(
    rec: Recording,
    st: Startup,
    readings: Readings,
    clutch: ClutchCurve,
    eta: float,
    ratio: float,
    detail: bool = True,
    kernel: kernels.Kernel | None = None,
    load_model: str = "auto",
    bad_r: int = 0,
) -> JointResult | str:
    """The joint fit, or a status string saying why there is none.  ``readings`` are the
    start-up's (from gear-in on); those up to shortly before lock-up are used.  ``kernel``
    chooses the implementation of the constant-load fit (default :data:`kernels.KERNEL`);
    ``load_model`` is one of :data:`amtlog.config.LOAD_MODELS` (docs/method.md); ``bad_r``
    the glitch readings already left out of ``readings``."""
    assert st.t_half_engagement_s is not None and st.t_lockup_s is not None
    r = readings.upto(st.t_lockup_s - LOCK_MARGIN_S)
    n = r.speed_rad_s.size
    if n < MIN_OBSERVATIONS:
        return STATUS_TOO_FEW
    xs, bad_x = drop_glitch_positions(rec.streams[units.CLUTCH_POSITION])
    t_ref = st.t_half_engagement_s
    sigma_x, sigma_wide = position_noise_levels(xs, t_ref - 1.0, st.t_lockup_s)
    gain = eta * ratio
    t_mid = r.t_mid_s
    drive_obs = gain * clutch.torque_nm(np.interp(t_mid, xs.t, xs.v))

    slip = lm.Slip(r, xs, clutch, gain, t_ref, st.t_start_s, sigma_x)

    def make(lag: float) -> lm.Problem:
        return lm.Problem(slip, lag)

    chosen, others, rival, diag = _choose(
        slip, make, load_model, kernel or kernels.KERNEL, t_mid, drive_obs, sigma_wide
    )
    if chosen is None or not chosen.fit.theta[0] > 0:
        return "fit_failed"

    # undithered position noise: the same fit under the error's long-run variance gives the
    # intervals, the fit above the estimates, weights and tests (docs/method.md, "Intervals")
    def wide(f: lm.ModelFit) -> lm.ModelFit | None:
        if sigma_wide is None:
            return None
        pbw = lm.Problem(replace(slip, sigma_x=sigma_wide), f.lag_s)
        if f.stribeck_speed_rad_s:
            return stribeck.fit_at(pbw, stribeck.Columns(pbw), f.stribeck_speed_rad_s)
        return pbw.fit(f.viscous, f.constrained)

    ctx = _Context(st, r, t_mid, drive_obs, bad_r + bad_x, wide)
    if diag is None:
        diag = ctx.diagnose(chosen)
    try:
        res = ctx.result(chosen, others, diag, detail, rival)
        return _with_alternatives(ctx, chosen, others, diag, res)
    except np.linalg.LinAlgError:  # absurd values (fuzzing): a singular Newey-West design
        return "fit_failed"


def _choose(
    slip: lm.Slip,
    make: Callable[[float], lm.Problem],
    load_model: str,
    kernel: kernels.Kernel,
    t_mid: NDArray[np.float64],
    drive_obs: NDArray[np.float64],
    sigma_wide: float | None,
) -> tuple[
    lm.Candidate | None,
    list[lm.Candidate],
    lm.Candidate | None,
    diagnostics.ResidualDiagnostics | None,
]:
    """The load model that gives the numbers (docs/method.md, "Choosing the model"), the
    others fitted, a Stribeck load the data cannot tell from it, and the chosen fit's residual
    diagnostics where they were computed."""
    chosen: lm.Candidate | None = None
    others: list[lm.Candidate] = []
    rival: lm.Candidate | None = None  # a Stribeck load the data cannot tell from the chosen
    diag: diagnostics.ResidualDiagnostics | None = None  # the chosen fit's, once computed
    if load_model == "viscous":
        pb = make(0.0)
        f = lm.by_constraint_test(pb.fit(True, False), pb.fit(True, True))
        if f is not None:
            chosen = lm.Candidate("viscous" if f.constrained else "viscous, static friction", f)
    else:
        fit: CoreFit = kernel.constant_fit(slip)
        model = _as_model(fit) if fit.ok else None
        if model is not None:
            chosen = lm.Candidate("constant" if fit.p == 2 else "static friction", model)
        if chosen is not None:
            diag = _diagnose(chosen.fit.residuals, t_mid, drive_obs, chosen.fit.p)
        departs = chosen is None or not chosen.fit.constrained or _not_white(diag)
        if load_model == "auto" and departs:
            cands = _every_candidate(make)
            if cands:
                chosen, others = lm.choose(cands)
                rival = _flat_rival(chosen, others)
                diag = None
        elif load_model == "auto" and chosen is not None:
            # white residuals: only a score test can start the search for a small excess
            # undithered position noise: the search runs under the error's long-run variance,
            # as the intervals do (a quantised position passed for an excess otherwise: an
            # outside trial's 0.05 mm quantum chose a Stribeck load on 8 % of clean start-ups)
            search = slip if sigma_wide is None else replace(slip, sigma_x=sigma_wide)
            chosen, others, rival = _stribeck_search(
                lambda lag: lm.Problem(search, lag), chosen, sigma_wide is not None
            )
            if others:
                diag = None
    return chosen, others, rival, diag


def _every_candidate(make: Callable[[float], lm.Problem]) -> list[lm.Candidate]:
    """Every load model, for BIC where the constant fit's tests failed: loadmodel's, the
    Stribeck load, and the Stribeck load with the clutch lag."""
    cands = lm.candidates(make)
    found = stribeck.candidate(make(0.0))
    if found is not None:
        cands.append(found)
        lagged = stribeck.lagged_candidate(make, found)
        if lagged is not None:
            cands.append(lagged)
    return cands


@dataclass(frozen=True)
class _Context:
    """What every result of one start-up's fit shares: the start-up, its readings, the
    inputs of the residual diagnostics, the glitches left out, and the fit under the
    undithered position noise (:func:`joint_fit`'s ``wide``)."""

    st: Startup
    r: Readings
    t_mid: NDArray[np.float64]
    drive_obs: NDArray[np.float64]
    rejected: int
    wide: Callable[[lm.ModelFit], lm.ModelFit | None]

    def diagnose(self, c: lm.Candidate) -> diagnostics.ResidualDiagnostics:
        """The residual diagnostics of a candidate's fit."""
        return _diagnose(c.fit.residuals, self.t_mid, self.drive_obs, c.fit.p + c.extra)

    def result(
        self,
        chosen: lm.Candidate,
        others: list[lm.Candidate],
        diag: diagnostics.ResidualDiagnostics,
        detail: bool = False,
        rival: lm.Candidate | None = None,
        lagged_only: bool = False,
    ) -> JointResult:
        """:func:`_joint_result` of ``chosen`` among ``others``."""
        return _joint_result(
            self.st, self.r, chosen, others, diag, self.rejected, detail,
            self.wide(chosen.fit), rival, lagged_only,
        )  # fmt: skip


def _with_alternatives(
    ctx: _Context,
    chosen: lm.Candidate,
    others: list[lm.Candidate],
    diag: diagnostics.ResidualDiagnostics,
    res: JointResult,
) -> JointResult:
    """``res`` with the results the recording's check may take instead where the recording
    shows a clutch lag (:func:`amtlog.estimate.checks.with_recording_lag`)."""
    # the (other) models with a lag, best first, unless the start-up's own data rule them out
    # (the recording's check takes the first whose lag agrees with the others', where the
    # chosen one has no lag or one that disagrees).  A lagged result whose lag-free rivals
    # widened it keeps them: a Stribeck excess common to a recording's start-ups can pass for
    # its clock offset, and dropping them made a start-up 13.5 % off silent (an outside trial)
    alts: list[JointResult] = []
    lagged = [o for o in others if o.lag_ci95_s is not None]
    for best in lagged[:MAX_ALTERNATIVES]:
        if lm.bic_gap(chosen, best) >= AMBIGUOUS_BIC:
            break
        rest = [chosen, *(o for o in others if o is not best)]
        alts.append(ctx.result(best, rest, ctx.diagnose(best), lagged_only=True))
    return replace(res, alternatives=tuple(alts)) if alts else res


def _stribeck_search(
    make: Callable[[float], lm.Problem], const: lm.Candidate, refit: bool = False
) -> tuple[lm.Candidate, list[lm.Candidate], lm.Candidate | None]:
    """(chosen, others, rival) after the Stribeck score test on a constant fit whose residuals
    passed the tests (docs/method.md, "Stribeck").  Where the likelihood ratio clears
    :data:`stribeck.CHOOSE_LR`, the clutch lag is fitted too (a late clutch clock places the
    breakaway as a static excess does) and BIC chooses among the three; where it only clears
    :data:`stribeck.AMBIGUOUS_LR`, the Stribeck load is a rival for the intervals to take in;
    ``const`` stands alone otherwise.  ``make`` builds the problems of the search; with
    ``refit`` (another noise model than ``const``'s) the constant load is fitted anew in it
    for the tests, and ``const`` stands where it wins."""
    pb = make(0.0)
    base = const
    if refit:
        f = pb.fit(False, True)
        if f is None:
            return const, [], None
        base = lm.Candidate("constant", f)
    if not base.fit.constrained or stribeck.score(pb, base.fit) <= stribeck.SCORE_LIMIT:
        return const, [], None
    found = stribeck.candidate(pb)
    if found is None:
        return const, [], None
    c = base.fit
    s2 = c.s2()
    lr = (c.ssr - found.fit.ssr) / s2
    if lr > stribeck.CHOOSE_LR:
        cands = [base, found]
        prof = lm.profile_lag(make, False, s2)
        if prof is not None:
            cands.append(lm.Candidate("clutch lag", prof.best, 1, prof.lag_ci95_s))
        lagged = stribeck.lagged_candidate(make, found)
        if lagged is not None:
            cands.append(lagged)
        chosen, others = lm.choose(cands)
        if chosen is base:
            return const, [], None
        return chosen, others, None
    return const, [], found if lr > stribeck.AMBIGUOUS_LR or _flat(found, base) else None


# a Stribeck profile whose w_s interval holds fits this far (relative) from the constant load's
# inertia: the data cannot tell them apart however small the likelihood ratio
FLAT_PROFILE_REL = 0.03


def _flat_rival(chosen: lm.Candidate, others: list[lm.Candidate]) -> lm.Candidate | None:
    """The Stribeck load, with the chosen model's lag or without, where its profile is flat
    around a chosen model that is no Stribeck load (:func:`_flat`): its intervals are taken in.
    An outside trial: 10 % excess fading by 1 rad/s with the clutch 20 ms late, the lag model
    chosen with the right lag and J 11-13 % off, unflagged."""
    if chosen.fit.stribeck_speed_rad_s:
        return None
    name = "stribeck" if chosen.lag_ci95_s is None else "stribeck, clutch lag"
    found = next((o for o in others if o.name == name), None)
    return found if found is not None and _flat(found, chosen) else None


def _flat(found: lm.Candidate, base: lm.Candidate) -> bool:
    """Does the Stribeck profile leave the inertia open beyond :data:`FLAT_PROFILE_REL` of the
    constant load's?  An outside trial: a 10 % excess fading by 1 rad/s gave a flat profile
    (SSR within 2.6 of the best from w_s 0.25 to 8 rad/s, J 124-148 kg*m^2), the likelihood
    ratio 0, and the constant load J 12.4 % off with +-0.6 %, unflagged."""
    if found.bounds is None:
        return False
    lo, hi = found.bounds["inertia"]
    j = base.fit.inertia_kgm2
    return bool(lo < j * (1 - FLAT_PROFILE_REL) or hi > j * (1 + FLAT_PROFILE_REL))


def _diagnose(
    e: NDArray[np.float64], t: NDArray[np.float64], u: NDArray[np.float64], p: int
) -> diagnostics.ResidualDiagnostics:
    """The residual diagnostics of docs/method.md; the input is the drive torque's rate, so
    that a lead or lag shows (a residual trend correlates with the torque's level too)."""
    return kernels.KERNEL.diagnose(e, t, np.gradient(u, t), p, OSCILLATION_BAND_HZ)


def _not_white(d: diagnostics.ResidualDiagnostics | None) -> bool:
    """Do the residuals show a departure from the model?  Then, with ``auto``, the other load
    models are tried (a refused breakaway constraint counts as one too)."""
    if d is None:
        return False
    # a negative lag-1 autocorrelation is the tone wheel's own: an edge placed late ends one
    # reading's window late and starts the next's late (docs/method.md); it is not a departure
    return bool(
        (d.ljung_box_p < P_WHITE and d.lag1_autocorr > 0)
        or d.input_xcorr_p < P_INPUT
        or d.oscillation_p < P_OSCILLATION
    )


def _sd(fit: lm.ModelFit, hac: NDArray[np.float64], grad: NDArray[np.float64]) -> float:
    """Standard deviation of a quantity with gradient ``grad``: the larger of the scaled
    least-squares one and the Newey-West one ``hac`` (residuals correlated in time widen it)."""
    s2 = fit.s2()
    var = max(float(grad @ fit.cov @ grad) * s2, float(grad @ hac @ grad))
    # nan where absurd inputs leave no variance (fuzzing): the result is then implausible
    return math.sqrt(var) if var >= 0.0 else float("nan")


def _rounding_named(
    causes: list[str], r: Readings, diag: diagnostics.ResidualDiagnostics
) -> list[str]:
    """``causes`` with an oscillation and residuals that are not white put down to the speeds'
    rounding, where it dominates the residuals (:func:`_rounded`): say so instead of
    compliance or a drift."""
    pattern = [c for c in causes if c.startswith((OSCILLATION_CAUSE, NOT_WHITE_CAUSE))]
    if not pattern or not _rounded(r, diag):
        return causes
    return [c for c in causes if c not in pattern] + [
        f"the speeds are logged rounded and the rounding dominates the residuals "
        f"(chi2/dof {diag.chi2_per_dof:.3g}): their tests cannot tell a departure of the "
        "model from its pattern (" + "; ".join(c.split(" (")[0] for c in pattern) + ")"
    ]


def _take_in(
    chosen: lm.Candidate,
    others: list[lm.Candidate],
    ci_j: tuple[float, float],
    ci_l: tuple[float, float],
    causes: list[str],
    lagged_only: bool,
) -> tuple[tuple[float, float], tuple[float, float]]:
    """The intervals widened to take in the models the data cannot tell from the chosen one
    (each appended to ``causes``)."""
    # models that are no special case of the chosen one (nor it of them), that the data cannot
    # tell from it, and that give other numbers: the interval takes them in
    # and the same model with a clutch lag added, when the lag's BIC penalty alone keeps it out:
    # where a clock offset moves the breakaway, a Stribeck excess may stand in for it (J 29 %
    # off, unflagged, with the lagged fit 0.2 apart in BIC and right: an outside trial)
    for o in others:
        if lagged_only and o.lag_ci95_s is None:
            continue
        lag_only = lm.PARAMETERS[o.name] - lm.PARAMETERS[chosen.name] == {"tau"}
        if (o.nested(chosen) and not lag_only) or lm.bic_gap(chosen, o) >= AMBIGUOUS_BIC:
            continue
        oj, ol = o.fit.inertia_kgm2, o.fit.load_torque_nm
        # its numbers, or its intervals where a profiled parameter gives it some
        bj, bl = (o.bounds["inertia"], o.bounds["load"]) if o.bounds else ((oj, oj), (ol, ol))
        wider = lm.hull(ci_j, bj), lm.hull(ci_l, bl)
        if lag_only and abs(o.fit.lag_s - chosen.fit.lag_s) < 0.5 * lm.LAG_STEP_S:
            # its best lag is the chosen one's: the same numbers, with the lag's uncertainty in
            # its intervals, which the reported ones take in; no other model (no flag)
            ci_j, ci_l = wider
            continue
        if wider != (ci_j, ci_l):
            what = (
                f"the same load with a clutch lag of {1e3 * o.fit.lag_s:.0f} ms"
                if lag_only
                else f"a {o.name.replace('stribeck', 'Stribeck')} load"
            )
            causes.append(
                f"{what} fits about as well and gives J {oj:.4g} kg*m^2, "
                f"T_L {ol:.4g} N*m (the interval takes it in)"
            )
            ci_j, ci_l = wider
    return ci_j, ci_l


def _joint_result(
    st: Startup,
    r: Readings,
    chosen: lm.Candidate,
    others: list[lm.Candidate],
    diag: diagnostics.ResidualDiagnostics,
    rejected: int,
    detail: bool,
    wide: lm.ModelFit | None = None,
    rival: lm.Candidate | None = None,
    lagged_only: bool = False,
) -> JointResult:
    """Estimates, intervals and the model-mismatch verdict of the chosen load model; ``wide``
    is the same model fitted under a larger position noise, whose inertia variance the interval
    takes where it is larger; ``rival`` a Stribeck load the data cannot tell from the chosen
    one, whose intervals the reported ones take in; with ``lagged_only``, only the other
    models with a clutch lag can be such rivals (the recording shows one)."""
    fit = chosen.fit
    n = fit.residuals.size
    dof = max(diag.effective_observations - fit.p - chosen.extra, 1.0)
    tq = t975(dof)
    grads = fit.gradients()
    j, load = fit.inertia_kgm2, fit.load_torque_nm
    hac = kernels.KERNEL.hac_cov(fit.design, fit.residuals)
    sd_j = _sd(fit, hac, grads["inertia"])
    sd_l = _sd(fit, hac, grads["load"])
    if wide is not None and wide.p == fit.p:
        # the inertia's only: the load torque's intervals held without it (92 % of the clean
        # undithered start-ups, 100 % with it; the inertia's 70 % and 97 %, docs/method.md)
        gw = wide.gradients()["inertia"]
        s2w = wide.s2()
        sd_j = max(sd_j, math.sqrt(float(gw @ wide.cov @ gw) * s2w))
    lag_ci = chosen.lag_ci95_s
    if lag_ci is not None:  # the lag's own uncertainty, carried to J and T_L by its effect
        sd_j = math.hypot(sd_j, _lag_effect(chosen, others, "inertia"))
        sd_l = math.hypot(sd_l, _lag_effect(chosen, others, "load"))
    ci_j = (j - tq * sd_j, j + tq * sd_j)
    ci_l = (load - tq * sd_l, load + tq * sd_l)
    if chosen.bounds is not None:  # a profiled parameter's own uncertainty (a Stribeck w_s)
        ci_j, ci_l = lm.hull(ci_j, chosen.bounds["inertia"]), lm.hull(ci_l, chosen.bounds["load"])
    warnings: list[str] = []
    if rival is not None and rival.bounds is not None:
        rj, rl = rival.fit.inertia_kgm2, rival.fit.load_torque_nm
        wider = lm.hull(ci_j, rival.bounds["inertia"]), lm.hull(ci_l, rival.bounds["load"])
        if wider != (ci_j, ci_l):
            ci_j, ci_l = wider
            warnings.append(
                f"start-up {st.index}: a Stribeck load (static "
                f"{stribeck.excess_nm(rival.fit):+.3g} N*m above running, fading by "
                f"{rival.fit.stribeck_speed_rad_s:.2g} rad/s) fits almost as well and gives "
                f"J {rj:.4g} kg*m^2, T_L {rl:.4g} N*m; the intervals are widened to hold "
                "its intervals"
            )
    causes = _rounding_named(_causes(chosen, diag), r, diag)
    if rejected:
        warnings.append(
            f"start-up {st.index}: {rejected} glitch sample{'s' if rejected > 1 else ''} "
            "(a value far from its neighbours) left out of the fit"
        )
        if rejected > GLITCH_SHARE_LIMIT * n:
            causes.append(f"sensor faults: {rejected} glitch samples in {n} readings")
    ci_j, ci_l = _take_in(chosen, others, ci_j, ci_l, causes, lagged_only)
    if causes:
        warnings.append(f"model mismatch: start-up {st.index}: " + "; ".join(causes))
    if lag_ci is not None:
        warnings.append(
            f"start-up {st.index}: the clutch-position clock lags the speeds by "
            f"{1e3 * fit.lag_s:.0f} ms [{1e3 * lag_ci[0]:.0f}, {1e3 * lag_ci[1]:.0f}]; "
            "estimated and corrected (clutch_lag_s)"
        )
    visc = visc_ci = None
    if fit.viscous:
        visc = fit.viscous_nms_rad
        sd_v = _sd(fit, hac, grads["viscous"])
        visc_ci = (visc - tq * sd_v, visc + tq * sd_v)
    excess = excess_ci = speed = None
    if fit.stribeck_speed_rad_s:
        excess, speed = stribeck.excess_nm(fit), fit.stribeck_speed_rad_s
        sd_e = _sd(fit, hac, grads["excess"])
        excess_ci = (excess - tq * sd_e, excess + tq * sd_e)
        if chosen.bounds is not None:
            excess_ci = lm.hull(excess_ci, chosen.bounds["excess"])
    hist = None
    if detail:
        hist = _joint_history(fit.design, fit.residuals + fit.design @ _fitted(fit), r)
    return JointResult(
        constrained=fit.constrained,
        warnings=tuple(warnings),
        load_torque_nm=load,
        load_torque_ci95_nm=ci_l,
        inertia_kgm2=j,
        inertia_ci95_kgm2=ci_j,
        t_breakaway_s=fit.t_breakaway_s,
        clutch_position_breakaway_mm=fit.clutch_position_breakaway_mm,
        observations=n,
        history=hist,
        load_model=_load_model(fit),
        viscous_nms_rad=visc,
        viscous_ci95_nms_rad=visc_ci,
        stribeck_excess_nm=excess,
        stribeck_excess_ci95_nm=excess_ci,
        stribeck_speed_rad_s=speed,
        clutch_lag_s=fit.lag_s if lag_ci is not None else None,
        clutch_lag_ci95_s=lag_ci,
        residuals=diag,
        model_mismatch=bool(causes),
        rejected_samples=rejected,
    )


def _load_model(fit: lm.ModelFit) -> str:
    """The ``load_model`` field of docs/json.md."""
    if fit.stribeck_speed_rad_s:
        return "stribeck"
    return "viscous" if fit.viscous else "constant"


def _fitted(fit: lm.ModelFit) -> NDArray[np.float64]:
    """The fitted parameters in the order of the fit's design columns."""
    th = fit.theta
    if fit.stribeck_speed_rad_s:
        return np.array([th[0], th[1], th[3]])
    if fit.constrained:
        return np.array([th[0], th[1], th[3]]) if fit.viscous else th[:2].copy()
    return th.copy() if fit.viscous else th[:3].copy()


def _lag_effect(chosen: lm.Candidate, others: list[lm.Candidate], what: str) -> float:
    """The standard deviation a lag uncertain within its interval adds to a quantity: half the
    quantity's change across the interval, over 1.96 (from the profile's fits at its ends)."""
    assert chosen.lag_ci95_s is not None
    lo, hi = chosen.lag_ci95_s
    f = chosen.fit
    span = hi - lo
    if not span > 0:
        return 0.0
    # the quantity's slope in the lag, from the same load model's fit without a lag
    base = {
        "clutch lag": "constant",
        "viscous, clutch lag": "viscous",
        "stribeck, clutch lag": "stribeck",
    }.get(chosen.name)
    ref = next((o.fit for o in others if o.name == base), None)
    if ref is None or f.lag_s == 0.0:
        return 0.0
    if what == "inertia":
        slope = (f.inertia_kgm2 - ref.inertia_kgm2) / f.lag_s
    else:
        slope = (f.load_torque_nm - ref.load_torque_nm) / f.lag_s
    return abs(slope) * 0.5 * span / 1.96


OSCILLATION_CAUSE = "the residuals oscillate at"
NOT_WHITE_CAUSE = "the residuals are not white"
# speeds logged rounded (a CAN signal's resolution, 1 rpm): where the rounding's error pattern
# dominates the residuals (chi2/dof above this, against about 1 for 0.125 rpm), a periodogram
# peak is its pattern, not a mode: 1 rpm flagged 15.6 % of clean start-ups for oscillations
# at 4-15 Hz with J within 0.4 % (benchmarks/mismatch.py, seed 11)
ROUNDED_CHI2 = 2.0
ROUNDED_MIN_LEVELS = 20  # distinct reading values that show a lattice


def _rounded(r: Readings, d: diagnostics.ResidualDiagnostics) -> bool:
    """Are a wheel's readings on a lattice (logged rounded), with residuals the rounding
    dominates?"""
    if not d.chi2_per_dof > ROUNDED_CHI2:
        return False
    for code in (0, 1):
        u = np.unique(r.speed_rad_s[r.table[5] == code])
        u = u[u > 0]
        if u.size < ROUNDED_MIN_LEVELS:
            continue
        q = float(np.min(np.diff(u)))
        k = u / q
        if q > 0 and bool(np.all(np.abs(k - np.round(k)) < 1e-6 * np.maximum(k, 1.0))):
            return True
    return False


def _causes(chosen: lm.Candidate, d: diagnostics.ResidualDiagnostics) -> list[str]:
    """What the chosen model leaves unexplained, each with its likely cause (docs/method.md,
    "Model mismatch")."""
    out: list[str] = []
    fit = chosen.fit
    if d.oscillation_p < P_OSCILLATION and d.oscillation_hz is not None:
        out.append(
            f"{OSCILLATION_CAUSE} {d.oscillation_hz:.1f} Hz (a compliant belt or "
            "shaft: a two-mass drive line)"
        )
    if not fit.constrained:
        out.append(
            "the drive torque at breakaway is above the running load (static or Stribeck "
            "friction): J and T_L rest on the slip alone, where a load that falls with speed "
            "cannot be told from inertia"
        )
    if chosen.lag_ci95_s is not None and abs(fit.lag_s) > LAG_CREDIBLE_S:
        out.append(
            f"only a clutch clock lag of {1e3 * fit.lag_s:.0f} ms would fit the breakaway "
            "(static or Stribeck friction is as likely)"
        )
    if d.ljung_box_p < P_WHITE and d.lag1_autocorr > 0:
        out.append(
            f"the residuals are not white (Ljung-Box p {d.ljung_box_p:.1g}, lag-1 "
            f"autocorrelation {d.lag1_autocorr:.2f}): the load or drive line departs from "
            f"the {chosen.name} model"
        )
    if d.input_xcorr_p < P_INPUT and chosen.lag_ci95_s is None:
        out.append(
            "the residuals follow the drive torque (a clock offset between the "
            "clutch-position and speed topics, or a clutch curve that is off)"
        )
    return out


def _as_model(fit: CoreFit) -> lm.ModelFit | None:
    """The constant-load core fit as a :class:`amtlog.loadmodel.ModelFit`."""
    assert fit.xw is not None and fit.yw is not None
    th = np.zeros(4)
    th[0], th[1] = fit.a, fit.b
    e = fit.yw - fit.xw[:, :2] @ th[:2]
    if fit.p == 3:  # the intercept of the free fit: least squares given a and b is its own
        col = fit.xw[:, 2]
        th[2] = float(col @ e) / float(col @ col)
        e = e - th[2] * col
    try:
        cov = np.asarray(np.linalg.inv(fit.xw.T @ fit.xw), dtype=np.float64)
    except np.linalg.LinAlgError:  # absurd values make the C fit's design singular (fuzzing)
        return None
    return lm.ModelFit(
        False, fit.p == 2, 0.0, th, cov, float(e @ e), e, fit.xw,
        fit.t_breakaway_s, fit.clutch_position_breakaway_mm,
    )  # fmt: skip


def _joint_history(xw: NDArray[np.float64], yw: NDArray[np.float64], r: Readings) -> pl.DataFrame:
    """The recursive form: estimate and 95% interval after each observation.

    ``xw``, ``yw`` are the whitened observations (unit variance, independent); whitening by a
    lower-triangular factor keeps them causal, so RLS over them after m observations is the
    generalised least squares of the first m.
    """
    n, p = xw.shape
    h = wls_history(xw, yw, JOINT_N_INIT)
    a, b = h.theta[:, 0], h.theta[:, 1]
    dof = np.arange(1, n + 1) - float(p)
    with np.errstate(invalid="ignore", divide="ignore"):
        s2 = np.maximum(1.0, h.ssr / dof)
        tq = np.where(dof > 0, t975_array(np.maximum(dof, 1.0)), np.nan)
        sd_j = np.sqrt(h.cov[:, 0, 0] * s2) / a**2
        var_l = (
            (b / a**2) ** 2 * h.cov[:, 0, 0]
            - 2 * (b / a**2) / a * h.cov[:, 0, 1]
            + h.cov[:, 1, 1] / a**2
        ) * s2
        j = 1.0 / a
        load = b / a
        sd_l = np.sqrt(var_l)
        prev = np.concatenate([[np.nan], j[:-1]])
        accuracy = np.abs(j - prev) / np.abs(prev)
    return pl.DataFrame(
        {
            "observation": np.arange(1, n + 1),
            "t_s": r.t_sample_s,
            "source": pl.Series("source", r.source.tolist(), dtype=pl.Utf8),
            "speed_rad_s": r.speed_rad_s,
            "window_s": r.window_s,
            "inertia_rls_kgm2": j,
            "inertia_lo_kgm2": j - tq * sd_j,
            "inertia_hi_kgm2": j + tq * sd_j,
            "load_torque_rls_nm": load,
            "load_torque_lo_nm": load - tq * sd_l,
            "load_torque_hi_nm": load + tq * sd_l,
            "estimation_accuracy": accuracy,
        }
    )
