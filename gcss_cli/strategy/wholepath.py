"""The whole path as one sparse nonlinear program, solved by IPOPT (through casadi).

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
compliance); the constraint Jacobian is block-banded; the Hessian is IPOPT's L-BFGS
(measured: a Gauss–Newton Hessian with the pose constraints' exact curvature converged
no faster and, where ellipses pass through round, failed from starts L-BFGS recovers
from).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcss_cli import host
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
# IPOPT iterations. Converged solves here take 12-150; on hard 10 of `make bench-hard` the
# whole-path problem needs 357 (44.56° mean, where 200 stop it at 44.77°). Of the 74 tasks of
# bench/compare.py's four sets no other mean moved by more than 0.04°; the five whose
# solves reach 200 take 1.5-1.7× as long (the hard rows of `make bench` stop below 60)
MAX_ITER = 400
TOL = 1e-8  # IPOPT's convergence tolerance (scaled KKT error)
CONSTRAINT_TOL = 1e-10  # pose residual [m, rad] IPOPT must reach: far below verify's thresholds
# The joint steps are held this fraction inside their bounds: where IPOPT stops at its
# iteration limit a little off the pose, the projection onto the pose afterwards moves a
# step by a few 1e-6 of its bound (on the 106° corner from seed 3 that lost an exact-axis
# solution at 1.000001-1.000005× the bound)
STEP_ROOM = 1e-5
# IPOPT also stops once, for 5 iterations in a row, the objective changes by less than
# ACCEPTABLE_OBJ_CHANGE (relative) with the scaled KKT error below ACCEPTABLE_TOL and the
# constraints held to ACCEPTABLE_CONSTRAINT_TOL: the axis error no longer moves. Near a
# solution L-BFGS brings the dual infeasibility down slowly: on the tilted arc of bench/tasks
# the two solves took 104 and 193 iterations where 40 and 83 reach the same mean axis error
# to 2e-4 deg.
ACCEPTABLE_TOL = 1e-3
ACCEPTABLE_OBJ_CHANGE = 1e-6
ACCEPTABLE_CONSTRAINT_TOL = 1e-9
# The start is kept where it is. By default IPOPT moves a start lying on or near a bound
# inside it, by min(1e-2·max(1, |bound|), 1e-2·(upper − lower)) — for a joint at its limit
# 0.01-0.06 rad, against step bounds of 0.01-0.5 rad — and the slacks of the step
# inequalities by 2 % of their bound. A global search's path has joints at their limits,
# and the constant Kj of Eq. 13 lies on its bounds. On the UR5 arc of tests/test_method.py
# (one search) the problem from a path at 0.017° mean ended at 4.1° mean; with its start
# kept, at 0.018° (keeping only the slacks' start, and μ capped at 1e-4, at 4.9°).
KEEP_START = 1e-8
# A pair of the scene enters the problem's clearance constraints at a waypoint where it is
# closer than its margin + this [m] at the start; a solution that brings another pair
# closer than the margin is not kept (`strategy.method.executable`). Each row costs a coal
# distance per evaluation: 0.1 m gave 125 rows on the UR5 arc and 5× its solve time.
CLEARANCE_WITHIN = 0.03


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
    # the smoothed |sin e| it did not within MAX_ITER on tasks/planar_3r_arc_schedule.yaml:
    # 6.2° against 0.03°)
    axis_term: str = "angle"
    clearance: Clearance | None = None  # the scene's pairs (`model.clearance`); None: none checked
    # further linear rows over q: |L q| ≤ bound ((r, N·n) scipy sparse, (r,)): the finite-difference
    # accelerations and jerks of a timed path with a controller (`core.sweep.difference_limits`)
    linear: tuple | None = None

    @property
    def n_wp(self) -> int:
        return len(self.position)

    @property
    def scheduled(self) -> bool:
        return self.kj_rate is not None


@dataclass
class NLPResult:
    q: np.ndarray  # (N,n) [rad]
    kj: np.ndarray  # (N,n) [N·m/rad] (constant rows unless scheduled)
    converged: bool
    status: str  # IPOPT's return status
    iterations: int
    constraint_violation: float  # largest pose residual [m, rad]
    stationarity: float  # ‖∇ Lagrangian‖∞ at the solution (first-order optimality)
    time_s: float


def _split(p: PathNLP, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n, nw = p.kin.n, p.n_wp
    q = x[: nw * n].reshape(nw, n)
    kj = x[nw * n:].reshape(nw, n) * _kj_scale(p) if p.scheduled else np.broadcast_to(p.kj, (nw, n))
    return q, kj


def _kj_scale(p: PathNLP) -> np.ndarray:
    return np.ones(p.kin.n) if p.kj_scale is None else np.asarray(p.kj_scale, float)


def axis_residuals(p: PathNLP, x: np.ndarray):
    """Per waypoint the axis residual r_k (N,m) with ‖r_k‖² = sin²(axis error_k) —
    r = (I − uuᵀ)d along, (u·d)u perpendicular, u the major stiffness axis — its Jacobian
    (N,m,p) in the waypoint's own variables (q_k, then Kj_k when scheduled), λmax/λmin (N,)
    and its gradient (N,p), from the batched kernel of `ellipse` (`axis_residual`,
    `axis_derivative`, `ratio_derivative`).
    """
    q, kj = _split(p, x)
    b = p.kin(q)
    js = b.jv[:, p.rows]
    djs = batch.linear_jacobian_derivative(b)[:, p.rows]  # (N, m, n, n)
    dc = ellipse.compliance_derivative(js, djs, kj)  # ∂C/∂q (N, m, m, n)
    if p.scheduled:  # then ∂C/∂(Kj/kj_scale)
        dc = np.concatenate([dc, ellipse.compliance_stiffness_derivative(js, kj, _kj_scale(p))], axis=3)
    e = ellipse.decompose(ellipse.compliance(js, kj))
    r, jr = ellipse.axis_residual(e.major, p.desired, ellipse.axis_derivative(e, dc), p.mode)
    return r, jr, e.ratio, ellipse.ratio_derivative(e, dc)


def beta_residuals(p: PathNLP, ratio: np.ndarray, dratio: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """β's term as residuals s_k (N,) with Jacobians (N,p): s = √w (1/ρ − 1/α)/(1 − 1/α) where
    ρ = λmax/λmin < α, else 0 — 1 for a round ellipse, 0 from α on (Eq. 11: β = min(ρ, α)),
    continuously differentiable, unlike the min itself.
    """
    scale = np.sqrt(BETA_WEIGHT) / (1.0 - 1.0 / p.alpha)
    short = ratio < p.alpha
    s = np.where(short, scale * (1.0 / ratio - 1.0 / p.alpha), 0.0)
    ds = np.where(short[:, None], -scale / (ratio * ratio)[:, None] * dratio, 0.0)
    return s, ds


def objective_and_gradient(p: PathNLP, x: np.ndarray, terms=None, axis: bool = True) -> tuple[float, np.ndarray]:
    """Σ_k √(e_k² + AXIS_SMOOTHING²), e_k the axis error [rad] (Σ_k sin² e_k with
    `p.axis_term` "squared") + Σ_k s_k² (β's term, `beta_residuals`), and its gradient;
    β's term alone with `axis` False (where constraints hold the axis exactly).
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


def pose_constraints(p: PathNLP, x: np.ndarray, jacobian: bool = True):
    """Stacked pose residuals (N·k,) and their Jacobian blocks (N,k,n)."""
    q, _ = _split(p, x)
    b = p.kin(q)
    h, a = batch.pose_residual(b, p.position, p.rotation, p.pose_idx, jacobian)
    return h.ravel(), a


def exact_axis_constraints(p: PathNLP, x: np.ndarray, frames: list) -> tuple[np.ndarray, np.ndarray, int]:
    """`ellipse.exact_axis_conditions` at every waypoint at once (frames[k] = `ellipse.axis_frame`
    of its desired axis): values (N, e) — the m−1 equalities Bᵀ(C/tr C)a, then the inequalities
    (≥ 0) — their Jacobians in q (N, e, n), and the number of equalities.
    """
    q, kj = _split(p, x)
    b = p.kin(q)
    a = np.array([f[0] for f in frames])  # (N, m)
    basis = np.array([f[1] for f in frames])  # (N, m−1, m)
    eq, ineq, d_eq, d_ineq = ellipse.exact_axis_conditions(
        b.jv[:, p.rows], batch.linear_jacobian_derivative(b)[:, p.rows], kj, a, basis)
    return np.concatenate([eq, ineq], axis=1), np.concatenate([d_eq, d_ineq], axis=1), a.shape[1] - 1


def clearance_pairs(p: PathNLP, q: np.ndarray) -> np.ndarray:
    """The (waypoint, pair) rows (R,2) of the clearance constraints: the pairs closer than
    margin + CLEARANCE_WITHIN at each waypoint of q (N,n).
    """
    if p.clearance is None:
        return np.zeros((0, 2), dtype=int)
    rows = [(w, k) for w in range(p.n_wp) for k in p.clearance.rows(q[w], CLEARANCE_WITHIN)[2]]
    return np.array(rows, dtype=int).reshape(-1, 2)


def clearance_constraints(p: PathNLP, x: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """D − margin ≥ 0 of the (waypoint, pair) rows (R,2): values (R,) [m], gradients in
    their waypoint's joints (R,n) [m/rad].
    """
    if p.clearance is None or not len(rows):
        return np.zeros(0), np.zeros((0, p.kin.n))
    return p.clearance.rows_along(_split(p, x)[0], rows)


def _memo(cache: dict, name: str, x: np.ndarray, compute: Callable[[], Any]) -> Any:
    """compute()'s value at x, computed once for the last x asked under `name`."""
    key = x.tobytes()
    if cache.get(name + "_key") != key:
        cache[name + "_key"], cache[name] = key, compute()
    return cache[name]


def _waypoint_rows(p: PathNLP, x: np.ndarray, exact_axis: list | None) -> tuple[np.ndarray, np.ndarray]:
    """(values, Jacobian blocks) of the rows of each waypoint: the pose residuals, then the
    exact-axis conditions when `exact_axis` gives a frame per waypoint.
    """
    h, a = pose_constraints(p, x)
    if exact_axis is not None:
        e, de, _ = exact_axis_constraints(p, x, exact_axis)
        h = np.concatenate([h.reshape(p.n_wp, len(p.pose_idx)), e], axis=1).ravel()
        a = np.concatenate([a, de], axis=1)
    return h, a


def _waypoint_row_bounds(p: PathNLP, x0: np.ndarray, exact_axis: list | None) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of one waypoint's rows: the pose residuals = 0, then the exact-axis
    equalities = 0 and its margins ≥ 0.
    """
    lb, ub = np.zeros(len(p.pose_idx)), np.zeros(len(p.pose_idx))
    if exact_axis is None:
        return lb, ub
    e0, _, n_eq = exact_axis_constraints(p, x0, exact_axis)
    n_in = e0.shape[1] - n_eq
    return np.r_[lb, np.zeros(n_eq + n_in)], np.r_[ub, np.zeros(n_eq), np.full(n_in, np.inf)]


def _jacobian_layout(p: PathNLP, k: int, q_start: np.ndarray, nx: int) -> tuple:
    """The constraint rows' layout: g = (k rows per waypoint, joint steps ((N−1)·n)[, Kj steps],
    the linear rows, the clearance rows of the pairs near q_start (N,n) [rad]), evaluated by one
    callback with its sparse Jacobian, so casadi differentiates nothing itself. Returns (the
    number of rows, the linear rows (COO) or None, the clearance pairs, casadi's sparsity, the
    column-major order of the triplets, the constant Jacobian entries).
    """
    import casadi as ca

    n, nw = p.kin.n, p.n_wp
    diff = _difference_matrix(nw, n)
    blocks = [_pose_pattern(nw, k, n), (diff.row + nw * k, diff.col, diff.data)]
    if p.scheduled:
        blocks.append((diff.row + nw * k + (nw - 1) * n, diff.col + nw * n, diff.data))
    n_g = nw * k + (nw - 1) * n * (2 if p.scheduled else 1)
    lin = None if p.linear is None else p.linear[0].tocoo()
    if lin is not None:
        blocks.append((lin.row + n_g, lin.col, lin.data))
        n_g += lin.shape[0]
    clear_rows = clearance_pairs(p, q_start)  # last, after the rows above: d − margin ≥ 0
    blocks.append((n_g + np.repeat(np.arange(len(clear_rows)), n),
                   (clear_rows[:, :1] * n + np.arange(n)).ravel(), None))
    n_g += len(clear_rows)
    rows = np.concatenate([b[0] for b in blocks])
    cols = np.concatenate([b[1] for b in blocks])
    jac_sparsity = ca.Sparsity.triplet(n_g, nx, rows.tolist(), cols.tolist())
    order = np.lexsort((rows, cols))  # casadi stores column-major
    constant = np.concatenate([b[2] for b in blocks[1:-1]])
    return n_g, lin, clear_rows, jac_sparsity, order, constant


def _bounds(p: PathNLP, per_wp_lb: np.ndarray, per_wp_ub: np.ndarray,
            n_clear: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(lbg, ubg, lbx, ubx) of the whole-path problem, in `solve`'s row order: the rows of each
    waypoint (`per_wp_lb/ub`), the joint steps within their bounds less STEP_ROOM, the Kj steps
    and bounds when scheduled, the linear rows, then the n_clear clearance rows (≥ 0).
    """
    nw = p.n_wp
    lbg = [np.tile(per_wp_lb, nw), -(1.0 - STEP_ROOM) * p.step.ravel()]
    ubg = [np.tile(per_wp_ub, nw), (1.0 - STEP_ROOM) * p.step.ravel()]
    lbx = [np.tile(p.lower, nw)]
    ubx = [np.tile(p.upper, nw)]
    if p.scheduled:
        lbg.append(-(p.kj_rate / _kj_scale(p)).ravel())
        ubg.append((p.kj_rate / _kj_scale(p)).ravel())
        lbx.append(np.tile(p.kj_bounds[:, 0] / _kj_scale(p), nw))
        ubx.append(np.tile(p.kj_bounds[:, 1] / _kj_scale(p), nw))
    if p.linear is not None:
        lbg.append(-(1.0 - STEP_ROOM) * p.linear[1])
        ubg.append((1.0 - STEP_ROOM) * p.linear[1])
    lbg.append(np.zeros(n_clear))
    ubg.append(np.full(n_clear, np.inf))
    return np.concatenate(lbg), np.concatenate(ubg), np.concatenate(lbx), np.concatenate(ubx)


def _ipopt_options(max_iter: int, time_limit_s: float | None, stop: object) -> dict:
    """IPOPT's options for the whole-path problem: limited-memory Hessian, the tolerances named
    above, the start kept (KEEP_START), the wall-time limit and the iteration callback `stop`.
    """
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
            "ipopt.hessian_approximation": "limited-memory",
            "ipopt.max_iter": max_iter, "ipopt.tol": TOL, "ipopt.constr_viol_tol": CONSTRAINT_TOL,
            "ipopt.acceptable_tol": ACCEPTABLE_TOL, "ipopt.acceptable_iter": 5,
            "ipopt.acceptable_obj_change_tol": ACCEPTABLE_OBJ_CHANGE,
            "ipopt.acceptable_constr_viol_tol": ACCEPTABLE_CONSTRAINT_TOL,
            **{f"ipopt.{o}": KEEP_START for o in ("bound_push", "bound_frac", "slack_bound_push", "slack_bound_frac")}}
    if time_limit_s is not None:
        opts["ipopt.max_wall_time"] = max(time_limit_s, 1e-3)
    opts["iteration_callback"] = stop
    return opts


def solve(p: PathNLP, q_start: np.ndarray, kj_start: np.ndarray | None = None, max_iter: int = MAX_ITER,
          time_limit_s: float | None = None, exact_axis: list | None = None) -> NLPResult:
    """Solve the whole-path problem from q_start (N,n) (and kj_start (N,n) when scheduled).
    With `exact_axis` (a frame per waypoint, `ellipse.axis_frame`), the major axis is held
    exactly at every waypoint as constraints (smooth where the ellipse is round, so it can
    turn the axis through a corner) and β alone is the objective.
    """
    import casadi as ca

    t0 = time.perf_counter()
    n, nw, k = p.kin.n, p.n_wp, len(p.pose_idx)
    nq = nw * n
    nx = nq + (nq if p.scheduled else 0)
    x0 = q_start.ravel().copy()
    if p.scheduled:
        kj0 = np.broadcast_to(p.kj if kj_start is None else kj_start, (nw, n)) / _kj_scale(p)
        x0 = np.concatenate([x0, kj0.ravel()])

    cache: dict = {}  # each callback's value at the last x it was asked at (IPOPT asks again)

    def terms(x):
        return _memo(cache, "r", x, lambda: axis_residuals(p, x))

    def obj(x):
        return _memo(cache, "f", x, lambda: objective_and_gradient(p, x, terms(x), axis=exact_axis is None))

    def cons(x):  # per waypoint: the pose residuals, then the exact-axis conditions when asked
        return _memo(cache, "h", x, lambda: _waypoint_rows(p, x, exact_axis))

    per_wp_lb, per_wp_ub = _waypoint_row_bounds(p, x0, exact_axis)
    k = len(per_wp_lb)  # rows per waypoint
    n_g, lin, clear_rows, jac_sparsity, order, constant = _jacobian_layout(p, k, q_start, nx)

    def clear(x):
        return _memo(cache, "c", x, lambda: clearance_constraints(p, x, clear_rows))

    def g_value(x):
        h, _ = cons(x)
        d = [np.diff(x[:nq].reshape(nw, n), axis=0).ravel()]
        if p.scheduled:
            d.append(np.diff(x[nq:].reshape(nw, n), axis=0).ravel())
        if lin is not None:
            d.append(lin @ x[:nq])
        return np.concatenate([h] + d + [clear(x)[0]])

    def g_jacobian(x):
        return np.concatenate([cons(x)[1].ravel(), constant, clear(x)[1].ravel()])[order]

    raised: list[BaseException] = []  # a Ctrl-C in a callback: IPOPT only stops, CasADi keeps it from us
    f_fun = _callback("f", nx, ca.Sparsity.dense(1, 1), lambda x: obj(x)[0],
                      ca.Sparsity.dense(1, nx), lambda x: obj(x)[1][None, :], raised)
    g_fun = _callback("g", nx, ca.Sparsity.dense(n_g, 1), g_value, jac_sparsity, g_jacobian, raised)
    x = ca.MX.sym("x", nx)  # f_fun, g_fun must outlive the solve: they are locals until it returns
    lbg, ubg, lbx_a, ubx_a = _bounds(p, per_wp_lb, per_wp_ub, len(clear_rows))
    stop = _stop_on_interrupt(nx, n_g)  # IPOPT asks it after every iteration
    opts = _ipopt_options(max_iter, time_limit_s, stop)
    x0 = np.clip(x0, lbx_a, ubx_a)
    # an interrupt (Ctrl-C, SIGTERM) is only recorded while CasADi runs (building the solver
    # calls back into Python too), the iteration callback stops IPOPT, and it is raised after:
    # raised in a callback, CasADi would catch it or turn it into a RuntimeError
    with host.interrupts_polled():
        solver = ca.nlpsol("gcss_path", "ipopt", {"x": x, "f": f_fun(x), "g": g_fun(x)}, opts)
        sol = solver(x0=x0, lbx=lbx_a, ubx=ubx_a, lbg=lbg, ubg=ubg)
    if raised:  # Python's own Ctrl-C (a library caller's, without the polled handler) ends the run too
        raise raised[0]
    xs = np.array(sol["x"]).ravel()
    return _result(p, xs, sol, solver.stats(), cons(xs), clear(xs)[1], clear_rows, exact_axis is None, t0)


def _result(p: PathNLP, xs: np.ndarray, sol: dict, stats: dict, rows: tuple, clear_jac: np.ndarray,
            clear_rows: np.ndarray, axis: bool, t0: float) -> NLPResult:
    """The solve's `NLPResult` at IPOPT's point xs: the pose rows' largest residual, and the
    stationarity with the clearance rows' share J_cᵀ λ_c added to the bound multipliers.
    """
    n, nw, nx = p.kin.n, p.n_wp, len(xs)
    q, kj = _split(p, xs)
    h, a = rows
    pose = h.reshape(nw, -1)[:, : len(p.pose_idx)]
    lam_g = np.array(sol["lam_g"]).ravel()
    lam_c = lam_g[len(lam_g) - len(clear_rows):]
    clear_part = np.zeros(nx)  # J_cᵀ λ_c, the clearance rows' share of the stationarity
    np.add.at(clear_part, (clear_rows[:, :1] * n + np.arange(n)).ravel(), (clear_jac * lam_c[:, None]).ravel())
    return NLPResult(q=q.copy(), kj=np.array(kj), converged=bool(stats["success"]),
                     status=str(stats["return_status"]), iterations=int(stats["iter_count"]),
                     constraint_violation=float(np.abs(pose).max(initial=0.0)),
                     stationarity=stationarity(p, xs, a, lam_g[: len(lam_g) - len(clear_rows)],
                                               np.array(sol["lam_x"]).ravel() + clear_part, axis=axis),
                     time_s=time.perf_counter() - t0)


def stationarity(p: PathNLP, x: np.ndarray, pose_jac: np.ndarray, lam_g: np.ndarray, lam_x: np.ndarray,
                 axis: bool = True) -> float:
    """‖∇f + J_gᵀ λ_g + λ_x‖∞: the first-order optimality (KKT) residual at x, for the
    multipliers of the constraints g = (pose residuals, joint steps[, Kj steps][, linear rows])
    and of the bounds (the clearance rows' share comes with `lam_x`), computed here from the
    problem's own derivatives.
    """
    n, nw, k = p.kin.n, p.n_wp, pose_jac.shape[1]  # k: nonlinear constraint rows per waypoint
    grad = objective_and_gradient(p, x, axis=axis)[1].copy()
    lam_h = lam_g[: nw * k].reshape(nw, k)
    grad[: nw * n] += np.einsum("wkn,wk->wn", pose_jac, lam_h).ravel()
    blocks = [(0, lam_g[nw * k: nw * k + (nw - 1) * n])]
    if p.scheduled:
        blocks.append((nw * n, lam_g[nw * k + (nw - 1) * n: nw * k + 2 * (nw - 1) * n]))
    for start, lam in blocks:  # d_k = x_{k+1} − x_k: ∂/∂x_{k+1} = +λ_k, ∂/∂x_k = −λ_k
        lam = lam.reshape(nw - 1, n)
        part = np.zeros((nw, n))
        part[1:] += lam
        part[:-1] -= lam
        grad[start: start + nw * n] += part.ravel()
    if p.linear is not None:
        grad[: nw * n] += p.linear[0].T @ lam_g[len(lam_g) - p.linear[0].shape[0]:]
    return float(np.abs(grad + lam_x).max())


def _pose_pattern(nw: int, k: int, n: int):
    """(rows, cols, None) of the block-diagonal pose Jacobian: waypoint w's k rows × its n columns."""
    rows = np.repeat(np.arange(nw * k), n)
    cols = np.broadcast_to(np.arange(nw)[:, None, None] * n + np.arange(n)[None, None, :], (nw, k, n)).ravel()
    return rows, cols, None


def _difference_matrix(nw: int, n: int):
    """D with (D x)_k = x_{k+1} − x_k for x the N stacked n-vectors (COO, (N−1)·n × N·n)."""
    from scipy.sparse import coo_matrix

    r = np.arange((nw - 1) * n)
    values = np.r_[-np.ones(len(r)), np.ones(len(r))]
    return coo_matrix((values, (np.r_[r, r], np.r_[r, r + n])), shape=((nw - 1) * n, nw * n))


def _stop_on_interrupt(nx: int, n_g: int):
    """IPOPT's intermediate callback (CasADi's `iteration_callback`): stop the solve once an
    interrupting signal was received (`host.received`).
    """
    import casadi as ca

    class Stop(ca.Callback):
        def __init__(self):
            ca.Callback.__init__(self)
            self.construct("gcss_stop", {})

        def get_n_in(self):
            return ca.nlpsol_n_out()

        def get_n_out(self):
            return 1

        def get_name_in(self, i):
            return ca.nlpsol_out(i)

        def get_name_out(self, i):
            return "stop"

        def get_sparsity_in(self, i):
            size = {"x": nx, "lam_x": nx, "g": n_g, "lam_g": n_g, "f": 1}.get(ca.nlpsol_out(i), 0)
            return ca.Sparsity.dense(size, 1) if size else ca.Sparsity(0, 0)

        def eval(self, arg):
            return [ca.DM(1.0 if host.received() is not None else 0.0)]

    return Stop()


def _callback(name: str, nx: int, out_sparsity, fn, jac_sparsity, jac_fn, raised: list[BaseException]):
    """A casadi function of x (nx,) evaluated by numpy, with its Jacobian also by numpy.
    A KeyboardInterrupt (or SystemExit) that an evaluation raises is appended to `raised`
    (CasADi catches it and only ends the solve with "NonIpopt_Exception_Thrown"), for the
    caller to raise again; an error ends the solve with that status, as before.
    """
    import casadi as ca

    def kept(f):
        def call(*args):
            try:
                return f(*args)
            except (KeyboardInterrupt, SystemExit) as e:
                raised.append(e)
                raise

        return call

    class Jac(ca.Callback):
        def __init__(self):
            ca.Callback.__init__(self)
            self.construct(name + "_jac", {})

        def get_n_in(self):
            return 2

        def get_n_out(self):
            return 1

        def get_sparsity_in(self, i):
            return ca.Sparsity.dense(nx, 1) if i == 0 else out_sparsity

        def get_sparsity_out(self, i):
            return jac_sparsity

        @kept
        def eval(self, arg):
            values = np.asarray(jac_fn(np.array(arg[0]).ravel()), dtype=float)
            if values.ndim == 2:  # dense
                return [ca.DM(values)]
            return [ca.DM(jac_sparsity, values)]

    class Fun(ca.Callback):
        def __init__(self):
            ca.Callback.__init__(self)
            self._jacobians: list = []
            self.construct(name, {"enable_fd": False})

        def get_n_in(self):
            return 1

        def get_n_out(self):
            return 1

        def get_sparsity_in(self, i):
            return ca.Sparsity.dense(nx, 1)

        def get_sparsity_out(self, i):
            return out_sparsity

        @kept
        def eval(self, arg):
            return [ca.DM(np.asarray(fn(np.array(arg[0]).ravel()), dtype=float).reshape(out_sparsity.shape))]

        def has_jacobian(self):
            return True

        def has_jac_sparsity(self, oind, iind):
            return True

        def get_jac_sparsity(self, oind, iind, symmetric):
            return jac_sparsity  # else casadi takes the Jacobian as dense

        def get_jacobian(self, jname, inames, onames, opts):
            jac = Jac()
            self._jacobians.append(jac)  # casadi holds no Python reference: keep each alive with the function
            return jac

    return Fun()
