"""`amtlog simulate`: recordings of the seed paper's bed with known truth."""

from __future__ import annotations

from pathlib import Path

import click

from amtlog.errors import ConfigError


def _floats(text: str, what: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ConfigError(f"--{what}: expected comma-separated numbers, got {text!r}") from None


@click.command(
    epilog="""\b
Examples:
  amtlog simulate run.mcap --startups 4 --gears 1,3 --loads-nm 1285.2,900
  amtlog simulate worn.csv --wear-mm 0.3 --kiss-tests 1 --truth worn.truth.json
  amtlog simulate bed-run.mcap --clutch-torque --bed-out bed.toml --seed 7
  amtlog simulate long.mcap --startups 20 --gears 1,2,3,4 --tile 24   # 480 start-ups

The format follows the suffix (.mcap or .csv). The truth JSON (--truth, default
OUT.truth.json) holds per start-up: gear, load torque (N*m), inertia (kg*m^2),
breakaway time (s) and position (mm), lock-up time (s); and the clutch's wear and kiss point."""
)
@click.argument("out", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--startups", default=3, show_default=True, help="Number of start-ups.")
@click.option("--gears", default="1,3", show_default=True, help="Gears, cycled over start-ups.")
@click.option(
    "--loads-nm",
    default="1285.2,1000",
    show_default=True,
    help="Load torques at the output (N*m), cycled.",
)
@click.option(
    "--ramps-mm-s", default="1.0", show_default=True, help="Clutch ramp rates (mm/s), cycled."
)
@click.option(
    "--wear-mm", default=0.0, show_default=True, help="Wear offset of the true clutch (mm)."
)
@click.option(
    "--kiss-point-mm", default=10.0, show_default=True, help="Kiss point of the new clutch (mm)."
)
@click.option(
    "--kiss-tests",
    default=0,
    show_default=True,
    help="Neutral kiss-point tests before the start-ups.",
)
@click.option(
    "--output-teeth", default=60, show_default=True, help="Tone-wheel teeth on the output shaft."
)
@click.option(
    "--input-teeth", default=40, show_default=True, help="Tone-wheel teeth on the input shaft."
)
@click.option(
    "--position-noise-mm",
    default=0.005,
    show_default=True,
    help="Clutch position noise (mm, 1 sigma).",
)
@click.option(
    "--clutch-torque", is_flag=True, help="Add the efficiency instrument's torque channels."
)
@click.option(
    "--compression",
    type=click.Choice(["zstd", "lz4", "none"]),
    default="zstd",
    show_default=True,
    help="MCAP chunk compression.",
)
@click.option(
    "--tile",
    default=1,
    show_default=True,
    help="Repeat the simulated recording this many times back to back (long files, fast).",
)
@click.option(
    "--seed",
    default=0,
    show_default=True,
    help="Random seed (the output is deterministic per seed).",
)
@click.option(
    "--truth",
    "truth_path",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Truth JSON path.",
)
@click.option(
    "--bed-out",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Also write a bed file (new clutch).",
)
def simulate(
    out: Path,
    startups: int,
    gears: str,
    loads_nm: str,
    ramps_mm_s: str,
    wear_mm: float,
    kiss_point_mm: float,
    kiss_tests: int,
    output_teeth: int,
    input_teeth: int,
    position_noise_mm: float,
    clutch_torque: bool,
    compression: str,
    tile: int,
    seed: int,
    truth_path: Path | None,
    bed_out: Path | None,
) -> None:
    """Simulate start-ups of the seed paper's bed and write OUT (MCAP or CSV) with its truth."""
    from amtlog import simulate as sim_mod
    from amtlog.config import ClutchCurve
    from amtlog.io.fileio import atomic_write_text

    suffix = out.suffix.lower()
    if suffix not in (".mcap", ".csv"):
        raise ConfigError(f"{out}: output must end in .mcap or .csv")
    plan = sim_mod.startup_plan(
        startups,
        [int(g) for g in _floats(gears, "gears")],
        _floats(loads_nm, "loads-nm"),
        _floats(ramps_mm_s, "ramps-mm-s"),
    )
    cfg = sim_mod.SimConfig(
        startups=plan,
        clutch=ClutchCurve(kiss_point_mm=kiss_point_mm, wear_offset_mm=wear_mm),
        output_teeth=output_teeth,
        input_teeth=input_teeth,
        position_noise_mm=position_noise_mm,
        kiss_tests=kiss_tests,
        clutch_torque=clutch_torque,
        seed=seed,
    )
    try:
        result = sim_mod.simulate(cfg)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    if tile > 1:
        result = sim_mod.tile(result, tile)
    if suffix == ".mcap":
        sim_mod.write_mcap(result, out, compression=compression)
    else:
        sim_mod.write_csv(result, out)
    sim_mod.write_truth(result, truth_path or out.with_suffix(".truth.json"))
    if bed_out is not None:
        atomic_write_text(bed_out, sim_mod.bed_toml(cfg))
    click.echo(
        f"wrote {out} ({result.truth['duration_s']:.1f} s, "
        f"{len(result.truth['startups'])} start-ups, {len(result.truth['kiss_tests'])} kiss tests)",
        err=True,
    )
