"""The JUnit XML report: a test case per check of each start-up, for CI."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from typing import TYPE_CHECKING

from amtlog.report.crossgear import CHECK_CROSS_GEAR

if TYPE_CHECKING:
    pass
from amtlog.report.model import FAIL, NOT_CHECKED, Report, StartupRow
from amtlog.report.render.common import _f, display_names

# --- JUnit ------------------------------------------------------------------------------------


def render_junit(rep: Report) -> str:
    """JUnit XML: a suite per recording, a test case per start-up and check.

    A failed check is a ``<failure>`` whose message carries the numbers; a check without a
    limit is ``<skipped>``; an unreadable input is an ``<error>`` in the suite "inputs".
    """
    root = ET.Element("testsuites", name="amtlog report")
    names = display_names(rep.rows)
    totals = {"tests": 0, "failures": 0, "errors": 0, "skipped": 0}
    by_rec: dict[str, list[StartupRow]] = {}
    for r in rep.rows:
        by_rec.setdefault(r.recording, []).append(r)
    for rec, rows in by_rec.items():
        suite = ET.SubElement(root, "testsuite", name=names[rec])
        counts = {"tests": 0, "failures": 0, "errors": 0, "skipped": 0}
        for r in rows:
            # dots in a classname make a package tree in CI viewers: keep the file name whole
            cls = f"amtlog.report.{names[rec].replace('.', '_')}.startup{r.index}"
            for c in r.checks:
                tc = ET.SubElement(
                    suite, "testcase", classname=cls, name=f"{c.name} (gear {r.gear})", time="0"
                )
                counts["tests"] += 1
                if c.outcome == FAIL:
                    counts["failures"] += 1
                    el = ET.SubElement(tc, "failure", message=c.detail, type=c.name)
                    el.text = (
                        f"{rec} start-up {r.index} (gear {r.gear}, t = {_f(r.t_start_s, 2)} s): "
                        f"{c.detail}"
                    )
                elif c.outcome == NOT_CHECKED:
                    counts["skipped"] += 1
                    ET.SubElement(tc, "skipped", message=c.detail)
            if r.warnings:
                out = ET.SubElement(suite, "system-out")
                out.text = "\n".join(r.warnings)
        _set_counts(suite, counts, totals)
    pairs = [(cg, p) for cg in rep.cross_gear for p in cg.pairs]
    if pairs:
        suite = ET.SubElement(root, "testsuite", name="cross-gear consistency")
        counts = {"tests": 0, "failures": 0, "errors": 0, "skipped": 0}
        for cg, p in pairs:
            tc = ET.SubElement(
                suite, "testcase", classname="amtlog.report.cross_gear",
                name=f"{CHECK_CROSS_GEAR} (gears {p.gear_a} and {p.gear_b})", time="0",
            )  # fmt: skip
            counts["tests"] += 1
            if not p.passed:
                counts["failures"] += 1
                el = ET.SubElement(tc, "failure", message=p.detail(), type=CHECK_CROSS_GEAR)
                el.text = f"{cg.source}: {p.detail()}"
        _set_counts(suite, counts, totals)
    problems = list(rep.unreadable) + list(rep.estimate_failures)
    if problems:
        suite = ET.SubElement(root, "testsuite", name="inputs")
        counts = {"tests": 0, "failures": 0, "errors": 0, "skipped": 0}
        for path, msg in problems:
            tc = ET.SubElement(suite, "testcase", classname="amtlog.report.inputs", name=path)
            ET.SubElement(tc, "error", message=msg, type="unreadable")
            counts["tests"] += 1
            counts["errors"] += 1
        _set_counts(suite, counts, totals)
    for k, n in totals.items():
        root.set(k, str(n))
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, "unicode") + "\n"


def _set_counts(el: ET.Element, counts: dict[str, int], totals: dict[str, int]) -> None:
    for k, n in counts.items():
        el.set(k, str(n))
        totals[k] += n
