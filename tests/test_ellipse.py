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
    eq, ineq, _, _ = ellipse.exact_axis_conditions(js3, None, np.ones(3), a, b, 0.02, ratio=1.5)
    np.testing.assert_allclose(eq, 0.0, atol=1e-15)
    # M = (diag(4, 9) − 1.5·1·I)/14 in some basis of the plane: trace and determinant
    m = (np.array([4.0, 9.0]) - 1.5) / 14
    np.testing.assert_allclose(ineq, [m.sum(), m.prod()], rtol=1e-12)
    # λ1/λ2 = 4 here: a ratio above it makes M indefinite (a negative determinant)
    assert ellipse.exact_axis_conditions(js3, None, np.ones(3), a, b, ratio=4.5)[1][1] < 0
    assert ellipse.major_ratio(ellipse.decompose(ellipse.compliance(js3, np.ones(3)))) == pytest.approx(4.0)
    assert ellipse.axis_frame(np.array([1.0, 0.0, 0.0]), "perpendicular") is None


def test_exact_axis_within_a_plane_hand_computed():
    # C = diag(1, 1/4, 1/9) (J_S = diag(1, 1/2, 1/3), Kj = I): stiffnesses 1, 4, 9, major axis z
    js = np.diag([1.0, 0.5, 1.0 / 3.0])
    tr = 1 + 1 / 4 + 1 / 9
    x, y, z = np.eye(3)

    def within(normal: np.ndarray, ratio: float = 1.5):
        f = ellipse.exact_frame(normal, "perpendicular")
        assert f.in_plane and f.equalities == 1
        return ellipse.exact_axis_conditions(js, None, np.ones(3), f.axis, f.basis, ratio=ratio, in_plane=True)[:2]

    # major axis z lies in the planes normal to x and to y: the equality holds; normal to x the
    # complement (x, y) has compliances 1 and 1/4 against the axis's 1/9: M = (diag(1, 1/4) − r/9·I)/tr C
    for normal in (x, y, (x + y) / np.sqrt(2)):
        eq, ineq = within(normal)
        assert eq[0] == pytest.approx(0.0, abs=1e-15)
    m = (np.array([1.0, 0.25]) - 1.5 / 9) / tr
    np.testing.assert_allclose(within(x)[1], [m.sum(), m.prod()], rtol=1e-12)
    # λ1/λ2 = 9/4 here: a ratio above it makes M indefinite
    assert within(x, ratio=2.3)[1][1] < 0 < within(x, ratio=2.2)[1][1]
    # normal to z, the plane's stiffest direction is y (compliance 1/4), not an eigenvector of
    # C's least compliance: the equality holds (y is an eigenvector) but z in the complement
    # is stiffer, so the determinant is negative
    eq, ineq = within(z)
    assert eq[0] == pytest.approx(0.0, abs=1e-15) and ineq[1] < 0
    # the coupling dᵀCu2 counts: C's major axis x (compliance 1) lies in the plane normal to z,
    # its other axes (y ± z)/√2 (compliances 1.2 and 10) are not d: M's diagonal is 5.6 − r
    # either way, and only its determinant (5.6 − r)² − 4.4² says whether λ1/λ2 = 1.2 ≥ r
    root = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 1.0], [0.0, 1.0, -1.0]]).T / np.array([1.0, np.sqrt(2), np.sqrt(2)])
    js_c = root @ np.diag(np.sqrt([1.0, 1.2, 10.0]))
    f = ellipse.exact_frame(z, "perpendicular")
    for r, sign in ((1.5, -1), (1.1, 1)):
        eq, ineq, _, _ = ellipse.exact_axis_conditions(js_c, None, np.ones(3), f.axis, f.basis, ratio=r, in_plane=True)
        assert eq[0] == pytest.approx(0.0, abs=1e-12)
        np.testing.assert_allclose(ineq, [2 * (5.6 - r) / 12.2, ((5.6 - r) ** 2 - 4.4**2) / 12.2**2], rtol=1e-9)
        assert np.sign(ineq[1]) == sign
    # a plane that holds no eigenvector: its stiffest direction is none, the equality is off zero
    tilted = np.ones(3) / np.sqrt(3)
    assert abs(within(tilted)[0][0]) > 1e-3


# Every derivative of the kernel against central finite differences (as mink's
# test_jacobians), on a batch of (2, 3) configurations whose J_S is linear in p variables:
# J_S(x) = js0 + Σ_k x_k djs[..., k]. Each case maps (inputs, x) to (value, derivative with
# the variables on the last axis).
BATCH, N_JOINTS, N_VARS = (2, 3), 6, 4


def _inputs(m: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    d = rng.standard_normal(BATCH + (m,))
    return {"js0": rng.standard_normal(BATCH + (m, N_JOINTS)), "djs": rng.standard_normal(BATCH + (m, N_JOINTS, N_VARS)),
            "kj": rng.uniform(20, 1200, BATCH + (N_JOINTS,)), "d": d / np.linalg.norm(d, axis=-1, keepdims=True),
            "x0": 0.1 * rng.standard_normal(N_VARS)}


def _js(i: dict, x: np.ndarray) -> np.ndarray:
    return i["js0"] + i["djs"] @ x


def _ellipse_at(i: dict, x: np.ndarray, grad: bool):
    js = _js(i, x)
    e = ellipse.decompose(ellipse.compliance(js, i["kj"]))
    return e, (ellipse.compliance_derivative(js, i["djs"], i["kj"]) if grad else None)


def _major(i: dict, x: np.ndarray, grad: bool):
    e, dc = _ellipse_at(i, x, grad)
    u0 = _ellipse_at(i, i["x0"], False)[0].major  # the eigenvector's sign, held to the one at x0
    sign = np.sign(np.einsum("...a,...a->...", e.major, u0))[..., None]
    return sign * e.major, (None if dc is None else sign[..., None] * ellipse.axis_derivative(e, dc))


def _exact(i: dict, x: np.ndarray, grad: bool):
    frames = [ellipse.exact_frame(d, i["mode"]) for d in i["d"].reshape(-1, i["d"].shape[-1])]
    a = np.array([f.axis for f in frames]).reshape(i["d"].shape)
    b = np.array([f.basis for f in frames]).reshape(a.shape[:-1] + (a.shape[-1] - 1, a.shape[-1]))
    return ellipse.exact_axis_conditions(_js(i, x), i["djs"] if grad else None, i["kj"], a, b,
                                         in_plane=frames[0].in_plane)


def _ratio(i: dict, x: np.ndarray, grad: bool):
    e, dc = _ellipse_at(i, x, grad)
    return e.ratio, (None if dc is None else ellipse.ratio_derivative(e, dc))


def _axis_residual(i: dict, x: np.ndarray, grad: bool):
    e, dc = _ellipse_at(i, x, grad)
    return ellipse.axis_residual(e.major, i["d"], None if dc is None else ellipse.axis_derivative(e, dc), i["mode"])


CASES = {
    "compliance": lambda i, x, g: (ellipse.compliance(_js(i, x), i["kj"]),
                                   ellipse.compliance_derivative(_js(i, x), i["djs"], i["kj"]) if g else None),
    "major axis": _major,
    "ratio": _ratio,
    "axis residual": _axis_residual,
    "surrogate": lambda i, x, g: ellipse.surrogate_and_gradient(_js(i, x), i["djs"] if g else None, i["kj"], i["d"],
                                                                i["mode"], i["alpha"]),
    "Gauss-Newton residual": lambda i, x, g: ellipse.residual_and_jacobian(_js(i, x), i["djs"] if g else None, i["kj"],
                                                                           i["d"], i["mode"], i["alpha"]),
    "exact-axis equalities": lambda i, x, g: _exact(i, x, g)[0::2],
    "exact-axis inequalities": lambda i, x, g: _exact(i, x, g)[1::2],
}


@pytest.mark.parametrize("name", list(CASES))
@pytest.mark.parametrize("mode,m,alpha", [("along", 2, 1e6), ("perpendicular", 2, 1e6), ("along", 3, 1e6),
                                          ("along", 3, 1.2), ("perpendicular", 3, 1e6)])
def test_every_derivative_against_finite_differences(name, mode, m, alpha):
    """∂C, ∂u, ∂ρ, ∂r, the surrogate's gradient, the Gauss–Newton Jacobian and the exact-axis
    conditions' Jacobians (α = 1.2 caps β, so the ratio's term drops out; α = 1e6 keeps it)."""
    i = _inputs(m, seed=7) | {"mode": mode, "alpha": alpha}
    f = CASES[name]
    _, deriv = f(i, i["x0"], True)
    eps = 1e-6
    fd = np.stack([(f(i, i["x0"] + eps * e, False)[0] - f(i, i["x0"] - eps * e, False)[0]) / (2 * eps)
                   for e in np.eye(N_VARS)], axis=-1)
    assert deriv.shape == fd.shape
    np.testing.assert_allclose(deriv, fd, rtol=1e-5, atol=1e-7 * max(1.0, np.abs(fd).max()))


@pytest.mark.parametrize("m", [2, 3])
def test_the_stiffness_derivative_against_finite_differences(m):
    """∂C/∂k_i = −J_i J_iᵀ / k_i², the derivative a stiffness schedule's variables need."""
    i = _inputs(m, seed=3)
    dk = ellipse.compliance_stiffness_derivative(i["js0"], i["kj"])  # (…, m, m, n)
    eps = 1e-4
    for j in range(N_JOINTS):
        step = eps * np.eye(N_JOINTS)[j]
        fd = (ellipse.compliance(i["js0"], i["kj"] + step) - ellipse.compliance(i["js0"], i["kj"] - step)) / (2 * eps)
        np.testing.assert_allclose(dk[..., j], fd, rtol=1e-6, atol=1e-8 * np.abs(fd).max())


def test_one_waypoint_is_the_batch_without_a_batch_shape():
    """The per-waypoint call (no leading shape) gives the batch's row: the kernel has no
    second, unbatched implementation."""
    i = _inputs(3, seed=5) | {"mode": "along", "alpha": 1e6}
    one = {k: (v[1, 2] if k in ("js0", "djs", "kj", "d") else v) for k, v in i.items()}
    for name in ("Gauss-Newton residual", "surrogate", "exact-axis inequalities"):
        batched, single = CASES[name](i, i["x0"], True), CASES[name](one, one["x0"], True)
        np.testing.assert_allclose(single[0], batched[0][1, 2], rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(single[1], batched[1][1, 2], rtol=1e-12, atol=1e-15)


def test_a_facing_plane_frame_keeps_the_equality_continuous_over_a_quarter_turn():
    """In a plane frame u's sign is chosen against the first basis row; facing it onto an
    axis (`ellipse.facing`) keeps the equality continuous while the axis turns up to a quarter
    turn from there, in either direction (a tilted major axis: the equality is off zero)."""
    z = np.array([0.0, 0.0, 1.0])
    start = np.array([np.cos(0.7), np.sin(0.7), 0.0])
    frame = ellipse.facing(ellipse.exact_frame(z, "perpendicular"), start + 0.3 * z)
    np.testing.assert_allclose(frame.basis[0], start, atol=1e-12)
    np.testing.assert_allclose(frame.basis @ z, 0.0, atol=1e-12)
    values = []
    for phi in np.linspace(-1.45, 1.45, 59):  # the axis turned by phi within the plane, tilted 0.2 rad out of it
        c, s = np.cos(0.7 + phi), np.sin(0.7 + phi)
        major = np.array([c * np.cos(0.2), s * np.cos(0.2), np.sin(0.2)])
        rest = np.linalg.svd(major[None])[2][1:]
        js = np.vstack([major, rest]).T @ np.diag(np.sqrt([1.0, 3.0, 5.0]))  # compliances 1 (major), 3, 5
        values.append(ellipse.exact_axis_conditions(js, None, np.ones(3), frame.axis, frame.basis, in_plane=True)[0][0])
    steps = np.abs(np.diff(values))
    assert np.abs(values).min() > 0.05 and steps.max() < 0.1 * np.abs(values).min(), (np.abs(values).min(), steps.max())
    along = ellipse.exact_frame(z, "along")
    assert ellipse.facing(along, start) is along  # a single axis has no sign to choose
