"""Each stage on the real Panda: baseline, initial stiffness (Eq. 13), optimise, verify."""

from __future__ import annotations

import numpy as np
import pytest

from gcss_cli.baseline import track
from gcss_cli.evaluate import evaluate
from gcss_cli.initial_stiffness import choose_stiffness, eq13_waypoints
from gcss_cli.kinematics import kinematics, pose_residual
from gcss_cli.optimize import optimize
from gcss_cli.pipeline import load_and_resolve
from gcss_cli.verify import verify
from tests.conftest import write_task


@pytest.fixture(scope="module")
def bolt(tmp_path_factory):
    folder = tmp_path_factory.mktemp("bolt")
    path = write_task(folder, "bolt_pulling", **{"trajectory.samples": 30})
    _, _, res = load_and_resolve(path)
    return res, track(res)


def test_baseline_tracks_every_waypoint_and_misses_the_axis(bolt):
    res, base = bolt
    for i in range(res.path.n):
        k = kinematics(res.arm, base.q[i])
        assert np.abs(pose_residual(k, res.path.position[i], res.path.rotation[i], res.pose_idx)).max() < 1e-8
    ev = evaluate(res, base.q, res.kj)
    assert ev.axis_error_deg.max() > 20.0  # the paper's "non-optimal" IK controller


def test_optimise_reaches_the_paper_figure_and_keeps_the_pose(bolt):
    res, base = bolt
    opt = optimize(res, res.kj, base.q[0])
    ev = evaluate(res, opt.q, res.kj)
    assert ev.axis_error_deg.max() < 0.1
    assert ev.held_position_error_m.max() < 1e-6 and ev.held_rotation_error_rad.max() < 1e-6
    ver = verify(res, opt.q, res.kj)
    assert ver.passed, [c for c in ver.checks if not c.passed]


def test_gn_sqp_and_scipy_slsqp_agree_on_a_waypoint(bolt):
    from gcss_cli.optimize import problem_at, solve_slsqp
    from gcss_cli.sqp import solve_gn_sqp

    res, base = bolt
    for i in (5, 15, 25):
        prob = problem_at(res, i, res.kj)
        a = solve_gn_sqp(prob, base.q[i], res.arm.lower, res.arm.upper)
        b = solve_slsqp(prob, base.q[i], res.arm.lower, res.arm.upper, 1e-12, 300)
        assert a.constraint_violation < 1e-9 and b.constraint_violation < 1e-6
        assert prob.value(a.q) <= prob.value(b.q) + 1e-9


def test_verify_catches_a_moved_joint(bolt):
    res, base = bolt
    q = base.q.copy()
    q[10, 1] += 0.05
    ver = verify(res, q, res.kj)
    failed = {c.name for c in ver.checks if not c.passed}
    assert "position_error_m" in failed


def test_initial_stiffness_lands_in_the_paper_pattern(bolt):
    """Bounds [20, 1200] on the bolt-pulling path: high on joints 1, 3, 5; low on 2, 4, 6."""
    res, base = bolt
    res.kj_bounds = np.array([[20.0, 1200.0]] * res.arm.n)
    ini = choose_stiffness(res, base.q)
    k = ini.kj
    assert np.all((k >= 20 - 1e-9) & (k <= 1200 + 1e-9))
    assert min(k[0], k[2], k[4]) > max(k[1], k[3], k[5]), k
    assert ini.objective < 1e-3
    assert ini.waypoints[0] == 0 and ini.waypoints[-1] == res.path.n - 1 and len(ini.waypoints) == 3
