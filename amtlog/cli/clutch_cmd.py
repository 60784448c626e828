"""`amtlog fit-clutch`: the clutch curve from calibration points, or the kiss point from a test."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from amtlog.cli._common import FiniteFloat, Option, echo_json, print_tables, warn
from amtlog.errors import BadInput, ConfigError, FitError

if TYPE_CHECKING:
    from amtlog.clutch.blocks import ClutchEvidence


@click.command(
    epilog="""\b
Examples:
  amtlog fit-clutch points.csv --kiss-point-mm 10 --friction 0.25
  amtlog fit-clutch points.csv --json --out clutch.toml
  amtlog fit-clutch --kiss-test kiss.mcap --bed bed.toml --out clutch.toml
  amtlog fit-clutch week1.mcap week2.mcap week3.mcap --bed bed.toml --out clutch.toml
  amtlog fit-clutch night.mcap --bed bed.toml --dataset fleet/   # wear, for `amtlog report fleet/`

POINTS.csv has columns clutch_position (mm) and clutch_torque (N*m), one row per
half-engagement point (and no time column). RECORDING... are taken in command-line
order: their kiss-point tests and clutch_torque channels give the kiss point, the curve
and a wear trend. --out writes a [clutch] table (and a PNG plot beside it) that
`amtlog estimate --clutch` reads. The method and the JSON fields are in docs/clutch.md."""
)
@click.argument(
    "inputs",
    nargs=-1,
    type=click.Path(dir_okay=False, path_type=Path),
    metavar="POINTS.csv | RECORDING...",
)
@click.option(
    "--kiss-point-mm",
    type=FiniteFloat(),
    help="Fix the kiss point (mm) instead of fitting it.",
)
@click.option(
    "--friction", type=FiniteFloat(), help="Friction coefficient mu'; also report K1..K3."
)
@click.option(
    "--kiss-test",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Kiss point from the neutral kiss-point test(s) in this recording only.",
)
@click.option(
    "--bed",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Bed file: the new clutch's curve and kiss point (wear offset = found - new).",
)
@click.option(
    "--input-inertia-kgm2",
    type=FiniteFloat(),
    cls=Option,
    show_default="the bed's [transmission] input_inertia_kgm2",
    help="Input-shaft inertia (kg·m²) for kiss-point tests.",
)
@click.option(
    "--torque-points",
    type=click.Choice(["slipping", "half-engagement"]),
    default="slipping",
    show_default=True,
    help="RECORDING...: fit the curve to every slipping clutch_torque sample, or to one point "
    "per start-up at half engagement.",
)
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
@click.option(
    "-o",
    "--out",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Write the [clutch] table (TOML) here, and a PNG plot beside it.",
)
@click.option(
    "--plot", type=click.Path(dir_okay=False, path_type=Path), help="Write the PNG plot here."
)
@click.option(
    "--dataset",
    "dataset_dir",
    type=click.Path(file_okay=False, path_type=Path),
    help="RECORDING...: add each kiss-point measurement to this fleet dataset (a new or empty "
    "folder starts one; a recording fitted again replaces its rows), whose `amtlog report "
    "DATASET` trends the wear offset per bed.  Example: --dataset fleet/",
)
def fit_clutch(
    inputs: tuple[Path, ...],
    kiss_point_mm: float | None,
    friction: float | None,
    kiss_test: Path | None,
    bed: Path | None,
    input_inertia_kgm2: float | None,
    torque_points: str,
    as_json: bool,
    out: Path | None,
    plot: Path | None,
    dataset_dir: Path | None,
) -> None:
    """Fit the clutch curve (eq. (1)), its kiss point and wear offset."""
    from amtlog import clutch, config
    from amtlog.io.fileio import atomic_write_text, refuse_overwrite_inputs
    from amtlog.results import clutch_points_document

    if not inputs and kiss_test is None:
        raise click.UsageError("give POINTS.csv, RECORDING... or --kiss-test RECORDING")
    if inputs and kiss_test is not None:
        raise click.UsageError("--kiss-test takes its recording; give no other inputs")
    names = [str(p) for p in (*inputs, kiss_test, bed) if p is not None]
    plot_path = plot if plot is not None else (out.with_suffix(".png") if out else None)
    clash = refuse_overwrite_inputs([p for p in (out, plot_path) if p is not None], names)
    if clash is not None:
        raise BadInput(f"{clash}: refusing to overwrite an input file")
    if input_inertia_kgm2 is not None and not input_inertia_kgm2 > 0:
        raise ConfigError(f"--input-inertia-kgm2 must be > 0, got {input_inertia_kgm2}")
    points = inputs[0] if len(inputs) == 1 and clutch.is_points_file(inputs[0]) else None
    bed_cfg = config.load_bed(bed) if bed is not None else None
    if points is None:
        recordings = [kiss_test] if kiss_test is not None else list(inputs)
        if bed_cfg is None:
            raise click.UsageError("recordings need --bed BED.toml (the new clutch and sensors)")
        if kiss_point_mm is not None or friction is not None:
            raise click.UsageError("--kiss-point-mm and --friction apply to POINTS.csv only")
        if dataset_dir is not None:
            from amtlog import dataset

            dataset.open_dataset(dataset_dir, create=True)
        _recordings(
            recordings,
            bed_cfg,
            input_inertia_kgm2,
            torque_points,
            kiss_test is None,
            as_json,
            out,
            plot_path,
            dataset_dir,
        )
        return
    if dataset_dir is not None:
        raise click.UsageError("--dataset takes RECORDING... (a points file has no date)")
    from amtlog.pywarnings import now_reading

    now_reading(str(points))  # polars' warnings on a ragged points file name it
    x, y = clutch.read_points(points)
    try:
        fit = clutch.fit_points(x, y, kiss_point_mm=kiss_point_mm, friction=friction)
    except FitError as exc:  # the fit knows points, not the file they came from
        raise FitError(f"{points}: {exc.message}") from None
    wear = 0.0 if bed_cfg is None else fit.kiss_point_mm - bed_cfg.clutch.kiss_point_mm
    for w in fit.warnings:
        warn(f"{points}: {w}")
    if out is not None:
        atomic_write_text(out, config.clutch_toml(fit.curve(wear_offset_mm=wear)))
    if plot_path is not None:
        clutch.plot_fit(fit, x, y, plot_path)
    doc = clutch_points_document(fit, wear)
    if as_json:
        echo_json(doc)
    else:
        _table(doc, f"clutch curve from {points}")


def _recordings(
    paths: list[Path],
    bed: Any,
    inertia_kgm2: float | None,
    torque_points: str,
    use_torque: bool,
    as_json: bool,
    out: Path | None,
    plot_path: Path | None,
    dataset_dir: Path | None = None,
) -> None:
    from amtlog import clutch, config
    from amtlog.clutch.blocks import read_evidence
    from amtlog.io.fileio import atomic_write_text
    from amtlog.results import clutch_recordings_document

    def evidence(p: Path) -> ClutchEvidence:
        from amtlog.pywarnings import now_reading

        now_reading(str(p))  # a library's warning names the file being read and fitted
        ev = read_evidence(p, bed, torque_points, use_torque)
        for w in ev.warnings:
            warn(w, str(p))
        return ev

    def recordings() -> Iterator[ClutchEvidence]:
        # each file read in blocks, keeping what the fit uses: memory bounded for any length.
        # Not held here while the fit runs (fit_recordings frees its samples before the fit).
        for p in paths:
            yield evidence(p)

    try:
        res = clutch.fit_recordings(
            recordings(),
            bed,
            inertia_kgm2=inertia_kgm2,
            torque_points=torque_points,
            use_torque=use_torque,
        )
    except FitError as exc:
        if any(exc.message.startswith(str(p)) for p in paths):
            raise
        files = str(paths[0]) + (f" and {len(paths) - 1} more" if len(paths) > 1 else "")
        raise FitError(f"{files}: {exc.message}") from None
    for w in res.warnings:
        warn(w)
    if out is not None:
        atomic_write_text(out, config.clutch_toml(res.curve))
    if plot_path is not None:
        clutch.plot_wear(res, plot_path)
    if dataset_dir is not None:
        from amtlog import dataset
        from amtlog.results import bed_summary

        names = list(dict.fromkeys(str(p) for p in paths))
        ids = dataset.identify_all(names, bed)
        frame = dataset.clutch_frame(res, bed, ids)
        hashes = [ids[p][0] for p in names]
        dataset.append_clutch(dataset_dir, frame, dataset.bed_name(bed), bed_summary(bed), hashes)
    doc = clutch_recordings_document(res)
    if as_json:
        echo_json(doc)
        return
    title = f"clutch from {paths[0]}" + (f" and {len(paths) - 1} more" if len(paths) > 1 else "")
    _table(doc, title)
    _wear_table(doc)


def _wear_table(doc: dict[str, Any]) -> None:
    from amtlog.tables import WEAR_COLUMNS

    print_tables([("wear offset", doc["wear"])], WEAR_COLUMNS, "--json")
    for line in trend_lines(doc):
        click.echo(line)
    warning = trend_span_warning(doc)
    if warning is not None:
        warn(warning)


TREND_MIN_SPAN_S = 86400.0  # a wear rate per day from less than a day of recording is a guess
TREND_MIN_SPAN_STARTUPS = 1000  # and one per 1,000 start-ups from fewer start-ups


def _span(doc: dict[str, Any]) -> tuple[float, int]:
    t = [w["t_s"] for w in doc["wear"]]
    n = [w["startups_before"] for w in doc["wear"]]
    return (max(t) - min(t) if t else 0.0), (max(n) - min(n) if n else 0)


def trend_lines(doc: dict[str, Any]) -> list[str]:
    """The wear trend as people count wear: mm per day, mm per 1,000 start-ups."""
    from amtlog.fmt import plural

    tr = doc["trend"]
    if tr is None:
        return []
    per_n = tr["offset_mm_per_startup"]
    out = [
        f"  trend: {tr['offset_mm_per_s'] * 86400:.3g} mm per day of recording"
        + ("" if per_n is None else f", {per_n * 1000:.3g} mm per 1,000 start-ups")
    ]
    if tr["limit_mm"] is not None:
        if tr["t_limit_s"] is None and tr["startups_limit"] is None:
            out.append(f"  wear limit {tr['limit_mm']} mm: not approached (offset not rising)")
        else:
            when = []
            if tr["t_limit_s"] is not None:
                when.append(f"after {tr['t_limit_s'] / 86400:.3g} days of recording")
            if tr["startups_limit"] is not None:
                when.append(f"after {plural(round(tr['startups_limit']), 'start-up')}")
            out.append(f"  wear limit {tr['limit_mm']} mm reached {' or '.join(when)}")
    return out


def trend_span_warning(doc: dict[str, Any]) -> str | None:
    """A warning when the wear points span too little to say a rate per day or per 1,000."""
    from amtlog.fmt import plural

    if doc["trend"] is None:
        return None
    span_s, span_n = _span(doc)
    if span_s >= TREND_MIN_SPAN_S or span_n >= TREND_MIN_SPAN_STARTUPS:
        return None
    return (
        f"the wear trend spans {span_s:.0f} s of recording and {plural(span_n, 'start-up')}: "
        f"too short to mean much (a day or {TREND_MIN_SPAN_STARTUPS:,} start-ups would); "
        "give recordings further apart"
    )


def _points_label(doc: dict[str, Any]) -> str:
    if "tests" not in doc:
        return "points"
    return "clutch_torque points" if doc["rmse_nm"] is not None else "kiss-point tests"


def _table(doc: dict[str, Any], title: str) -> None:
    from amtlog.tables import QUANTITY_COLUMNS, quantity_rows

    print_tables([(title, quantity_rows(doc, _points_label(doc)))], QUANTITY_COLUMNS, "--json")
    for t in doc.get("tests", []):
        click.echo(
            f"  test at {t['t_kiss_s']:.2f} s in {Path(t['path']).name}: "
            f"kiss {t['kiss_point_mm']:.3f} mm, shaft turns "
            f"{t['onset_mm']:.3f} mm, first reading {t['first_reading_mm']:.3f} mm"
        )
