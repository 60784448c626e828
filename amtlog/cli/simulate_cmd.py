"""`amtlog simulate`: recordings of the seed paper's bed with known truth."""

from __future__ import annotations

from pathlib import Path

import click

from amtlog.cli._common import FiniteFloat, FiniteFloatRange, Option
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

Departures from the estimator's model (none by default; docs/simulate.md):
  amtlog simulate belt.mcap --compliance-hz 4          # two-mass drive line, 4 Hz mode
  amtlog simulate visc.mcap --viscous-frac 0.15        # T_L = T0 + c*w, 15 % at lock-up
  amtlog simulate strib.mcap --stribeck-frac 0.2       # static friction 20 % above running
  amtlog simulate late.mcap --clock-offset-ms 30       # clutch topic stamped 30 ms late
  amtlog simulate off.mcap --clutch-scale 1.05 --kiss-offset-mm 0.15 --bed-out bed.toml
  amtlog simulate eta.mcap --efficiency-slope 0.05 --bed-out bed.toml
  amtlog simulate bad.mcap --glitches 1 --glitch-kind 65535 --glitch-channel input_speed

The format follows the suffix (.mcap or .csv). The truth JSON (--truth, default
OUT.truth.json) holds per start-up: gear, load torque (N*m), inertia (kg*m^2),
breakaway time (s) and position (mm), lock-up time (s); the clutch's wear and kiss point;
and, with a departure, its settings under "departures" (fields in docs/simulate.md)."""
)
@click.argument("out", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--startups", default=3, show_default=True, help="Number of start-ups.")
@click.option(
    "--gears",
    default="1,3",
    metavar="LIST",
    show_default=True,
    help="Gears, cycled over start-ups.",
)
@click.option(
    "--loads-nm",
    default="1285.2,1000",
    metavar="LIST",
    show_default=True,
    help="Load torques at the output (N·m), cycled.",
)
@click.option(
    "--ramps-mm-s",
    default="1.0",
    metavar="LIST",
    show_default=True,
    help="Clutch ramp rates (mm/s), cycled.",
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
    "--compliance-hz",
    type=FiniteFloatRange(min=0, min_open=True),
    default=None,
    help="Two-mass output side: first (free-free) mode of the shaft/belt spring (Hz, e.g. 2-8).",
)
@click.option(
    "--compliance-output-share",
    type=FiniteFloatRange(0, 1, min_open=True, max_open=True),
    default=0.2,
    show_default=True,
    help="With --compliance-hz: share of the output inertia on the transmission side (1).",
)
@click.option(
    "--compliance-damping-ratio",
    type=FiniteFloatRange(min=0),
    default=0.05,
    show_default=True,
    help="With --compliance-hz: damping ratio of the mode (1).",
)
@click.option(
    "--viscous-frac",
    type=FiniteFloatRange(min=0),
    default=0.0,
    show_default=True,
    help="Load T0 + c*w: c*w at the nominal lock-up speed as a share of T0 (1, e.g. 0.05-0.3).",
)
@click.option(
    "--stribeck-frac",
    type=FiniteFloatRange(min=0),
    default=0.0,
    show_default=True,
    help="Stribeck friction: static load this share above the running T0 (1, e.g. 0.15-0.3).",
)
@click.option(
    "--stribeck-speed-rad-s",
    type=FiniteFloatRange(min=0, min_open=True),
    default=2.0,
    show_default=True,
    help="With --stribeck-frac: output speed w_s of the decay exp(-(w/w_s)^2) (rad/s).",
)
@click.option(
    "--clock-offset-ms",
    type=FiniteFloat(),
    default=0.0,
    show_default=True,
    help="Clutch-position topic stamped this late (>0) or early (<0) against the speeds (ms).",
)
@click.option(
    "--speed-quantum-rpm",
    type=FiniteFloat(),
    default=0.0,
    show_default=True,
    help="Log the speed channels rounded to this resolution (rpm; 0: not rounded).",
)
@click.option(
    "--speed-filter-ms",
    type=FiniteFloatRange(min=0),
    default=0.0,
    show_default=True,
    help="Log the speed channels through a first-order low-pass of this time constant "
    "(ms; 0: unfiltered), as a TCU that smooths them.",
)
@click.option(
    "--clutch-scale",
    type=FiniteFloatRange(min=0, min_open=True),
    default=1.0,
    show_default=True,
    help="True clutch coefficients = nominal x this (1); --bed-out keeps the nominal curve.",
)
@click.option(
    "--kiss-offset-mm",
    type=FiniteFloat(),
    default=0.0,
    show_default=True,
    help="True kiss point = nominal + this (mm); --bed-out keeps the nominal kiss point.",
)
@click.option(
    "--efficiency-slope",
    type=FiniteFloatRange(0, 1, max_open=True),
    default=0.0,
    show_default=True,
    help="eta = eta0 - k*T_c/600 N*m with k this (1); --bed-out keeps eta0.",
)
@click.option(
    "--glitches",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="Bad samples per start-up, placed in the slip (breakaway to lock-up).",
)
@click.option(
    "--glitch-kind",
    type=click.Choice(["65535", "zero", "spike"]),
    default="65535",
    show_default=True,
    help="65535 rpm (a bus error value), zero (a dropout) or spike (+ --glitch-spike-rpm).",
)
@click.option(
    "--glitch-channel",
    type=click.Choice(["output_speed", "input_speed", "motor_speed"]),
    default="output_speed",
    show_default=True,
    help="Speed channel the glitches go to.",
)
@click.option(
    "--glitch-spike-rpm",
    type=FiniteFloat(),
    default=200.0,
    show_default=True,
    help="With --glitch-kind spike: added to the reading (rpm).",
)
@click.option(
    "--truth",
    "truth_path",
    type=click.Path(dir_okay=False, path_type=Path),
    cls=Option,
    show_default="OUT with .truth.json",
    help="Truth JSON path.",
)
@click.option(
    "--bed-out",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Also write a bed file (new clutch, nominal curve and efficiency).",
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
    compliance_hz: float | None,
    compliance_output_share: float,
    compliance_damping_ratio: float,
    viscous_frac: float,
    stribeck_frac: float,
    stribeck_speed_rad_s: float,
    clock_offset_ms: float,
    speed_quantum_rpm: float,
    speed_filter_ms: float,
    clutch_scale: float,
    kiss_offset_mm: float,
    efficiency_slope: float,
    glitches: int,
    glitch_kind: str,
    glitch_channel: str,
    glitch_spike_rpm: float,
    truth_path: Path | None,
    bed_out: Path | None,
) -> None:
    """Simulate start-ups of the seed paper's bed and write OUT (MCAP or CSV) with its truth."""
    from amtlog import simulate as sim_mod
    from amtlog.config import ClutchCurve
    from amtlog.fmt import plural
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
    try:
        departures = sim_mod.Departures(
            compliance_hz=compliance_hz,
            compliance_output_share=compliance_output_share,
            compliance_damping_ratio=compliance_damping_ratio,
            viscous_frac=viscous_frac,
            stribeck_frac=stribeck_frac,
            stribeck_speed_rad_s=stribeck_speed_rad_s,
            clock_offset_s=clock_offset_ms * 1e-3,
            speed_quantum_rpm=speed_quantum_rpm,
            speed_filter_s=speed_filter_ms * 1e-3,
            clutch_scale=clutch_scale,
            kiss_offset_mm=kiss_offset_mm,
            efficiency_slope=efficiency_slope,
            glitches=glitches,
            glitch_kind=glitch_kind,
            glitch_channel=glitch_channel,
            glitch_spike_rpm=glitch_spike_rpm,
        )
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    cfg = sim_mod.SimConfig(
        startups=plan,
        clutch=ClutchCurve(kiss_point_mm=kiss_point_mm, wear_offset_mm=wear_mm),
        output_teeth=output_teeth,
        input_teeth=input_teeth,
        position_noise_mm=position_noise_mm,
        kiss_tests=kiss_tests,
        clutch_torque=clutch_torque,
        seed=seed,
        departures=departures,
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
        f"{plural(len(result.truth['startups']), 'start-up')}, "
        f"{plural(len(result.truth['kiss_tests']), 'kiss test')})",
        err=True,
    )
