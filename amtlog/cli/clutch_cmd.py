"""`amtlog fit-clutch`: the clutch curve from calibration points, or the kiss point from a test."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from amtlog.cli._common import echo_json, warn
from amtlog.errors import BadInput, ConfigError


@click.command(
    epilog="""\b
Examples:
  amtlog fit-clutch points.csv --kiss-point-mm 10 --friction 0.25
  amtlog fit-clutch points.csv --json --out clutch.toml
  amtlog fit-clutch --kiss-test kiss.mcap --bed bed.toml --input-inertia-kgm2 0.135

POINTS.csv has columns clutch_position (mm) and clutch_torque (N*m), one row per
half-engagement point. --out writes a [clutch] table (and a PNG plot beside it) that
`amtlog estimate --clutch` reads. The method and the JSON fields are in docs/clutch.md."""
)
@click.argument(
    "points", required=False, type=click.Path(dir_okay=False, path_type=Path), metavar="POINTS.csv"
)
@click.option("--kiss-point-mm", type=float, help="Fix the kiss point (mm) instead of fitting it.")
@click.option("--friction", type=float, help="Friction coefficient mu'; also report K1..K3.")
@click.option(
    "--kiss-test",
    type=click.Path(dir_okay=False, path_type=Path),
    metavar="RECORDING",
    help="Find the kiss point from the neutral kiss-point test(s) in this recording.",
)
@click.option(
    "--bed",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Bed file: the new clutch's curve and kiss point (wear offset = found - new).",
)
@click.option(
    "--input-inertia-kgm2",
    type=float,
    help="Input-shaft inertia (kg*m^2): lets --kiss-test separate the shaft's drag.",
)
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
@click.option(
    "--out",
    type=click.Path(dir_okay=False, path_type=Path),
    metavar="CLUTCH.toml",
    help="Write the [clutch] table, and a PNG plot beside it.",
)
@click.option(
    "--plot", type=click.Path(dir_okay=False, path_type=Path), help="Write the PNG plot here."
)
def fit_clutch(
    points: Path | None,
    kiss_point_mm: float | None,
    friction: float | None,
    kiss_test: Path | None,
    bed: Path | None,
    input_inertia_kgm2: float | None,
    as_json: bool,
    out: Path | None,
    plot: Path | None,
) -> None:
    """Fit the clutch curve (eq. (1)), its kiss point and wear offset."""
    from amtlog import clutch, config
    from amtlog.fileio import atomic_write_text, refuse_overwrite_inputs

    if (points is None) == (kiss_test is None):
        raise click.UsageError("give either POINTS.csv or --kiss-test RECORDING")
    inputs = [str(p) for p in (points, kiss_test, bed) if p is not None]
    plot_path = plot if plot is not None else (out.with_suffix(".png") if out else None)
    clash = refuse_overwrite_inputs([p for p in (out, plot_path) if p is not None], inputs)
    if clash is not None:
        raise BadInput(f"{clash}: refusing to overwrite an input file")
    bed_cfg = config.load_bed(bed) if bed is not None else None
    if kiss_test is not None:
        if bed_cfg is None:
            raise click.UsageError("--kiss-test needs --bed BED.toml (the new clutch and sensors)")
        if kiss_point_mm is not None or friction is not None:
            raise click.UsageError("--kiss-point-mm and --friction apply to POINTS.csv only")
        _kiss_test(kiss_test, bed_cfg, input_inertia_kgm2, as_json, out, plot_path)
        return
    assert points is not None
    x, y = clutch.read_points(points)
    fit = clutch.fit_points(x, y, kiss_point_mm=kiss_point_mm, friction=friction)
    wear = 0.0 if bed_cfg is None else fit.kiss_point_mm - bed_cfg.clutch.kiss_point_mm
    for w in fit.warnings:
        warn(f"{points}: {w}")
    if out is not None:
        atomic_write_text(out, config.clutch_toml(fit.curve(wear_offset_mm=wear)))
    if plot_path is not None:
        clutch.plot_fit(fit, x, y, plot_path)
    doc: dict[str, Any] = {
        "coefficients": list(fit.coefficients),
        "kiss_point_mm": fit.kiss_point_mm,
        "kiss_point_ci95_mm": None
        if fit.kiss_point_ci95_mm is None
        else list(fit.kiss_point_ci95_mm),
        "wear_offset_mm": wear,
        "rmse_nm": fit.rmse_nm,
        "points": fit.points,
        "warnings": list(fit.warnings),
    }
    if fit.k_coefficients is not None:
        doc["friction"] = fit.friction
        doc["k_coefficients"] = list(fit.k_coefficients)
    if as_json:
        echo_json(doc)
    else:
        _table(doc, f"clutch curve from {points}")


def _kiss_test(
    path: Path,
    bed: Any,
    inertia_kgm2: float | None,
    as_json: bool,
    out: Path | None,
    plot_path: Path | None,
) -> None:
    from amtlog import clutch, config
    from amtlog.fileio import atomic_write_text
    from amtlog.ingest import load_recording

    if inertia_kgm2 is not None and not inertia_kgm2 > 0:
        raise ConfigError(f"--input-inertia-kgm2 must be > 0, got {inertia_kgm2}")
    rec = load_recording(path, bed)
    for w in rec.warnings:
        warn(w)
    res = clutch.find_kiss_tests(
        rec,
        bed.clutch,
        bed.input_teeth,
        inertia_kgm2=inertia_kgm2,
        max_wear_offset_mm=bed.limits.max_wear_offset_mm,
    )
    for w in res.warnings:
        warn(w)
    last = res.tests[-1]
    curve = config.ClutchCurve(
        coefficients=bed.clutch.coefficients,
        kiss_point_mm=bed.clutch.kiss_point_mm,
        wear_offset_mm=res.wear_offset_mm,
    )
    if out is not None:
        atomic_write_text(out, config.clutch_toml(curve))
    if plot_path is not None:
        clutch.plot_wear(res, plot_path)
    tr = res.trend
    doc: dict[str, Any] = {
        "coefficients": list(curve.coefficients),
        "kiss_point_mm": last.kiss_point_mm,
        "kiss_point_ci95_mm": list(last.kiss_point_ci95_mm),
        "wear_offset_mm": res.wear_offset_mm,
        "rmse_nm": None,
        "points": len(res.tests),
        "warnings": list(res.warnings),
        "tests": [
            {
                "t_kiss_s": k.t_kiss_s,
                "kiss_point_mm": k.kiss_point_mm,
                "kiss_point_ci95_mm": list(k.kiss_point_ci95_mm),
                "wear_offset_mm": k.wear_offset_mm,
                "onset_mm": k.onset_mm,
                "first_reading_mm": k.first_reading_mm,
                "ramp_mm_s": k.ramp_mm_s,
                "drag_nm": k.drag_nm,
                "inertia_kgm2": k.inertia_kgm2,
                "rmse_rpm": k.rmse_rpm,
            }
            for k in res.tests
        ],
        "trend": None
        if tr is None
        else {
            "offset_mm_per_s": tr.offset_mm_per_s,
            "limit_mm": tr.limit_mm,
            "t_limit_s": tr.t_limit_s,
        },
    }
    if as_json:
        echo_json(doc)
    else:
        _table(doc, f"kiss-point tests in {path}")


def _table(doc: dict[str, Any], title: str) -> None:
    from rich.console import Console
    from rich.table import Table

    def fmt(v: Any) -> str:
        if v is None:
            return "-"
        if isinstance(v, float):
            return f"{v:.4g}"
        if isinstance(v, list):
            return ", ".join(fmt(x) for x in v)
        return str(v)

    table = Table(title=title)
    table.add_column("quantity")
    table.add_column("value", justify="right")
    rows = [
        ("mu'*K1, mu'*K2, mu'*K3 (N*m/mm^k)", doc["coefficients"]),
        ("kiss point (mm)", doc["kiss_point_mm"]),
        ("kiss point 95% (mm)", doc["kiss_point_ci95_mm"]),
        ("wear offset (mm)", doc["wear_offset_mm"]),
        ("RMS residual (N*m)", doc["rmse_nm"]),
        ("points" if "tests" not in doc else "kiss-point tests", doc["points"]),
    ]
    if "k_coefficients" in doc:
        rows.append(("K1, K2, K3 (coefficients / mu')", doc["k_coefficients"]))
    for name, v in rows:
        table.add_row(name, fmt(v))
    Console().print(table)
    for t in doc.get("tests", []):
        click.echo(
            f"  test at {t['t_kiss_s']:.2f} s: kiss {t['kiss_point_mm']:.3f} mm, shaft turns "
            f"{t['onset_mm']:.3f} mm, first reading {t['first_reading_mm']:.3f} mm"
        )
    tr = doc.get("trend")
    if tr and tr["t_limit_s"] is not None:
        click.echo(f"  wear limit {tr['limit_mm']} mm reached at t = {tr['t_limit_s']:.4g} s")
