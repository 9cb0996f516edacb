"""The stiffness ellipse/ellipsoid and the GCSS objective (paper Eq. 2–11; docs/method.md).

Pure numpy, no robot: inputs are the task-space Jacobian `J_S` (…, m, n), m = 2 or 3,
the joint stiffness `kj` (…, n) [N·m/rad] and the desired major axis `d` (…, m); every
function takes any leading batch shape `…` (a waypoint, a path, samples × waypoints), and
one waypoint is the case without one. Everything is computed on the compliance
`C = J_S Kj⁻¹ J_Sᵀ` [m/N], so nothing is inverted near a singularity: the stiffness
eigenvalues are `λ = 1/σ(C)` [N/m] and the major stiffness axis is the eigenvector of the
smallest compliance σ.

Derivatives with respect to p variables x come from `djs` (…, m, n, p) = ∂J_S/∂x_k and are
laid out variables last: ∂C (…, m, m, p), ∂u (…, m, p), ∂ρ (…, p).
"""

# mypy: disable-error-code="no-any-return"
# (numpy types the results of its operators as Any; the annotations say what they are)
from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

# a scalar or an array of any batch shape
Values = float | np.ndarray

# The floors of the decomposition, each a rule that keeps every reported number finite:
# the largest compliance eigenvalue is held above TINY_COMPLIANCE [m/N] (1/σ stays finite
# in float64, whose largest value is 1.8e308) …
TINY_COMPLIANCE = 1e-280
# … and a compliance eigenvalue below SINGULAR_RATIO times the largest marks a singular
# direction (stiffness → ∞): it is raised to that fraction and the waypoint flagged.
SINGULAR_RATIO = 1e-12
# Below this compliance eigen-gap (relative to the largest σ) the major axis is undefined:
# the eigenvector derivative 1/(σ0 − σi) is clipped there instead of blowing up.
GAP_FLOOR = 1e-9

AXES = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2), "xyz": (0, 1, 2)}


def selection(space: str) -> np.ndarray:
    """Rows of the 3×3 identity that pick the stiffness space S (m×3)."""
    return np.eye(3)[list(AXES[space])]


def desired_axes(tangent: np.ndarray, sel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The desired axis at each waypoint: its unit tangent (N,3) projected onto the stiffness
    space S (m×3) and normalised (N,m), and the projection's length (N,) before it (near 0:
    the motion has no component in the space, so no axis there).
    """
    proj = tangent @ sel.T
    norm = np.linalg.norm(proj, axis=1)
    return proj / np.maximum(norm, np.finfo(float).tiny)[:, None], norm


def _t(a: np.ndarray) -> np.ndarray:
    """The transpose of the last two axes (a stack of matrices)."""
    return np.swapaxes(a, -1, -2)


def compliance(js: np.ndarray, kj: np.ndarray) -> np.ndarray:
    """Cartesian compliance C = J_S Kj⁻¹ J_Sᵀ (…, m, m) [m/N] (inverse of Eq. 2).

    Args:
        js: task-space Jacobian (…, m, n) [m/rad].
        kj: joint stiffness (…, n) [N·m/rad], broadcast against the batch of `js`.
    """
    return (js / np.asarray(kj)[..., None, :]) @ _t(js)


def compliance_derivative(js: np.ndarray, djs: np.ndarray, kj: np.ndarray) -> np.ndarray:
    """∂C/∂x_k = t + tᵀ with t = ∂J_S K⁻¹ J_Sᵀ, for all p variables at once: (…, m, m, p).

    Args:
        js: task-space Jacobian (…, m, n) [m/rad].
        djs: its derivatives (…, m, n, p), ∂J_S/∂x_k.
        kj: joint stiffness (…, n) [N·m/rad], held constant.
    """
    t = np.einsum("...anp,...bn->...abp", djs, js / np.asarray(kj)[..., None, :])
    return t + np.swapaxes(t, -3, -2)


def compliance_stiffness_derivative(js: np.ndarray, kj: np.ndarray, scale: Values = 1.0) -> np.ndarray:
    """∂C/∂(k_i/s_i) = −s_i J_i J_iᵀ / k_i² (…, m, m, n) [m/N per N·m/rad], J_i the i-th column of
    J_S, for stiffness variables k_i/s_i (`scale` s (n,), default 1: the stiffness itself).
    """
    return -np.einsum("...ai,...bi->...abi", js, js) * np.expand_dims(scale / (kj * kj), (-3, -2))


@dataclass
class Ellipse:
    """Eigen-decomposition of the Cartesian stiffness (Eq. 3–6), in S coordinates, for any
    leading batch shape `…` (none for one waypoint).
    """

    sigma: np.ndarray  # (…, m) compliance eigenvalues ascending [m/N], floored (see `decompose`)
    vectors: np.ndarray  # (…, m, m) columns: eigenvectors; column 0 is the major stiffness axis
    singular: np.ndarray  # (…,) bool: some direction has (numerically) zero compliance

    @property
    def major(self) -> np.ndarray:
        """The major stiffness axis (…, m), unit (its sign is arbitrary)."""
        return self.vectors[..., :, 0]

    @property
    def lambda_max(self) -> np.ndarray:
        """Largest stiffness eigenvalue [N/m] (Eq. 5)."""
        return 1.0 / self.sigma[..., 0]

    @property
    def lambda_min(self) -> np.ndarray:
        """Smallest stiffness eigenvalue [N/m] (Eq. 6)."""
        return 1.0 / self.sigma[..., -1]

    @property
    def ratio(self) -> np.ndarray:
        """ρ = λmax/λmin = σmax/σmin."""
        return self.sigma[..., -1] / self.sigma[..., 0]


def decompose(c: np.ndarray) -> Ellipse:
    """Symmetric eigen-decomposition of the compliance (…, m, m) [m/N], guarded against
    singularity: σ is floored at max(SINGULAR_RATIO·σmax, TINY_COMPLIANCE), so 1/σ and the
    ratio stay finite, and a floored waypoint is flagged `singular`.
    """
    sigma, vectors = np.linalg.eigh(c)
    top = np.maximum(sigma[..., -1:], TINY_COMPLIANCE)
    floor = np.maximum(top * SINGULAR_RATIO, TINY_COMPLIANCE)
    return Ellipse(sigma=np.maximum(sigma, floor), vectors=vectors, singular=sigma[..., 0] <= floor[..., 0])


def theta(u: np.ndarray, d: np.ndarray) -> np.ndarray:
    """θ [rad] in [0, π/2] (Eq. 8) between unit vectors u and d (…, m); u's sign is irrelevant."""
    return np.arccos(np.clip(np.abs(np.einsum("...a,...a->...", u, d)), 0.0, 1.0))


def axis_angle(major: np.ndarray, desired: np.ndarray) -> np.ndarray:
    """θ = ∠(U_max, U_d) [rad] in [0, π/2] (Eq. 8) of vectors of any length (…, m)."""
    return theta(major / np.linalg.norm(major, axis=-1, keepdims=True),
                 desired / np.linalg.norm(desired, axis=-1, keepdims=True))


def beta(ratio: Values, alpha: float) -> Values:
    """β = min(λmax/λmin, α) (Eq. 11)."""
    return np.minimum(ratio, alpha)


def objective(theta: Values, b: Values, mode: str) -> Values:
    """F = θ/β (along, Eq. 9) or (π/2 − θ)/β (perpendicular, Eq. 10)."""
    return axis_error(theta, mode) / b


def axis_error(theta: Values, mode: str) -> Values:
    """The figure every report shows [rad]: θ (along) or π/2 − θ (perpendicular)."""
    return theta if mode == "along" else np.pi / 2 - theta


def axis_error_deg(js: np.ndarray, kj: np.ndarray, d: np.ndarray, mode: str) -> np.ndarray:
    """Axis error [deg] (Eq. 8; θ or 90° − θ) of J_S (…, m, n) with Kj (…, n) against unit d (…, m)."""
    return np.rad2deg(axis_error(theta(decompose(compliance(js, kj)).major, d), mode))


def axis_derivative(e: Ellipse, dc: np.ndarray) -> np.ndarray:
    """∂u (…, m, p) of the major axis u from ∂C (…, m, m, p): Σ_{i>0} v_i (v_iᵀ ∂C u)/(σ0 − σi),
    the gap floored at GAP_FLOOR·σmax.
    """
    v, s = e.vectors, e.sigma
    proj = np.einsum("...ai,...abp,...b->...ip", v, dc, v[..., :, 0])  # v_iᵀ ∂C u
    gap = s[..., :1] - s[..., 1:]
    floor = GAP_FLOOR * s[..., -1:]
    gap = np.where(np.abs(gap) < floor, -floor, gap)
    return np.einsum("...ai,...ip->...ap", v[..., :, 1:], proj[..., 1:, :] / gap[..., :, None])


def ratio_derivative(e: Ellipse, dc: np.ndarray) -> np.ndarray:
    """∂ρ (…, p) of ρ = σmax/σmin from ∂C (…, m, m, p): ∂σ_i = v_iᵀ ∂C v_i."""
    v, s = e.vectors, e.sigma
    dsig = np.einsum("...ai,...abp,...bi->...ip", v, dc, v)
    return (dsig[..., -1, :] * s[..., :1] - s[..., -1:] * dsig[..., 0, :]) / (s[..., :1] ** 2)


def axis_residual(u: np.ndarray, d: np.ndarray, du: np.ndarray | None, mode: str
                  ) -> tuple[np.ndarray, np.ndarray | None]:
    """The axis residual r (…, m) with ‖r‖² = sin²(axis error): r = (I − uuᵀ)d along, (u·d)u
    perpendicular (both invariant to u's sign), and ∂r (…, m, p) from ∂u (None when du is).
    """
    ud = np.einsum("...a,...a->...", u, d)
    r = d - ud[..., None] * u if mode == "along" else ud[..., None] * u
    if du is None:
        return r, None
    dud = np.einsum("...ap,...a->...p", du, d)
    drud = dud[..., None, :] * u[..., :, None] + ud[..., None, None] * du  # ∂((u·d)u)
    return r, (-drud if mode == "along" else drud)


def _fit_terms(js: np.ndarray, djs: np.ndarray | None, kj: np.ndarray, alpha: float, e: Ellipse | None = None
               ) -> tuple[Ellipse, np.ndarray, np.ndarray | None, np.ndarray | None]:
    """The ellipse (`e` when given: `decompose(compliance(js, kj))` computed already) and β,
    and with djs ∂u and ∂β = ∂ρ where ρ < α (else 0), at one or many configurations.
    """
    e = decompose(compliance(js, kj)) if e is None else e
    b = np.minimum(e.ratio, alpha)  # β (Eq. 11) of every configuration
    if djs is None:
        return e, b, None, None
    dc = compliance_derivative(js, djs, kj)
    return e, b, axis_derivative(e, dc), np.where((e.ratio < alpha)[..., None], ratio_derivative(e, dc), 0.0)


def surrogate_and_gradient(
    js: np.ndarray, djs: np.ndarray | None, kj: np.ndarray, d: np.ndarray, mode: str, alpha: float
) -> tuple[np.ndarray, np.ndarray | None]:
    """Smooth surrogate g of the objective and its gradient (…, p) (None when djs is None).

    g = sin²θ/β (along) or cos²θ/β (perpendicular), sin²θ = 1 − (u·d)²: smooth where θ is
    not, with the same minimisers. `djs` (…, m, n, p) holds ∂J_S/∂x_k for the p variables x.
    """
    e, b, du, db = _fit_terms(js, djs, kj, alpha)
    u = e.major
    ud = np.einsum("...a,...a->...", u, d)
    fit = 1.0 - ud * ud if mode == "along" else ud * ud
    g = fit / b
    if du is None or db is None:
        return g, None
    dfit = (-2.0 if mode == "along" else 2.0) * ud[..., None] * np.einsum("...ap,...a->...p", du, d)
    return g, dfit / b[..., None] - (fit / (b * b))[..., None] * db


def residual_and_jacobian(
    js: np.ndarray, djs: np.ndarray | None, kj: np.ndarray, d: np.ndarray, mode: str, alpha: float,
    e: Ellipse | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Least-squares form of the surrogate: g = ‖r‖² with r = `axis_residual`/√β (along:
    ‖r‖² = sin²θ/β; perpendicular: cos²θ/β). Returns r (…, m) and ∂r/∂x (…, m, p) for a
    Gauss–Newton solver (None when djs is None); `e`: `decompose(compliance(js, kj))` when
    the caller has it already.
    """
    e, b, du, db = _fit_terms(js, djs, kj, alpha, e)
    r, dr = axis_residual(e.major, d, du, mode)
    sb = np.sqrt(b)[..., None]
    r = r / sb
    if dr is None or db is None:  # the residual alone (a trial point that may end the solve)
        return r, None
    return r, dr / sb[..., None] - r[..., :, None] * db[..., None, :] / (2.0 * b[..., None, None])


# The margin of the exact-axis conditions: (σmax − σmin)/tr C ≥ this, so the wanted axis is
# the stiffest with room to spare (λmax/λmin ≥ `guaranteed_ratio()` = 1.04)
EXACT_MARGIN = 0.02


# … and in 3-D, where the two largest stiffnesses may be close while λmax/λmin is large, the
# margin is on their ratio: λ1/λ2 ≥ this, so the major axis is distinct (not at a crossing
# of the two stiffest directions, where it is undefined)
MAJOR_RATIO = 1.01


def major_ratio(e: Ellipse) -> np.ndarray:
    """λ1/λ2 = σ1/σ0 (…,): the largest stiffness over the second largest (1 where the two
    stiffest directions cross and the major axis is undefined).
    """
    return e.sigma[..., 1] / e.sigma[..., 0]


def guaranteed_ratio(margin: float = EXACT_MARGIN) -> float:
    """The least λmax/λmin that the margin of `exact_axis_conditions` leaves in a plane."""
    return (1 + margin) / (1 - margin)


def axis_frame(d: np.ndarray, mode: str) -> tuple[np.ndarray, np.ndarray] | None:
    """The unit vector `a` the major axis must lie along and an orthonormal basis B (m−1, m)
    of the directions it must not: along: a = d; perpendicular in a plane: a = d rotated
    by 90°. None for perpendicular in 3-D, where the major axis may be anywhere in the
    plane normal to d (no single axis to hold it to; `exact_frame` holds it to that plane).
    """
    if len(d) == 2:
        normal = np.array([-d[1], d[0]])
        return (d, normal[None]) if mode == "along" else (normal, d[None])
    if mode != "along":
        return None
    _, _, vt = np.linalg.svd(d[None])  # rows 1, 2 span the plane normal to d
    return d, vt[1:]


def _quad(x: np.ndarray, m: np.ndarray, y: np.ndarray) -> np.ndarray:
    """xᵀ M y over the batch: x, y (…, m), M (…, m, m) → (…,)."""
    return np.einsum("...a,...ab,...b->...", x, m, y)


class ExactFrame(NamedTuple):
    """What `exact_axis_conditions` holds the major axis to at a waypoint: exactly along
    `axis` (m,), `basis` (m−1, m) the orthonormal rows normal to it (`axis_frame`); or, with
    `in_plane` (perpendicular in 3-D), anywhere in the plane normal to `axis` that `basis` spans.
    """

    axis: np.ndarray
    basis: np.ndarray
    in_plane: bool = False

    @property
    def equalities(self) -> int:
        """How many equalities hold the axis: m − 1 for a single axis, 1 within a plane (the
        codimension of the configurations that hold it, on the self-motion manifold).
        """
        return 1 if self.in_plane else len(self.axis) - 1


def exact_frame(d: np.ndarray, mode: str) -> ExactFrame:
    """The frame the exact-axis conditions hold the major axis to for desired axis d (m,) and
    `mode`: `axis_frame`'s single axis where there is one; perpendicular in 3-D, the plane
    normal to d (the axis may turn within it, so it needs no turn where d turns about it).
    """
    fixed = axis_frame(d, mode)
    if fixed is not None:
        return ExactFrame(*fixed)
    along = axis_frame(d, "along")
    assert along is not None  # every axis has its normal plane
    return ExactFrame(*along, in_plane=True)


BEND_RAD = 1e-3  # [rad] a turn of the path below this (0.06°) is no bend (`required_turns_deg`)


def required_turns_deg(desired: np.ndarray, in_plane: bool) -> np.ndarray:
    """(N−1,) the least turn [deg] of the major axis from each waypoint to the next that the
    desired axes (N,m) ask for: a single axis's own turn; within the plane normal to it
    (`in_plane`), none at a single bend of the path — neighbouring planes share the line c of
    their normals' cross product — and between bends a and b the turn from c_a to c_b, spread
    evenly over the steps from a to b (below BEND_RAD, c's direction is round-off or noise).
    """
    turn: np.ndarray = np.rad2deg(theta(desired[1:], desired[:-1]))
    if not in_plane:
        return turn
    c = np.cross(desired[:-1], desired[1:])
    norm = np.linalg.norm(c, axis=1)
    bends = np.flatnonzero(norm > np.sin(BEND_RAD))
    out = np.zeros(len(turn))
    for a, b in itertools.pairwise(bends):
        out[a + 1:b + 1] = np.rad2deg(float(theta(c[a] / norm[a], c[b] / norm[b]))) / (b - a)
    return out


def facing(frame: ExactFrame, major: np.ndarray) -> ExactFrame:
    """An `in_plane` frame whose first basis row is the unit `major` (m,) projected into the
    plane: `exact_axis_conditions` then chooses u's sign against it, so the sign flips only
    where the axis has turned a quarter turn within the plane from `major` (a solve's start).
    The frame as it is where it is not `in_plane` or `major` is normal to the plane.
    """
    if not frame.in_plane:
        return frame
    first = major - frame.axis * float(frame.axis @ major)
    norm = float(np.linalg.norm(first))
    if norm < 1e-9:
        return frame
    first = first / norm
    return ExactFrame(frame.axis, np.stack([first, np.cross(frame.axis, first)]), in_plane=True)


def exact_axis_conditions(js: np.ndarray, djs: np.ndarray | None, kj: np.ndarray, a: np.ndarray, b: np.ndarray,
                          margin: float = EXACT_MARGIN, ratio: float = MAJOR_RATIO, in_plane: bool = False
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]:
    """The major axis exactly along `a` (…, m) as smooth conditions on the compliance C
    (Eq. 2), normalised by tr C so they are unit-free: equalities Bᵀ C a / tr C = 0 (a is an
    eigenvector of C; B (…, m−1, m) from `axis_frame`) and inequalities ≥ 0 that make it the
    one of least compliance with room to spare — in a plane (bᵀCb − aᵀCa)/tr C − margin,
    i.e. λmax/λmin ≥ (1 + margin)/(1 − margin); in 3-D the trace and determinant of
    M = (BᵀCB − ratio·aᵀCa·I)/tr C (both ≥ 0: M is positive semidefinite), i.e. the two
    largest stiffnesses keep λ1/λ2 ≥ `ratio` (`major_ratio`).

    With `in_plane` (3-D; `ExactFrame`), the major axis anywhere in the plane normal to `a`
    that the rows of B span: the axis held is the plane's direction of least compliance
    u = Bᵀw, w the eigenvector of the least eigenvalue μ1 of C_p = B C Bᵀ / tr C, and the one
    equality is aᵀ C u / tr C = 0 (u is then an eigenvector of C); the inequalities are those
    above on the complement (a, Bᵀw2). u is smooth where μ1 < μ2, which the ratio keeps
    (μ2 ≥ ratio·μ1), up to its sign, chosen with w's first entry ≥ 0: where u crosses B's
    second row the equality and its Jacobian change sign (its zeros stay), so a solve
    should start with B's first row on its axis (`facing`), a quarter turn from the flip.

    Unlike θ, these stay smooth where the ellipse is nearly round, so a solver can pass
    the axis through a round ellipse to turn it quickly (a polyline's corner).
    Returns (eq (…, m−1; 1 in_plane), ineq (…, 1 or 2), ∂eq (…, ·, p), ∂ineq (…, ·, p)); the
    derivatives are None when djs (…, m, n, p), ∂J_S/∂x_k, is None.
    """
    c = compliance(js, kj)
    tr = np.asarray(np.trace(c, axis1=-2, axis2=-1))[..., None, None]
    cn = c / tr
    dc = None if djs is None else compliance_derivative(js, djs, kj)  # (…, m, m, p)
    dcn = None if dc is None else (dc - cn[..., None] * np.einsum("...aap->...p", dc)[..., None, None, :]) / tr[..., None]
    if in_plane:
        return _in_plane_conditions(cn, dcn, a, b, ratio)
    eq = np.einsum("...ka,...ab,...b->...k", b, cn, a)
    aca = _quad(a, cn, a)
    planar = a.shape[-1] == 2
    if planar:
        ineq = (_quad(b[..., 0, :], cn, b[..., 0, :]) - aca - margin)[..., None]
    else:
        mm = np.einsum("...ka,...ab,...lb->...kl", b, cn, b) - (ratio * aca)[..., None, None] * np.eye(2)
        ineq = np.stack([mm[..., 0, 0] + mm[..., 1, 1], np.linalg.det(mm)], axis=-1)
    if dcn is None:
        return eq, ineq, None, None
    d_eq = np.einsum("...ka,...abp,...b->...kp", b, dcn, a)
    d_aca = np.einsum("...a,...abp,...b->...p", a, dcn, a)
    if planar:
        b0 = b[..., 0, :]
        d_ineq = (np.einsum("...a,...abp,...b->...p", b0, dcn, b0) - d_aca)[..., None, :]
    else:
        dm = (np.einsum("...ka,...abp,...lb->...klp", b, dcn, b)
              - ratio * d_aca[..., None, None, :] * np.eye(2)[:, :, None])
        d_ineq = np.stack([dm[..., 0, 0, :] + dm[..., 1, 1, :], _det2_derivative(mm, dm)], axis=-2)
    return eq, ineq, d_eq, d_ineq


def _det2_derivative(mm: np.ndarray, dm: np.ndarray) -> np.ndarray:
    """∂ det M (…, p) of 2×2 matrices M (…, 2, 2) from ∂M (…, 2, 2, p)."""
    return (dm[..., 0, 0, :] * mm[..., 1, 1, None] + mm[..., 0, 0, None] * dm[..., 1, 1, :]
            - dm[..., 0, 1, :] * mm[..., 1, 0, None] - mm[..., 0, 1, None] * dm[..., 1, 0, :])


def _in_plane_conditions(cn: np.ndarray, dcn: np.ndarray | None, d: np.ndarray, plane: np.ndarray, ratio: float
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]:
    """`exact_axis_conditions` with `in_plane`: cn = C/tr C (…, 3, 3), dcn its derivative
    (…, 3, 3, p) or None, d the plane's normal (…, 3), plane its basis rows (…, 2, 3).
    """
    mu, w = np.linalg.eigh(np.einsum("...ka,...ab,...lb->...kl", plane, cn, plane))
    w = w * np.where(w[..., :1, :] < 0, -1.0, 1.0)  # each eigenvector's first entry ≥ 0
    u, u2 = (np.einsum("...ka,...k->...a", plane, w[..., :, j]) for j in (0, 1))  # stiffest, then the other
    eq = _quad(d, cn, u)[..., None]
    s, dd = _quad(d, cn, u2), _quad(d, cn, d)
    mm = np.empty(mu.shape[:-1] + (2, 2))
    mm[..., 0, 0], mm[..., 1, 1] = dd - ratio * mu[..., 0], mu[..., 1] - ratio * mu[..., 0]
    mm[..., 0, 1] = mm[..., 1, 0] = s
    ineq = np.stack([mm[..., 0, 0] + mm[..., 1, 1], mm[..., 0, 0] * mm[..., 1, 1] - s * s], axis=-1)
    if dcn is None:
        return eq, ineq, None, None

    def quad_d(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return np.einsum("...a,...abp,...b->...p", x, dcn, y)

    # ∂u = u2·γ/(μ1 − μ2) and ∂u2 = −u·γ/(μ1 − μ2), γ = u2ᵀ ∂C_p u (first-order eigenvector
    # perturbation in the plane); the gap is floored where the solver passes a round section
    gamma = quad_d(u2, u) / np.minimum(mu[..., 0] - mu[..., 1], -GAP_FLOOR)[..., None]  # cn has unit trace
    d_eq = (quad_d(d, u) + s[..., None] * gamma)[..., None, :]
    d_mu1, d_mu2 = quad_d(u, u), quad_d(u2, u2)
    dm = np.empty(mm.shape + d_mu1.shape[-1:])
    dm[..., 0, 0, :] = quad_d(d, d) - ratio * d_mu1
    dm[..., 1, 1, :] = d_mu2 - ratio * d_mu1
    dm[..., 0, 1, :] = dm[..., 1, 0, :] = quad_d(d, u2) - eq * gamma
    d_ineq = np.stack([dm[..., 0, 0, :] + dm[..., 1, 1, :], _det2_derivative(mm, dm)], axis=-2)
    return eq, ineq, d_eq, d_ineq
