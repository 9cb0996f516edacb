"""The controller stage: controller.csv recomputed independently (finite differences of q,
Pinocchio forward kinematics), limits, the between-waypoint pose check, the duration that
fits, `gcss verify` on it and the ROS 2 export read back."""

from __future__ import annotations

import csv
import json
import re

import numpy as np
import pytest

from tests.conftest import invoke, write_task

# libfranka include/franka/rate_limiting.h, kMaxJointAcceleration [rad/s²]; typed here, not imported
PANDA_ACCELERATION = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
PANDA_JERK = np.array([7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0])  # kMaxJointJerk [rad/s³]
BOLT_START, BOLT_END = np.array([0.45, -0.20, 0.30]), np.array([0.45, 0.20, 0.30])


def _bolt(tmp_path, name, timed: bool, samples: int = 20, **changes):
    """The bolt example, small: `samples` waypoints, the greedy sweep (its quality is not
    tested here, so the axis threshold is loose), and `controller: {}` (every default)."""
    return write_task(tmp_path, "bolt_pulling", name, **{
        "simulate": None, "trajectory.samples": samples, "trajectory.duration": 6.0 if timed else None,
        "solver.strategy": "greedy", "verify.max_axis_error_deg": 90, "controller": {}, **changes})


def _read(path):
    rows = list(csv.reader(path.read_text().splitlines()))
    return rows[0], np.array(rows[1:], dtype=float)


def _columns(header, data, prefix):
    return data[:, [k for k, h in enumerate(header) if h.startswith(prefix)]]


@pytest.mark.slow  # a controller rerun of the example (4-6 s); tests/test_active.py plays one in the fast tier
@pytest.mark.parametrize("timed", [False, True], ids=["example-untimed", "timed"])
def test_controller_csv_recomputed_independently(tmp_path, runner, timed):
    """1 kHz; q̇ and q̈ are the derivatives of q; recomputed from q alone (finite differences at
    1 kHz, the rest state held before the first and after the last sample), velocity,
    acceleration and jerk stay within the URDF velocity and libfranka's acceleration and jerk
    limits (FD tolerance 2 % / 5 %); it starts at q0 and ends at the last waypoint at rest with
    q̈ = 0, passes through every waypoint of joints.csv, and the end effector stays on the bolt
    line, pointing down, between waypoints (Pinocchio FK, verify's thresholds). Untimed: the
    project's example, tasks/bolt_pulling_controller.yaml, as it is (its axis error ≤ 0.1°)."""
    import pinocchio as pin

    from gcss_cli.model.robots import load_arm
    from tests.conftest import ROOT

    out = tmp_path / "out"
    task = _bolt(tmp_path, "bolt", timed) if timed else ROOT / "tasks" / "bolt_pulling_controller.yaml"
    r = invoke(runner, "optimize", task, "-o", out, "--no-plots", "--no-recording")
    assert r.exit_code == 0, r.stdout + r.stderr
    header, d = _read(out / "controller.csv")
    t, phase = d[:, 0], d[:, 1]
    q, qd, qdd = _columns(header, d, "q_"), _columns(header, d, "qd_"), _columns(header, d, "qdd_")
    assert q.shape[1] == qd.shape[1] == qdd.shape[1] == 7
    assert np.allclose(np.diff(t), 1e-3, rtol=0, atol=1e-12)

    # derivatives, by the trapezoid rule over each 1 ms step: q̇ integrates to q and q̈ to q̇ (q̈
    # is continuous with |q⃛| ≤ j: the rule's error is at most dt²/8 times a jump of q⃛, ≤ 2j)
    dt = 1e-3
    res_q = np.abs(np.diff(q, axis=0) - 0.5 * dt * (qd[1:] + qd[:-1])).max(axis=1)
    assert res_q.max() < 1e-5
    res_qd = np.abs(np.diff(qd, axis=0) - 0.5 * dt * (qdd[1:] + qdd[:-1])).max(axis=1)
    assert np.all(res_qd <= dt**2 / 4 * PANDA_JERK.max())

    arm = load_arm("panda")
    ext = np.vstack([q[:1]] * 3 + [q] + [q[-1:]] * 3)  # at rest before and after
    v_fd = np.diff(ext, axis=0) / dt
    a_fd = np.diff(v_fd, axis=0) / dt
    j_fd = np.diff(a_fd, axis=0) / dt
    assert np.all(np.abs(v_fd) <= arm.velocity_limit * 1.02)
    assert np.all(np.abs(a_fd) <= PANDA_ACCELERATION * 1.02)
    assert np.all(np.abs(j_fd) <= PANDA_JERK * 1.05)
    assert np.all(np.abs(qd) <= arm.velocity_limit * (1 + 1e-6))
    assert np.all(np.abs(qdd) <= PANDA_ACCELERATION * (1 + 1e-6))
    assert np.abs(qdd[[0, -1]]).max() < 1e-6 and np.abs(qd[[0, -1]]).max() < 1e-6  # at rest, no q̈ step
    if not timed:
        assert np.abs(_columns(header, d, "axis_error_deg")[phase != 0]).max() <= 0.1

    rep = json.loads((out / "report.json").read_text())
    q0 = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785])
    _, joints = _read(out / "joints.csv")
    wp = joints[:, 1:]
    assert np.allclose(q[0], q0, atol=1e-12) and np.abs(qd[0]).max() < 1e-9
    assert np.allclose(q[-1], wp[-1], atol=1e-9)
    assert phase[0] == 0 and phase[-1] != 0  # approach first, marked
    # through every waypoint: the sample nearest each waypoint's time is as far from it as its
    # velocity and the acceleration limit allow over that time (at most half a period)
    for k, tk in enumerate(rep["controller"]["waypoint_times_s"]):
        m = int(np.argmin(np.abs(t - tk)))
        h = abs(t[m] - tk)
        assert h <= 0.5e-3 + 1e-12
        assert np.all(np.abs(q[m] - wp[k]) <= np.abs(qd[m]) * h + 0.5 * PANDA_ACCELERATION * h**2 + 1e-9)
    if timed:  # the task's 6 s between the first and last waypoint, plus the ramps from/to rest
        times = rep["controller"]["waypoint_times_s"]
        assert times[-1] - times[0] >= 6.0

    model, data = arm.model, arm.model.createData()
    fid = model.getFrameId("panda_hand_tcp")
    line = (BOLT_END - BOLT_START) / np.linalg.norm(BOLT_END - BOLT_START)
    worst_off, worst_tilt = 0.0, 0.0
    for m in np.flatnonzero(phase != 0)[::5]:
        pin.framesForwardKinematics(model, data, arm.to_pin(q[m]))
        oMf = data.oMf[fid]
        rel = oMf.translation - BOLT_START
        worst_off = max(worst_off, float(np.linalg.norm(rel - rel.dot(line) * line)))
        worst_tilt = max(worst_tilt, float(np.arccos(np.clip(-oMf.rotation[2, 2], -1, 1))))
    assert worst_off <= 1e-4  # verify.max_position_error_m
    assert worst_tilt <= 1e-3 * np.sqrt(2)  # rx and ry each within verify.max_orientation_error_rad
    checks = {c["name"]: c for c in rep["checks"]}
    assert checks["controller_position_error_m"]["value"] >= worst_off - 1e-12

    v = invoke(runner, "verify", out)
    assert v.exit_code == 0, v.stdout + v.stderr


@pytest.mark.slow
def test_sparse_waypoints_are_held_on_the_path_between_them(tmp_path, runner):
    """6 waypoints on the 40 cm bolt line: the joint spline alone leaves the line between them
    (millimetres); the played trajectory is on the line and pointing down at every sample,
    recomputed from controller.csv by Pinocchio's forward kinematics, within the limits."""
    import pinocchio as pin

    from gcss_cli.control.limits import ControllerSettings
    from gcss_cli.control.planning import plan
    from gcss_cli.model.robots import load_arm

    out = tmp_path / "out"
    r = invoke(runner, "optimize", _bolt(tmp_path, "sparse", False, samples=6), "-o", out, "--no-plots",
               "--no-recording")
    assert r.exit_code == 0, r.stdout + r.stderr
    header, d = _read(out / "controller.csv")
    q, phase = _columns(header, d, "q_"), d[:, 1]
    arm = load_arm("panda")
    model, data = arm.model, arm.model.createData()
    fid = model.getFrameId("panda_hand_tcp")
    line = (BOLT_END - BOLT_START) / np.linalg.norm(BOLT_END - BOLT_START)
    off, tilt = [], []
    for m in np.flatnonzero(phase != 0)[::7]:
        pin.framesForwardKinematics(model, data, arm.to_pin(q[m]))
        rel = data.oMf[fid].translation - BOLT_START
        off.append(float(np.linalg.norm(rel - rel.dot(line) * line)))
        tilt.append(float(np.arccos(np.clip(-data.oMf[fid].rotation[2, 2], -1, 1))))
    assert max(off) <= 1e-4 and max(tilt) <= 1e-3 * np.sqrt(2)
    rep = json.loads((out / "report.json").read_text())
    checks = {c["name"]: c for c in rep["checks"]}
    assert checks["controller_position_error_m"]["passed"] and checks["controller_acceleration"]["passed"]
    # what it corrects: the spline through the same waypoints, unheld, leaves the line
    joints = _read(out / "joints.csv")[1][:, 1:]
    settings_q0 = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785])
    st = ControllerSettings(rate_hz=1000.0, velocity_limit=arm.velocity_limit, acceleration_limit=PANDA_ACCELERATION,
                            jerk_limit=PANDA_JERK, approach=False, rest_to_rest=True)
    raw = plan(np.linspace(0, 1, len(joints)), joints, False, settings_q0, st)
    spline_off = 0.0
    for m in range(0, len(raw.q), 7):
        pin.framesForwardKinematics(model, data, arm.to_pin(raw.q[m]))
        rel = data.oMf[fid].translation - BOLT_START
        spline_off = max(spline_off, float(np.linalg.norm(rel - rel.dot(line) * line)))
    assert spline_off > 1e-4


UR5_CIRCLE = """
name: ur5-circle
robot: {{name: ur5}}
trajectory: {{type: circle, center: [0.45, 0.10, 0.30], radius: 0.05, normal: [0, 0, 1], samples: 20,
             duration: {duration}}}
constraints: {{pose: [x, y, z, rx, ry, rz]}}
stiffness: {{mode: perpendicular, alpha: 5, space: xy, joint: [500, 500, 500, 500, 500, 500]}}
solver: {{strategy: greedy}}
verify: {{max_axis_error_deg: 90}}
controller: {{acceleration_limit: [4, 4, 4, 4, 4, 4], jerk_limit: [40, 40, 40, 40, 40, 40], approach: false}}
"""


@pytest.mark.slow
def test_too_short_duration_names_the_one_that_fits_and_that_one_passes(tmp_path, runner):
    """A full 5 cm circle in 1 s: the UR5 (6 components held, so the waypoints are the IK's)
    needs more than 4 rad/s² at the task's timing (the played motion may pass, ramping from rest
    slowly enough, but the waypoints do not keep the task's timing); the named duration passes."""
    task = tmp_path / "fast.yaml"
    task.write_text(UR5_CIRCLE.format(duration=1.0))
    r = invoke(runner, "optimize", task, "-o", tmp_path / "fast", "--no-plots", "--no-recording")
    assert r.exit_code == 1, r.stdout + r.stderr
    rep = json.loads((tmp_path / "fast" / "report.json").read_text())
    check = next(c for c in rep["checks"] if c["name"] == "controller_waypoint_timing")
    assert not check["passed"] and check["value"] > 1
    fits = float(re.search(r"trajectory\.duration of ([0-9.]+) s fits",
                           check["detail"]).group(1))
    # the export refuses the failing folder, naming the check, and writes it with --force
    e = invoke(runner, "export", tmp_path / "fast", "--ros2", tmp_path / "fast.mcap")
    assert e.exit_code == 1 and "controller_waypoint_timing" in e.stderr and "--force" in e.stderr
    assert not (tmp_path / "fast.mcap").exists()
    e = invoke(runner, "export", tmp_path / "fast", "--ros2", tmp_path / "fast.mcap", "--force")
    assert e.exit_code == 0 and (tmp_path / "fast.mcap").is_file(), e.stdout + e.stderr
    assert fits > 1.0
    task.write_text(UR5_CIRCLE.format(duration=fits))
    r = invoke(runner, "optimize", task, "-o", tmp_path / "fits", "--no-plots", "--no-recording")
    assert r.exit_code == 0, r.stdout + r.stderr
    header, d = _read(tmp_path / "fits" / "controller.csv")
    assert np.abs(_columns(header, d, "qdd_")).max() <= 4 * (1 + 1e-6)


@pytest.mark.slow
def test_ros2_export_reads_back_equal_to_controller_csv(tmp_path, runner):
    from gcss_cli.output.export_ros2 import read_mcap

    out = tmp_path / "out"
    r = invoke(runner, "optimize", _bolt(tmp_path, "bolt", True, samples=10), "-o", out, "--no-plots",
               "--no-recording")
    assert r.exit_code in (0, 1), r.stdout + r.stderr
    # 10 waypoints do not hold the pose between them: what is tested here is the file, so --force
    e = invoke(runner, "export", out, "--ros2", tmp_path / "bolt.mcap", "--force")
    assert e.exit_code == 0, e.stdout + e.stderr
    back = read_mcap(tmp_path / "bolt.mcap")
    header, d = _read(out / "controller.csv")
    assert back["joint_names"] == [f"panda_joint{k}" for k in range(1, 8)]
    assert np.array_equal(back["q"], _columns(header, d, "q_"))
    assert np.array_equal(back["qd"], _columns(header, d, "qd_"))
    assert np.array_equal(back["qdd"], _columns(header, d, "qdd_"))
    assert np.array_equal(back["states_q"], _columns(header, d, "q_"))
    assert np.array_equal(back["states_qd"], _columns(header, d, "qd_"))
    assert np.abs(back["t"] - d[:, 0]).max() <= 1e-9  # ROS times are whole nanoseconds
    assert np.abs(back["states_t"] - d[:, 0]).max() <= 1e-9


@pytest.mark.slow
def test_verify_notices_an_edited_controller_csv(tmp_path, runner):
    out = tmp_path / "out"
    r = invoke(runner, "optimize", _bolt(tmp_path, "bolt", False, samples=10), "-o", out, "--no-plots",
               "--no-recording")
    assert r.exit_code in (0, 1), r.stdout + r.stderr
    lines = (out / "controller.csv").read_text().splitlines()
    cells = lines[100].split(",")
    cells[3] = repr(float(cells[3]) + 1e-3)
    lines[100] = ",".join(cells)
    (out / "controller.csv").write_text("\n".join(lines) + "\n")
    v = invoke(runner, "verify", out)
    assert v.exit_code == 1
    rep = json.loads((out / "report.json").read_text())
    check = next(c for c in rep["checks"] if c["name"] == "controller_csv_matches")
    assert not check["passed"] and "row 101" in check["detail"] and "q_panda_joint1" in check["detail"]


def test_export_without_a_controller_stage_names_the_file(tmp_path, runner):
    out = tmp_path / "out"
    task = write_task(tmp_path, "bolt_pulling", "plain", **{"simulate": None, "trajectory.samples": 10,
                                                            "solver.strategy": "greedy"})
    invoke(runner, "optimize", task, "-o", out, "--no-plots", "--no-recording")
    e = invoke(runner, "export", out, "--ros2", tmp_path / "x.mcap")
    assert e.exit_code == 2
    assert "controller.csv" in e.stderr and "controller:" in e.stderr


@pytest.mark.parametrize("change, field", [
    ({"controller": {"acceleration_limit": [1, 2, 3]}}, "controller.acceleration_limit"),
    ({"controller": {"velocity_scale": 1.5}}, "controller.velocity_scale"),
    ({"controller": {"rate": 500}}, "controller.rate"),
])
def test_bad_controller_settings_name_the_field(tmp_path, runner, change, field):
    task = write_task(tmp_path, "bolt_pulling", "bad", **{"simulate": None, "trajectory.samples": 5,
                                                          "solver.strategy": "greedy", **change})
    r = invoke(runner, "optimize", task, "-o", tmp_path / "out", "--no-plots", "--no-recording")
    assert r.exit_code == 2, r.stdout + r.stderr
    assert field in r.stderr
    assert not (tmp_path / "out").exists()


def test_an_arm_without_published_accelerations_asks_for_them(tmp_path, runner):
    """`gcss validate` (nothing computed) names both limits the UR5 lacks, and the joints."""
    task = write_task(tmp_path, "ur5_wiping", "ur5", **{"trajectory.samples": 5, "controller": {}})
    r = invoke(runner, "validate", task)
    assert r.exit_code == 2, r.stdout + r.stderr
    assert "controller.acceleration_limit" in r.stderr and "shoulder_pan_joint" in r.stderr
    assert "controller.jerk_limit" in r.stderr
    r = invoke(runner, "optimize", task, "-o", tmp_path / "out", "--no-plots", "--no-recording")
    assert r.exit_code == 2 and "controller.jerk_limit" in r.stderr and not (tmp_path / "out").exists()


def _assert_within_by_differences(q, h, lim):
    """The velocity, acceleration and jerk of q (M, n) sampled every h [s], recomputed by finite
    differences with the rest state held before and after, each within its limit (0.1 % for
    the differences' own error)."""
    ext = np.vstack([q[:1]] * 3 + [q] + [q[-1:]] * 3)
    v = np.diff(ext, axis=0) / h
    a = np.diff(v, axis=0) / h
    j = np.diff(a, axis=0) / h
    assert np.all(np.abs(v) <= lim.v * 1.001) and np.all(np.abs(a) <= lim.a * 1.001)
    assert np.all(np.abs(j) <= lim.j * 1.001)


def test_approach_is_a_jerk_limited_rest_to_rest_move():
    """Rest to rest along a straight joint line: q̇ = q̈ = 0 at both ends, every joint within its
    velocity, acceleration and jerk limits (the derivatives recomputed by finite differences of q),
    and no faster than the jerk-free trapezoid's closed-form minimum (1.5 s) nor much slower than
    that minimum plus the two filters, at the planning margin."""
    from gcss_cli.control.planning import PLAN_MARGIN, approach
    from gcss_cli.control.timing import Limits

    q0, q1 = np.zeros(3), np.array([1.0, -0.5, 0.2])
    lim = Limits(np.array([1.0, 1.0, 1.0]), np.array([2.0, 4.0, 4.0]), np.array([40.0, 40.0, 40.0]))
    seg = approach(q0, q1, lim, 1e-5)
    h = 1e-4
    tau = np.arange(0.0, seg.duration + h, h)
    q, qd, qdd, _, _, phase = seg.evaluate(tau)
    assert np.allclose(q[0], q0) and np.allclose(q[-1], q1, atol=1e-12)
    assert np.abs(qd[[0, -1]]).max() < 1e-9 and np.abs(qdd[[0, -1]]).max() < 1e-6
    _assert_within_by_differences(q, h, lim)
    assert np.abs(qd - np.gradient(q, h, axis=0)).max() < 1e-3  # q̇ is the derivative of q
    assert 1.5 <= seg.duration <= (1.5 + 2 * 2.0 / 40.0) / PLAN_MARGIN + 1e-9  # two filters of width a/j
    assert np.all(phase == 0)


def test_a_piece_too_short_for_its_ramps_is_played_slower_within_the_limits():
    """A timed piece of 0.2 s at 0.9 of the velocity limit: starting from rest within the
    acceleration limit takes at least 0.9·v/a = 0.45 s, more than the piece, so its ramps from
    and to rest cannot be kept apart. Played, it still starts and ends at rest on its end
    configurations, passes its waypoints in order, and stays within every limit (finite
    differences of q)."""
    from gcss_cli.control.planning import timed_path
    from gcss_cli.control.timing import Limits

    lim = Limits(np.ones(2), np.full(2, 2.0), np.full(2, 40.0))
    t = np.linspace(0.0, 0.2, 5)
    q = np.outer(t, [0.9, -0.45])  # 0.9 rad/s on the first joint
    seg = timed_path(t, q, lim, 1e-4)
    h = 1e-4
    tau = np.arange(0.0, seg.duration + h, h)
    qs, qd, qdd, _, _, _ = seg.evaluate(tau)
    assert np.allclose(qs[0], q[0], atol=1e-12) and np.allclose(qs[-1], q[-1], atol=1e-9)
    assert np.abs(qd[[0, -1]]).max() < 1e-9 and np.abs(qdd[[0, -1]]).max() < 1e-6
    _assert_within_by_differences(qs, h, lim)
    assert seg.duration > 0.45 and np.all(np.diff(seg.waypoint_times) > 0)
    assert np.allclose(seg.evaluate(seg.waypoint_times)[0], q, atol=1e-6)  # each waypoint at its time


@pytest.mark.slow
def test_simulate_plays_the_controller_trajectory(tmp_path, runner):
    """With a controller stage, the simulated reference is controller.csv from the first path
    sample on (the approach is not simulated), its end the path's end; one verdict line per
    comparison; the force limit's plot input (the low-passed force) is stored."""
    pytest.importorskip("mujoco")
    out = tmp_path / "out"
    task = _bolt(tmp_path, "bolt", True, samples=10, simulate={"hold": 0.2, "slot": {"angle_deg": 7},
                                                               "force_limit": 20, "probe": {"waypoints": 2}})
    r = invoke(runner, "optimize", task, "-o", out, "--no-plots", "--no-recording")
    assert r.exit_code in (0, 1), r.stdout + r.stderr
    s = invoke(runner, "simulate", out, "-s", "gcss", "-s", "stiff", "--no-plots", "--no-recording")
    assert s.exit_code == 0, s.stdout + s.stderr
    _, d = _read(out / "controller.csv")
    on_path = d[d[:, 1] != 0]
    rep = json.loads((out / "simulation.json").read_text())
    assert rep["trajectory_duration_s"] == pytest.approx(on_path[-1, 0] - on_path[0, 0], abs=1e-9)
    assert "controller-rate" in rep["reference"]
    z = np.load(out / "simulation.npz")
    assert np.allclose(z["gcss_reference"][0], BOLT_START, atol=1e-9)  # starts on the path, not at q0
    assert z["gcss_force_filtered"].shape == z["gcss_force"].shape
    assert s.stdout.count("verdict gcss vs") == 1 and "verdict gcss vs stiff" in s.stdout


def test_probe_sets_urdf_friction_aside_and_says_so(tmp_path, runner):
    """The Z1's URDF declares joint friction 1–2 N·m: C·F has none, so the probe sets it aside
    (and the console says so) and then agrees with C·F."""
    pytest.importorskip("mujoco")
    task = tmp_path / "z1.yaml"
    task.write_text("""
name: z1-line
robot: {name: z1}
trajectory: {type: line, offset: [0, 0.1, 0], samples: 10, duration: 2.0}
constraints: {pose: [x, y, z]}
stiffness: {mode: along, alpha: 5, space: xy, joint: [100, 100, 100, 100, 100, 100]}
solver: {strategy: greedy}
verify: {max_axis_error_deg: 90}
simulate: {hold: 0.2, probe: {waypoints: 3}, scenarios: [gcss]}
""")
    out = tmp_path / "out"
    r = invoke(runner, "optimize", task, "-o", out, "--no-plots", "--no-recording")
    assert r.exit_code in (0, 1), r.stdout + r.stderr
    s = invoke(runner, "simulate", out, "--no-plots", "--no-recording")
    assert s.exit_code == 0, s.stdout + s.stderr
    probe = json.loads((out / "simulation.json").read_text())["probe"]
    assert probe["passed"] and probe["unsettled_waypoint_indices"] == []
    assert max(probe["urdf_joint_friction_set_aside_Nm"]) == pytest.approx(2.0)
    assert "friction (up to 2 N·m)" in s.stdout and "aside" in s.stdout


POLYLINE = """
name: corner
robot: {name: panda}
trajectory:
  type: polyline
  points: [[0.45, -0.15, 0.30], [0.45, 0.10, 0.30], [0.55, 0.10, 0.24]]
  orientation: {rpy_deg: [180, 0, 0]}
  samples: 30
  duration: 3.0
constraints: {pose: [x, y, z, rx, ry]}
stiffness: {mode: along, alpha: 10, space: xy, joint: [300, 300, 300, 300, 300, 300, 300]}
solver: {searches: 1}
verify: {max_axis_error_deg: 90}
controller: {}
"""


@pytest.mark.slow
def test_a_polyline_is_played_on_its_segments_at_rest_at_the_corner(tmp_path, runner):
    """A 90° corner at 0.1 m/s: the played trajectory stops at the corner (q̇ = 0 there) and
    stays on the two segments at every sample (distance to the polyline by Pinocchio FK of
    controller.csv within verify's 0.1 mm), within the limits recomputed from q alone."""
    import pinocchio as pin

    from gcss_cli.model.robots import load_arm

    task = tmp_path / "corner.yaml"
    task.write_text(POLYLINE)
    out = tmp_path / "out"
    r = invoke(runner, "optimize", task, "-o", out, "--no-plots", "--no-recording")
    assert r.exit_code == 0, r.stdout + r.stderr
    header, d = _read(out / "controller.csv")
    q, qd, phase, wp = _columns(header, d, "q_"), _columns(header, d, "qd_"), d[:, 1], d[:, 2]
    corner = 0.25 / 0.25 / (1 + np.hypot(0.10, 0.06) / 0.25) * 29  # the corner's waypoint index
    at = int(np.argmin(np.abs(wp - corner) + (phase == 0) * 1e9))
    # at rest there: the sample nearest the stop (within 1 ms of it) moves 1e-4 of the peak speed
    assert abs(wp[at] - corner) < 1e-6 and np.abs(qd[at]).max() < 1e-4 * np.abs(qd).max()
    a, b, c = np.array([0.45, -0.15, 0.30]), np.array([0.45, 0.10, 0.30]), np.array([0.55, 0.10, 0.24])

    def off(p, s, e):
        f = np.clip((p - s) @ (e - s) / ((e - s) @ (e - s)), 0.0, 1.0)
        return float(np.linalg.norm(p - s - f * (e - s)))

    arm = load_arm("panda")
    model, data = arm.model, arm.model.createData()
    fid = model.getFrameId("panda_hand_tcp")
    worst = 0.0
    for m in np.flatnonzero(phase != 0)[::5]:
        pin.framesForwardKinematics(model, data, arm.to_pin(q[m]))
        p = data.oMf[fid].translation
        worst = max(worst, min(off(p, a, b), off(p, b, c)))
    assert worst <= 1e-4
    ext = np.vstack([q[:1]] * 3 + [q] + [q[-1:]] * 3)
    v = np.diff(ext, axis=0) * 1e3
    acc = np.diff(v, axis=0) * 1e3
    jerk = np.diff(acc, axis=0) * 1e3
    assert np.all(np.abs(v) <= arm.velocity_limit * 1.02)
    assert np.all(np.abs(acc) <= PANDA_ACCELERATION * 1.02)
    assert np.all(np.abs(jerk) <= PANDA_JERK * 1.05)


def test_validate_names_urdf_joints_without_velocity_limits_for_a_controller(tmp_path, runner):
    """A URDF whose joints give no velocity limit (`velocity="0"`): with `controller:` (acceleration and jerk
    given) `gcss validate` exits 2 naming the URDF file and the joints; without a controller
    section the same file validates."""
    from tests.conftest import ROOT

    urdf = (ROOT / "tasks" / "robots" / "planar_3r.urdf").read_text()
    (tmp_path / "robots").mkdir()
    (tmp_path / "robots" / "planar_3r.urdf").write_text(re.sub(r' velocity="[0-9.]+"', ' velocity="0"', urdf))
    task = (ROOT / "tasks" / "planar_3r_urdf.yaml").read_text()
    (tmp_path / "plain.yaml").write_text(task)
    (tmp_path / "ctrl.yaml").write_text(task + "controller: {acceleration_limit: [5, 5, 5], jerk_limit: [50, 50, 50]}\n")
    plain = invoke(runner, "validate", tmp_path / "plain.yaml")
    assert plain.exit_code == 0, plain.stdout + plain.stderr
    r = invoke(runner, "validate", tmp_path / "ctrl.yaml")
    assert r.exit_code == 2, r.stdout + r.stderr
    assert "planar_3r.urdf" in r.stderr and "no velocity limit" in r.stderr
    assert all(j in r.stderr for j in ("joint1", "joint2", "joint3")), r.stderr
    assert "Traceback" not in r.stderr


def test_the_joint_limit_check_names_the_joint_and_the_excursion():
    """Two joints, the second passing its upper limit 1.0 rad by 2 mrad at one sample: the check
    fails with 0.002 rad and names that joint; within the limits (and for a joint with none) it
    passes with 0."""
    from gcss_cli.control.checks import joint_limit_check
    from gcss_cli.control.planning import Samples

    q = np.zeros((5, 2))
    q[3, 1] = 1.002
    q[:, 0] = 50.0  # no limits on the first joint
    zeros = np.zeros_like(q)
    s = Samples(t=np.arange(5) * 1e-3, q=q, qd=zeros, qdd=zeros, qddd=zeros, phase=np.ones(5, int),
                waypoint=np.linspace(0, 1, 5), waypoint_times=np.array([0.0, 4e-3]), approach_s=0.0, method="")
    lower, upper = np.array([-np.inf, -1.0]), np.array([np.inf, 1.0])
    check = joint_limit_check(s, lower, upper, ["a", "b"], 1e-9)
    assert not check.passed and check.value == pytest.approx(0.002) and check.detail.startswith("b ")
    q[3, 1] = 0.999
    assert joint_limit_check(s, lower, upper, ["a", "b"], 1e-9).passed


@pytest.mark.slow
def test_an_approach_through_the_table_is_named_and_its_hint_passes(tmp_path, runner):
    """A task whose optimised first configuration is reached from robot.q0 by a straight joint
    move through the mounting plane: controller_clearance_m fails at a sample of the approach
    and says so; following its hint (controller.approach: false) passes that check."""
    import yaml

    from tests.conftest import ROOT

    task = yaml.safe_load((ROOT / "tests" / "data" / "ur5_approach_through_table.yaml").read_text())
    first = tmp_path / "first.yaml"
    first.write_text(yaml.safe_dump(task))
    r = invoke(runner, "optimize", first, "-o", tmp_path / "first", "--no-plots", "--no-recording")
    assert r.exit_code == 1, r.stdout + r.stderr
    rep = json.loads((tmp_path / "first" / "report.json").read_text())
    check = next(c for c in rep["checks"] if c["name"] == "controller_clearance_m")
    header, d = _read(tmp_path / "first" / "controller.csv")
    assert not check["passed"] and d[check["sample"], header.index("phase")] == 0  # in the approach
    assert "approach from robot.q0" in check["detail"] and "controller.approach: false" in check["detail"]
    task["controller"]["approach"] = False
    again = tmp_path / "again.yaml"
    again.write_text(yaml.safe_dump(task))
    invoke(runner, "optimize", again, "-o", tmp_path / "again", "--no-plots", "--no-recording")
    rep = json.loads((tmp_path / "again" / "report.json").read_text())
    assert next(c for c in rep["checks"] if c["name"] == "controller_clearance_m")["passed"]
