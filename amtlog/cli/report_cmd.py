"""`amtlog report`: tables, plots and soft-start checks over `amtlog estimate` results."""

from __future__ import annotations

import os
from pathlib import Path

import click

from amtlog import report as rpt
from amtlog.cli._common import FiniteFloatRange, Option, progress_bar, warn
from amtlog.report.plots import FIGURE_CHOICES, FIGURES_FLAGGED
from amtlog.results import DEFAULT_MAX_CI_WIDTH_PCT, DEFAULT_MIN_OBSERVATIONS, Limits

_POSITIVE = FiniteFloatRange(min=0.0, min_open=True)


@click.command(
    epilog="""\b
Examples:
  amtlog report results/                              # markdown on stdout
  amtlog report results/ --format markdown >> "$GITHUB_STEP_SUMMARY"
  amtlog report nightly/*/ --format junit --out report.xml
  amtlog report results/ --format html --out report.html --plots figs/
  amtlog report results/ --format html --out all.html --figures all   # every start-up
  amtlog report nightly/*/ --format html --out r.html --figures none  # summary only
  amtlog report nightly/*/ --plots figs/ -j 2         # figures on two cores
  amtlog report run.json --max-belt-accel 0.25 --max-start-time 8
  amtlog report results/ --inertia-nominal 167.5 --tolerance 2 --format json
  amtlog report fleet/ --horizon-days 14            # a dataset: trends across nights

\b
RESULTS are `amtlog estimate --json` files or `amtlog estimate --out` folders
(estimate.json + observations.parquet; the HTML figures need the latter), or one
fleet dataset (`amtlog estimate --out DIR --dataset`): its trends per bed and gear,
and per bed the wear offset that `amtlog fit-clutch ... --dataset DIR` added.
Limits default to the bed's [limits] the estimate ran with; flags override them.
A check without a limit is "not checked".  Checks and formats: docs/report.md.

\b
Exit status: 0 every check holds; 1 a check failed; 3 a result does not exist;
4 no result is readable; 8 some results were unreadable (the rest is reported).""",
)
@click.argument("results", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option(
    "--format",
    "fmt",
    type=click.Choice(rpt.FORMATS),
    default="markdown",
    show_default=True,
    help="Output format.",
)
@click.option(
    "-o",
    "--out",
    "out_file",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Write the report here (atomically) instead of stdout.",
)
@click.option("--max-belt-accel", type=_POSITIVE, help="Limit on peak belt acceleration (m/s²).")
@click.option("--max-start-time", type=_POSITIVE, help="Limit on start time, start to lock-up (s).")
@click.option("--inertia-nominal", type=_POSITIVE, help="Nominal inertia (kg·m²).")
@click.option("--load-nominal", type=_POSITIVE, help="Nominal load torque (N·m).")
@click.option("--tolerance", type=_POSITIVE, help="Tolerance around the nominals (%).")
@click.option(
    "--max-ci-width-pct",
    type=_POSITIVE,
    cls=Option,
    show_default=f"{DEFAULT_MAX_CI_WIDTH_PCT:g}",
    help="Largest 95%-interval width, % of the value.",
)
@click.option(
    "--min-observations",
    type=click.IntRange(min=0),
    cls=Option,
    show_default=str(DEFAULT_MIN_OBSERVATIONS),
    help="Fewest observations per estimate.",
)
@click.option(
    "--plots",
    "plots_dir",
    type=click.Path(file_okay=False, path_type=Path),
    help="Also write the figures into this folder: the summary ones and one per start-up "
    "that --figures selects.",
)
@click.option(
    "--figures",
    type=click.Choice(FIGURE_CHOICES),
    default=FIGURES_FLAGGED,
    show_default=True,
    help="Which start-ups get a figure of their own (HTML and --plots): those that failed a "
    "check or carry a warning, every one, or none.  The summary figures over all start-ups "
    "are always drawn.  With 'all' the HTML page draws each start-up as light SVG panels "
    "(docs/report.md).",
)
@click.option(
    "--plot-format",
    type=click.Choice(["png", "svg"]),
    default="png",
    show_default=True,
    help="Image format of the figures (files and HTML).",
)
@click.option(
    "-j",
    "--jobs",
    type=click.IntRange(min=1),
    default=None,
    cls=Option,
    show_default="the number of cores",
    help="Figures drawn in parallel.",
)
@click.option(
    "--horizon-days",
    type=_POSITIVE,
    cls=Option,
    default=None,
    show_default="30",
    help="Dataset trends: fail a trend that will cross a bed limit (load, inertia, "
    "max_wear_offset_mm) within this many days.",
)
@click.pass_context
def report(
    ctx: click.Context,
    results: tuple[Path, ...],
    fmt: str,
    out_file: Path | None,
    max_belt_accel: float | None,
    max_start_time: float | None,
    inertia_nominal: float | None,
    load_nominal: float | None,
    tolerance: float | None,
    max_ci_width_pct: float | None,
    min_observations: int | None,
    plots_dir: Path | None,
    figures: str,
    plot_format: str,
    jobs: int | None,
    horizon_days: float | None,
) -> None:
    """Report start-ups, check them against soft-start limits, set the exit status."""
    from amtlog.dataset import is_dataset
    from amtlog.io.fileio import atomic_write_text

    flags = Limits(
        max_belt_accel_m_s2=max_belt_accel,
        max_start_time_s=max_start_time,
        inertia_nominal_kgm2=inertia_nominal,
        load_nominal_nm=load_nominal,
        tolerance_pct=tolerance,
        max_ci_width_pct=max_ci_width_pct,
        min_observations=min_observations,
    )
    if any(is_dataset(p) for p in results):
        from amtlog.report.trends import DEFAULT_HORIZON_DAYS, fleet_report

        if len(results) > 1:
            raise click.UsageError("a fleet dataset is reported alone: give one DATASET")
        if fmt not in ("markdown", "json"):
            raise click.UsageError("a fleet dataset's report is --format markdown or json")
        horizon = DEFAULT_HORIZON_DAYS if horizon_days is None else horizon_days
        text, code = fleet_report(results[0], fmt, flags, horizon)
        if out_file is None:
            click.echo(text, nl=False)
        else:
            atomic_write_text(out_file, text)
        ctx.exit(code)
    with progress_bar("drawing figures", 0) as progress:
        rep, text = rpt.run(
            [str(p) for p in results], fmt, flags, plot_format, plots_dir,
            jobs or os.cpu_count() or 1, progress, figures,
        )  # fmt: skip
    for _, message in rep.unreadable + rep.estimate_failures:
        warn(message)
    if out_file is None:
        click.echo(text, nl=False)
    else:
        atomic_write_text(out_file, text)
    ctx.exit(int(rep.exit_code))
