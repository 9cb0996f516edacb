"""The command line end to end: every example task optimised and verified; honest failures."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from gcss_cli.diagnose.hints import VELOCITY_BINDS
from tests.conftest import TASKS, invoke, write_task

EXAMPLES = sorted(p.stem for p in TASKS.glob("*.yaml"))


def _example(name: str):
    """The example as a parameter; one with a stage after the trajectory method (a controller
    rerun, a Kj schedule: 6-8 s each) runs in the slow tier."""
    task = yaml.safe_load((TASKS / f"{name}.yaml").read_text())
    extra = "controller" in task or "schedule" in task.get("stiffness", {})
    return pytest.param(name, marks=pytest.mark.slow) if extra else name


@pytest.mark.parametrize("name", [_example(n) for n in EXAMPLES])
def test_every_example_task_runs_and_verifies(tmp_path, runner, name):
    task = write_task(tmp_path, name, simulate=None)  # as shipped
    out = tmp_path / "out"
    r = invoke(runner, "optimize", task, "-o", out, "--no-plots", "--no-recording")
    assert r.exit_code == 0, r.stdout + r.stderr
    for f in ("task.yaml", "joints.csv", "stiffness.csv", "result.npz", "report.json"):
        assert (out / f).exists(), f
    rep = json.loads((out / "report.json").read_text())
    assert set(rep["timings_s"]) >= {"resolve", "baseline", "initial_stiffness", "optimize", "verify", "write", "total"}
    assert rep["passed"] is True
    v = invoke(runner, "verify", out)
    assert v.exit_code == 0, v.stdout + v.stderr
    res = np.load(out / "result.npz")
    assert res["q"].shape == (len(res["t"]), len(res["joint_names"]))
    # with stiffness.active the task is met by the total stiffness (passive + active)
    err = res["active_total_axis_error_deg"] if "active_total_axis_error_deg" in res else res["axis_error_deg"]
    assert err.max() <= rep["checks"][0]["limit"]
    _clear_recomputed(task, out)


def _clear_recomputed(task, out):
    """No link closer than the scene's margin to the mounting plane or to another link
    (the SRDF's pairs) at any waypoint, nor at every 10th controller sample, from the written
    joints alone with the collision meshes as they are (tests/clearance_recompute.py)."""
    from gcss_cli.api.pipeline import load_and_resolve
    from tests.clearance_recompute import mesh_clearance

    _, _, resolved = load_and_resolve(task)
    if resolved.clearance is None:  # a URDF without collision geometry: nothing to check
        return
    arm, margin = resolved.arm, resolved.clearance.margin
    q = np.array([r.split(",") for r in (out / "joints.csv").read_text().splitlines()[1:]], dtype=float)[:, 1:]
    controller = out / "controller.csv"
    if controller.exists():
        rows = list(csv.reader(controller.read_text().splitlines()))
        cols = [rows[0].index(f"q_{j}") for j in arm.joint_names]
        q = np.vstack([q, np.array([[float(r[c]) for c in cols] for r in rows[1::10]])])
    plane, pairs = mesh_clearance(arm, q, arm.srdf_path)
    assert plane.min() >= margin - 1e-6 and pairs.min() >= margin - 1e-6


def test_bolt_pulling_numbers_recomputed_independently(tmp_path, runner):
    """< 0.1° over the whole path, pose to 1e-6, baseline tens of degrees — from joints.csv alone."""
    import pinocchio as pin

    from gcss_cli.model.robots import load_arm

    out = tmp_path / "bolt"
    r = invoke(runner, "optimize", TASKS / "bolt_pulling.yaml", "-o", out, "--no-plots", "--no-recording")
    assert r.exit_code == 0, r.stdout + r.stderr
    rows = list(csv.reader((out / "joints.csv").read_text().splitlines()))
    q = np.array(rows[1:], dtype=float)[:, 1:]
    arm = load_arm("panda")
    model, data = arm.model, arm.model.createData()
    fid = model.getFrameId("panda_hand_tcp")
    kj = np.array([1200, 20, 1200, 20, 250, 20, 20], float)
    start, end = np.array([0.45, -0.20, 0.30]), np.array([0.45, 0.20, 0.30])
    rot_d = pin.rpy.rpyToMatrix(np.pi, 0, 0)
    for i, qi in enumerate(q):
        qp = np.concatenate([qi, [0.0, 0.0]])[: model.nq]
        pin.framesForwardKinematics(model, data, qp)
        target = start + (end - start) * i / (len(q) - 1)
        np.testing.assert_allclose(data.oMf[fid].translation, target, atol=1e-6)
        err = pin.log3(rot_d.T @ data.oMf[fid].rotation)
        assert np.abs(err[:2]).max() < 1e-6
        j = pin.computeFrameJacobian(model, data, qp, fid, pin.LOCAL_WORLD_ALIGNED)[:2, :7]
        _, v = np.linalg.eigh(j @ np.diag(1 / kj) @ j.T)
        major = v[:, 0]
        assert np.degrees(np.arcsin(min(1.0, abs(major[0])))) < 0.1  # angle to the y axis
    base = np.load(out / "result.npz")["baseline_axis_error_deg"]
    assert base.max() > 20.0


def test_hand_edited_joint_file_fails_verify(tmp_path, runner):
    task = write_task(tmp_path, "bolt_pulling", **{"trajectory.samples": 20, "simulate": None})
    out = tmp_path / "out"
    assert invoke(runner, "optimize", task, "-o", out, "--no-plots", "--no-recording").exit_code == 0
    lines = (out / "joints.csv").read_text().splitlines()
    cells = lines[8].split(",")
    cells[3] = repr(float(cells[3]) + 0.02)
    lines[8] = ",".join(cells)
    (out / "joints.csv").write_text("\n".join(lines) + "\n")
    r = invoke(runner, "verify", out)
    assert r.exit_code == 1
    assert "position_error_m" in r.stdout
    assert json.loads((out / "report.json").read_text())["passed"] is False


def test_perpendicular_with_the_along_kj_is_reported_honestly(tmp_path, runner):
    task = write_task(tmp_path, "bolt_pulling", "infeasible", **{"stiffness.mode": "perpendicular",
                                                                  "trajectory.samples": 20, "simulate": None,
                                                                  "verify.max_axis_error_deg": 1.0})
    out = tmp_path / "out"
    r = invoke(runner, "optimize", task, "-o", out, "--no-plots", "--no-recording")
    assert r.exit_code == 1, r.stdout + r.stderr
    assert "axis error above 1°" in r.stdout and "worst" in r.stdout and "over" in r.stdout
    assert "joint_bounds" in r.stdout  # the hint to run the initial-stiffness stage
    assert (out / "joints.csv").exists() and (out / "report.json").exists()
    rep = json.loads((out / "report.json").read_text())
    assert rep["passed"] is False and rep["metrics"]["optimized"]["axis_error_deg"]["max"] > 1.0
    # the joints run at their velocity limit, but every waypoint that misses misses alone too
    # (the robot and Kj, not the trajectory): no duration hint, which would not help
    ratio = next(c for c in rep["checks"] if c["name"] == "joint_step_ratio")["value"]
    assert ratio >= VELOCITY_BINDS and rep["reachable"]["waypoints_limited_by_trajectory"] == 0
    assert "trajectory.duration" not in r.stdout
    # report.json keeps the hints the console words (`diagnose.hints`); following the Kj hint,
    # with the bounds it names, passes
    kj = next(h for h in rep["hints"] if h["kind"] == "kj_fixed")
    assert kj["key"] == "stiffness.joint_bounds" and kj["facts"]["suggested_bounds"] == [20.0, 1200.0]
    data = yaml.safe_load(Path(task).read_text())
    del data["stiffness"]["joint"]
    data["stiffness"]["joint_bounds"] = kj["facts"]["suggested_bounds"]
    Path(task).write_text(yaml.safe_dump(data))
    again = invoke(runner, "optimize", task, "-o", tmp_path / "again", "--no-plots", "--no-recording")
    assert again.exit_code == 0, again.stdout + again.stderr


def test_no_duration_hint_when_untimed(tmp_path, runner):
    task = write_task(tmp_path, "bolt_pulling", "untimed", **{"stiffness.mode": "perpendicular",
                                                               "trajectory.samples": 20, "trajectory.duration": None,
                                                               "simulate": None})
    r = invoke(runner, "optimize", task, "-o", tmp_path / "out", "--no-plots", "--no-recording")
    assert r.exit_code == 1, r.stdout + r.stderr
    assert "joint_bounds" in r.stdout and "trajectory.duration" not in r.stdout


def test_six_dof_arm_with_five_constraints_is_reported_honestly(tmp_path, runner):
    task = write_task(tmp_path, "ur5_wiping", "ur5_five", **{"constraints.pose": ["x", "y", "z", "rx", "ry"],
                                                            "trajectory.orientation": {"rpy_deg": [180, 0, 0]},
                                                            "trajectory.samples": 15, "simulate": None,
                                                            "stiffness.joint_bounds": None,
                                                            "stiffness.joint": [800, 200, 800, 60, 60, 20],
                                                            "verify.max_axis_error_deg": 0.5})
    out = tmp_path / "out"
    r = invoke(runner, "optimize", task, "-o", out, "--no-plots", "--no-recording")
    assert r.exit_code == 1, r.stdout + r.stderr
    assert "axis error above" in r.stdout and "worst" in r.stdout
    assert "each waypoint alone can reach" in r.stdout
    assert (out / "report.json").exists() and (out / "joints.csv").exists()


def test_help_names_the_commands(runner):
    r = invoke(runner, "--help")
    assert r.exit_code == 0
    for cmd in ("optimize", "verify", "validate"):
        assert cmd in r.stdout


def test_reachable_summary_counts_what_limits_each_waypoint():
    """Hand-made case, threshold 1°: the bound above it → robot and Kj; the bound below it →
    the trajectory; a robot-limited waypoint far above its own bound counts for both."""
    import numpy as np

    from gcss_cli.output.files import reachable_summary

    err = np.array([0.5, 5.0, 30.0, 3.0, 12.0])
    bound = np.array([0.0, 0.2, 10.0, 2.5, 11.5])
    rs = reachable_summary(err, bound, 1.0)
    assert rs["waypoints_limited_by_trajectory"] == 1  # waypoint 1
    assert rs["waypoints_limited_by_robot_and_kj"] == 3  # waypoints 2, 3, 4
    assert rs["waypoints_robot_limited_and_above_bound"] == 1  # waypoint 2: 20° above its bound
    assert abs(rs["gap_mean_deg"] - np.mean(err - bound)) < 1e-12


def test_pose_shortfall_names_the_waypoints_that_lose_the_pose():
    import numpy as np

    from gcss_cli.cli.summary import pose_shortfall
    from gcss_cli.core.evaluate import Evaluation

    ev = Evaluation.__new__(Evaluation)
    ev.held_position_error_m = np.array([0.0, 2e-4, 3e-4, 0.0, 0.0, 5e-2])
    ev.held_rotation_error_rad = np.array([0.0, 0.0, 0.0, 0.0, 2e-3, 0.0])
    text = pose_shortfall(ev, 1e-4, 1e-3)
    assert "at 4 waypoints (1–2, 4–5)" in text and "0.05 m" in text
    ev.held_position_error_m = np.zeros(6)
    ev.held_rotation_error_rad = np.zeros(6)
    assert pose_shortfall(ev, 1e-4, 1e-3) == ""


def test_validate_runs_the_reach_check(tmp_path, runner):
    """`validate` finds what `optimize` would: a line whose far end IK cannot reach (exit 2)."""
    from tests.test_task_errors import base_task

    data = base_task()
    data["trajectory"].update(end=[0.95, 0.0, 0.3], samples=10)
    path = tmp_path / "far.yaml"
    path.write_text(yaml.safe_dump(data))
    r = invoke(runner, "validate", path)
    assert r.exit_code == 2, r.stdout + r.stderr
    text = " ".join(r.stderr.split())
    assert "trajectory: 3 of 10 waypoints cannot be reached" in text and "waypoint(s) 7–9" in text, text


def test_validate_prints_where_the_end_effector_is_at_q0(tmp_path, runner):
    """The printed q0 position and the path's distances, recomputed with plain Pinocchio."""
    import re

    import pinocchio as pin

    from gcss_cli.model.robots import load_arm

    r = invoke(runner, "validate", TASKS / "bolt_pulling.yaml")
    assert r.exit_code == 0, r.stdout + r.stderr
    text = " ".join(r.stdout.split())
    found = re.search(r"end effector at q0: \[([^\]]*)\] m; the path starts ([0-9.]+) m from it and is at most "
                      r"([0-9.]+) m from it \(waypoint (\d+)\)", text)
    assert found, text
    arm = load_arm("panda")
    model, data = arm.model, arm.model.createData()
    q0 = np.array(yaml.safe_load((TASKS / "bolt_pulling.yaml").read_text())["robot"]["q0"])
    pin.framesForwardKinematics(model, data, q0)
    at_q0 = data.oMf[model.getFrameId("panda_hand_tcp")].translation
    np.testing.assert_allclose([float(v) for v in found.group(1).split(",")], at_q0, atol=6e-4)
    start, end = np.array([0.45, -0.20, 0.30]), np.array([0.45, 0.20, 0.30])
    assert abs(float(found.group(2)) - np.linalg.norm(start - at_q0)) < 6e-4
    far = max(np.linalg.norm(start - at_q0), np.linalg.norm(end - at_q0))
    assert abs(float(found.group(3)) - far) < 6e-4
    assert "IK from q0 reaches all 100 waypoints" in text


def test_quiet_prints_one_line(tmp_path, runner):
    from tests.test_task_errors import base_task

    data = base_task()
    data["solver"] = {"strategy": "greedy"}
    ok = tmp_path / "ok.yaml"
    ok.write_text(yaml.safe_dump(data))
    r = invoke(runner, "optimize", ok, "-o", tmp_path / "ok", "--no-plots", "--no-recording", "-q")
    assert r.exit_code == 0, r.stdout + r.stderr
    assert len(r.stdout.strip().splitlines()) == 1 and r.stdout.startswith("PASS")
    data["stiffness"]["mode"] = "perpendicular"  # with the along Kj: infeasible
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(data))
    r = invoke(runner, "optimize", bad, "-o", tmp_path / "bad", "--no-plots", "--no-recording", "-q")
    assert r.exit_code == 1, r.stdout + r.stderr
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("FAIL") and "axis error above" in lines[0], r.stdout
    assert str(tmp_path / "bad") in lines[0]
