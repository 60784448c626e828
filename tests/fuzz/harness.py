"""One fuzz case: make the mutated input (from a seed), run the real CLI on it in this
process, and judge the outcome.

A case is mishandled when amtlog exits 70 (internal error) or with an undocumented code,
prints a traceback or a line that is not ``amtlog: warning/error: ...`` (or an error's
indented hint), fails without naming the input at fault, prints an invalid or non-finite
JSON document, changes an input, or runs past its time limit.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import math
import random
import re
import shutil
import signal
import sys
import time
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # tests/: inputs.py

import mutate  # noqa: E402
from inputs import BED, CSV, MCAP, SAMPLES, messages, rewrite_mcap  # noqa: E402

from amtlog.cli import main  # noqa: E402
from amtlog.errors import ExitCode  # noqa: E402

DOCUMENTED = {int(c) for c in ExitCode if c != ExitCode.INTERNAL} | {130}
WORN = SAMPLES / "worn_clutch.mcap"
POINTS = SAMPLES / "calibration_points.csv"
CASE_SECONDS = 30.0

# kind -> weight: what the cases of a campaign are
KINDS = {
    "mcap": 40,  # structure-aware record / chunk / summary mutations of the sample
    "mcap-writer": 15,  # messages rewritten by the official writer
    "csv": 25,
    "bed": 10,
    "clutch": 5,
    "points": 5,
    # values an estimate rests on: glitches in a slip, scaled channels, the bed's physics
    # (their estimates are checked for plausibility: see implausible)
    "mcap-values": 10,
    "csv-values": 8,
    "bed-physics": 6,
}


# Defects the campaign still finds in code this suite does not own, each with where it is
# and who fixes it: such a case is counted as "known open", apart from the mishandled ones
# (tests/fuzz/test_fuzz.py checks every entry still reproduces: a fixed one must go).
KNOWN_OPEN: dict[str, str] = {}
# Unflagged implausible estimates (see implausible) of code this suite does not own, by the
# start of the finding: counted apart; tests/fuzz/test_fuzz.py checks each still reproduces
KNOWN_IMPLAUSIBLE: dict[str, str] = {}


class CaseTimeout(BaseException):
    """Raised by the alarm: a BaseException, so amtlog's own ``except Exception`` does not
    turn a hang into an internal error."""


@dataclass
class Outcome:
    case: int
    kind: str
    what: str
    args: list[str]
    code: int
    seconds: float
    err: list[str]
    problems: list[str] = field(default_factory=list)
    known: str = ""  # a KNOWN_OPEN defect this case ran into (its problems are that one)
    # status-ok, unflagged start-ups whose numbers cannot be physically right (implausible),
    # and those of a KNOWN_IMPLAUSIBLE defect
    implausible: list[str] = field(default_factory=list)
    known_implausible: list[str] = field(default_factory=list)
    startups_ok: int = 0  # status-ok start-ups that were checked

    @property
    def mishandled(self) -> bool:
        return bool(self.problems) and not self.known

    def message_class(self) -> str:
        """The first error line (else the first warning's), without paths and numbers."""
        errors = [ln for ln in self.err if ln.startswith("amtlog: error: ")]
        warns = [ln for ln in self.err if ln.startswith("amtlog: warning: ")]
        if self.known:
            return "KNOWN OPEN: " + self.known[:70]
        if self.problems:
            return "MISHANDLED: " + self.problems[0][:70]
        if self.implausible:
            why = re.sub(r"-?\d[\d.e+-]*", "#", self.implausible[0])
            return "UNFLAGGED IMPLAUSIBLE: " + why[:60]
        line = errors[0] if errors else (warns[0] if warns else "")
        if not line:
            return "ok, silent"
        text = line.split(": ", 2)[2]
        text = re.sub(r"\S*/(?:case|fuzz|tmp)\S*?(?=[:\s]|$)", "FILE", text)
        text = re.sub(r"\S+\.(mcap|csv|toml)\b", "FILE", text)
        text = re.sub(r"'[^']*'|\"[^\"]*\"", "'…'", text)
        text = re.sub(r"-?\d+(\.\d+)?(e[-+]?\d+)?", "#", text)
        text = re.sub(r"\(.*", "", text).strip()
        kind = "error" if errors else "warning"
        return f"{kind}: {text[:64]}"


def _hash(paths: list[Path]) -> dict[str, str]:
    return {str(p): hashlib.sha256(p.read_bytes()).hexdigest() for p in paths if p.is_file()}


@contextlib.contextmanager
def _alarm(seconds: float) -> Iterator[None]:
    def fire(_sig: int, _frame: Any) -> None:
        raise CaseTimeout()

    old = signal.signal(signal.SIGALRM, fire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def run_cli(args: list[str], seconds: float = CASE_SECONDS) -> tuple[int, str, str, bool]:
    """``amtlog ARGS`` in this process: (exit code, stdout, stderr, timed out)."""
    out, err = io.StringIO(), io.StringIO()
    code, timed_out = 0, False
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            with _alarm(seconds):
                main(args)
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
        except CaseTimeout:
            timed_out, code = True, -1
    return code, out.getvalue(), err.getvalue(), timed_out


def make_case(
    case: int, seed: int, folder: Path, kinds: Sequence[str] | None = None
) -> tuple[str, str, list[str], list[Path]]:
    """The case's kind (one of ``kinds``, by their weights; default all), what was mutated,
    its command line and its inputs (written into ``folder``)."""
    rng = random.Random(f"amtlog-fuzz:{seed}:{case}")
    pool = list(kinds or KINDS)
    kind = rng.choices(pool, weights=[KINDS[k] for k in pool])[0]
    bed = folder / "bed.toml"
    shutil.copy(BED, bed)
    if kind in ("mcap", "mcap-writer"):
        src = rng.choice([MCAP, MCAP, WORN])
        f = folder / "rec.mcap"
        if kind == "mcap":
            m = rng.choice(mutate.MCAP_MUTATIONS)(rng, src.read_bytes())
            f.write_bytes(m.data)
            what = m.what
        else:
            fn, what = mutate.mcap_messages(rng, f"{seed}:{case}")
            from mcap.writer import CompressionType

            comp = rng.choice([CompressionType.ZSTD, CompressionType.LZ4, CompressionType.NONE])
            extra = rng.choice([{}, {"chunk_size": 4096}, {"use_chunking": False}])
            rewrite_mcap(f, fn, src, comp, **extra)  # type: ignore[arg-type]
            what += f" ({comp.name.lower()}, {extra or 'default chunks'})"
        cmd = rng.choice(["estimate", "estimate", "estimate-paper", "info", "out", "kiss"])
        if cmd == "kiss" and src == WORN:
            args = ["fit-clutch", "--kiss-test", str(f), "--bed", str(bed), "--json"]
        elif cmd == "info":
            args = ["info", str(f), "--bed", str(bed), "--json"]
        elif cmd == "out":
            args = ["estimate", str(f), "--bed", str(bed), "--out", str(folder / "res")]
        else:
            args = ["estimate", str(f), "--bed", str(bed), "--json"]
            args += ["--method", "paper"] if cmd == "estimate-paper" else []
        return kind, what, args, [f, bed]
    if kind == "mcap-values":
        src = rng.choice([MCAP, WORN])
        f = folder / "rec.mcap"
        fn, what = mutate.mcap_values(rng, messages(src))
        rewrite_mcap(f, fn, src)  # type: ignore[arg-type]
        args = ["estimate", str(f), "--bed", str(bed), "--json"]
        args += rng.choice([[], [], ["--method", "paper"], ["--load-model", "auto"]])
        return kind, f"{what} ({src.stem})", args, [f, bed]
    if kind == "csv" or kind == "csv-values":
        f = folder / "rec.csv"
        if kind == "csv":
            m = mutate.csv_mutate(rng, CSV.read_bytes())
            cmd = rng.choice(["estimate", "estimate", "info"])
        else:
            m = mutate.csv_values(rng, CSV.read_bytes())
            cmd = "estimate"
        f.write_bytes(m.data)
        args = [cmd, str(f), "--bed", str(bed), "--json"]
        if kind == "csv-values":
            args += rng.choice([[], ["--method", "paper"]])
        return kind, m.what, args, [f, bed]
    if kind == "bed-physics":
        m = mutate.bed_physics(rng, BED.read_bytes())
        bed.write_bytes(m.data)
        rec = rng.choice([CSV, MCAP, WORN])
        args = ["estimate", str(rec), "--bed", str(bed), "--json"]
        args += rng.choice([[], [], ["--method", "paper"]])
        return kind, m.what, args, [bed]
    if kind == "points":
        f = folder / "points.csv"
        m = mutate.csv_mutate(rng, POINTS.read_bytes())
        f.write_bytes(m.data)
        return kind, m.what, ["fit-clutch", str(f), "--json"], [f]
    if kind == "bed":
        m = mutate.toml_mutate(rng, BED.read_bytes())
        bed.write_bytes(m.data)
        rec = rng.choice([CSV, MCAP])
        return kind, m.what, ["estimate", str(rec), "--bed", str(bed), "--json"], [bed]
    from amtlog.config import ClutchCurve, clutch_toml

    clutch = folder / "clutch.toml"
    m = mutate.toml_mutate(rng, clutch_toml(ClutchCurve()).encode())
    clutch.write_bytes(m.data)
    args = ["estimate", str(CSV), "--bed", str(bed), "--clutch", str(clutch), "--json"]
    return "clutch", m.what, args, [clutch]


_LINE_OK = ("amtlog: warning: ", "amtlog: error: ", "  ")


def judge(
    case: int,
    kind: str,
    what: str,
    args: list[str],
    inputs: list[Path],
    seconds: float = CASE_SECONDS,
) -> Outcome:
    before = _hash([*inputs, BED, CSV, MCAP, WORN, POINTS])
    t0 = time.monotonic()
    code, out, err, timed_out = run_cli(args, seconds)
    o = Outcome(case, kind, what, args, code, time.monotonic() - t0, err.splitlines())
    p = o.problems
    if timed_out:
        p.append(f"hang: still running after {seconds:.0f} s")
    elif code == ExitCode.INTERNAL:
        p.append("exit 70: " + next((ln for ln in o.err if "internal" in ln), "?"))
    elif code not in DOCUMENTED:
        p.append(f"undocumented exit code {code}")
    if "Traceback" in err:
        p.append("traceback on stderr")
    if code != ExitCode.USAGE:
        bad = [ln for ln in o.err if not ln.startswith(_LINE_OK)]
        if bad:
            p.append(f"defective message line: {bad[0][:100]!r}")
    errors = [ln for ln in o.err if ln.startswith("amtlog: error: ")]
    names = [str(x) for x in inputs] + [a for a in args if "/" in a]
    if code not in (0, ExitCode.USAGE, -1):
        if not errors:
            p.append("failed without an error line")
        elif not any(n in ln for ln in errors for n in names):
            p.append(f"error names no input: {errors[0][:100]!r}")
    blind = [ln for ln in o.err if ln.startswith("amtlog: warning: ") and not _names(ln, names)]
    if blind:
        p.append(f"warning names no input: {blind[0][:100]!r}")
    if code == 0 and "--json" in args:
        _check_document(o, out)
    after = _hash([*inputs, BED, CSV, MCAP, WORN, POINTS])
    changed = [k for k in before if after.get(k) != before[k]]
    if changed:
        p.append(f"input modified: {changed[0]}")
    if code == ExitCode.INTERNAL and not changed:
        o.known = next((why for key, why in KNOWN_OPEN.items() if key in err), "")
    return o


# what no start-up of a belt conveyor's drive can be (docs/method.md, "Plausibility"): set
# here, not taken from amtlog, so that the check is one amtlog did not write
INERTIA_KGM2 = (1e-3, 1e6)
LOAD_OF_PEAK = (-0.05, 1.05)  # the load against the largest drive torque of the start-up


def _option(args: list[str], name: str) -> str | None:
    return args[args.index(name) + 1] if name in args else None


def implausible(doc: dict[str, Any], args: list[str]) -> tuple[int, list[str]]:
    """The status-ok start-ups of an ``estimate --json`` document (and how many there were)
    that are not flagged (``model_mismatch``) and yet cannot be physically right: an inertia
    or load that is missing or not finite, an inertia outside INERTIA_KGM2 or whose interval
    lies below the transmission's own J_in i^2, an interval without its estimate, a load
    outside LOAD_OF_PEAK of the largest drive torque (eta i T_c(x)) the start-up reached."""
    ok = [
        (rec, st)
        for rec in doc.get("recordings", [])
        for st in rec.get("startups", [])
        if st.get("status") == "ok"
    ]
    if not ok:
        return 0, []
    from dataclasses import replace

    import numpy as np

    from amtlog import units
    from amtlog.config import load_bed, load_clutch
    from amtlog.io.ingest import iter_blocks

    bed = load_bed(_option(args, "--bed") or BED)
    clutch = _option(args, "--clutch")
    if clutch is not None:
        bed = replace(bed, clutch=load_clutch(clutch))
    found: list[str] = []
    recs: dict[str, Any] = {}
    for rec, st in ok:
        if st.get("model_mismatch"):
            continue  # flagged: its numbers are not to be trusted, and say so
        j, load = st.get("inertia_kgm2"), st.get("load_torque_nm")
        j_ci, load_ci = st.get("inertia_ci95_kgm2"), st.get("load_torque_ci95_nm")
        joint = st.get("method") == "joint"
        why = ""
        nums = [j, load, *(j_ci or [None] * 2), *(load_ci or [None] * 2)] if joint else [j, load]
        if any(not isinstance(v, int | float) or not math.isfinite(v) for v in nums):
            why = "a number missing or not finite"
        elif not INERTIA_KGM2[0] <= j <= INERTIA_KGM2[1]:
            why = f"inertia {j:.4g} kg*m^2"
        elif joint and not (j_ci[0] <= j <= j_ci[1] and load_ci[0] <= load <= load_ci[1]):
            why = "an interval without its estimate"
        elif (
            joint
            and bed.input_inertia_kgm2 is not None
            and (j_ci[1] < bed.input_inertia_kgm2 * bed.ratios[st["gear"]] ** 2)
        ):
            why = f"inertia {j:.4g} kg*m^2 below the transmission's own"
        else:
            path = rec["path"]
            if path not in recs:  # read as estimate reads it: in blocks
                parts = [b.streams[units.CLUTCH_POSITION] for b in iter_blocks(path, bed)]
                t = np.concatenate([x.t for x in parts])
                recs[path] = (t, np.concatenate([x.v for x in parts]))
            t, x = recs[path]
            xs = x[(t >= st["t_start_s"]) & (t <= st["t_lockup_s"])]
            g = st["gear"]
            peak = (
                bed.efficiency[g]
                * bed.ratios[g]
                * float(max(bed.clutch.torque_nm(xs).max(initial=0.0), 0.0))
            )
            if not LOAD_OF_PEAK[0] * peak <= load <= LOAD_OF_PEAK[1] * peak:
                why = f"load {load:.4g} N*m against a drive torque of at most {peak:.4g} N*m"
        if why:
            found.append(f"{st.get('method')} start-up {st.get('index')}: {why}")
    return len(ok), found


def _names(line: str, names: list[str]) -> bool:
    """Whether a message line names one of the inputs (or a path of the command line)."""
    return any(n in line for n in names)


def _check_document(o: Outcome, out: str) -> None:
    """An exit-0 ``--json`` document: finite JSON; an estimate's start-ups plausible."""
    try:
        doc = json.loads(out, parse_constant=lambda c: (_ for _ in ()).throw(ValueError(c)))
    except ValueError as exc:
        o.problems.append(f"stdout is not finite JSON ({str(exc)[:60]})")
        return
    if o.args[0] == "estimate":
        try:
            with warnings.catch_warnings():  # the run has told them; the check reads again
                warnings.simplefilter("ignore")
                o.startups_ok, found = implausible(doc, o.args)
        except Exception as exc:  # the check's own failure: shown, not hidden
            found = [f"plausibility not checked: {exc!r}"[:200]]
        for why in found:
            known = any(why.startswith(k) for k in KNOWN_IMPLAUSIBLE)
            (o.known_implausible if known else o.implausible).append(why)


def run_case(
    case: int,
    seed: int,
    root: Path,
    seconds: float = CASE_SECONDS,
    kinds: Sequence[str] | None = None,
) -> Outcome:
    folder = root / f"case-{case}"
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    try:
        kind, what, args, inputs = make_case(case, seed, folder, kinds)
    except Exception as exc:  # the fuzzer's own failure, not amtlog's
        return Outcome(case, "make", f"case could not be made: {exc!r}", [], 0, 0.0, [])
    o = judge(case, kind, what, args, inputs, seconds)
    if not o.mishandled and not o.implausible:
        shutil.rmtree(folder, ignore_errors=True)
    return o
