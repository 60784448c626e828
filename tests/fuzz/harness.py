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
import random
import re
import shutil
import signal
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # tests/: inputs.py

import mutate  # noqa: E402
from inputs import BED, CSV, MCAP, SAMPLES, rewrite_mcap  # noqa: E402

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
}


# Defects the campaign still finds in code this suite does not own, each with where it is
# and who fixes it: such a case is counted as "known open", apart from the mishandled ones
# (tests/fuzz/test_fuzz.py checks every entry still reproduces: a fixed one must go).
KNOWN_OPEN: dict[str, str] = {}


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


def make_case(case: int, seed: int, folder: Path) -> tuple[str, str, list[str], list[Path]]:
    """The case's kind, what was mutated, its command line and its inputs (written into
    ``folder``)."""
    rng = random.Random(f"amtlog-fuzz:{seed}:{case}")
    kind = rng.choices(list(KINDS), weights=list(KINDS.values()))[0]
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
    if kind == "csv":
        f = folder / "rec.csv"
        m = mutate.csv_mutate(rng, CSV.read_bytes())
        f.write_bytes(m.data)
        cmd = rng.choice(["estimate", "estimate", "info"])
        args = [cmd, str(f), "--bed", str(bed), "--json"]
        return kind, m.what, args, [f, bed]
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
    if code not in (0, ExitCode.USAGE, -1):
        names = [str(x) for x in inputs] + [a for a in args if "/" in a]
        if not errors:
            p.append("failed without an error line")
        elif not any(n in ln for ln in errors for n in names):
            p.append(f"error names no input: {errors[0][:100]!r}")
    if code == 0 and "--json" in args:
        try:
            json.loads(out, parse_constant=lambda c: (_ for _ in ()).throw(ValueError(c)))
        except ValueError as exc:
            p.append(f"stdout is not finite JSON ({str(exc)[:60]})")
    after = _hash([*inputs, BED, CSV, MCAP, WORN, POINTS])
    changed = [k for k in before if after.get(k) != before[k]]
    if changed:
        p.append(f"input modified: {changed[0]}")
    if code == ExitCode.INTERNAL and not changed:
        o.known = next((why for key, why in KNOWN_OPEN.items() if key in err), "")
    return o


def run_case(case: int, seed: int, root: Path, seconds: float = CASE_SECONDS) -> Outcome:
    folder = root / f"case-{case}"
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    try:
        kind, what, args, inputs = make_case(case, seed, folder)
    except Exception as exc:  # the fuzzer's own failure, not amtlog's
        return Outcome(case, "make", f"case could not be made: {exc!r}", [], 0, 0.0, [])
    o = judge(case, kind, what, args, inputs, seconds)
    if not o.mishandled:
        shutil.rmtree(folder, ignore_errors=True)
    return o
