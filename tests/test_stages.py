"""Each stage on the real Panda: baseline, initial stiffness (Eq. 13), optimise, verify."""

from __future__ import annotations

import numpy as np
import pytest

from gcss_cli.api.pipeline import load_and_resolve
from gcss_cli.core.baseline import track
from gcss_cli.core.evaluate import evaluate
from gcss_cli.core.initial_stiffness import choose_stiffness, eq13_waypoints
from gcss_cli.core.verify import verify
from gcss_cli.model.kinematics import kinematics, pose_residual
from gcss_cli.strategy.method import optimize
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
    from gcss_cli.core.sqp import solve_gn_sqp
    from gcss_cli.core.sweep import problem_at, solve_slsqp

    res, base = bolt
    for i in (5, 15, 25):
        prob = problem_at(res, i, res.kj)
        a = solve_gn_sqp(prob, base.q[i], res.arm.lower, res.arm.upper)
        b = solve_slsqp(prob, base.q[i], res.arm.lower, res.arm.upper, 1e-12, 300)
        assert a.constraint_violation < 1e-9 and b.constraint_violation < 1e-6
        assert prob.value(a.q) <= prob.value(b.q) + 1e-9


def test_gn_sqp_stopped_at_a_stall_is_as_good_as_slsqp_run_to_convergence(tmp_path):
    """Across the motion with the along Kj no waypoint can meet the axis (a large residual,
    where Gauss–Newton converges linearly): stopping once ten iterations gain < 0.1 % must
    still end within 0.1 % of the objective scipy's SLSQP reaches in up to 500 iterations."""
    from gcss_cli.core.sqp import solve_gn_sqp
    from gcss_cli.core.sweep import problem_at, solve_slsqp

    path = write_task(tmp_path, "bolt_pulling", **{"trajectory.samples": 30, "stiffness.mode": "perpendicular"})
    _, _, res = load_and_resolve(path)
    base = track(res)
    for i in range(0, 30, 3):
        prob = problem_at(res, i, res.kj)
        a = solve_gn_sqp(prob, base.q[i], res.arm.lower, res.arm.upper, tol=1e-8, maxiter=200)
        b = solve_slsqp(prob, base.q[i], res.arm.lower, res.arm.upper, 1e-12, 500)
        assert a.constraint_violation < 1e-9 and a.iterations < 200
        assert prob.axis_error_deg(a.q) > 45.0  # the large-residual case this is about
        assert prob.value(a.q) <= prob.value(b.q) * (1 + 1e-3), i
        assert abs(prob.axis_error_deg(a.q) - prob.axis_error_deg(b.q)) < 0.05, i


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


def test_eq13_stacked_residual_jacobian_against_finite_differences(bolt):
    """∂r/∂(log Kj, q_1..q_k) of the stacked Eq. 13 problem, on the real Panda."""
    from gcss_cli.core.initial_stiffness import StackedProblem
    from gcss_cli.core.sweep import problem_at

    res, base = bolt
    idx = eq13_waypoints(res.path.n, 3)
    n = res.arm.n
    rng = np.random.default_rng(5)
    x = np.concatenate([np.log(rng.uniform(20, 1200, n)), base.q[idx].ravel() + 0.05 * rng.standard_normal(3 * n)])
    for mode in ("along", "perpendicular"):
        problems = [problem_at(res, int(i), np.ones(n)) for i in idx]
        for pr in problems:
            pr.mode = mode
        stacked = StackedProblem(problems, n)
        r, jac = stacked.residual(x)
        np.testing.assert_array_equal(stacked.residual_value(x), r)  # the trial-point shortcut
        fd = np.zeros_like(jac)
        for k in range(len(x)):
            e = np.zeros_like(x)
            e[k] = 1e-6
            fd[:, k] = (stacked.residual(x + e)[0] - stacked.residual(x - e)[0]) / 2e-6
        np.testing.assert_allclose(jac, fd, atol=1e-6 * max(1.0, np.abs(fd).max()))
        # ‖r‖² is the summed surrogate of the waypoints
        kj, qs = stacked.split(x)
        total = 0.0
        for pr, qj in zip(problems, qs):
            pr.kj = kj
            total += pr.value(qj)
        assert abs(r @ r - total) < 1e-12


def test_eq13_held_objective_vectorised_matches_the_exact_evaluation(bolt):
    from gcss_cli.core.initial_stiffness import eq13_objective, held_objective

    res, base = bolt
    idx = eq13_waypoints(res.path.n, 3)
    logk = np.log(np.random.default_rng(2).uniform(20, 1200, (6, res.arm.n)))
    batched = held_objective(res, idx, base.q[idx], logk)
    exact = [eq13_objective(res, idx, base.q[idx], np.exp(lk)) for lk in logk]
    np.testing.assert_allclose(batched, exact, rtol=1e-9, atol=1e-12)


def test_eq13_gn_sqp_and_scipy_slsqp_both_reach_zero(bolt):
    """The default (Gauss–Newton) and the paper's SLSQP reach the same Eq. 13 optimum, 0."""
    from dataclasses import replace

    res, base = bolt
    for method in ("gn-sqp", "slsqp"):  # copies: the module's fixture stays as it was
        run = replace(res, kj_bounds=np.array([[20.0, 1200.0]] * res.arm.n), solver=res.solver.model_copy(update={"method": method}))
        ini = choose_stiffness(run, base.q)
        assert ini.objective < 1e-6, (method, ini.objective)


@pytest.mark.parametrize("method,given,applied", [("gn-sqp", None, 1e-8), ("slsqp", None, 1e-10),
                                                  ("gn-sqp", 1e-12, 1e-12), ("slsqp", 1e-7, 1e-7)])
def test_the_task_s_ftol_is_what_the_waypoint_solver_receives(tmp_path, monkeypatch, method, given, applied):
    """`solver.ftol` from the file reaches the solver as it is (no clamp), and where the file
    gives none the method's documented default applies."""
    from gcss_cli.core import sqp, sweep

    path = write_task(tmp_path, "bolt_pulling", **{"trajectory.samples": 5, "solver.method": method,
                                                    "solver.ftol": given})
    _, _, res = load_and_resolve(path)
    seen = []
    monkeypatch.setattr(sqp, "solve_gn_sqp", lambda *a, tol, **k: seen.append(tol))
    monkeypatch.setattr(sweep, "solve_slsqp", lambda prob, q, lo, hi, ftol, maxiter: seen.append(ftol))
    lo, hi = sweep.waypoint_bounds(res, 0, None)
    sweep.solve_waypoint(sweep.problem_at(res, 0, res.kj), res.arm.q0, lo, hi, res.solver)
    assert seen == [applied]


# A timed Panda polyline across the motion, position held, Kj by Eq. 13 (bench/feasible_tasks.py
# --pose x,y,z, seed 5, task 9): its SLSQP polishes stop at their iteration limit a little off the pose
POLISHED_TASK = {
    "name": "feas9", "robot": {"name": "panda"},
    "trajectory": {"type": "polyline", "points": [[0.4815, 0.174, 0.4347], [0.4086, 0.1955, 0.2875],
                                                  [0.5276, -0.1371, 0.331]],
                   "orientation": {"rpy_deg": [180, 0, 0]}, "samples": 60, "duration": 4.699},
    "constraints": {"pose": ["x", "y", "z"]},
    "stiffness": {"mode": "perpendicular", "alpha": 10, "space": "xy", "joint_bounds": [20, 1200]},
    "solver": {"initial_stiffness_waypoints": 3}, "verify": {"max_axis_error_deg": 1.0}}


def test_eq13_judges_every_start_on_the_pose_and_its_value_is_recomputed(tmp_path):
    """Every start of Eq. 13 is judged at configurations on the pose — one that stopped a
    little off it (here the SLSQP polishes, at their iteration limit) is taken onto it first,
    not dropped — and the chosen Kj's objective is Eq. 13 recomputed at the returned
    configurations, which hold the pose at Eq. 13's waypoints."""
    import yaml

    from gcss_cli.core.initial_stiffness import EQ13, eq13_objective
    from gcss_cli.core.sweep import problem_at

    path = tmp_path / "feas9.yaml"
    path.write_text(yaml.safe_dump(POLISHED_TASK))
    _, _, res = load_and_resolve(path)
    chosen = choose_stiffness(res, track(res).q)
    polished = [s for s in chosen.starts if s["solver"] == "slsqp polish"]
    assert polished and all(np.isfinite(s["objective"]) for s in chosen.starts)
    assert chosen.objective <= min(s["objective"] for s in chosen.starts) + EQ13.tie  # the best, up to a tie
    assert chosen.objective == pytest.approx(eq13_objective(res, chosen.waypoints, chosen.q, chosen.kj), rel=1e-9)
    for i, q in zip(chosen.waypoints, chosen.q):
        assert np.abs(problem_at(res, int(i), chosen.kj).constraint(q)).max() <= res.solver.ctol
