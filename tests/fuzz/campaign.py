"""``make fuzz``: a seeded campaign of N cases through the real CLI, and its outcome classes.

    python tests/fuzz/campaign.py --cases 10000 --seed 1 --jobs 2

Cases run in worker processes (each many cases, in process, for speed) limited to
``--memory-gib`` of address space; a worker that stops answering for ``--timeout`` seconds is
killed and its case counted as a hang, one that dies (a crash, the memory limit reached
outside Python) as a crash.  Prints the counts per exit code and per message class and every
mishandled case, whose inputs are kept under ``--keep`` for a rerun with ``--only CASE``.
Exits 1 when any case was mishandled.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import resource
import selectors
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))


def worker(
    seed: int, root: Path, memory_gib: float, seconds: float, kinds: list[str] | None
) -> None:
    """Read case numbers on stdin, answer one JSON line each on stdout."""
    limit = int(memory_gib * 2**30)
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    import harness

    real_stdout = sys.stdout
    for line in sys.stdin:
        case = int(line)
        o = harness.run_case(case, seed, root, seconds, kinds)
        rss_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        doc = {
            "case": o.case,
            "kind": o.kind,
            "what": o.what,
            "args": o.args,
            "code": o.code,
            "seconds": round(o.seconds, 3),
            "class": o.message_class(),
            "problems": [] if o.known else o.problems,
            "known": o.known,
            "implausible": o.implausible,
            "known_implausible": o.known_implausible,
            "startups_ok": o.startups_ok,
            "err": o.err[:5],
            "rss_mib": round(rss_mib),
        }
        real_stdout.write(json.dumps(doc) + "\n")
        real_stdout.flush()


class Worker:
    def __init__(self, args: argparse.Namespace, root: Path) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, __file__, "--worker", "--seed", str(args.seed), "--keep", str(root),
             "--memory-gib", str(args.memory_gib), "--timeout", str(args.timeout),
             *(["--kinds", args.kinds] if args.kinds else [])],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            bufsize=1,
        )  # fmt: skip
        self.case: int | None = None
        self.since = 0.0

    def give(self, case: int) -> None:
        assert self.proc.stdin is not None
        self.case, self.since = case, time.monotonic()
        self.proc.stdin.write(f"{case}\n")
        self.proc.stdin.flush()

    def kill(self) -> None:
        self.proc.kill()
        self.proc.wait()


def campaign(args: argparse.Namespace) -> int:
    root = Path(args.keep or tempfile.mkdtemp(prefix="amtlog-fuzz-"))
    root.mkdir(parents=True, exist_ok=True)
    todo = list(args.only) if args.only else list(range(args.start, args.start + args.cases))
    todo.reverse()
    results: list[dict[str, Any]] = []
    sel = selectors.DefaultSelector()
    workers: list[Worker] = []

    def start() -> Worker:
        w = Worker(args, root)
        assert w.proc.stdout is not None
        sel.register(w.proc.stdout, selectors.EVENT_READ, w)
        workers.append(w)
        return w

    def feed(w: Worker) -> None:
        if todo:
            w.give(todo.pop())
        else:
            w.case = None

    def lost(w: Worker, why: str) -> None:
        assert w.proc.stdout is not None and w.case is not None
        sel.unregister(w.proc.stdout)
        workers.remove(w)
        w.kill()
        results.append(
            {"case": w.case, "kind": "?", "what": "", "args": [], "code": -1, "seconds": 0.0,
             "class": f"MISHANDLED: {why}", "problems": [why], "err": [], "rss_mib": 0,
             "implausible": [], "known_implausible": [], "startups_ok": 0}
        )  # fmt: skip
        feed(start())

    t0 = time.monotonic()
    for _ in range(max(1, min(args.jobs, len(todo)))):
        feed(start())
    while any(w.case is not None for w in workers):
        for key, _ in sel.select(timeout=1.0):
            w = key.data
            line = w.proc.stdout.readline()
            if not line:
                lost(w, "crash: the worker died (signal or memory outside Python)")
                continue
            results.append(json.loads(line))
            done = len(results)
            if args.progress and done % 500 == 0:
                print(f"  {done} cases, {time.monotonic() - t0:.0f} s", file=sys.stderr)
            feed(w)
        now = time.monotonic()
        for w in list(workers):
            if w.case is not None and now - w.since > args.timeout + 10:
                lost(w, f"hang: no answer after {args.timeout:.0f} s")
    for w in workers:
        w.kill()
    return report(results, root, time.monotonic() - t0, args)


def report(
    results: list[dict[str, Any]], root: Path, seconds: float, args: argparse.Namespace
) -> int:
    bad = [r for r in results if r["problems"]]
    by_code = collections.Counter(r["code"] for r in results)
    by_kind = collections.Counter(r["kind"] for r in results)
    by_class = collections.Counter((r["code"], r["class"]) for r in results)
    only = f", kinds {args.kinds}" if args.kinds else ""
    print(f"amtlog fuzz campaign: {len(results)} cases, seed {args.seed}{only}, {seconds:.0f} s")
    print("kinds: " + ", ".join(f"{k} {n}" for k, n in sorted(by_kind.items())))
    print("\n| exit code | cases |\n|---:|---:|")
    for code, n in sorted(by_code.items()):
        print(f"| {code} | {n} |")
    print("\n| cases | exit | message class |\n|---:|---:|---|")
    for (code, cls), n in sorted(by_class.items(), key=lambda kv: (-kv[1], kv[0])):
        print(f"| {n} | {code} | {cls} |")
    slowest = max(results, key=lambda r: r["seconds"], default=None)
    if slowest is not None:
        print(f"\nslowest case: {slowest['case']} ({slowest['seconds']} s, {slowest['what']})")
        print(f"largest worker peak: {max(r['rss_mib'] for r in results)} MiB")
    known = collections.Counter(r.get("known", "") for r in results if r.get("known"))
    print(f"\nknown open (not this suite's code, harness.KNOWN_OPEN): {sum(known.values())}")
    for why, n in known.items():
        print(f"- {n} cases: {why}")
    import harness

    odd = [r for r in results if r.get("implausible")]
    checked = sum(r.get("startups_ok", 0) for r in results)
    print(
        f"\nstatus-ok start-ups checked for plausibility: {checked} in"
        f" {sum(1 for r in results if r.get('startups_ok'))} cases;"
        f" unflagged implausible: {sum(len(r['implausible']) for r in odd)} in {len(odd)} cases"
    )
    for r in odd:
        print(f"- case {r['case']} [{r['kind']}] {r['what']}: {'; '.join(r['implausible'])}")
        print(f"  amtlog {' '.join(r['args'])}")
    for key, why in harness.KNOWN_IMPLAUSIBLE.items():
        hit = [r for r in results if any(w.startswith(key) for w in r.get("known_implausible", []))]
        n = sum(1 for r in hit for w in r["known_implausible"] if w.startswith(key))
        print(f"known open implausible ({why}): {n} start-ups in {len(hit)} cases")
        for r in hit[:5]:
            print(f"- case {r['case']} [{r['kind']}] {r['what']}: {r['known_implausible'][0]}")
            print(f"  amtlog {' '.join(r['args'])}")
    unmade = [r for r in results if r["kind"] == "make"]
    if unmade:
        print(f"\ncases the fuzzer could not make (its own bug): {len(unmade)}")
        for r in unmade[:5]:
            print(f"- case {r['case']}: {r['what'][:150]}")
    print(f"\nmishandled: {len(bad)}")
    for r in bad:
        print(f"- case {r['case']} [{r['kind']}] {r['what']}: {'; '.join(r['problems'])}")
        print(f"  amtlog {' '.join(r['args'])}")
        for ln in r["err"][-2:]:
            print(f"    {ln[:200]}")
    if bad or odd:
        print(f"inputs of those cases: {root}/case-N (rerun: --only N --keep {root})")
    return 1 if bad or odd else 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--cases", type=int, default=10_000)
    ap.add_argument("--start", type=int, default=0, help="first case number")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--timeout", type=float, default=30.0, help="seconds per case")
    ap.add_argument("--memory-gib", type=float, default=3.0, help="address space per worker")
    ap.add_argument("--keep", help="folder for the cases' inputs (kept when mishandled)")
    ap.add_argument("--only", type=int, nargs="*", help="run just these case numbers")
    ap.add_argument("--kinds", help="only these kinds of case, comma-separated (harness.KINDS)")
    ap.add_argument("--progress", action="store_true")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        kinds = args.kinds.split(",") if args.kinds else None
        worker(args.seed, Path(args.keep), args.memory_gib, args.timeout, kinds)
        return 0
    return campaign(args)


if __name__ == "__main__":
    sys.exit(main())
