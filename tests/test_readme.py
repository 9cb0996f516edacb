"""The README as a user reads it: its Python example runs, its links lead somewhere, it stays short."""

from __future__ import annotations

import re

import numpy as np

from tests.conftest import ROOT

README = (ROOT / "README.md").read_text(encoding="utf-8")


def test_readme_python_example_runs(tmp_path, monkeypatch, capsys):
    blocks = re.findall(r"```python\n(.*?)```", README, flags=re.DOTALL)
    assert blocks, "the README has no Python example"
    monkeypatch.chdir(tmp_path)  # the example writes out/… relative to the working folder
    scope: dict = {}
    exec(compile(blocks[0], "README.md", "exec"), scope)  # noqa: S102 - the README's own example
    run = scope["run"]
    assert run.passed
    assert run.q.shape == (20, len(run.joint_names))
    assert np.all(run.axis_error_deg <= 1.0)
    written = tmp_path / "out" / "bolt-from-python"
    rows = (written / "joints.csv").read_text().splitlines()
    assert rows[0] == "t," + ",".join(run.joint_names) and len(rows) == 21
    np.testing.assert_array_equal(np.array([r.split(",") for r in rows[1:]], float)[:, 1:], run.q)
    assert "True" in capsys.readouterr().out


def test_readme_links_and_size():
    assert len(README.encode("utf-8")) <= 12 * 1024
    for target in re.findall(r"\]\(([^)#]+)\)", README):
        if not target.startswith("http"):
            assert (ROOT / target).exists(), target


def test_readme_task_file_is_valid(tmp_path, runner):
    """The README's task file passes `gcss validate`, and it is the bolt example's own task."""
    import yaml

    from tests.conftest import TASKS, invoke

    text = re.findall(r"```yaml\n(.*?)```", README, flags=re.DOTALL)[0]
    path = tmp_path / "readme_task.yaml"
    path.write_text(text)
    r = invoke(runner, "validate", path)
    assert r.exit_code == 0, r.stdout + r.stderr
    shown, shipped = yaml.safe_load(text), yaml.safe_load((TASKS / "bolt_pulling.yaml").read_text())
    for section in ("trajectory", "constraints", "stiffness"):
        assert shown[section] == shipped[section], section
