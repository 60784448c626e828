"""Every start-up of a recording: the paper's recipe and the joint estimator on each, in its
own window, and the recording's result.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import polars as pl

from amtlog import diagnostics, units
from amtlog.config import LOAD_MODELS, Bed, ClutchCurve
from amtlog.estimate import kernels
from amtlog.estimate.checks import (
    Quantities,
    friction_shared,
    implausible,
    implausible_values,
    lags_agree,
    smoothed_speeds,
    stamped_alike,
    uninformative,
    wheels_disagree,
    with_recording_lag,
)
from amtlog.estimate.joint import JointResult, joint_fit
from amtlog.estimate.paper import PAPER_N_INIT, PaperInputs, PaperResult, paper_history
from amtlog.estimate.readings import drop_glitch_readings, max_belt_accel
from amtlog.estimate.types import RecordingEstimate, StartupEstimate
from amtlog.recording import Recording, column
from amtlog.results import STATUS_IMPLAUSIBLE, STATUS_OK, STATUS_TOO_FEW, STATUS_UNKNOWN_GEAR
from amtlog.segment import Startup, find_startups
from amtlog.windows import StartupWindow, window_of

METHODS = ("joint", "paper")


def paper_estimate(
    rec: Recording,
    st: Startup,
    clutch: ClutchCurve,
    eta: float,
    ratio: float,
    load_nm: float | None = None,
    detail: bool = True,
    kernel: kernels.Kernel | None = None,
) -> PaperResult:
    """The paper's recipe for one start-up; ``load_nm`` replaces eq. (2) in (3) when given
    (the accuracy benchmark uses it to separate the two sources of the recipe's bias).

    The numbers come from ``kernel`` (default :data:`kernels.KERNEL`) with and without
    ``detail``; the history, with ``detail``, from the numpy RLS of the same observations.
    """
    f = rec.frame
    t = f[units.TIME].to_numpy()
    n_out = column(f, units.OUTPUT_SPEED)
    x = f[units.CLUTCH_POSITION].to_numpy()
    assert st.t_half_engagement_s is not None
    h = int(np.searchsorted(t, st.t_half_engagement_s - 1e-9))
    end = len(t) if st.t_lockup_s is None else int(np.searchsorted(t, st.t_lockup_s + 1e-9))
    d = PaperInputs(t, n_out, x, h, end, clutch, eta, ratio, rec.dt_s, load_nm)
    got = (kernel or kernels.KERNEL).paper(d)
    return replace(got, history=paper_history(d)) if detail else got


def estimate_startup(
    rec: Recording,
    st: Startup,
    bed: Bed,
    method: str = "joint",
    detail: bool = True,
) -> StartupEstimate:
    """One start-up's estimates; its recursive history as well with ``detail``.  The joint
    estimator's load model is the bed's (:attr:`Bed.load_model`, docs/method.md)."""
    clutch = bed.clutch
    base: dict[str, Any] = {
        "index": st.index,
        "gear": st.gear,
        "method": method,
        "t_start_s": st.t_start_s,
        "t_half_engagement_s": st.t_half_engagement_s,
        "t_lockup_s": st.t_lockup_s,
    }
    warnings = list(st.warnings)
    if st.gear not in bed.ratios or st.gear not in bed.efficiency:
        warnings.append(
            f"gear {st.gear}: the bed file has no ratio/efficiency for it; not estimated"
        )
        return StartupEstimate(status=STATUS_UNKNOWN_GEAR, warnings=tuple(warnings), **base)
    if st.status != STATUS_OK:
        return StartupEstimate(status=st.status, warnings=tuple(warnings), **base)
    assert st.t_half_engagement_s is not None and st.t_lockup_s is not None
    ratio, eta = bed.ratios[st.gear], bed.efficiency[st.gear]
    paper = paper_estimate(rec, st, clutch, eta, ratio, detail=detail)
    x_half = float(
        np.interp(
            st.t_half_engagement_s,
            rec.streams[units.CLUTCH_POSITION].t,
            rec.streams[units.CLUTCH_POSITION].v,
        )
    )
    readings, bad_r = drop_glitch_readings(
        kernels.KERNEL.readings(rec, bed, ratio, st.t_start_s, st.t_end_s)
    )
    common: dict[str, Any] = {
        **base,
        "clutch_position_half_mm": x_half,
        "clutch_torque_half_nm": float(clutch.torque_nm(x_half)),
        "load_torque_half_engagement_nm": paper.load_torque_nm,
        "inertia_paper_rls_kgm2": paper.inertia_kgm2,
        "observations_paper": paper.observations,
        "start_time_s": st.t_lockup_s - st.t_start_s,
        "max_belt_accel_m_s2": max_belt_accel(readings, bed),
    }
    if paper.inertia_kgm2 is None:
        warnings.append(f"start-up {st.index}: fewer than {PAPER_N_INIT} output-speed updates")
    paper_hist = None if paper.history is None else _tagged(paper.history, "method", "paper")
    if method == "paper":
        status = STATUS_OK if paper.inertia_kgm2 is not None else STATUS_TOO_FEW
        if paper.inertia_kgm2 is not None:
            q = Quantities(paper.inertia_kgm2, paper.load_torque_nm)
            why = implausible_values(q, 0, rec, st, bed, ratio, eta)
            if why:
                warnings.append(f"start-up {st.index}: implausible estimate: {why}")
                status = STATUS_IMPLAUSIBLE
        return StartupEstimate(
            status=status,
            load_torque_nm=paper.load_torque_nm,
            inertia_kgm2=paper.inertia_kgm2,
            observations=paper.observations,
            warnings=tuple(warnings),
            history=paper_hist,
            **common,
        )
    joint = joint_fit(
        rec, st, readings, clutch, eta, ratio, detail, load_model=bed.load_model, bad_r=bad_r
    )
    if isinstance(joint, str):
        warnings.append(f"start-up {st.index}: joint estimate not possible ({joint})")
        return StartupEstimate(status=joint, warnings=tuple(warnings), history=paper_hist, **common)
    hist = paper_hist
    if joint.history is not None:
        hist = _tagged(joint.history, "method", "joint")
        if paper_hist is not None:
            hist = pl.concat([hist, paper_hist], how="diagonal_relaxed")
    # the start-up's own causes, which every alternative result shares
    shared = [
        f"model mismatch: start-up {st.index}: {why}"
        for why in (
            wheels_disagree(readings, st),
            smoothed_speeds(readings, st),
            stamped_alike(readings, st),
        )
        if why
    ]

    def result(j: JointResult) -> StartupEstimate:
        mine = uninformative(Quantities(j.inertia_kgm2, j.load_torque_nm, j.inertia_ci95_kgm2))
        flags = [*shared, *([f"model mismatch: start-up {st.index}: {mine}"] if mine else [])]
        out = [*warnings, *j.warnings, *flags]
        if flags:
            j = replace(j, model_mismatch=True)
        why = implausible(j, rec, st, bed, ratio, eta)
        if why:
            out.append(f"start-up {st.index}: implausible estimate: {why}")
        return StartupEstimate(
            status=STATUS_IMPLAUSIBLE if why else STATUS_OK,
            load_model=j.load_model,
            viscous_nms_rad=j.viscous_nms_rad,
            viscous_ci95_nms_rad=j.viscous_ci95_nms_rad,
            stribeck_excess_nm=j.stribeck_excess_nm,
            stribeck_excess_ci95_nm=j.stribeck_excess_ci95_nm,
            stribeck_speed_rad_s=j.stribeck_speed_rad_s,
            clutch_lag_s=j.clutch_lag_s,
            clutch_lag_ci95_s=j.clutch_lag_ci95_s,
            model_mismatch=j.model_mismatch,
            rejected_samples=j.rejected_samples,
            **_residual_fields(j.residuals),
            t_breakaway_s=j.t_breakaway_s,
            clutch_position_breakaway_mm=j.clutch_position_breakaway_mm,
            load_torque_nm=j.load_torque_nm,
            load_torque_ci95_nm=j.load_torque_ci95_nm,
            inertia_kgm2=j.inertia_kgm2,
            inertia_ci95_kgm2=j.inertia_ci95_kgm2,
            observations=j.observations,
            breakaway_constrained=j.constrained,
            warnings=tuple(out),
            **common,
        )

    alternatives = tuple(result(a) for a in joint.alternatives)
    return replace(result(joint), history=hist, alternatives=alternatives)


def _residual_fields(d: diagnostics.ResidualDiagnostics | None) -> dict[str, Any]:
    """The flat result fields of the residual diagnostics."""
    if d is None:
        return {}
    return {
        "observations_effective": d.effective_observations,
        "residual_chi2_per_dof": d.chi2_per_dof,
        "residual_lag1_autocorr": d.lag1_autocorr,
        "residual_ljung_box_p": d.ljung_box_p,
        "residual_input_xcorr": d.input_xcorr,
        "residual_input_xcorr_p": d.input_xcorr_p,
        "residual_oscillation_hz": d.oscillation_hz,
        "residual_oscillation_p": d.oscillation_p,
    }


TRACE_COLUMNS = {
    units.MOTOR_SPEED: "motor_speed_rpm",
    units.INPUT_SPEED: "input_speed_rpm",
    units.OUTPUT_SPEED: "output_speed_rpm",
    units.CLUTCH_POSITION: "clutch_position_mm",
    units.GEAR: "gear",
}


def startup_trace(rec: Recording, st: Startup) -> pl.DataFrame:
    """The aligned signals around a start-up (the data of the paper's Figs. 5 and 9): from
    0.5 s before gear-in to 2 s after lock-up (or to the end of the start-up), within the
    start-up's window (which begins 1 s before :attr:`Startup.t_from_s`)."""
    t = rec.frame[units.TIME].to_numpy()
    i0 = int(np.searchsorted(t, st.t_start_s - 0.5, side="left"))
    i1 = int(np.searchsorted(t, st.t_end_s, side="right"))
    f = rec.frame.slice(i0, max(i1 - i0, 0))
    # Series by Series: eager, no query per start-up
    cols = [f[units.TIME].alias("t_s")] + [
        f[k].alias(v) for k, v in TRACE_COLUMNS.items() if k in f.columns
    ]
    return pl.DataFrame(cols)


def _tagged(df: pl.DataFrame, name: str, value: str) -> pl.DataFrame:
    """``df`` with a constant string column (eager: ``with_columns`` runs a query)."""
    return df.hstack([pl.Series(name, [value] * df.height, dtype=pl.Utf8)])


def estimate_window(
    w: StartupWindow,
    bed: Bed,
    method: str = "joint",
    detail: bool = True,
) -> StartupEstimate:
    """One start-up from its own window of the recording (:mod:`amtlog.windows`)."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if bed.load_model not in LOAD_MODELS:
        raise ValueError(f"load_model must be one of {LOAD_MODELS}, got {bed.load_model!r}")
    est = estimate_startup(w.recording, w.startup, bed, method, detail)
    return replace(est, trace=startup_trace(w.recording, w.startup)) if detail else est


def recording_estimate(
    path: str,
    method: str,
    starts: list[Startup],
    ests: list[StartupEstimate],
    warnings: list[str],
) -> RecordingEstimate:
    """The recording's result, with a warning when it has no (complete) start-up; start-ups
    whose clutch lags the recording contradicts are flagged
    (:func:`amtlog.estimate.checks.lags_agree`), and so are those without the friction law most
    of its start-ups fit (:func:`amtlog.estimate.checks.friction_shared`)."""
    ests = friction_shared(lags_agree(with_recording_lag(ests)))
    out = list(warnings)
    if not starts:
        out.append(f"{path}: no start-up found (no gear was ever engaged)")
    elif all(s.status != STATUS_OK for s in starts):
        out.append(
            f"{path}: no complete start-up (statuses: {', '.join(s.status for s in starts)})"
        )
    return RecordingEstimate(path, method, tuple(ests), tuple(out))


def estimate_recording(
    rec: Recording,
    bed: Bed,
    method: str = "joint",
    detail: bool = True,
) -> RecordingEstimate:
    """Every start-up of ``rec`` (in memory): segmentation, then the chosen estimator (and the
    paper's), each start-up in its own window.

    ``detail`` adds what only the result files carry: each start-up's recursive history
    (observations.parquet) and its signal trace (traces.parquet).  The estimates themselves
    are the same without it.
    """
    starts = find_startups(rec, bed)
    ests = [
        estimate_window(StartupWindow(s, window_of(rec, s)), bed, method, detail) for s in starts
    ]
    return recording_estimate(rec.path, method, starts, ests, list(rec.warnings))
