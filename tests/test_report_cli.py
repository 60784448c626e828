"""`amtlog report` through click, on results estimated from a simulated recording."""

from __future__ import annotations

import json
import re
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from click.testing import CliRunner

from amtlog.cli import cli
from amtlog.config import parse_bed
from amtlog.errors import BadInput, ExitCode
from amtlog.estimate import estimate_recording
from amtlog.pipeline import write_outputs
from amtlog.results import estimate_document
from amtlog.simulate import SimConfig, StartupSpec, bed_toml, simulate, to_recording


@pytest.fixture(scope="module")
def results(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An `amtlog estimate --out` folder for two start-ups in 1st gear (and its --json file)."""
    d = tmp_path_factory.mktemp("report")
    cfg = SimConfig(startups=(StartupSpec(1, 1285.2), StartupSpec(1, 1000.0)), seed=3)
    text = bed_toml(cfg)
    bed = parse_bed(tomllib.loads(text), text, "bed.toml")
    est = estimate_recording(to_recording(simulate(cfg), path="run.mcap"), bed)
    doc = estimate_document([est], bed, None, [])
    write_outputs(d / "out", [est], doc, [])
    (d / "run.json").write_text(json.dumps(doc), encoding="utf-8")
    return d


def invoke(*args: str) -> tuple[int, str, str]:
    r = CliRunner().invoke(cli, ["report", *args])
    if r.exception is not None and not isinstance(r.exception, SystemExit):
        raise r.exception
    return r.exit_code, r.stdout, r.stderr


def test_markdown_default_passes_with_the_bed_limit(results: Path) -> None:
    code, out, _ = invoke(str(results / "out"))
    assert code == 0, out
    assert out.startswith("# amtlog report\n\n**PASS: 2 start-ups in 1 recording")
    rows = [ln for ln in out.splitlines() if ln.startswith("| run.mcap |")]
    assert len(rows) == 4  # two in the start-up table, two in the checks table
    assert rows[2] == "| run.mcap | 0 | 1 | pass | – | – | – | pass | pass |"
    # limits come from the bed the estimate ran with
    assert "| " + str(results / "out") + " | 0.3 | not checked |" in out


def test_junit_failures_when_a_limit_is_tightened(results: Path) -> None:
    code, out, _ = invoke(str(results / "run.json"), "--format", "junit",
                          "--max-belt-accel", "0.01", "--max-start-time", "100")  # fmt: skip
    assert code == ExitCode.CHECK_FAILED
    root = ET.fromstring(out)
    assert root.get("failures") == "2"
    msgs = [f.get("message", "") for f in root.iter("failure")]
    assert all(
        re.fullmatch(r"peak belt acceleration 0\.\d+ m/s² > limit 0\.01 m/s²", m) for m in msgs
    )
    names = {tc.get("name") for tc in root.iter("testcase")}
    assert "start_time (gear 1)" in names


def test_json_and_csv_to_a_file(results: Path, tmp_path: Path) -> None:
    target = tmp_path / "r.json"
    code, out, _ = invoke(str(results / "out"), "--format", "json", "--out", str(target),
                          "--inertia-nominal", "167.5", "--tolerance", "5")  # fmt: skip
    assert code == 0 and out == ""
    doc = json.loads(target.read_text(encoding="utf-8"))
    assert doc["counts"]["startups"] == 2
    checks = {c["name"]: c for c in doc["startups"][0]["checks"]}
    assert checks["inertia_nominal"]["outcome"] == "pass"
    assert checks["inertia_nominal"]["limit"] == 167.5
    g = doc["gears"][0]
    lo, hi = g["inertia_fused_ci95_kgm2"]
    assert lo < 167.5 < hi  # the simulated truth of the 1st gear
    code, out, _ = invoke(str(results / "out"), "--format", "csv")
    assert out.splitlines()[0].startswith("source,recording,startup,gear,status,")
    assert len(out.splitlines()) == 3


def test_html_is_one_file_with_embedded_figures(results: Path, tmp_path: Path) -> None:
    page_path, plots = tmp_path / "r.html", tmp_path / "figs"
    code, _, _ = invoke(str(results / "out"), "--format", "html", "--out", str(page_path),
                        "--plots", str(plots), "--figures", "all")  # fmt: skip
    assert code == 0
    page = page_path.read_text(encoding="utf-8")
    # the summary figures as images; with --figures all each start-up as SVG panels, and its
    # matplotlib figure only in the --plots folder
    assert page.count('src="data:image/png;base64,') == 2
    assert page.count("<svg ") == 2
    assert '<figure id="run-startup000"><svg ' in page
    assert "(c) RLS convergence of the inertia" in page
    assert sorted(p.name for p in plots.iterdir()) == [
        "run-startup000.png", "run-startup001.png", "summary-1-per-gear.png",
        "summary-2-checks.png",
    ]  # fmt: skip
    assert list(tmp_path.iterdir()) != []
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_bad_file_is_a_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "notes.json"
    bad.write_text('{"format": "something/1"}', encoding="utf-8")
    r = CliRunner().invoke(cli, ["report", str(bad)])
    assert isinstance(r.exception, BadInput)
    assert r.exception.exit_code == ExitCode.BAD_INPUT
    assert r.exception.message == (f"{bad}: not an amtlog estimate result (format 'something/1')")


def test_main_maps_the_error_to_its_exit_code(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from amtlog.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["report", str(tmp_path / "missing.json")])
    assert exc.value.code == ExitCode.NOT_FOUND
    assert (
        capsys.readouterr().err
        == f"amtlog: error: {tmp_path / 'missing.json'}: no such file or folder\n"
    )


def test_mix_of_good_and_bad_reports_the_good(results: Path, tmp_path: Path) -> None:
    bad = tmp_path / "truncated.json"
    bad.write_text('{"format": "amtlog.estimate/1", "recor', encoding="utf-8")
    code, out, err = invoke(str(results / "run.json"), str(bad))
    assert code == ExitCode.PARTIAL
    assert "2 start-ups" in out and "1 unreadable result" in out
    assert f"amtlog: warning: {bad}: not an amtlog estimate result (not JSON" in err


def test_help_has_examples() -> None:
    r = CliRunner().invoke(cli, ["report", "--help"])
    assert r.exit_code == 0
    assert "amtlog report results/ --format html --out report.html" in r.stdout


def test_figures_drawn_by_workers_are_the_same(
    results: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """--jobs draws the figures in worker processes: the same bytes, in the same order, and
    the progress counts each one."""
    from amtlog import report
    from amtlog import results as res
    from amtlog.progress import Progress
    from amtlog.report import plots

    class Seen(Progress):
        def __init__(self) -> None:
            self.n: int | None = None
            self.steps: list[str] = []

        def total(self, n: int) -> None:
            self.n = n

        def step(self, name: str) -> None:
            self.steps.append(name)

    good, bad = res.load_results([str(results / "out")])
    rep = report.build_report(good, res.Limits(), bad)
    serial = plots.draw_figures(rep, "png", jobs=1, which="all")
    monkeypatch.setattr(plots, "PARALLEL_MIN_FIGURES", 1)  # two figures are worth workers here
    seen = Seen()
    spread = plots.draw_figures(rep, "png", jobs=2, progress=seen, which="all")
    assert list(spread.images) == list(serial.images) and len(serial.images) == 2
    assert spread.images == serial.images
    assert seen.n == 2 and len(seen.steps) == 2 and "start-up 0" in seen.steps[0]


def test_report_on_recordings_without_a_start_up_is_no_pass(tmp_path: Path) -> None:
    # a recording whose estimate found no start-up (all log times 0, a conveyor that never
    # started): nothing was analysed, and a nightly gate must not stay green
    doc: dict[str, object] = {
        "amtlog_version": "0.1.0", "format": "amtlog.estimate/1",
        "bed": {"path": None, "limits": {}, "conveyor": None, "clutch": None},
        "clutch": None, "failed": [],
        "recordings": [{"path": "r.mcap", "method": "joint", "warnings": [], "startups": []}],
    }  # fmt: skip
    f = tmp_path / "r.json"
    f.write_text(json.dumps(doc))
    r = CliRunner().invoke(cli, ["report", str(f)])
    assert r.exit_code == 3, r.output
    assert "nothing analysed: the recordings hold no start-up" in r.output


def test_html_draws_a_start_up_figure_only_when_flagged_by_default(
    results: Path, tmp_path: Path
) -> None:
    def images(*args: str) -> tuple[int, int]:
        page_path = tmp_path / "r.html"
        code, _, _ = invoke(str(results / "out"), "--format", "html", "--out", str(page_path),
                            *args)  # fmt: skip
        page = page_path.read_text(encoding="utf-8")
        # a start-up's figure: a matplotlib image, or (--figures all) SVG panels
        return code, page.count('<img alt="run.mcap start-up ') + page.count(
            '<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 1000 670" width="960" '
            'height="643" role="img" aria-label="run.mcap start-up '
        )

    assert images() == (0, 0)  # both start-ups pass, without a warning: the summary only
    assert images("--max-belt-accel", "0.01") == (ExitCode.CHECK_FAILED, 2)  # both fail
    assert images("--max-belt-accel", "0.01", "--figures", "none") == (ExitCode.CHECK_FAILED, 0)
    assert images("--figures", "all") == (0, 2)


@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
@pytest.mark.parametrize("option", ["--horizon-days", "--tolerance", "--max-belt-accel"])
def test_a_limit_that_is_no_finite_number_is_a_usage_error(
    samples: Path, option: str, value: str
) -> None:
    # an outside trial: --horizon-days nan passed a trend that crosses its limit in 4.8 days,
    # and with --format json nan/inf limits stopped with an internal error (exit 70)
    golden = samples / "golden" / "new_clutch.estimate.json"
    r = CliRunner().invoke(cli, ["report", str(golden), option, value, "--format", "json"])
    assert r.exit_code == 2
    assert option in r.output  # "not a finite number", or out of range for -inf
