"""The stiffness ellipse/ellipsoid and the GCSS objective (paper Eq. 2–11; docs/method.md).

Pure numpy, no robot: inputs are the task-space Jacobian `J_S` (m×n, m = 2 or 3),
the joint stiffness `kj` (n,) [N·m/rad] and the desired major axis `d` (m,).
Everything is computed on the compliance `C = J_S Kj⁻¹ J_Sᵀ` [m/N], so nothing is
inverted near a singularity: the stiffness eigenvalues are `λ = 1/σ(C)` [N/m] and the
major stiffness axis is the eigenvector of the smallest compliance σ.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Below this compliance eigen-gap (relative) the major axis is undefined: the
# eigenvector derivative 1/(σ0 − σi) is clipped there instead of blowing up.
_GAP_FLOOR = 1e-9
# A compliance eigenvalue below this fraction of the largest marks a singular direction
# (stiffness → ∞): the waypoint is flagged and its numbers clipped, never inf/NaN.
SINGULAR_RATIO = 1e-12

AXES = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2), "xyz": (0, 1, 2)}


def selection(space: str) -> np.ndarray:
    """Rows of the 3×3 identity that pick the stiffness space S (m×3)."""
    return np.eye(3)[list(AXES[space])]


def compliance(js: np.ndarray, kj: np.ndarray) -> np.ndarray:
    """Cartesian compliance C = J_S Kj⁻¹ J_Sᵀ [m/N] (inverse of Eq. 2)."""
    return (js / kj) @ js.T


@dataclass
class Ellipse:
    """Eigen-decomposition of the Cartesian stiffness (Eq. 3–6), in S coordinates."""

    sigma: np.ndarray  # compliance eigenvalues ascending [m/N]
    vectors: np.ndarray  # columns: eigenvectors; column 0 is the major stiffness axis
    singular: bool  # some direction has (numerically) zero compliance

    @property
    def major(self) -> np.ndarray:
        return self.vectors[:, 0]

    @property
    def lambda_max(self) -> float:
        """Largest stiffness eigenvalue [N/m] (Eq. 5)."""
        return 1.0 / self.sigma[0]

    @property
    def lambda_min(self) -> float:
        """Smallest stiffness eigenvalue [N/m] (Eq. 6)."""
        return 1.0 / self.sigma[-1]

    @property
    def ratio(self) -> float:
        """λmax/λmin = σmax/σmin."""
        return self.sigma[-1] / self.sigma[0]


def decompose(c: np.ndarray) -> Ellipse:
    """Symmetric eigen-decomposition of the compliance, guarded against singularity."""
    c = 0.5 * (c + c.T)
    sigma, vectors = np.linalg.eigh(c)
    top = max(float(sigma[-1]), 1e-280)
    floor = max(top * SINGULAR_RATIO, 1e-280)  # 1/floor stays finite
    singular = bool(sigma[0] <= floor)
    sigma = np.maximum(sigma, floor)
    return Ellipse(sigma=sigma, vectors=vectors, singular=singular)


def axis_angle(major: np.ndarray, desired: np.ndarray) -> float:
    """θ = arcsin(|U_max × U_d|) [rad] in [0, π/2] (Eq. 8); eigenvector sign is irrelevant."""
    u = major / np.linalg.norm(major)
    d = desired / np.linalg.norm(desired)
    c = min(1.0, abs(float(u @ d)))
    s = np.sqrt(max(0.0, 1.0 - c * c))  # |u × d| for unit vectors, in any dimension
    return float(np.arcsin(min(1.0, s)))


def beta(ratio: float, alpha: float) -> float:
    """β = min(λmax/λmin, α) (Eq. 11)."""
    return min(ratio, alpha)


def objective(theta: float, b: float, mode: str) -> float:
    """f = θ/β (along, Eq. 9) or (π/2 − θ)/β (perpendicular, Eq. 10)."""
    return (theta if mode == "along" else np.pi / 2 - theta) / b


def axis_error(theta: float, mode: str) -> float:
    """The figure every report shows [rad]: θ (along) or π/2 − θ (perpendicular)."""
    return theta if mode == "along" else np.pi / 2 - theta


def _fit(js: np.ndarray, kj: np.ndarray, d: np.ndarray, mode: str, alpha: float):
    """Ellipse, u·d, the fit term (sin²θ or cos²θ), the ratio and β at one configuration."""
    e = decompose(compliance(js, kj))
    ud = float(e.major @ d)
    fit = 1.0 - ud * ud if mode == "along" else ud * ud
    return e, ud, fit, e.ratio, min(e.ratio, alpha)


def surrogate_and_gradient(
    js: np.ndarray, djs: np.ndarray | None, kj: np.ndarray, d: np.ndarray, mode: str, alpha: float
) -> tuple[float, np.ndarray | None]:
    """Smooth surrogate g of the objective and its gradient.

    g = sin²θ/β (along) or cos²θ/β (perpendicular); sin²θ = 1 − (u·d)² is smooth
    where θ is not, and has the same minimisers. `djs` (m×n×p) holds ∂J_S/∂x_k for
    the p variables x; None skips the gradient. Eigenvector derivative:
    ∂u = Σ_{i>0} v_i (v_iᵀ ∂C u)/(σ0 − σi).
    """
    e, ud, fit, r, b = _fit(js, kj, d, mode, alpha)
    g = fit / b
    if djs is None:
        return g, None
    # ∂C/∂x_k = ∂J K⁻¹ Jᵀ + J K⁻¹ ∂Jᵀ, for all k at once: (m, m, p)
    jk = js / kj  # m×n
    t = np.einsum("anp,bn->abp", djs, jk)
    dc = t + t.transpose(1, 0, 2)
    return g, _surrogate_grad_from_dc(e, d, dc, ud, fit, r, b, alpha, mode)


def _surrogate_grad_from_dc(e: Ellipse, d, dc, ud, fit, r, b, alpha, mode) -> np.ndarray:
    v = e.vectors
    s = e.sigma
    u = v[:, 0]
    dcu = np.einsum("abp,b->ap", dc, u)  # ∂C u, (m, p)
    proj = v.T @ dcu  # v_iᵀ ∂C u, (m, p)
    gap = s[0] - s[1:]
    gap = np.where(np.abs(gap) < _GAP_FLOOR * s[-1], -_GAP_FLOOR * s[-1], gap)
    coef = (v[:, 1:].T @ d) / gap  # (m-1,)
    d_ud = coef @ proj[1:]  # ∂(u·d), (p,)
    dfit = (-2.0 if mode == "along" else 2.0) * ud * d_ud
    grad = dfit / b
    if r < alpha:
        ds0 = proj[0]  # u0ᵀ ∂C u0
        vl = v[:, -1]
        dsl = np.einsum("a,abp,b->p", vl, dc, vl)
        dr = (dsl * s[0] - s[-1] * ds0) / (s[0] * s[0])
        grad = grad - fit / (b * b) * dr
    return grad


def residual_and_jacobian(
    js: np.ndarray, djs: np.ndarray, kj: np.ndarray, d: np.ndarray, mode: str, alpha: float
) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares form of the surrogate: g = ‖r‖² with

    r = (I − uuᵀ)d/√β (along: ‖r‖² = sin²θ/β) or r = (u·d)u/√β (perpendicular:
    ‖r‖² = cos²θ/β); both are invariant to the eigenvector's sign. Returns r (m,) and
    ∂r/∂x (m×p) for a Gauss–Newton solver (None when djs is None). Written with batched matmuls (variables
    first): this runs once per solver iteration.
    """
    jk = js / kj
    c = jk @ js.T
    sigma, v = np.linalg.eigh(c)
    top = max(float(sigma[-1]), 1e-280)
    sigma = np.maximum(sigma, max(top * SINGULAR_RATIO, 1e-280))
    u = v[:, 0]
    ud = float(u @ d)
    ratio = sigma[-1] / sigma[0]
    b = min(ratio, alpha)
    sb = np.sqrt(b)
    if djs is None:  # the residual alone (a trial point that may end the solve)
        return ((d - ud * u) if mode == "along" else ud * u) / sb, None
    t = djs.transpose(2, 0, 1) @ jk.T  # (p, m, m): ∂J K⁻¹ Jᵀ
    dc = t + t.transpose(0, 2, 1)
    proj = (dc @ u) @ v  # (p, m): v_iᵀ ∂C u
    gap = sigma[0] - sigma[1:]
    gap = np.where(np.abs(gap) < _GAP_FLOOR * sigma[-1], -_GAP_FLOOR * sigma[-1], gap)
    du = (proj[:, 1:] / gap) @ v[:, 1:].T  # (p, m)
    dud = du @ d  # (p,)
    if mode == "along":
        r = (d - ud * u) / sb
        drt = -(dud[:, None] * u + ud * du) / sb  # (p, m)
    else:
        r = ud * u / sb
        drt = (dud[:, None] * u + ud * du) / sb
    if ratio < alpha:
        vl = v[:, -1]
        dsl = (dc @ vl) @ vl
        dratio = (dsl * sigma[0] - sigma[-1] * proj[:, 0]) / (sigma[0] * sigma[0])
        drt = drt - dratio[:, None] * r / (2.0 * b)
    return r, drt.T


# The margin of the exact-axis conditions: (σmax − σmin)/tr C ≥ this, so the wanted axis is
# the stiffest with room to spare (λmax/λmin ≥ `guaranteed_ratio()` = 1.04)
EXACT_MARGIN = 0.02


def guaranteed_ratio(margin: float = EXACT_MARGIN) -> float:
    """The least λmax/λmin that the margin of `exact_axis_conditions` leaves in a plane."""
    return (1 + margin) / (1 - margin)


def axis_frame(d: np.ndarray, mode: str) -> tuple[np.ndarray, np.ndarray] | None:
    """The unit vector `a` the major axis must lie along and an orthonormal basis B (m−1, m)
    of the directions it must not: along: a = d; perpendicular in a plane: a = d rotated
    by 90°. None for perpendicular in 3-D, where the major axis may be anywhere in the
    plane normal to d (no single axis to hold it to)."""
    if len(d) == 2:
        normal = np.array([-d[1], d[0]])
        return (d, normal[None]) if mode == "along" else (normal, d[None])
    if mode != "along":
        return None
    _, _, vt = np.linalg.svd(d[None])  # rows 1, 2 span the plane normal to d
    return d, vt[1:]


def exact_axis_conditions(js: np.ndarray, djs: np.ndarray | None, kj: np.ndarray, a: np.ndarray, b: np.ndarray,
                          margin: float = EXACT_MARGIN):
    """The major axis exactly along `a` as smooth conditions on the compliance C (Eq. 2),
    normalised by tr C so they are unit-free: equalities Bᵀ C a / tr C = 0 (a is an
    eigenvector of C) and inequalities ≥ 0 that make it the one of least compliance with
    room to spare — in a plane (bᵀCb − aᵀCa)/tr C − margin, i.e. λmax/λmin ≥
    (1 + margin)/(1 − margin); in 3-D the trace and determinant of
    M = BᵀCB/tr C − (aᵀCa/tr C + margin)·I (both ≥ 0: M is positive semidefinite).

    Unlike θ, these stay smooth where the ellipse is nearly round, so a solver can pass
    the axis through a round ellipse to turn it quickly (a polyline's corner).
    Returns (eq (m−1,), ineq (1 or 2,), ∂eq (m−1, p), ∂ineq (·, p)); the derivatives are
    None when djs (m×n×p, ∂J_S/∂x_k) is None."""
    jk = js / kj
    c = jk @ js.T
    tr = np.trace(c)
    cn = c / tr
    eq = b @ cn @ a
    m_mat = None
    if len(a) == 2:
        ineq = np.array([b[0] @ cn @ b[0] - a @ cn @ a - margin])
    else:
        m_mat = b @ cn @ b.T - (a @ cn @ a + margin) * np.eye(2)
        ineq = np.array([np.trace(m_mat), np.linalg.det(m_mat)])
    if djs is None:
        return eq, ineq, None, None
    t = np.einsum("anp,bn->abp", djs, jk)
    dc = t + t.transpose(1, 0, 2)  # ∂C/∂x_k (m, m, p)
    dcn = (dc - cn[:, :, None] * np.einsum("aap->p", dc)[None, None]) / tr  # ∂(C/tr C)
    d_eq = np.einsum("ka,abp,b->kp", b, dcn, a)
    d_aca = np.einsum("a,abp,b->p", a, dcn, a)
    if m_mat is None:
        d_ineq = (np.einsum("a,abp,b->p", b[0], dcn, b[0]) - d_aca)[None]
    else:
        dm = np.einsum("ka,abp,lb->klp", b, dcn, b) - d_aca[None, None] * np.eye(2)[:, :, None]
        d_det = (dm[0, 0] * m_mat[1, 1] + m_mat[0, 0] * dm[1, 1] - dm[0, 1] * m_mat[1, 0] - m_mat[0, 1] * dm[1, 0])
        d_ineq = np.stack([dm[0, 0] + dm[1, 1], d_det])
    return eq, ineq, d_eq, d_ineq
