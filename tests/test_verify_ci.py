"""`gcss verify` for CI (issue 34): many folders in one call, -q, --json, --junit, and a
report.json it may not write."""

from __future__ import annotations

import json
import os
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from tests.conftest import invoke
from tests.test_outputs_safety import _edit_joint, write


@pytest.fixture(scope="module")
def template(tmp_path_factory):
    """One complete output folder of a small task, copied by each test."""
    from typer.testing import CliRunner

    tmp = tmp_path_factory.mktemp("verify")
    out = tmp / "out"
    r = invoke(CliRunner(), "optimize", write(tmp), "-o", out, "--no-plots", "--no-recording", "-q")
    assert r.exit_code == 0, r.stdout + r.stderr
    return out


def copy(template: Path, to: Path) -> Path:
    shutil.copytree(template, to)
    return to


def partials(folder: Path) -> list[str]:
    return [p.name for p in folder.iterdir() if ".tmp-" in p.name]


def test_read_only_report_is_exit_2_and_kept(template, tmp_path, runner):
    out = copy(template, tmp_path / "out")
    report = out / "report.json"
    before = report.read_bytes()
    report.chmod(0o444)
    r = invoke(runner, "verify", out)
    assert r.exit_code == 2, r.stdout + r.stderr
    assert "report.json" in r.stderr and "read-only" in r.stderr and "Traceback" not in r.stderr
    assert report.read_bytes() == before and (report.stat().st_mode & 0o777) == 0o444
    assert partials(out) == []


def test_report_that_cannot_be_written_is_exit_2_and_leaves_no_temp_file(template, tmp_path, runner, monkeypatch):
    from gcss_cli.output import files

    out = copy(template, tmp_path / "out")

    def denied(src, dst):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(files.os, "replace", denied)
    r = invoke(runner, "verify", out)
    assert r.exit_code == 2, r.stdout + r.stderr
    assert "report.json" in r.stderr and "Permission denied" in r.stderr and "Traceback" not in r.stderr
    assert partials(out) == []


def test_quiet_prints_the_verdict_line_only(template, tmp_path, runner):
    out = copy(template, tmp_path / "out")
    r = invoke(runner, "verify", out, "-q")
    assert r.exit_code == 0, r.stdout + r.stderr
    assert r.stdout.splitlines() == [f"PASS: {out}"]


def test_many_folders_json_and_junit(template, tmp_path, runner):
    """a passes, b fails a check, c is missing: exit 2 (the worst), a summary, one JSON object
    per folder, and JUnit XML that xml.etree reads back with one test case per check per folder."""
    a = copy(template, tmp_path / "a")
    b = copy(template, tmp_path / "b")
    _edit_joint(b)
    c = tmp_path / "c"
    xml = tmp_path / "r.xml"
    r = invoke(runner, "verify", a, b, c, "--junit", xml, "-q")
    assert r.exit_code == 2, r.stdout + r.stderr
    assert r.stdout.splitlines()[-1] == "3 folders: 1 pass, 1 fails a check, 1 could not be verified"
    checks = {f: json.loads((f / "report.json").read_text())["checks"] for f in (a, b)}  # as verify recorded them
    suites = {s.get("name"): s for s in ET.parse(xml).getroot().iter("testsuite")}
    assert set(suites) == {str(a), str(b), str(c)}
    for f in (a, b):
        cases = suites[str(f)].findall("testcase")
        assert [case.get("name") for case in cases] == [ch["name"] for ch in checks[f]]
        failed = {case.get("name") for case in cases if case.find("failure") is not None}
        assert failed == {ch["name"] for ch in checks[f] if not ch["passed"]}
    assert not any(case.find("failure") is not None for case in suites[str(a)].iter("testcase"))
    assert "position_error_m" in {case.get("name") for case in suites[str(b)].iter("testcase")
                                  if case.find("failure") is not None}
    assert [e.find("error") is not None for e in suites[str(c)].findall("testcase")] == [True]

    r = invoke(runner, "verify", a, b, "--json")
    assert r.exit_code == 1, r.stdout + r.stderr
    objects = json.loads(r.stdout)  # stdout is the JSON alone
    assert [o["folder"] for o in objects] == [str(a), str(b)] and [o["exit_code"] for o in objects] == [0, 1]
    for o, f in zip(objects, (a, b)):
        recorded = json.loads((f / "report.json").read_text())["checks"]
        assert [(ch["name"], ch["passed"], ch["value"], ch["limit"]) for ch in o["checks"]] == \
               [(ch["name"], ch["passed"], ch["value"], ch["limit"]) for ch in recorded]
        assert o["metrics"] == json.loads((f / "report.json").read_text())["metrics"]["verified"]


def test_unwritable_junit_file_is_exit_2(template, tmp_path, runner):
    out = copy(template, tmp_path / "out")
    r = invoke(runner, "verify", out, "--junit", tmp_path / "no" / "such" / "r.xml")
    assert r.exit_code == 2 and "--junit" in r.stderr and "Traceback" not in r.stderr
    assert os.listdir(out) == os.listdir(template)


def test_a_what_if_task_leaves_the_report_as_it_is(template, tmp_path, runner):
    """`--task OTHER.yaml` checks the folder's joints against another task (a stricter
    threshold here, which they fail); the folder's record stays its own task's, and the
    console says so. The folder's own task.yaml given as --task records as usual."""
    import yaml

    out = copy(template, tmp_path / "out")
    report = out / "report.json"
    before = report.read_bytes()
    other = yaml.safe_load((out / "task.yaml").read_text())
    other.setdefault("verify", {})["max_axis_error_deg"] = 1e-12
    (tmp_path / "other.yaml").write_text(yaml.safe_dump(other))
    r = invoke(runner, "verify", out, "--task", tmp_path / "other.yaml")
    assert r.exit_code == 1, r.stdout + r.stderr
    assert report.read_bytes() == before and "left as it is" in " ".join(r.stdout.split())
    same = tmp_path / "same.yaml"
    same.write_bytes((out / "task.yaml").read_bytes())
    r = invoke(runner, "verify", out, "--task", same)
    assert r.exit_code == 0, r.stdout + r.stderr
    assert "verified" in json.loads(report.read_text())["metrics"]
