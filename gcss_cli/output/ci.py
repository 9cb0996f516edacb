"""`gcss verify DIR…` for a CI pipeline: every folder's result as a JSON object and as
JUnit XML test cases (one per check), and the exit code of the whole call (the worst).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gcss_cli.errors import OutputError

PASS, FAIL, UNREADABLE = 0, 1, 2  # a folder's exit code, as `gcss verify DIR` alone gives it
LOAD_CASE = "read the folder"  # the JUnit test case of what kept a folder from being verified


@dataclass
class FolderResult:
    """One folder of `gcss verify`: its checks (`core.verify.Check`), the recomputed metrics
    (`files.metrics`), and what kept it from being verified or recorded (`error`, exit 2).
    """

    folder: Path
    checks: list[Any] = field(default_factory=list)
    error: str = ""
    metrics: dict[str, Any] = field(default_factory=dict)

    @property
    def exit_code(self) -> int:
        """0 every check passes, 1 one fails, 2 the folder could not be read or recorded."""
        if self.error:
            return UNREADABLE
        return PASS if all(c.passed for c in self.checks) else FAIL


def worst_exit_code(results: list[FolderResult]) -> int:
    """The exit code of a call over many folders: the worst of theirs (2 over 1 over 0)."""
    return max((r.exit_code for r in results), default=PASS)


def summary_line(results: list[FolderResult]) -> str:
    """'3 folders: 1 pass, 1 fails a check, 1 could not be verified'."""
    count = [sum(r.exit_code == code for r in results) for code in (PASS, FAIL, UNREADABLE)]
    return (f"{len(results)} folders: {count[PASS]} pass, {count[FAIL]} {'fails' if count[FAIL] == 1 else 'fail'} "
            f"a check, {count[UNREADABLE]} could not be verified")


def _number(v: float) -> float | None:
    """A float for strict JSON: None for NaN and ±inf (a check without a limit, say)."""
    v = float(v)
    return v if math.isfinite(v) else None


def _strict(v: Any) -> Any:
    """`v` (numbers, lists and dicts of them) with every float made strict JSON (`_number`)."""
    if isinstance(v, dict):
        return {k: _strict(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_strict(x) for x in v]
    return _number(v) if isinstance(v, float) else v


def as_json(r: FolderResult) -> dict[str, Any]:
    """A folder as one JSON object: folder, exit_code, passed, error, checks (name, passed,
    value, limit, detail) and metrics; non-finite numbers as null.
    """
    return {
        "folder": str(r.folder), "exit_code": r.exit_code, "passed": r.exit_code == PASS,
        "error": r.error or None,
        "checks": [{"name": c.name, "passed": bool(c.passed), "value": _number(c.value),
                    "limit": _number(c.limit), "detail": c.detail} for c in r.checks],
        "metrics": _strict(r.metrics),
    }


def junit_xml(results: list[FolderResult]) -> str:
    """JUnit XML: a <testsuite> per folder, a <testcase> per check (a <failure> when it fails,
    with its value, limit and detail); a folder that could not be read or recorded has a
    test case LOAD_CASE with an <error> (and its checks, where they were computed).
    """
    root = ET.Element("testsuites", name="gcss verify")
    totals = {"tests": 0, "failures": 0, "errors": 0}
    for r in results:
        suite = ET.SubElement(root, "testsuite", name=str(r.folder))
        classname = "gcss.verify." + str(r.folder).replace("/", ".").strip(".")
        if r.error:
            case = ET.SubElement(suite, "testcase", classname=classname, name=LOAD_CASE)
            ET.SubElement(case, "error", message=r.error).text = r.error
        for c in r.checks:
            case = ET.SubElement(suite, "testcase", classname=classname, name=c.name)
            if not c.passed:
                text = f"value {c.value:g}, limit {c.limit:g}: {c.detail}"
                ET.SubElement(case, "failure", message=text).text = text
        counts = {"tests": len(r.checks) + bool(r.error), "failures": sum(not c.passed for c in r.checks),
                  "errors": int(bool(r.error))}
        for key, n in counts.items():
            suite.set(key, str(n))
            totals[key] += n
    for key, n in totals.items():
        root.set(key, str(n))
    ET.indent(root)
    return ET.tostring(root, encoding="unicode", xml_declaration=True) + "\n"


def write_junit(results: list[FolderResult], path: Path) -> None:
    """Write `junit_xml(results)` to `path`; `OutputError` (exit 2) when it cannot be written."""
    try:
        Path(path).write_text(junit_xml(results), encoding="utf-8")
    except OSError as e:
        raise OutputError(f"cannot write the JUnit report: {e.strerror or e}", file=path, field="--junit") from e
