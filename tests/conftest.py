"""Shared fixtures: the real pipeline on small copies of the example tasks."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
TASKS = ROOT / "tasks"


def write_task(folder: Path, base: str, name: str | None = None, **changes) -> Path:
    """Copy tasks/<base>.yaml into `folder`, with dotted-key changes ("trajectory.samples": 20).
    The copy runs one global search unless the changes say how many (`solver.searches`):
    the tests that use it do not depend on how many run, and each costs as much again
    (the example files themselves run as they are, two, in tests/test_cli.py)."""
    data = yaml.safe_load((TASKS / f"{base}.yaml").read_text())
    # files named relative to the task (a URDF, a CSV path) stay where the copy finds them
    for section, key in (("robot", "urdf"), ("trajectory", "file")):
        if key in data.get(section, {}):
            data[section][key] = str(TASKS / data[section][key])
    for key, value in changes.items():
        node = data
        *parents, last = key.split(".")
        for p in parents:
            node = node.setdefault(p, {})
        if value is None:
            node.pop(last, None)
        else:
            node[last] = value
    if isinstance(data.get("solver", {}), dict):
        data.setdefault("solver", {}).setdefault("searches", 1)
    path = folder / f"{name or base}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.fixture
def runner():
    from typer.testing import CliRunner

    return CliRunner()


def invoke(runner, *args):
    from gcss_cli.cli.app import app

    return runner.invoke(app, [str(a) for a in args], prog_name="gcss")


def pytest_collection_modifyitems(config, items):
    """Under `--dist loadgroup` (`make test`), the tests of a file that share a fixture
    the file defines with a wider scope than a test (a study, a simulation) stay on one
    worker, so it is built once; every other test goes to whichever worker is free."""
    for item in items:
        info = getattr(item, "_fixtureinfo", None)
        module = item.nodeid.split("::")[0]
        if info is not None and any(d.scope != "function" and d.baseid == module
                                    for defs in info.name2fixturedefs.values() for d in defs):
            item.add_marker(pytest.mark.xdist_group(module))
