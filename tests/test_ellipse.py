"""Formulas (Eq. 2–11) against hand-computed cases, and gradients against finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from gcss_cli.model import ellipse


def planar_2r_jacobian(q1: float, q2: float, l1: float, l2: float) -> np.ndarray:
    s1, c1, s12, c12 = np.sin(q1), np.cos(q1), np.sin(q1 + q2), np.cos(q1 + q2)
    return np.array([[-l1 * s1 - l2 * s12, -l2 * s12], [l1 * c1 + l2 * c12, l2 * c12]])


def test_2r_arm_ellipse_matches_hand_computation():
    # q = (0, 90°), l1 = l2 = 1 m, Kj = I: J = [[-1, -1], [1, 0]], C = [[2, -1], [-1, 1]]
    js = planar_2r_jacobian(0.0, np.pi / 2, 1.0, 1.0)
    c = ellipse.compliance(js, np.array([1.0, 1.0]))
    np.testing.assert_allclose(c, [[2.0, -1.0], [-1.0, 1.0]], atol=1e-15)
    e = ellipse.decompose(c)
    sig_small, sig_big = (3 - np.sqrt(5)) / 2, (3 + np.sqrt(5)) / 2
    assert e.lambda_max == pytest.approx(1 / sig_small)
    assert e.lambda_min == pytest.approx(1 / sig_big)
    assert e.ratio == pytest.approx(sig_big / sig_small)
    golden = (1 + np.sqrt(5)) / 2  # (C − σ_small I) v = 0 → v ∝ (1, φ)
    expected = np.array([1.0, golden]) / np.hypot(1.0, golden)
    assert abs(e.major @ expected) == pytest.approx(1.0)
    # Kc = C⁻¹ has the same axes (Eq. 2–3)
    kc = np.linalg.inv(c)
    assert kc @ e.major == pytest.approx(e.lambda_max * e.major)


def test_stiffer_joint_turns_the_major_axis():
    # stretched along x (q = 0, 0): only y motion; a stiff base keeps y stiff: major axis ∥ y
    js = planar_2r_jacobian(0.3, 1.2, 0.5, 0.4)
    soft = ellipse.decompose(ellipse.compliance(js, np.array([10.0, 10.0])))
    stiff = ellipse.decompose(ellipse.compliance(js, np.array([1000.0, 10.0])))
    assert ellipse.axis_angle(soft.major, stiff.major) > np.deg2rad(5)


def test_axis_angle_cases():
    x, y = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    assert ellipse.axis_angle(x, x) == pytest.approx(0.0)
    assert ellipse.axis_angle(-x, x) == pytest.approx(0.0)  # sign irrelevant
    assert ellipse.axis_angle(x, y) == pytest.approx(np.pi / 2)
    d = np.array([1.0, 1.0, 0.0])
    assert np.rad2deg(ellipse.axis_angle(x, d)) == pytest.approx(45.0)
    assert np.rad2deg(ellipse.axis_angle(np.array([1.0, 0.0]), np.array([np.cos(0.3), np.sin(0.3)]))) == pytest.approx(
        np.rad2deg(0.3))


def test_beta_objective_axis_error():
    assert ellipse.beta(3.0, 10.0) == 3.0
    assert ellipse.beta(30.0, 10.0) == 10.0
    assert ellipse.objective(0.2, 4.0, "along") == pytest.approx(0.05)
    assert ellipse.objective(0.2, 4.0, "perpendicular") == pytest.approx((np.pi / 2 - 0.2) / 4)
    assert ellipse.axis_error(0.2, "perpendicular") == pytest.approx(np.pi / 2 - 0.2)


def test_singular_compliance_is_flagged_not_infinite():
    js = np.array([[1.0, 1.0], [0.0, 0.0]])  # no y motion at all
    e = ellipse.decompose(ellipse.compliance(js, np.array([1.0, 1.0])))
    assert e.singular
    assert np.isfinite(e.lambda_max) and np.isfinite(e.ratio)


@pytest.mark.parametrize("mode", ["along", "perpendicular"])
@pytest.mark.parametrize("alpha", [1.2, 1e6])
@pytest.mark.parametrize("m", [2, 3])
def test_surrogate_gradient_and_residual_against_finite_differences(mode, alpha, m):
    rng = np.random.default_rng(7)
    n, p = 6, 4
    js0 = rng.standard_normal((m, n))
    djs = rng.standard_normal((m, n, p))  # J_S(x) = js0 + Σ x_k djs[..., k] (linear in x)
    kj = rng.uniform(20, 1200, n)
    d = rng.standard_normal(m)
    d /= np.linalg.norm(d)

    def js_at(x):
        return js0 + djs @ x

    x0 = 0.1 * rng.standard_normal(p)
    g, grad = ellipse.surrogate_and_gradient(js_at(x0), djs, kj, d, mode, alpha)
    r, jr = ellipse.residual_and_jacobian(js_at(x0), djs, kj, d, mode, alpha)
    assert r @ r == pytest.approx(g, rel=1e-12, abs=1e-15)
    eps = 1e-6
    fd = np.zeros(p)
    fd_r = np.zeros((m, p))
    for k in range(p):
        e = np.zeros(p)
        e[k] = eps
        fd[k] = (ellipse.surrogate_and_gradient(js_at(x0 + e), None, kj, d, mode, alpha)[0]
                 - ellipse.surrogate_and_gradient(js_at(x0 - e), None, kj, d, mode, alpha)[0]) / (2 * eps)
        fd_r[:, k] = (ellipse.residual_and_jacobian(js_at(x0 + e), djs, kj, d, mode, alpha)[0]
                      - ellipse.residual_and_jacobian(js_at(x0 - e), djs, kj, d, mode, alpha)[0]) / (2 * eps)
    np.testing.assert_allclose(grad, fd, atol=1e-7 * max(1.0, np.abs(fd).max()))
    np.testing.assert_allclose(jr, fd_r, atol=1e-7 * max(1.0, np.abs(fd_r).max()))


def test_exact_axis_conditions_hand_computed():
    # C = R(φ) diag(1, 4) R(φ)ᵀ (Kj = I, J_S = R diag(1, 2)): its major stiffness axis is
    # R(φ)·e1, C12 = cos φ sin φ (1 − 4), tr C = 5
    phi = 0.3
    rot = np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])
    js = rot @ np.diag([1.0, 2.0])
    kj = np.ones(2)
    x, y = np.array([1.0, 0.0]), np.array([0.0, 1.0])
    a, b = ellipse.axis_frame(x, "along")
    eq, ineq, _, _ = ellipse.exact_axis_conditions(js, None, kj, a, b, 0.02)
    assert eq[0] == pytest.approx(-3 * np.cos(phi) * np.sin(phi) / 5)
    # along the true major axis: the equality holds and the margin is (4 − 1)/5 − 0.02
    a, b = ellipse.axis_frame(rot @ x, "along")
    eq, ineq, _, _ = ellipse.exact_axis_conditions(js, None, kj, a, b, 0.02)
    assert eq[0] == pytest.approx(0.0, abs=1e-15)
    assert ineq[0] == pytest.approx(0.6 - 0.02)
    # across the minor axis is the same axis; along the minor axis the equality holds but
    # the margin is negative (it is the wrong eigenvector)
    a, b = ellipse.axis_frame(rot @ y, "perpendicular")
    assert abs(a @ (rot @ x)) == pytest.approx(1.0)
    a, b = ellipse.axis_frame(rot @ y, "along")
    eq, ineq, _, _ = ellipse.exact_axis_conditions(js, None, kj, a, b, 0.02)
    assert eq[0] == pytest.approx(0.0, abs=1e-15) and ineq[0] == pytest.approx(-0.6 - 0.02)
    # 3-D along: the ellipsoid's major axis meets both equalities and both inequalities
    js3 = np.diag([1.0, 2.0, 3.0])
    a, b = ellipse.axis_frame(np.array([1.0, 0.0, 0.0]), "along")
    eq, ineq, _, _ = ellipse.exact_axis_conditions(js3, None, np.ones(3), a, b, 0.02)
    np.testing.assert_allclose(eq, 0.0, atol=1e-15)
    # M = diag(4, 9)/14 − (1/14 + 0.02)·I in some basis of the plane: trace and determinant
    m = np.array([4 / 14, 9 / 14]) - (1 / 14 + 0.02)
    np.testing.assert_allclose(ineq, [m.sum(), m.prod()], rtol=1e-12)
    assert ellipse.axis_frame(np.array([1.0, 0.0, 0.0]), "perpendicular") is None


@pytest.mark.parametrize("mode,m", [("along", 2), ("perpendicular", 2), ("along", 3)])
def test_exact_axis_conditions_gradient_against_finite_differences(mode, m):
    rng = np.random.default_rng(11)
    n, p = 6, 4
    js0 = rng.standard_normal((m, n))
    djs = rng.standard_normal((m, n, p))  # J_S(x) = js0 + Σ x_k djs[..., k]
    kj = rng.uniform(20, 1200, n)
    d = rng.standard_normal(m)
    a, b = ellipse.axis_frame(d / np.linalg.norm(d), mode)
    x0 = 0.1 * rng.standard_normal(p)
    _, _, d_eq, d_ineq = ellipse.exact_axis_conditions(js0 + djs @ x0, djs, kj, a, b, 0.02)
    eps = 1e-6
    for k in range(p):
        e = np.zeros(p)
        e[k] = eps
        up = ellipse.exact_axis_conditions(js0 + djs @ (x0 + e), None, kj, a, b, 0.02)
        down = ellipse.exact_axis_conditions(js0 + djs @ (x0 - e), None, kj, a, b, 0.02)
        np.testing.assert_allclose(d_eq[:, k], (up[0] - down[0]) / (2 * eps), rtol=1e-5, atol=1e-9)
        np.testing.assert_allclose(d_ineq[:, k], (up[1] - down[1]) / (2 * eps), rtol=1e-5, atol=1e-9)
