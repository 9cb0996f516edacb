"""The least active Cartesian stiffness that completes the ellipse's shape (docs/method.md).

Pure numpy on one waypoint, in S coordinates (m = 2 or 3): the passive stiffness
`K_p = (J_S Kj⁻¹ J_Sᵀ)⁻¹` [N/m] (Eq. 2) and an active stiffness `K_a` [N/m] that a
Cartesian impedance controller adds, so that the total `K = K_p + K_a` has its major axis
exactly on a unit axis `a` with λmax/λmin ≥ α:

    Bᵀ K a = 0                      (a is an eigenvector of K; B: orthonormal complement of a)
    Bᵀ K B ⪯ (aᵀ K a / α) · I       (every other direction at most 1/α as stiff)
    K_a ⪰ 0                         (the active part stores energy: the impedance stays passive)

The first is linear, the second a linear matrix inequality (exactly the ratio condition in
a plane, a sufficient one in 3-D). In the frame (a, B), K_p = [[p, rᵀ], [r, S]]: the
equality fixes K_a's off-diagonal block to −r, so K_a = [[x, −rᵀ], [−r, Z]] and Z ⪰ rrᵀ/x.
Replacing Z by rrᵀ/x keeps every constraint and lowers K_a in the PSD order, so the least
K_a is rank one, K_a = w wᵀ with w = (√x, −r/√x), and every unitarily invariant norm of it
(largest eigenvalue, trace, Frobenius) equals ‖w‖² = x + ‖r‖²/x. The least x ≥ ‖r‖ (the
minimiser of x + ‖r‖²/x) that satisfies λmax(S + rrᵀ/x) ≤ (p + x)/α is a quadratic's root in
a plane and a one-dimensional convex root in 3-D: no solver is needed.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from gcss_cli.model import ellipse

# Relative margin on α: the total's ratio is at least α·(1 + margin), so that round-off
# never puts a recomputed ratio below α.
RATIO_MARGIN = 1e-9
# Relative width to which the 3-D root is bisected (on the side that meets the ratio).
ROOT_RTOL = 1e-13
# Below this coupling ‖Bᵀ K_p a‖ (relative to aᵀ K_p a) `a` already is an eigenvector of K_p.
EIGENVECTOR_TOL = 1e-15


def passive_stiffness(js: np.ndarray, kj: np.ndarray) -> np.ndarray:
    """The passive Cartesian stiffness K_p = C⁻¹ (m×m) [N/m] of J_S (m×n) and Kj (n,) [N·m/rad],
    from the guarded decomposition of the compliance (finite near a singularity).
    """
    e = ellipse.decompose(ellipse.compliance(js, kj))
    k: np.ndarray = (e.vectors / e.sigma) @ e.vectors.T
    return k


def total_ellipse(k: np.ndarray) -> ellipse.Ellipse:
    """The ellipse of a stiffness K (m×m) [N/m]: the decomposition of its compliance K⁻¹."""
    return ellipse.decompose(np.linalg.inv(0.5 * (k + k.T)))


def axis_met(k: np.ndarray, d: np.ndarray, mode: str, max_axis_error_rad: float) -> bool:
    """Whether the major axis of a stiffness K (m×m) [N/m] meets the task's axis at a waypoint:
    axis error (θ along, π/2 − θ perpendicular) ≤ `max_axis_error_rad`, the figure verify checks.
    """
    e = total_ellipse(k)
    return bool(ellipse.axis_error(ellipse.axis_angle(e.major, d), mode) <= max_axis_error_rad)


def target_axis(k_p: np.ndarray, d: np.ndarray, mode: str) -> np.ndarray:
    """The unit axis the total's major axis is put on: d (along); in a plane d turned by 90°
    (perpendicular); in 3-D perpendicular, the passive stiffness's stiffest direction within
    the plane normal to d (the top eigenvector of K_p restricted to it), so the active part
    works with the passive ellipsoid rather than against it.
    """
    frame = ellipse.axis_frame(d, mode)
    if frame is not None:
        return np.asarray(frame[0], dtype=float)
    plane = _complement(d)  # (2, 3) orthonormal rows spanning the plane normal to d
    _, vec = np.linalg.eigh(plane @ k_p @ plane.T)
    a: np.ndarray = plane.T @ vec[:, -1]
    return a / float(np.linalg.norm(a))


def _complement(a: np.ndarray) -> np.ndarray:
    """Orthonormal rows B ((m−1)×m) spanning the directions normal to the unit vector a
    (the kernel's frame of an axis held `along` a).
    """
    frame = ellipse.axis_frame(a, "along")
    assert frame is not None
    return np.asarray(frame[1], dtype=float)


def least_active(k_p: np.ndarray, a: np.ndarray, alpha: float, margin: float = RATIO_MARGIN,
                 rtol: float = ROOT_RTOL) -> np.ndarray:
    """The least PSD K_a (m×m) [N/m] such that K_p + K_a has `a` (unit, m) as an eigenvector
    with every other eigenvalue at most aᵀKa/(α(1 + margin)) — the module docstring's problem.

    The minimiser is rank one and the same in every unitarily invariant norm; its largest
    eigenvalue (= trace) is `effort(K_a)`. Zero when K_p already satisfies the conditions. In 3-D
    the root is bracketed to the relative width `rtol`, on its feasible side.
    """
    a = a / np.linalg.norm(a)
    b = _complement(a)
    k_p = 0.5 * (k_p + k_p.T)
    p = float(a @ k_p @ a)
    r = b @ k_p @ a  # (m−1,)
    s = b @ k_p @ b.T  # (m−1, m−1)
    al = alpha * (1.0 + margin)
    rn = float(np.linalg.norm(r))
    if rn <= EIGENVECTOR_TOL * max(p, 1.0):  # already an eigenvector: only the ratio may need stiffness along a
        x = max(0.0, al * float(np.linalg.eigvalsh(s)[-1]) - p)
        return x * np.outer(a, a)

    def excess(x: float) -> float:  # convex, decreasing in x > 0: λmax(S + rrᵀ/x) − (p + x)/α
        return float(np.linalg.eigvalsh(s + np.outer(r, r) / x)[-1]) - (p + x) / al

    # bracket: λmax(S + rrᵀ/x) ≤ λmax(S) + ‖r‖²/x, so the plane's root with s = λmax(S) is feasible
    c = al * float(np.linalg.eigvalsh(s)[-1]) - p
    hi = 0.5 * (c + np.sqrt(c * c + 4.0 * al * rn * rn))
    x_lo = hi if len(a) == 2 else _feasible_root(excess, hi, rtol)
    x = max(rn, x_lo)
    w = np.sqrt(x) * a - (r @ b) / np.sqrt(x)
    k_a: np.ndarray = np.outer(w, w)
    return k_a


def _feasible_root(excess: Callable[[float], float], hi: float, rtol: float) -> float:
    """The least x in (0, hi] with excess(x) ≤ 0, for a decreasing `excess` with excess(hi) ≤ 0,
    by bisection that keeps the feasible end (so the result always meets the condition).
    """
    if excess(hi) > 0.0:  # round-off at the bound itself
        return hi
    lo = 0.0
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:
            break
        if excess(mid) <= 0.0:
            hi = mid
        else:
            lo = mid
    return hi


def effort(k_a: np.ndarray) -> float:
    """The size of an active stiffness: its largest eigenvalue [N/m] (0 for none)."""
    return max(0.0, float(np.linalg.eigvalsh(0.5 * (k_a + k_a.T))[-1]))


def waypoint_active(js: np.ndarray, kj: np.ndarray, d: np.ndarray, mode: str, alpha: float,
                    max_axis_error_rad: float, margin: float = RATIO_MARGIN) -> np.ndarray:
    """The active stiffness K_a (m×m) [N/m] at one waypoint: zero where the passive stiffness
    of J_S (m×n) and Kj (n,) [N·m/rad] meets the axis threshold alone (`axis_met`: what the
    passive result is verified on, so a task that passes without the active part needs none),
    else `least_active` on `target_axis`, whose total also reaches the ratio `alpha`.
    """
    k_p = passive_stiffness(js, kj)
    if axis_met(k_p, d, mode, max_axis_error_rad):
        return np.zeros_like(k_p)
    return least_active(k_p, target_axis(k_p, d, mode), alpha, margin)
