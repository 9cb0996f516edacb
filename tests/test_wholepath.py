"""The whole-path problem (pathnlp.py, pathrows.py, wholepath.py): derivatives, and first-order
optimality at IPOPT's solution."""

from __future__ import annotations

import numpy as np
import pytest

from gcss_cli.api.pipeline import load_and_resolve
from gcss_cli.core.baseline import track
from gcss_cli.strategy import candidates, pathnlp, wholepath
from tests.conftest import write_task


@pytest.fixture(scope="module")
def hard(tmp_path_factory):
    """The bolt path across the motion with the along Kj, untimed: infeasible per waypoint,
    so the solution has nonzero multipliers (a real KKT point, not a zero residual)."""
    path = write_task(tmp_path_factory.mktemp("hard"), "bolt_pulling", **{
        "stiffness.mode": "perpendicular", "trajectory.samples": 12, "trajectory.duration": None, "simulate": None})
    _, _, res = load_and_resolve(path)
    return res, track(res)


def _fd_gradient(p, x, idx, eps=1e-6):
    out = []
    for i in idx:
        xp, xm = x.copy(), x.copy()
        xp[i] += eps
        xm[i] -= eps
        out.append((pathnlp.objective_and_gradient(p, xp)[0] - pathnlp.objective_and_gradient(p, xm)[0]) / (2 * eps))
    return np.array(out)


@pytest.mark.parametrize("mode", ["along", "perpendicular"])
@pytest.mark.parametrize("axis_term", ["angle", "squared"])
def test_objective_gradient_matches_finite_differences(hard, mode, axis_term):
    res, base = hard
    p = candidates.path_nlp(res, res.kj)
    p.mode, p.axis_term = mode, axis_term
    x = base.q.ravel() + 0.05 * np.random.default_rng(0).standard_normal(base.q.size)
    _, g = pathnlp.objective_and_gradient(p, x)
    idx = np.random.default_rng(1).choice(len(x), 25, replace=False)
    np.testing.assert_allclose(g[idx], _fd_gradient(p, x, idx), atol=1e-6)


@pytest.mark.parametrize("mode", ["along", "perpendicular"])
@pytest.mark.parametrize("space", ["xy", "xyz"])
def test_axis_residual_is_the_sine_of_the_axis_error(hard, mode, space):
    """‖r_k‖² = sin²(axis error_k), the axis error by its definition (Eq. 8) from `ellipse`."""
    from dataclasses import replace

    from gcss_cli.model import ellipse

    res, base = hard
    rng = np.random.default_rng(5)
    d = rng.standard_normal((res.path.n, len(ellipse.AXES[space])))
    res = replace(res, sel=ellipse.selection(space), mode=mode, desired=d / np.linalg.norm(d, axis=1, keepdims=True))
    p = candidates.path_nlp(res, res.kj)
    r = pathnlp.axis_residuals(p, base.q.ravel())[0]
    want = np.sin(np.deg2rad(candidates.axis_errors(res, base.q, res.kj))) ** 2
    np.testing.assert_allclose(np.sum(r * r, axis=1), want, atol=1e-12)


def test_axis_term_is_the_smoothed_sum_of_the_axis_errors(hard):
    """The objective's axis term is Σ √(e_k² + AXIS_SMOOTHING²), the errors e_k [rad] by
    their definition (Eq. 8)."""
    res, base = hard
    p = candidates.path_nlp(res, res.kj)
    x = base.q.ravel()
    f_all, _ = pathnlp.objective_and_gradient(p, x)
    f_beta, _ = pathnlp.objective_and_gradient(p, x, axis=False)
    e = np.deg2rad(candidates.axis_errors(res, base.q, res.kj))
    np.testing.assert_allclose(f_all - f_beta, np.sqrt(e ** 2 + pathnlp.AXIS_SMOOTHING ** 2).sum(),
                               rtol=1e-10)


def test_objective_gradient_in_a_stiffness_schedule_matches_finite_differences(hard):
    res, base = hard
    p = candidates.path_nlp(res, res.kj)
    n = res.arm.n
    p.kj_bounds = np.tile([20.0, 1200.0], (n, 1))
    p.kj_rate = np.full((res.path.n - 1, n), 50.0)
    rng = np.random.default_rng(2)
    kj = np.broadcast_to(res.kj, base.q.shape) * rng.uniform(0.7, 1.3, base.q.shape)
    x = np.concatenate([base.q.ravel(), kj.ravel()])
    _, g = pathnlp.objective_and_gradient(p, x)
    idx = np.r_[rng.choice(base.q.size, 8, replace=False), base.q.size + rng.choice(base.q.size, 12, replace=False)]
    np.testing.assert_allclose(g[idx], _fd_gradient(p, x, idx, eps=1e-4), rtol=1e-4, atol=1e-8)


def test_scaled_stiffness_variables_give_the_same_objective_and_a_scaled_gradient(hard):
    """x holds Kj / kj_scale: the same Kj gives the same objective, and ∂f/∂(Kj/s) = s ∂f/∂Kj."""
    res, base = hard
    n = res.arm.n
    p = candidates.path_nlp(res, res.kj)
    p.kj_bounds = np.tile([20.0, 1200.0], (n, 1))
    p.kj_rate = np.full((res.path.n - 1, n), 50.0)
    rng = np.random.default_rng(3)
    kj = np.broadcast_to(res.kj, base.q.shape) * rng.uniform(0.7, 1.3, base.q.shape)
    f, g = pathnlp.objective_and_gradient(p, np.concatenate([base.q.ravel(), kj.ravel()]))
    p.kj_scale = np.sqrt(20.0 * 1200.0) * rng.uniform(0.5, 2.0, n)
    xs = np.concatenate([base.q.ravel(), (kj / p.kj_scale).ravel()])
    fs, gs = pathnlp.objective_and_gradient(p, xs)
    assert fs == pytest.approx(f, rel=1e-12)
    nq = base.q.size
    np.testing.assert_allclose(gs[:nq], g[:nq], rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(gs[nq:], (g[nq:].reshape(-1, n) * p.kj_scale).ravel(), rtol=1e-9, atol=1e-14)
    idx = nq + rng.choice(nq, 10, replace=False)
    np.testing.assert_allclose(gs[idx], _fd_gradient(p, xs, idx, eps=1e-6), rtol=1e-4, atol=1e-8)


def test_solution_is_a_kkt_point_holding_the_pose_and_the_step_bounds(hard):
    res, base = hard
    p = candidates.path_nlp(res, res.kj)
    sol = wholepath.solve(p, base.q)
    assert sol.converged, sol.status
    assert sol.constraint_violation < 1e-8
    # ∇f + J_gᵀλ_g + λ_x ≈ 0, recomputed from the problem's own derivatives and IPOPT's multipliers
    start_gradient = np.abs(pathnlp.objective_and_gradient(p, base.q.ravel())[1]).max()
    assert sol.stationarity < 1e-4 * start_gradient
    steps = np.abs(np.diff(sol.q, axis=0))
    assert np.all(steps <= p.step * (1 + 1e-6))
    ok, why = candidates.executable(res, sol.q)
    assert ok, why
    f_start = pathnlp.objective_and_gradient(p, base.q.ravel())[0]
    assert pathnlp.objective_and_gradient(p, sol.q.ravel())[0] < f_start


@pytest.mark.parametrize("space,mode", [("xy", "along"), ("xyz", "along"), ("xyz", "perpendicular")])
def test_exact_axis_constraints_are_the_per_waypoint_conditions(hard, space, mode):
    """The batched exact-axis conditions equal `ellipse.exact_axis_conditions` waypoint by
    waypoint, values and Jacobians (the latter also against finite differences)."""
    from dataclasses import replace

    from gcss_cli.model import batch, ellipse

    res, base = hard
    res = replace(res, sel=ellipse.selection(space), mode=mode)
    rng = np.random.default_rng(4)
    desired = rng.standard_normal((res.path.n, len(res.sel)))
    res = replace(res, desired=desired / np.linalg.norm(desired, axis=1, keepdims=True))
    p = candidates.path_nlp(res, res.kj)
    frames = [ellipse.exact_frame(d, mode) for d in res.desired]
    x = base.q.ravel()
    values, jac, n_eq = pathnlp.exact_axis_constraints(p, x, frames)
    b = p.kin(base.q)
    djs = batch.linear_jacobian_derivative(b)[:, p.rows]
    for k, f in enumerate(frames):
        eq, ineq, d_eq, d_ineq = ellipse.exact_axis_conditions(b.jv[k, p.rows], djs[k], res.kj, f.axis, f.basis,
                                                               in_plane=f.in_plane)
        np.testing.assert_allclose(values[k], np.r_[eq, ineq], atol=1e-12)
        np.testing.assert_allclose(jac[k], np.r_[d_eq, d_ineq], atol=1e-10)
    assert n_eq == (1 if mode == "perpendicular" else len(res.sel) - 1)
    eps, n = 1e-6, res.arm.n
    for j in range(n):
        xp, xm = x.copy(), x.copy()
        xp[3 * n + j] += eps
        xm[3 * n + j] -= eps
        fd = (pathnlp.exact_axis_constraints(p, xp, frames)[0][3] - pathnlp.exact_axis_constraints(p, xm, frames)[0][3])
        np.testing.assert_allclose(jac[3][:, j], fd / (2 * eps), atol=1e-6)


def _interrupt_at_evaluation(monkeypatch, k: int, action):
    """Run `action()` at the k-th evaluation of the objective (inside IPOPT's callbacks)."""
    real = pathnlp.objective_and_gradient
    calls = []

    def counted(*args, **kwargs):
        calls.append(1)
        if len(calls) == k:
            action()
        return real(*args, **kwargs)

    monkeypatch.setattr(pathnlp, "objective_and_gradient", counted)
    return calls


def test_ctrl_c_inside_ipopt_ends_the_solve_and_is_raised(hard, monkeypatch):
    """Python's own Ctrl-C (a library caller's) raised in a callback: CasADi catches it and
    IPOPT returns "NonIpopt_Exception_Thrown"; solve raises it again instead of returning."""
    res, base = hard

    def ctrl_c():
        raise KeyboardInterrupt

    calls = _interrupt_at_evaluation(monkeypatch, 3, ctrl_c)
    with pytest.raises(KeyboardInterrupt):
        wholepath.solve(candidates.path_nlp(res, res.kj), base.q)
    assert len(calls) == 3  # IPOPT stopped at the interrupted evaluation


def test_sigterm_inside_ipopt_stops_it_at_its_next_iteration(hard, monkeypatch):
    """Under gcss's handler (host.interrupts_raise) a signal during the solve is recorded,
    IPOPT stops at its next iteration, and solve raises `Interrupted` with the signal."""
    import os
    import signal

    from gcss_cli import host

    res, base = hard
    calls = _interrupt_at_evaluation(monkeypatch, 3, lambda: os.kill(os.getpid(), signal.SIGTERM))
    with host.interrupts_raise(), pytest.raises(host.Interrupted) as e:
        wholepath.solve(candidates.path_nlp(res, res.kj), base.q)
    assert e.value.signum == signal.SIGTERM and e.value.exit_code == 143
    assert len(calls) <= 5  # a solve runs to dozens of evaluations
    assert host.received() is None  # forgotten with the block: a later solve in this process runs


def test_a_stalled_violation_stops_the_exact_axis_solve_and_a_falling_one_does_not():
    """`FeasibilityStall` on hand-made violation sequences (the first is the start's): it
    stops where the least violation of the last window is above half the least before it
    (the start left out), never while the violation keeps halving, nor below the floor."""
    from dataclasses import replace

    tuning = replace(wholepath.IPOPT, stall_window=3, stall_factor=0.5, stall_floor=1e-6)

    def stops(violations, lower=-np.inf, upper=0.0):
        # one row lower ≤ g ≤ upper, fed g = upper + v (above it) or lower − v (below it)
        stall = wholepath.FeasibilityStall(np.full(1, lower), np.full(1, upper), tuning, np.full(1, np.inf))
        return [stall(np.array([upper + v if np.isfinite(upper) else lower - v])) for v in violations]

    assert stops([1.0, 0.9, 0.8, 0.7, 0.6, 0.5]) == [False, False, False, False, True, True]
    assert stops([1.0, 0.9, 0.8, 0.7, 0.6, 0.5], lower=0.0, upper=np.inf)[-1]  # below a lower bound too
    assert not any(stops([1.0, 0.6, 0.45, 0.3, 0.2, 0.1, 0.05, 0.03]))
    # a nearly feasible start that IPOPT leaves before it converges is no stall
    assert not any(stops([1e-3, 0.1, 0.05, 0.02, 0.01, 0.005]))
    # a rise within the window does not hide that the least violation fell enough
    assert not any(stops([1.0, 1.0, 0.4, 5.0, 5.0, 0.1, 5.0, 5.0, 0.04]))
    # rows within their bounds are no violation; below the floor it is no stall
    assert not any(stops([-1.0] * 6))
    assert not any(stops([1.0] + [0.5 * tuning.stall_floor] * 6))
    # the same stalled axis row beside a step row (bound 1, slack 1e-5): the solve stops only
    # at an iterate whose step is within its slack, so that its point is kept as a trajectory
    stalled = [1.0, 0.9, 0.8, 0.7, 0.6, 0.5]

    def with_step(step_over):
        stall = wholepath.FeasibilityStall(np.array([-np.inf, -1.0]), np.array([0.0, 1.0]), tuning,
                                           np.array([np.inf, 1e-5]))
        return [stall(np.array([v, 1.0 + s])) for v, s in zip(stalled, step_over)]

    assert with_step([0.0, 0.0, 0.0, 0.0, 0.0, 0.0]) == stops(stalled)  # the step held: as alone
    assert with_step([0.0, 0.0, 0.0, 0.0, 5e-6, 0.0])[-2:] == [True, True]  # within the slack
    assert not any(with_step([0.0, 0.0, 0.0, 0.0, 0.013, 0.013]))  # the step 1.3 % over: no stop
    # the followed violation is the axis row's alone: a stalling step row is not followed
    stall = wholepath.FeasibilityStall(np.array([-np.inf, -1.0]), np.array([0.0, 1.0]), tuning,
                                       np.array([np.inf, 1e-5]))
    assert not any(stall(np.array([0.0, 1.0 + v])) for v in stalled)
