"""`amtlog estimate`: every start-up's load torque and inertia, with intervals."""

from __future__ import annotations

import os
from contextlib import ExitStack
from dataclasses import replace
from pathlib import Path

import click

from amtlog.cli._common import (
    Option,
    echo_json,
    error_lines,
    progress_bar,
    stdout_is_terminal,
    warn,
)


@click.command(
    epilog="""\b
Examples:
  amtlog estimate run.mcap --bed bed.toml
  amtlog estimate run.mcap --bed bed.toml --json > run.json
  amtlog estimate nightly/*.mcap --bed bed.toml -o results/ -j 2
  amtlog estimate 'nightly/**/*.mcap' nightly-csv/ --bed bed.toml --json > night.json
  amtlog estimate worn.mcap --bed bed.toml --clutch clutch.toml --method paper
  amtlog estimate belt.mcap --bed bed.toml --load-model viscous
  amtlog estimate nightly/ --bed bed.toml --dask local:2 -o results/
  amtlog estimate /shared/nightly/ --bed bed.toml --dask tcp://scheduler:8786 -o /shared/out/

--out DIR writes startups.csv, startups.parquet, observations.parquet (every observation
with its RLS history), traces.parquet, estimates.mcap (the start-ups, their events and the
estimate histories on the recording's own time base, to open beside it in Foxglove) and
estimate.json, each atomically. The JSON format is in
docs/json.md; exit codes in docs/exit-codes.md."""
)
@click.argument("recordings", nargs=-1, required=True, type=click.Path())  # str: URLs keep //
@click.option(
    "--bed", "bed_path", required=True, type=click.Path(path_type=Path), help="Test-bed TOML file."
)
@click.option(
    "--clutch",
    "clutch_path",
    type=click.Path(path_type=Path),
    help="Clutch TOML from `amtlog fit-clutch --out`; overrides the bed's [clutch].",
)
@click.option(
    "--method",
    type=click.Choice(["joint", "paper"]),
    default="joint",
    show_default=True,
    help="joint: amtlog's estimator; paper: the seed paper's eqs. (2)-(9).",
)
@click.option(
    "--load-model",
    type=click.Choice(["auto", "constant", "viscous"]),
    default=None,
    cls=Option,
    show_default="the bed's [estimate] load_model, else auto",
    help="joint: the load model; auto tries a viscous load, a clutch clock lag, static and "
    "Stribeck friction when the constant model's residuals depart, and keeps the best by "
    "BIC; where they pass, a score test looks for a Stribeck excess (docs/method.md).",
)
@click.option(
    "-j",
    "--jobs",
    type=click.IntRange(min=1),
    default=None,
    cls=Option,
    show_default="the number of cores",
    help="Files estimated in parallel; with one file, its start-ups on this many threads "
    "(at most the cores; with the C kernel).",
)
@click.option(
    "--dask",
    "dask_spec",
    metavar="ADDRESS",
    help="Run one task per recording on Dask: local (a LocalCluster, one worker process per "
    "core), local:N (N worker processes) or a scheduler address such as tcp://scheduler:8786, "
    "whose workers read the inputs themselves (shared storage).  Needs the extra: "
    "pip install 'amtlog[dask]'.  Same results as --jobs (docs/scale.md).",
)
@click.option("--json", "as_json", is_flag=True, help="Print one JSON document on stdout.")
@click.option(
    "--wide",
    is_flag=True,
    help="Every table column even where the terminal is narrower (piped output has them all).",
)
@click.option(
    "-o",
    "--out",
    "out_dir",
    type=click.Path(file_okay=False, path_type=Path),
    help="Write result files here.",
)
@click.option(
    "--dataset",
    "as_dataset",
    is_flag=True,
    help="--out is a fleet dataset: start it in a new or empty folder, or add this run's "
    "start-ups to it (hive-partitioned Parquet, bed=<bed>/date=<day>/startups.parquet; a "
    "recording estimated again replaces its rows).  An --out that is a dataset is always "
    "added to.  `amtlog report DATASET` shows the trends (docs/scale.md).",
)
def estimate(  # noqa: C901 (one command: options, outputs and exit codes in order)
    recordings: tuple[str, ...],
    bed_path: Path,
    clutch_path: Path | None,
    method: str,
    load_model: str | None,
    jobs: int | None,
    dask_spec: str | None,
    as_json: bool,
    wide: bool,
    out_dir: Path | None,
    as_dataset: bool,
) -> int:
    """Estimate load torque and equivalent inertia for every start-up in RECORDINGS."""
    dask_spec_ = None
    if dask_spec is not None:
        from amtlog.engines import dask as dask_engine

        if jobs is not None:
            raise click.UsageError("--dask and --jobs cannot be used together")
        dask_spec_ = dask_engine.parse_spec(dask_spec, os.cpu_count() or 1)
        if dask_spec_.workers is not None:
            # first: the workers' imports, in the fork server, overlap the ones below
            dask_engine.start_fork_server()
        dask_engine.require()
    from amtlog import config
    from amtlog.errors import AmtlogError, ExitCode
    from amtlog.pipeline import estimate_files, write_outputs
    from amtlog.results import estimate_document

    bed = config.load_bed(bed_path)
    if clutch_path is not None:
        bed = bed.with_clutch(config.load_clutch(clutch_path))
    if load_model is not None:
        bed = replace(bed, load_model=load_model)
    inputs = list(recordings)
    dataset_dir = None
    if out_dir is not None:
        from amtlog import dataset

        if as_dataset or dataset.is_dataset(out_dir):
            dataset.open_dataset(out_dir, create=as_dataset)
            dataset_dir, out_dir = out_dir, None
    elif as_dataset:
        raise click.UsageError("--dataset needs --out DIR (the dataset's folder)")
    with ExitStack() as outer, ExitStack() as stack:
        # the recursive histories and traces only go to the --out files, as they come; the
        # folder is built beside --out and replaces it whole (amtlog/io/outdir.py)
        spill = folder = None
        if out_dir is not None:
            from amtlog.details import DetailSpill
            from amtlog.io.outdir import ResultsFolder
            from amtlog.pipeline import OUT_FILES, refuse_inputs_in

            refuse_inputs_in(out_dir, inputs)
            folder = outer.enter_context(ResultsFolder(out_dir, OUT_FILES))
            spill = stack.enter_context(DetailSpill(folder.path))
        from amtlog.pipeline import expand_inputs

        client = None
        if dask_spec_ is not None:
            client = outer.enter_context(dask_engine.client_for(dask_spec_))
        with progress_bar("estimating", len(inputs), expand_inputs(inputs)) as progress:
            results, failures = estimate_files(
                inputs,
                bed,
                method,
                jobs or os.cpu_count() or 1,
                progress,
                detail=False,  # only the --out files carry the details: spill implies them
                spill=spill,
                dask_client=client,
            )
        for path, err in failures:
            for line in error_lines(path, err):
                click.echo(line, err=True)
        for r in results:
            for w in r.warnings:
                warn(w, r.path)
            for s in r.startups:
                for w in s.warnings:
                    warn(w, r.path)
        doc = estimate_document(results, bed, clutch_path, failures)
        if folder is not None and (results or not failures):
            # a run whose every input failed leaves --out as it was
            write_outputs(folder.path, results, doc, inputs, spill, bed)
            stack.close()  # the spill's part files go before the folder moves into place
            folder.commit()
        if dataset_dir is not None and results:
            from amtlog.results import bed_summary

            ids = dataset.identify_all([r.path for r in results], bed, client)
            frame = dataset.dataset_frame(results, bed, ids)
            hashes = sorted({sha for sha, _ in ids.values()})
            dataset.append(dataset_dir, frame, dataset.bed_name(bed), bed_summary(bed), hashes)
    if as_json:
        echo_json(doc)
    elif results or not failures:
        from amtlog.tables import RICH_MAX_ROWS, startups_table, startups_text

        if stdout_is_terminal() and sum(len(r.startups) for r in results) <= RICH_MAX_ROWS:
            from rich.console import Console

            console = Console(soft_wrap=False)
            table, needed = startups_table(results, None if wide else console.width)
            if needed > console.width:  # --wide: the terminal wraps lines, nothing is cut
                console = Console(soft_wrap=False, width=needed)
            console.print(table)
        else:
            click.echo(startups_text(results), nl=False)
    if failures:
        if not results:
            first = failures[0][1]
            return (
                int(first.exit_code) if isinstance(first, AmtlogError) else int(ExitCode.BAD_INPUT)
            )
        return int(ExitCode.PARTIAL)
    return 0
