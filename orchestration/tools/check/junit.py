"""JUnit XML of a check, for CI servers."""
from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, Union

from orchestration.tools.check.outcomes import format_outcome
from orchestration.tools.check.model import Assertion
from orchestration.util.output import atomic_path

if TYPE_CHECKING:  # pragma: no cover
    from orchestration.tools.check import CheckReport

__all__ = ["write_junit", "attachment"]


def attachment(path: Union[str, Path]) -> str:
    """``[[ATTACHMENT|path]]``: how GitLab finds a test case's file in the JUnit XML's
    ``system-out`` (the path relative to the job's folder, where GitLab looks for it among the
    job's artifacts; an absolute path when the file is outside it)."""
    p = Path(path).resolve()
    try:
        p = p.relative_to(Path.cwd().resolve())
    except ValueError:
        pass
    return f"[[ATTACHMENT|{p.as_posix()}]]"


def write_junit(report: CheckReport, path: Union[str, Path]) -> Path:
    """JUnit XML (one ``testsuite`` per spec, one ``testcase`` per assertion, one per failed
    run), written under a temporary name and renamed."""
    import xml.etree.ElementTree as ET

    path = Path(path)
    spec = report.spec
    suite = ET.Element("testsuite", name=f"pza-cosim check {spec.name}",
                       tests=str(len(report.outcomes) + len(report.run_errors)),
                       failures=str(len(report.failed)),
                       errors=str(len(report.errors) + len(report.run_errors)),
                       skipped="0", time=f"{report.wall_time_s:.3f}",
                       timestamp=time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime()))
    props = ET.SubElement(suite, "properties")
    ET.SubElement(props, "property", name="spec", value=str(spec.path))
    ET.SubElement(props, "property", name="executor", value=report.executor)
    for run in report.run_errors:
        case = ET.SubElement(suite, "testcase", classname=f"{spec.name}.{run.system}",
                             name=f"{run.system}: run", time=f"{run.wall_time_s:.3f}")
        el = ET.SubElement(case, "error", message=f"run failed: {run.error}"[:1000])
        el.text = run.error
    for o in report.outcomes:
        a = o.assertion
        # its own evaluation, and its systems' runs only where it is the first assertion on
        # them (Outcome.time_s): the test cases add up to the suite, not to a multiple of it
        case = ET.SubElement(suite, "testcase", classname=f"{spec.name}.{a.systems[0]}",
                             name=a.name, time=f"{o.time_s:.3f}")
        if a.line is not None:
            case.set("file", str(spec.path))
            case.set("line", str(a.line))
        line = format_outcome(o)
        if o.status == "fail":
            el = ET.SubElement(case, "failure", message=line[:1000], type="AssertionError")
            el.text = line + "\n" + _run_details(report, a)
        elif o.status == "error":
            el = ET.SubElement(case, "error", message=line[:1000])
            el.text = o.detail
        out = ET.SubElement(case, "system-out")
        out.text = line + "\n" + _run_details(report, a)
        if o.plot is not None:  # GitLab shows it with the failed test case
            out.text += "\n" + attachment(o.plot)
    tree = ET.ElementTree(ET.Element("testsuites"))
    tree.getroot().append(suite)
    ET.indent(tree)
    with atomic_path(path) as tmp:  # a regular file only: never a device, FIFO or folder
        tree.write(tmp, encoding="utf-8", xml_declaration=True)
    return path


def _run_details(report: CheckReport, a: Assertion) -> str:
    lines = []
    for n in a.systems:
        r = report.runs.get(n)
        if r is None:
            continue
        s = report.spec.systems[n]
        what = f"{s.scenario}/{s.run}" if s.scenario else s.ssp
        lines.append(f"{n}: {what}, step {r.step:g} s, {r.algorithm}, verdict {r.verdict}, "
                     f"{r.wall_time_s:.2f} s" + (f", set {s.set}" if s.set else ""))
    return "\n".join(lines)
