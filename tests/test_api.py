"""The public API (`import gcss_cli`): what the CLI itself uses, usable without files."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

import gcss_cli
from tests.conftest import TASKS


def test_all_names_exist():
    for name in gcss_cli.__all__:
        assert hasattr(gcss_cli, name), name


def test_a_mapping_gives_the_same_joints_as_the_file():
    path = TASKS / "bolt_pulling.yaml"
    raw = yaml.safe_load(path.read_text())
    raw["trajectory"]["samples"] = 20
    a = gcss_cli.optimize_task(raw, base_dir=TASKS)
    b = gcss_cli.optimize_task(gcss_cli.task_from_dict(raw), base_dir=TASKS)
    np.testing.assert_array_equal(a.q, b.q)
    assert a.q.shape == (20, 7) and a.axis_error_deg.shape == (20,) and len(a.joint_names) == 7
    assert a.passed and a.timings_s["total"] >= a.timings_s["optimize"]


def test_verify_trajectory_recomputes_and_catches_a_moved_joint():
    raw = yaml.safe_load((TASKS / "bolt_pulling.yaml").read_text())
    raw["trajectory"]["samples"] = 20
    r = gcss_cli.optimize_task(raw, base_dir=TASKS)
    ok = gcss_cli.verify_trajectory(raw, r.q, base_dir=TASKS)
    assert ok.passed
    np.testing.assert_allclose(ok.evaluation.axis_error_deg, r.axis_error_deg, atol=1e-12)
    q = r.q.copy()
    q[10, 1] += 0.02  # the pose is no longer held there
    bad = gcss_cli.verify_trajectory(raw, q, base_dir=TASKS)
    assert not bad.passed and not next(c for c in bad.checks if c.name == "position_error_m").passed


def test_bad_input_raises_the_packages_error_naming_the_field():
    raw = yaml.safe_load((TASKS / "bolt_pulling.yaml").read_text())
    raw["stiffness"]["alpha"] = 0.5
    with pytest.raises(gcss_cli.TaskError) as e:
        gcss_cli.optimize_task(raw)
    assert any(p.field == "stiffness.alpha" for p in e.value.problems)
    with pytest.raises(gcss_cli.GcssError, match="waypoints"):
        gcss_cli.verify_trajectory(TASKS / "bolt_pulling.yaml", np.zeros((3, 7)))
