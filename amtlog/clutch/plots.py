"""PNG figures of a clutch fit and of the wear over recordings (matplotlib, imported on use)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from amtlog.clutch.curve import ClutchFit, curve_band
from amtlog.clutch.recordings import RecordingsFit
from amtlog.io.fileio import atomic_write


def plot_fit(fit: ClutchFit, x_mm: ArrayLike, torque_nm: ArrayLike, path: str | Path) -> None:
    """PNG of the points, the fitted curve and its 95% band (written atomically)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = np.asarray(x_mm, dtype=np.float64)
    lo = min(fit.kiss_point_mm, float(x.min())) - 0.3
    grid = np.linspace(lo, float(x.max()) + 0.2, 300)
    t, b_lo, b_hi = curve_band(fit, grid)
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=110)
    ax.fill_between(grid, b_lo, b_hi, alpha=0.25, label="95% band")
    ax.plot(grid, t, label="fit, eq. (1)")
    ax.plot(x, np.asarray(torque_nm), "o", label=f"points ({fit.points})")
    ax.axvline(fit.kiss_point_mm, ls="--", lw=0.8, color="grey")
    ax.set_xlabel("clutch position x (mm)")
    ax.set_ylabel("clutch torque $T_c$ (N·m)")
    ax.set_title(f"clutch curve, kiss point {fit.kiss_point_mm:.3f} mm, RMSE {fit.rmse_nm:.2f} N·m")
    ax.legend()
    ax.grid(alpha=0.3)
    _save(fig, path)


def plot_wear(res: RecordingsFit, path: str | Path) -> None:
    """PNG of the wear offsets (95% intervals) and their trend against recorded time and
    start-up count, and the latest clutch_torque fit with its points when there is one."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    rc = next((r for r in reversed(res.recordings) if r.torque_fit is not None), None)
    panels = 3 if rc is not None else 2
    fig, axes = plt.subplots(1, panels, figsize=(5.0 * panels, 4.2), dpi=110)
    tr = res.trend
    # recorded time in the unit its span reads in: seconds, hours or days
    t_max = max([w.t_s for w in res.wear] + [0.0])
    t_unit, t_scale = (
        ("d", 86400.0) if t_max > 2 * 86400 else ("h", 3600.0) if t_max > 7200 else ("s", 1.0)
    )
    for ax, axis in zip(axes[:2], ("t", "n"), strict=True):
        for source, fmt in (("kiss-test", "o"), ("clutch-torque", "s")):
            pts = [w for w in res.wear if w.source == source]
            if not pts:
                continue
            u = np.array([w.t_s / t_scale if axis == "t" else w.startups for w in pts], dtype=float)
            v = np.array([w.wear_offset_mm for w in pts])
            err = np.array(
                [
                    0.0
                    if w.kiss_point_ci95_mm is None
                    else (w.kiss_point_ci95_mm[1] - w.kiss_point_ci95_mm[0]) / 2
                    for w in pts
                ]
            )
            ax.errorbar(u, v, yerr=err, fmt=fmt, capsize=3, label=f"{source} (95%)")
        if tr is not None:
            if axis == "t":
                u_end = tr.t_limit_s if tr.t_limit_s is not None else max(w.t_s for w in res.wear)
                uu = np.linspace(0.0, max(u_end, 1e-9), 50)
                ax.plot(uu / t_scale, tr.offset_at_t0_mm + tr.offset_mm_per_s * uu, label="trend")
            elif tr.offset_mm_per_startup is not None and tr.offset_at_start0_mm is not None:
                n_end = (
                    tr.startups_limit
                    if tr.startups_limit is not None
                    else max(w.startups for w in res.wear)
                )
                uu = np.linspace(0.0, max(n_end, 1.0), 50)
                ax.plot(uu, tr.offset_at_start0_mm + tr.offset_mm_per_startup * uu, label="trend")
            if tr.limit_mm is not None:
                ax.axhline(tr.limit_mm, ls="--", color="red", lw=0.8, label="limit")
        if axis == "t":
            ax.set_xlabel(f"recorded time t ({t_unit})")
        else:
            ax.set_xlabel("start-ups before N")
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # no half start-ups
        ax.set_ylabel("wear offset Δx (mm)")
        ax.legend(fontsize=9)
        ax.grid(alpha=0.3)
    if rc is not None:
        ax = axes[2]
        fit = rc.torque_fit
        assert fit is not None
        x = rc.torque_position_mm
        step = max(1, x.size // 2000)
        ax.plot(
            x[::step], rc.torque_nm[::step], ".", ms=2, alpha=0.5, label=f"points ({fit.points})"
        )
        grid = np.linspace(min(fit.kiss_point_mm, float(x.min())) - 0.3, float(x.max()) + 0.2, 300)
        t, b_lo, b_hi = curve_band(fit, grid)
        ax.fill_between(grid, b_lo, b_hi, alpha=0.25, label="95% band")
        ax.plot(grid, t, label="fit, eq. (1)")
        ax.axvline(fit.kiss_point_mm, ls="--", lw=0.8, color="grey")
        ax.set_xlabel("clutch position x (mm)")
        ax.set_ylabel("clutch torque $T_c$ (N·m)")
        ax.set_title(Path(rc.path).name, fontsize=10)
        ax.legend(fontsize=9)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    _save(fig, path)


def _save(fig: Any, path: str | Path) -> None:
    import matplotlib.pyplot as plt

    def write(tmp: Path) -> None:
        fig.savefig(tmp, format="png")

    try:
        atomic_write(path, write)
    finally:
        plt.close(fig)
