"""The bounded, seeded part of the fuzz campaign that ``make test`` runs (``make fuzz`` runs
10 000 cases: tests/fuzz/campaign.py).  Every case goes through the real CLI; none may be
mishandled (tests/fuzz/harness.py says what that means)."""

from __future__ import annotations

import json
import resource
import subprocess
import sys
from pathlib import Path

import harness
import pytest
from inputs import BED, CSV

SEED = 20261215
CASES = 200  # make fuzz runs other cases (seed 1) and 10 000 of them


@pytest.mark.parametrize("block", range(8))
def test_fuzz_cases_are_handled(block: int, tmp_path: Path) -> None:
    bad = []
    per = CASES // 8
    for case in range(block * per, (block + 1) * per):
        o = harness.run_case(case, SEED, tmp_path)
        if o.mishandled or o.implausible or o.kind == "make":
            why = o.problems + o.implausible + ([o.what] if o.kind == "make" else [])
            bad.append(f"case {o.case} [{o.kind}] {o.what}: {why} ({' '.join(o.args)})")
    assert not bad, "\n".join(bad)


def test_plausibility_check_finds_what_cannot_be(tmp_path: Path) -> None:
    """The check of every exit-0 estimate is not blind: an ok start-up with a negative or
    absurd inertia, an interval without its estimate, a load beyond the drive torque, or a
    missing number is caught; a flagged one (model_mismatch, a status) is not counted."""
    args = ["estimate", str(CSV), "--bed", str(BED), "--json"]
    code, out, _err, _ = harness.run_cli(args)
    assert code == 0
    doc = json.loads(out)
    assert harness.implausible(doc, args) == (3, [])
    st = doc["recordings"][0]["startups"][0]
    j, (lo, hi) = st["inertia_kgm2"], st["inertia_ci95_kgm2"]
    for change, said in [
        ({"inertia_kgm2": -j, "inertia_ci95_kgm2": [-hi, -lo]}, "inertia -"),
        ({"inertia_kgm2": 7e13, "inertia_ci95_kgm2": [6e13, 8e13]}, "inertia 7e+13"),
        ({"inertia_kgm2": 1.3e-15, "inertia_ci95_kgm2": [0, 1e-14]}, "inertia 1.3e-15"),
        ({"inertia_ci95_kgm2": [hi + 1, hi + 2]}, "interval without"),
        ({"load_torque_nm": 1e7, "load_torque_ci95_nm": [0, 2e7]}, "drive torque of at most"),
        ({"load_torque_nm": None}, "missing"),
        ({"inertia_kgm2": 0.5, "inertia_ci95_kgm2": [0.4, 0.6]}, "transmission's own"),
    ]:
        bad = json.loads(json.dumps(doc))
        bad["recordings"][0]["startups"][0].update(change)
        n, found = harness.implausible(bad, args)
        assert n == 3 and len(found) == 1 and said in found[0], (change, found)
        for flag in ({"model_mismatch": True}, {"status": "implausible"}):
            bad["recordings"][0]["startups"][0].update(flag)
            assert harness.implausible(bad, args)[1] == []
            bad["recordings"][0]["startups"][0].update({"model_mismatch": False, "status": "ok"})


def test_every_kind_of_case_is_made(tmp_path: Path) -> None:
    kinds = set()
    for c in range(CASES):
        (tmp_path / str(c)).mkdir()
        kinds.add(harness.make_case(c, SEED, tmp_path / str(c))[0])
    assert kinds == set(harness.KINDS)


def test_judge_finds_what_is_mishandled(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The harness is not blind: an internal error, a line that is not amtlog's, a failure
    without an error line and a modified input are each caught."""
    f = tmp_path / "rec.csv"
    f.write_text("time,x\n0,1\n")
    o = harness.judge(0, "csv", "", ["estimate", str(f), "--bed", str(tmp_path / "no.toml")], [f])
    assert o.code == 3 and not o.mishandled  # the missing bed is named
    o = harness.judge(0, "csv", "", ["estimate"], [f])
    assert o.code == 2 and not o.mishandled  # click's usage error

    import amtlog.cli as cli

    def boom(*a: object, **k: object) -> None:
        f.write_text("changed")
        print("raw text", file=sys.stderr)
        raise RuntimeError("boom")

    monkeypatch.setattr(cli.cli, "main", boom)
    o = harness.judge(0, "csv", "", ["info", str(f)], [f])
    text = " | ".join(o.problems)
    assert o.code == 70 and o.message_class().startswith("MISHANDLED: exit 70")
    for said in ("exit 70", "defective message line", "failed without", "input modified"):
        assert said in text, said


# (seed, case) that reproduces a KNOWN_OPEN entry (the singular matrix of seed 1, case 4572
# is borderline: it reproduces with the C fit, not with AMTLOG_PURE_PYTHON's numpy fit)
KNOWN_CASES: dict[str, tuple[int, int]] = {}

# (seed, case) of campaigns that found a defect, fixed since: each must stay handled
REGRESSIONS = [
    (SEED, 101),  # a message index length near 2^63: its int64 sum wrapped negative
    (1, 137),  # info: the official reader's error with an empty message (IndexError)
    (1, 282),  # info: a record length the official reader allocated (MemoryError)
    (1, 563),  # info: a summary Statistics record cut short (struct.error)
    (1, 599),  # info: a zstd chunk that does not decompress (ZstdError)
    (1, 1768),  # info: an lz4 chunk that does not decompress (RuntimeError)
    (1, 1913),  # a chunk index's message index offset beyond 2^63 (seek ValueError)
    (1, 4648),  # fit-clutch --kiss-test: a kiss test of 65535 values (LinAlgError)
    (1, 7294),  # fit-clutch POINTS.csv: a torque of -1e308 (eigvals of inf)
    (SEED, 152),  # a speed of ~5e-324 rpm: max_belt_accel's grid from a 1e322 s tooth period
    (1, 4572),  # speeds of 1e17 rpm: the C fit's design singular (LinAlgError in _as_model)
    (1, 2595),  # speed fields of 4294967295: a singular Newey-West design (LinAlgError)
    (1, 9180),  # speed fields of 4294967295: a negative variance in _sd (math domain error)
]


@pytest.mark.parametrize(("seed", "case"), REGRESSIONS)
def test_cases_once_mishandled(seed: int, case: int, tmp_path: Path) -> None:
    o = harness.run_case(case, seed, tmp_path)
    assert not o.mishandled and not o.known, (o.what, o.problems, o.err[-2:])


@pytest.mark.parametrize("key", sorted(KNOWN_CASES))
def test_known_open_defects_still_reproduce(key: str, tmp_path: Path) -> None:
    """Each entry of KNOWN_OPEN is a defect that is still there: once fixed, this fails and
    the entry (and its case here) must go."""
    seed, case = KNOWN_CASES[key]
    o = harness.run_case(case, seed, tmp_path)
    assert o.known == harness.KNOWN_OPEN[key], (o.problems, o.err[-2:])


def test_hang_and_memory_in_a_subprocess(tmp_path: Path) -> None:
    """A few cases in a separate process under a 2.5 GiB address-space limit and a time
    limit: an allocation from an absurd value or an endless loop would fail it."""
    cases = [str(c) for c in range(CASES, CASES + 24)]

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (5 << 29, 5 << 29))

    r = subprocess.run(
        [sys.executable, str(Path(harness.__file__).with_name("campaign.py")), "--seed",
         str(SEED), "--jobs", "1", "--keep", str(tmp_path), "--memory-gib", "2.5",
         "--timeout", "60", "--only", *cases],
        capture_output=True, text=True, timeout=300, preexec_fn=limit,
    )  # fmt: skip
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert "24 cases" in r.stdout and "mishandled: 0" in r.stdout


# (seed, case, kinds) that reproduces a KNOWN_IMPLAUSIBLE entry
KNOWN_IMPLAUSIBLE_CASES: dict[str, tuple[int, int, list[str]]] = {}


@pytest.mark.parametrize("key", sorted(harness.KNOWN_IMPLAUSIBLE))
def test_known_implausible_estimates_still_reproduce(key: str, tmp_path: Path) -> None:
    """Each KNOWN_IMPLAUSIBLE entry is still there (a CSV whose clutch positions are x1000:
    the paper method's inertia of 7e10 kg*m^2 comes out ok): once fixed, this fails and the
    entry must go."""
    seed, case, kinds = KNOWN_IMPLAUSIBLE_CASES[key]
    o = harness.run_case(case, seed, tmp_path, kinds=kinds)
    assert o.known_implausible and all(w.startswith(key) for w in o.known_implausible)
    assert not o.implausible and not o.mishandled


def test_the_paper_methods_implausible_estimate_is_flagged(tmp_path: Path) -> None:
    """Once a KNOWN_IMPLAUSIBLE entry: clutch positions x1000 in a CSV gave the paper method an
    inertia of 6e10 kg*m^2 with status ok; the plausibility checks now cover it too."""
    o = harness.run_case(662, 11, tmp_path, kinds=["csv-values"])
    assert not o.known_implausible and not o.implausible and not o.mishandled, o.what
    assert any("implausible estimate" in line for line in o.err), o.err[-3:]
