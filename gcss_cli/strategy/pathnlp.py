"""The whole path as one sparse nonlinear program: its data, objective and constraints.

Variables: the configurations q_1..q_N [rad] (and, with a stiffness schedule, the joint
stiffness Kj_1..Kj_N [N·m/rad]). Constraints: the held pose components at every waypoint
(Eq. 12, equalities), the joint limits (bounds), every joint step within its bound
|q_{k+1} − q_k| ≤ v_max·Δt (or the jump threshold when untimed; linear inequalities),
for a timed path with a controller its finite-difference accelerations and jerks (linear
inequalities, `PathNLP.linear`), and for a schedule its bounds and rate limit. Objective, in the paper's order of
priority: the axis error first — Σ_k e_k, the summed axis error [rad] itself (what the
mean reports and what the global search minimises), smoothed where it vanishes — then the
ellipse's elongation β (Eq. 11) with a small weight, so β only decides between
configurations whose axis errors are (nearly) equal. (Σ sin² e would weigh a waypoint by
its error and trade small errors for large ones; Σ |sin e| flattens towards 90°, so it
gives up waypoints already far off: on feasible 5 comp 3 of bench/feasible_tasks.py it
ended at 37.5° mean from the global search's 36.8°, where Σ e ends at 36.3°.) The
β-divided objective of Eq. 9/10 is not used here: summed over a path it rewards
elongation even where the axis is wrong.

Derivatives are exact (batched kinematics and the eigenvector derivative of the
compliance). The rows in IPOPT's order and their bounds are `pathrows`; the solve is
`wholepath.solve`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gcss_cli.model import batch, ellipse
from gcss_cli.model.clearance import Clearance

# β's term is at most BETA_WEIGHT a waypoint, against the axis error e [rad] itself: β can
# buy at most 1e-4 rad (0.006°) of axis error at a waypoint, so it comes second.
BETA_WEIGHT = 1e-4
# the axis error e [rad] smoothed as √(e² + s²): quadratic below s (0.6° here), so the
# objective is differentiable where the axis is met, and ≈ e above it
AXIS_SMOOTHING = 0.01
# below this sin e the factor e / sin e of ∂e is its limit 1 (the two differ by e²/6 < 2e-17)
SMALL_SINE = 1e-8
# cos e is floored here in ∂e = r·∂r / (sin e cos e): at e = 90° r·∂r vanishes with cos e
COS_FLOOR = 1e-9
# A pair of the scene enters the problem's clearance constraints at a waypoint where it is
# closer than its margin + this [m] at the start; a solution that brings another pair
# closer than the margin is not kept (`strategy.candidates.executable`). Each row costs a coal
# distance per evaluation: 0.1 m gave 125 rows on the UR5 arc and 5× its solve time.
CLEARANCE_WITHIN = 0.03

# what the major axis is held to (`ellipse.exact_frame`), one per waypoint for the problem with
# the axis held exactly
Frame = ellipse.ExactFrame
# per waypoint: the axis residual r (N,m), its Jacobian (N,m,p), λmax/λmin (N,) and its gradient (N,p)
AxisTerms = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


@dataclass
class PathNLP:
    """The data of the whole-path problem: plain arrays, no task schema."""

    kin: batch.BatchKinematics
    rows: np.ndarray  # rows of J_v spanning the stiffness space S
    kj: np.ndarray  # (n,) joint stiffness [N·m/rad]
    mode: str  # along | perpendicular
    alpha: float  # Eq. 11
    position: np.ndarray  # (N,3) target positions [m]
    rotation: np.ndarray  # (N,3,3) target rotations
    desired: np.ndarray  # (N,m) unit desired axes in S
    pose_idx: np.ndarray  # held pose components (indices into x, y, z, rx, ry, rz)
    lower: np.ndarray  # (n,) joint limits [rad] (±inf for continuous joints)
    upper: np.ndarray
    step: np.ndarray  # (N−1, n) largest joint step between consecutive waypoints [rad]
    kj_bounds: np.ndarray | None = None  # (n,2) [N·m/rad]: with `kj_rate`, Kj is scheduled
    kj_rate: np.ndarray | None = None  # (N−1, n) largest change of Kj between waypoints [N·m/rad]
    # (n,) [N·m/rad]: the scheduled variables are Kj / kj_scale, of order one like q [rad]
    # (unscaled, IPOPT's L-BFGS steps in Kj are far too short); None: 1
    kj_scale: np.ndarray | None = None
    # the axis term: "angle", Σ √(e² + AXIS_SMOOTHING²) (the summed error e [rad]), or
    # "squared", Σ sin² e (better conditioned: with Kj variables L-BFGS converges on it, on
    # the smoothed |sin e| it did not within wholepath.IPOPT.max_iter on tasks/planar_3r_arc_schedule.yaml:
    # 6.2° against 0.03°)
    axis_term: str = "angle"
    clearance: Clearance | None = None  # the scene's pairs (`model.clearance`); None: none checked
    # further linear rows over q: |L q| ≤ bound ((r, N·n) scipy sparse, (r,)): the finite-difference
    # accelerations and jerks of a timed path with a controller (`core.sweep.difference_limits`)
    linear: tuple[Any, np.ndarray] | None = None
    major_ratio: float = ellipse.MAJOR_RATIO  # the least λ1/λ2 the exact-axis conditions ask in 3-D
    # (q's bytes, kinematics, ∂J_S/∂q) at the last q evaluated (`_kinematics`)
    _kin_of: tuple[bytes, batch.Batch, np.ndarray] | None = field(default=None, init=False, repr=False, compare=False)

    @property
    def n_wp(self) -> int:
        """The number of waypoints N."""
        return len(self.position)

    @property
    def scheduled(self) -> bool:
        """Are the joint stiffnesses variables too (a stiffness schedule)?"""
        return self.kj_rate is not None


def split(p: PathNLP, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The configurations q (N,n) [rad] and joint stiffnesses Kj (N,n) [N·m/rad] of the
    variables x: Kj from x's second half times `kj_scale` when scheduled, else `p.kj` on every row.
    """
    n, nw = p.kin.n, p.n_wp
    q = x[: nw * n].reshape(nw, n)
    kj = x[nw * n:].reshape(nw, n) * kj_scale(p) if p.scheduled else np.broadcast_to(p.kj, (nw, n))
    return q, kj


def kj_scale(p: PathNLP) -> np.ndarray:
    """(n,) [N·m/rad]: the scheduled variables are Kj / this (`PathNLP.kj_scale`, ones when unset)."""
    return np.ones(p.kin.n) if p.kj_scale is None else np.asarray(p.kj_scale, float)


def axis_residuals(p: PathNLP, x: np.ndarray) -> AxisTerms:
    """Per waypoint the axis residual r_k (N,m) with ‖r_k‖² = sin²(axis error_k) —
    r = (I − uuᵀ)d along, (u·d)u perpendicular, u the major stiffness axis — its Jacobian
    (N,m,p) in the waypoint's own variables (q_k, then Kj_k when scheduled), λmax/λmin (N,)
    and its gradient (N,p), from the batched kernel of `ellipse` (`axis_residual`,
    `axis_derivative`, `ratio_derivative`).

    Args:
        p: the problem.
        x: the variables (q stacked [rad], then Kj / kj_scale when scheduled).

    Returns:
        (r, ∂r/∂x_k, λmax/λmin, its gradient), each with the waypoints first.
    """
    q, kj = split(p, x)
    b, djs = _kinematics(p, q)
    js = b.jv[:, p.rows]
    dc = ellipse.compliance_derivative(js, djs, kj)  # ∂C/∂q (N, m, m, n)
    if p.scheduled:  # then ∂C/∂(Kj/kj_scale)
        dc = np.concatenate([dc, ellipse.compliance_stiffness_derivative(js, kj, kj_scale(p))], axis=3)
    e = ellipse.decompose(ellipse.compliance(js, kj))
    r, jr = ellipse.axis_residual(e.major, p.desired, ellipse.axis_derivative(e, dc), p.mode)
    assert jr is not None  # asked with the axis' derivative
    return r, jr, e.ratio, ellipse.ratio_derivative(e, dc)


def _kinematics(p: PathNLP, q: np.ndarray) -> tuple[batch.Batch, np.ndarray]:
    """The batched kinematics at q (N,n) [rad] and ∂J_S/∂q (N,m,n,n), kept for the last q asked:
    IPOPT asks for the objective and the constraints at the same point, and each needs them.
    """
    key = q.tobytes()
    if p._kin_of is None or p._kin_of[0] != key:
        b = p.kin(q)
        p._kin_of = (key, b, batch.linear_jacobian_derivative(b)[:, p.rows])
    return p._kin_of[1], p._kin_of[2]


def beta_residuals(p: PathNLP, ratio: np.ndarray, dratio: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """β's term as residuals s_k (N,) with Jacobians (N,p): s = √w (1/ρ − 1/α)/(1 − 1/α) where
    ρ = λmax/λmin < α, else 0 — 1 for a round ellipse, 0 from α on (Eq. 11: β = min(ρ, α)),
    continuously differentiable, unlike the min itself.

    Args:
        p: the problem (its α).
        ratio: λmax/λmin at every waypoint (N,).
        dratio: its gradient in the waypoint's variables (N,p).

    Returns:
        (s (N,), ∂s (N,p)).
    """
    scale = np.sqrt(BETA_WEIGHT) / (1.0 - 1.0 / p.alpha)
    short = ratio < p.alpha
    s = np.where(short, scale * (1.0 / ratio - 1.0 / p.alpha), 0.0)
    ds = np.where(short[:, None], -scale / (ratio * ratio)[:, None] * dratio, 0.0)
    return s, ds


def objective_and_gradient(p: PathNLP, x: np.ndarray, terms: AxisTerms | None = None,
                           axis: bool = True) -> tuple[float, np.ndarray]:
    """Σ_k √(e_k² + AXIS_SMOOTHING²), e_k the axis error [rad] (Σ_k sin² e_k with
    `p.axis_term` "squared") + Σ_k s_k² (β's term, `beta_residuals`), and its gradient;
    β's term alone with `axis` False (where constraints hold the axis exactly).

    Args:
        p: the problem.
        x: the variables (q stacked [rad], then Kj / kj_scale when scheduled).
        terms: `axis_residuals(p, x)` when already computed.
        axis: whether the axis term is part of the objective.

    Returns:
        (the objective's value, its gradient in x (len(x),)).
    """
    r, jr, ratio, dratio = axis_residuals(p, x) if terms is None else terms
    s, ds = beta_residuals(p, ratio, dratio)
    rr = np.einsum("ma,ma->m", r, r)
    if p.axis_term == "squared":
        value = float(rr.sum() * axis + s @ s)
        grad = 2.0 * (np.einsum("map,ma->mp", jr, r) * axis + s[:, None] * ds)  # (N, p)
    else:
        sin_e = np.sqrt(np.minimum(rr, 1.0))  # ‖r‖ = sin e
        # ‖d − r‖ = cos e in both modes (r ⟂ d − r), exact near 90° where √(1 − ‖r‖²) cancels
        cos_e = np.linalg.norm(p.desired - r, axis=1)
        e = np.arctan2(sin_e, cos_e)
        root = np.sqrt(e * e + AXIS_SMOOTHING**2)
        # ∂e = r·∂r / (sin e cos e), with e / sin e → 1 as e → 0; as e → 90° (its maximum,
        # a kink) r·∂r vanishes with cos e, and the floor only keeps 0/0 finite
        e_over_sin = np.divide(e, sin_e, out=np.ones_like(e), where=sin_e > SMALL_SINE)
        factor = e_over_sin / (np.maximum(cos_e, COS_FLOOR) * root)
        value = float(root.sum() * axis + s @ s)
        grad = np.einsum("map,ma->mp", jr, r) * factor[:, None] * axis + 2.0 * s[:, None] * ds
    n = p.kin.n
    if not p.scheduled:
        return value, grad.ravel()
    return value, np.concatenate([grad[:, :n].ravel(), grad[:, n:].ravel()])


def pose_constraints(p: PathNLP, x: np.ndarray, jacobian: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """Stacked pose residuals (N·k,) [m, rad] and their Jacobian blocks (N,k,n) (None without `jacobian`)."""
    q, _ = split(p, x)
    b = _kinematics(p, q)[0]
    h, a = batch.pose_residual(b, p.position, p.rotation, p.pose_idx, jacobian)
    return h.ravel(), a


def exact_axis_constraints(p: PathNLP, x: np.ndarray, frames: list[Frame]) -> tuple[np.ndarray, np.ndarray, int]:
    """`ellipse.exact_axis_conditions` at every waypoint at once (frames[k] = `ellipse.exact_frame`
    of its desired axis; one mode, so all or none `in_plane`): values (N, e) — the equalities,
    then the inequalities (≥ 0) — their Jacobians in q (N, e, n), and the number of equalities.
    """
    q, kj = split(p, x)
    b, djs = _kinematics(p, q)
    a = np.array([f.axis for f in frames])  # (N, m)
    basis = np.array([f.basis for f in frames])  # (N, m−1, m)
    eq, ineq, d_eq, d_ineq = ellipse.exact_axis_conditions(b.jv[:, p.rows], djs, kj, a, basis, ratio=p.major_ratio,
                                                           in_plane=frames[0].in_plane)
    assert d_eq is not None and d_ineq is not None  # asked with djs
    return np.concatenate([eq, ineq], axis=1), np.concatenate([d_eq, d_ineq], axis=1), eq.shape[1]


def clearance_pairs(p: PathNLP, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The (waypoint, pair) rows (R,2) of the clearance constraints — the pairs closer than
    margin + CLEARANCE_WITHIN at each waypoint of q (N,n) [rad] — and their d − margin (R,) [m].
    """
    if p.clearance is None:
        return np.zeros((0, 2), dtype=int), np.zeros(0)
    rows, values = [], []
    for w in range(p.n_wp):
        v, _, which = p.clearance.rows(q[w], CLEARANCE_WITHIN)
        rows += [(w, int(k)) for k in which]
        values.append(v)
    return np.array(rows, dtype=int).reshape(-1, 2), np.concatenate(values)


def clearance_constraints(p: PathNLP, x: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """D − margin ≥ 0 of the (waypoint, pair) rows (R,2): values (R,) [m], gradients in
    their waypoint's joints (R,n) [m/rad].
    """
    if p.clearance is None or not len(rows):
        return np.zeros(0), np.zeros((0, p.kin.n))
    return p.clearance.rows_along(split(p, x)[0], rows)

