"""Dense null-space samples linked over the path (sampled.py) and free joints (kinematics.py)."""

from __future__ import annotations

import numpy as np
import pytest

from gcss_cli import ellipse
from gcss_cli.baseline import track
from gcss_cli.evaluate import evaluate
from gcss_cli.kinematics import free_joints, kinematics, pose_residual
from gcss_cli.optimize import greedy, optimize, step_limit
from gcss_cli.pipeline import load_and_resolve
from gcss_cli.sampled import ON_POSE, STEP_MARGIN, _link, sampled_path
from tests.conftest import ROOT, write_task

INFEASIBLE = ROOT / "bench" / "tasks" / "panda_polyline_infeasible.yaml"


@pytest.fixture(scope="module")
def infeasible():
    _, _, res = load_and_resolve(INFEASIBLE)
    return res, track(res)


def test_free_joints_move_neither_the_pose_nor_the_stiffness(tmp_path):
    _, _, res = load_and_resolve(write_task(tmp_path, "bolt_pulling"))
    arm = res.arm
    assert free_joints(arm, np.arange(5)).tolist() == [False] * 6 + [True]  # rz free: the flange joint
    assert not free_joints(arm, np.arange(6)).any()  # rz held: none
    q = np.array([0.3, -0.4, 0.2, -2.0, 0.5, 1.8, 0.1])
    moved = q.copy()
    moved[6] += 1.3
    k0, k1 = kinematics(arm, q), kinematics(arm, moved)
    target_p, target_R = k0.position, k0.rotation
    assert np.abs(pose_residual(k1, target_p, target_R, np.arange(5))).max() < 1e-12
    assert abs(pose_residual(k1, target_p, target_R, np.arange(6))[5]) > 1.0  # only rz changes
    kj = np.array([1200, 20, 1200, 20, 250, 20, 20.0])
    np.testing.assert_allclose(ellipse.compliance(k1.jv[:2], kj), ellipse.compliance(k0.jv[:2], kj), atol=1e-15)


def test_batched_log3_and_its_jacobian_match_pinocchio():
    """The samples' pose residual is batched: it must be Pinocchio's log3 and Jlog3."""
    import pinocchio as pin

    from gcss_cli.sampled import _jlog3, _log3

    rng = np.random.default_rng(3)
    rots = np.array([pin.exp3(rng.normal(size=3) * scale) for scale in (1e-7, 1e-3, 0.3, 1.0, 2.5)])
    logs = _log3(rots)
    np.testing.assert_allclose(logs, [pin.log3(r) for r in rots], atol=1e-12)
    np.testing.assert_allclose(_jlog3(logs), [pin.Jlog3(r) for r in rots], atol=1e-9)


def test_sample_link_finds_the_cheapest_path_within_the_step_bound(tmp_path):
    """Three waypoints, hand-made samples: the cheap sample at the last waypoint is out of
    reach from the first waypoint's cheap one, so the optimum pays at the start."""
    _, _, res = load_and_resolve(write_task(tmp_path, "bolt_pulling", **{"trajectory.samples": 3,
                                                                        "trajectory.duration": None}))
    n = res.arm.n
    keep = np.ones(n, dtype=bool)
    keep[-1] = False
    lim = STEP_MARGIN * res.task.solver.jump_threshold_rad  # 0.475 rad
    at = lambda *xs: np.array([[x] + [0.0] * (n - 1) for x in xs])  # samples on joint 1
    samples = [at(0.0, 1.0), at(0.45, 0.6), at(0.2, 0.9)]
    errors = [np.array([0.0, 5.0]), np.array([1.0, 1.0]), np.array([30.0, 0.0])]
    limits = [np.full(n, res.task.solver.jump_threshold_rad)] * 2
    got_q, got_e = _link(res, samples, errors, keep, limits)
    # 0.0 → 0.45 → 0.9 (0.45 twice, within) costs 0 + 1 + 0; 1.0 → 0.6 → 0.9 costs 5 + 1 + 0;
    # 0.0 → 0.6 (0.6) and 1.0 → 0.45 (0.55) are out of reach
    np.testing.assert_allclose(got_q[:, 0], [0.0, 0.45, 0.9])
    np.testing.assert_allclose(got_e, [0.0, 1.0, 0.0])
    assert np.all(np.abs(np.diff(got_q[:, 0])) <= lim + 1e-12)
    errors[1] = np.array([1.0, 0.0])  # now 1.0 → 0.6 → 0.9 costs 5 + 0 + 0, still more
    assert _link(res, samples, errors, keep, limits)[0][0, 0] == 0.0
    errors[0] = np.array([0.0, 0.5])
    assert _link(res, samples, errors, keep, limits)[0][0, 0] == 1.0


def test_sampled_path_holds_the_pose_and_the_step_bound(infeasible):
    res, base = infeasible
    kj = res.kj
    sp = sampled_path(res, kj, base.q)
    ev = evaluate(res, sp.q, kj)
    assert ev.held_position_error_m.max() < ON_POSE
    steps = np.abs(np.diff(sp.q, axis=0))
    limits = np.stack([step_limit(res, i) for i in range(1, res.path.n)])
    assert np.all(steps <= limits * (1 + 1e-9))
    np.testing.assert_array_equal(sp.waypoints, np.arange(res.path.n))  # 60 waypoints: every one sampled
    np.testing.assert_allclose(sp.axis_error_deg, ev.axis_error_deg, atol=1e-6)  # its errors are the definition's
    np.testing.assert_array_equal(sp.q[:, 6], base.q[:, 6])  # the free joint follows q_free
    assert np.all(sp.best_error_deg <= sp.axis_error_deg + 1e-9)


def test_a_long_path_is_sampled_at_every_kth_waypoint_within_the_step_bound(tmp_path, monkeypatch):
    """300 waypoints, at most 150 sampled: every 2nd is sampled (and the last), two step
    bounds between them; the path between them is straight in joint space, so each step
    stays within the bound."""
    import yaml

    from gcss_cli import sampled

    monkeypatch.setattr(sampled, "MAX_SAMPLED_WAYPOINTS", 150)

    data = yaml.safe_load(INFEASIBLE.read_text())
    data["trajectory"]["samples"] = 300
    path = tmp_path / "long.yaml"
    path.write_text(yaml.safe_dump(data))
    _, _, res = load_and_resolve(path)
    base = track(res)
    sp = sampled_path(res, res.kj, base.q)
    assert sp.waypoints[1] == 2 and sp.waypoints[-1] == res.path.n - 1 and len(sp.waypoints) == 151
    ev = evaluate(res, sp.q, res.kj)
    assert ev.held_position_error_m[sp.waypoints].max() < ON_POSE  # the sampled waypoints hold the pose
    np.testing.assert_allclose(sp.axis_error_deg, ev.axis_error_deg[sp.waypoints], atol=1e-6)
    steps = np.abs(np.diff(sp.q, axis=0))
    limits = np.stack([step_limit(res, i) for i in range(1, res.path.n)])
    assert np.all(steps <= limits * (1 + 1e-9))


def test_dp_on_an_infeasible_polyline_stays_within_the_velocity_limits_and_near_the_bound(infeasible):
    """bench/tasks/panda_polyline_infeasible.yaml: greedy drifts to 66° mean; tracks and
    their transitions alone reached 50°; with the sampled manifold dp reaches 38° against a
    per-waypoint bound of 33°, every step within the URDF velocity limits."""
    res, base = infeasible
    kj = res.kj
    e_greedy = evaluate(res, greedy(res, kj, base.q[0]).q, kj).axis_error_deg
    res.task.solver.strategy = "dp"
    d = optimize(res, kj, base.q[0])
    ev = evaluate(res, d.q, kj)
    steps = np.abs(np.diff(d.q, axis=0))
    limits = np.stack([step_limit(res, i) for i in range(1, res.path.n)])
    assert e_greedy.mean() > 60.0
    assert ev.axis_error_deg.mean() < 40.0
    assert np.all(d.bound_deg <= ev.axis_error_deg + 1e-9)
    # the bound is what its own configurations reach, recomputed from them
    np.testing.assert_allclose(evaluate(res, d.bound_q, kj).axis_error_deg, d.bound_deg, atol=1e-6)
    assert ev.axis_error_deg.mean() - d.bound_deg.mean() < 6.0
    assert np.all(steps <= limits * (1 + 1e-9) + 1e-9)
    assert ev.held_position_error_m.max() < 1e-6
