"""The per-waypoint problem (Eq. 7–12) and the sweep along the path.

For each waypoint: minimise the surrogate of Eq. 9/10 over q subject to the held pose
components (Eq. 12), with bounds = joint limits ∩ q_prev ± step, where step is
v_max·Δt when the path is timed (so the output is executable) and the jump threshold
otherwise; a timed path with a controller also keeps its finite-difference accelerations
and jerks within the controller's limits (`difference_limits`). Warm-started from the
previous waypoint's optimum.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from gcss_cli.core.problem import WaypointProblem, WaypointResult, project_to_pose
from gcss_cli.core.setting import Resolved
from gcss_cli.task.sections import Solver

if TYPE_CHECKING:
    from scipy.sparse import csr_matrix

Progress = Callable[[int, int], None]  # (waypoints done, of how many)


@dataclass(frozen=True)
class Optimized:
    """A joint trajectory from the trajectory method, with each waypoint's solve."""

    q: np.ndarray  # (N,n) [rad]
    waypoints: list[WaypointResult]
    # the global searches' lowest-error sample at each waypoint [rad], when they ran: seeds
    # for the diagnose stage's per-waypoint bound (each solved alone there)
    sampled_q: np.ndarray | None = None  # (N,n)
    chosen: str = "sweep"  # the stage of the method whose trajectory is the result
    chosen_search: int | None = None  # and the global search it belongs to (1, 2, …), if any
    stages: list[dict[str, Any]] = field(default_factory=list)  # what each stage of the method produced
    budget_ended: bool = False  # solver.time_limit_s stopped the search
    # (waypoint, pose residual [m, rad]) where a sweep asked to (`greedy`'s stop_off_pose)
    # stopped: no configuration there held the pose; None when it ran to the end
    off_pose: tuple[int, float] | None = None

    @property
    def iterations(self) -> np.ndarray:
        """Solver iterations per waypoint (N,)."""
        return np.array([w.iterations for w in self.waypoints])

    @property
    def failures(self) -> list[int]:
        """The waypoints whose solve failed."""
        return [i for i, w in enumerate(self.waypoints) if not w.success]

    def with_stage(self, stage: dict[str, Any]) -> Optimized:
        """A copy with `stage` (what a later stage produced) after the stages so far."""
        return replace(self, stages=[*self.stages, stage])

    def with_trajectory(self, q: np.ndarray, axis_error_deg: np.ndarray, chosen: str,
                        chosen_search: int | None = None, success: bool | None = None) -> Optimized:
        """A copy whose result is the trajectory q (N,n) [rad], with its axis error (N,) [deg],
        made by the stage `chosen` (of the global search `chosen_search`); each waypoint's
        solve keeps its figures, its success set to `success` where given.
        """
        waypoints = [replace(w, q=q[i], axis_error_deg=float(axis_error_deg[i]),
                             success=w.success if success is None else success)
                     for i, w in enumerate(self.waypoints)]
        return replace(self, q=q, waypoints=waypoints, chosen=chosen, chosen_search=chosen_search,
                       stages=list(self.stages))


def problem_at(res: Resolved, i: int, kj: np.ndarray) -> WaypointProblem:
    """Waypoint i's problem (Eq. 7–12) at joint stiffness kj (n,) [N·m/rad]."""
    p = res.path
    return WaypointProblem(res.arm, res.sel, kj, res.mode, res.alpha, p.position[i], p.rotation[i],
                           res.desired[i], res.pose_idx, res.clearance, res.clearance_activation)


def step_limit(res: Resolved, i: int, j: int | None = None) -> np.ndarray:
    """Largest joint change allowed between waypoints j (default i−1) and i [rad]."""
    j = i - 1 if j is None else j
    if res.path.timed:
        step: np.ndarray = res.arm.velocity_limit * abs(res.path.t[i] - res.path.t[j])
        return step
    return np.full(res.arm.n, res.solver.jump_threshold_rad)


EXCESS_WEIGHT = 10.0  # cost per degree above the task's threshold, on top of the degree itself
MOTION_WEIGHT_DEG_PER_RAD = 0.1  # the global search's tie-break: 0.1° of axis error per rad of joint motion


def dp_cost(axis_error_deg: np.ndarray, limit_deg: float) -> np.ndarray:
    """What a waypoint's axis error costs in the trajectory method [deg]: the error, plus
    EXCESS_WEIGHT times its excess over the threshold, so a path that meets the threshold
    everywhere beats one that is better on average but misses it somewhere; where
    every path misses, it still minimises the mean.
    """
    return axis_error_deg + EXCESS_WEIGHT * np.maximum(axis_error_deg - limit_deg, 0.0)


def step_ratios(res: Resolved, q: np.ndarray) -> np.ndarray:
    """Each joint step of the trajectory q (N×n) over its step limit, (N−1, n); a joint
    without a velocity limit in the URDF counts 0.
    """
    limits = np.stack([step_limit(res, i) for i in range(1, len(q))])
    ratio = np.abs(np.diff(q, axis=0)) / limits
    return np.where(np.isfinite(ratio), ratio, 0.0)


# A timed path with a controller is played as the C² spline through its waypoints. Its q̈ at
# waypoint k, M_k, solves (λ_k M_{k−1} + 2 M_k + μ_k M_{k+1})/3 = d_k (d_k the finite-difference
# acceleration there, λ_k + μ_k = 1); the matrix has row sums 1 and an inverse of ∞-norm ≤ 3, so
# |M_k − d_k| ≤ max |λ d_{k−1} − d_k + μ d_{k+1}|. The trajectory problem bounds |d| by
# acceleration·a and that curvature of d by (1 − acceleration)·a (the margins below): then |M| ≤ a
# at the interior waypoints, and q̈ is linear between them. The spline's jerk (M_{k+1} − M_k)/h_k
# is then within jerk·j + 2(1 − acceleration)·a/h of the finite-difference jerk's bound
# jerk·j. Its velocity can exceed the mean Δq/h (held to v by the step bound) by up to
# a·h/2 while it accelerates (a step bound of v·h − a·h²/2 would cover that, but it halved the
# steps of sparse waypoints and lost the pose on the bolt path): the controller's check has the
# last word.
# The velocity at the waypoints (central differences) stays within velocity·v as well:
# the spline's velocity at a waypoint is the central difference up to h·|ΔM|/12.
@dataclass(frozen=True)
class DifferenceMargins:
    """The shares of the controller's limits that the finite differences at the waypoints may
    use (the rest covers the spline between them, as derived above).
    """

    velocity: float = 0.95
    acceleration: float = 0.8  # the acceleration's curvature gets 1 − this
    jerk: float = 0.8


MARGINS = DifferenceMargins()


@dataclass(frozen=True)
class DifferenceLimit:
    """|Σ_m coeff[r, m] q_{r+m}| ≤ bound per joint for every row r: a finite-difference quantity
    over `order` + 1 consecutive waypoints (2: the central velocity [rad/s] or the acceleration
    [rad/s²], 3: the jerk [rad/s³], 4: the acceleration's curvature [rad/s²]), a time derivative
    of `degree` (1 velocity, 2 acceleration, 3 jerk: stretching the path's times by c divides
    its values by c^degree).
    """

    order: int
    coeff: np.ndarray  # (N − order, order + 1)
    bound: np.ndarray  # (n,)
    degree: int = 1

    def values(self, q: np.ndarray) -> np.ndarray:
        """(N − order, n) the finite differences of q (N, n)."""
        rows = len(self.coeff)
        diff: np.ndarray = sum(self.coeff[:, m, None] * q[m:m + rows] for m in range(self.order + 1))
        return diff


def difference_limits(res: Resolved, margins: DifferenceMargins = MARGINS) -> list[DifferenceLimit]:
    """The velocity, acceleration and jerk bounds at the waypoints of a timed path with
    `res.motion_limits`, in this order: central velocity, acceleration, its curvature (N ≥ 5),
    jerk (N ≥ 4); [] otherwise. Non-uniform times h_i: a_i = (v_i − v_{i−1}) / ((h_{i−1} + h_i)/2)
    with v_i = (q_{i+1} − q_i)/h_i, and the jerk (a_{i+1} − a_i)/h_i.
    """
    if res.motion_limits is None or not res.path.timed or res.path.n < 3:
        return []
    h = np.diff(res.path.t)
    v = np.stack([-1.0 / h, 1.0 / h], axis=1)  # (N−1, 2)
    half = 0.5 * (h[:-1] + h[1:])
    acc = np.zeros((len(h) - 1, 3))
    acc[:, :2] -= v[:-1] / half[:, None]
    acc[:, 1:] += v[1:] / half[:, None]
    span = (h[:-1] + h[1:])[:, None]  # the velocity at waypoints 1..N−2, central differences
    central = np.hstack([-1.0 / span, np.zeros_like(span), 1.0 / span])
    out = [DifferenceLimit(2, central, margins.velocity * res.arm.velocity_limit, 1),
           DifferenceLimit(2, acc, margins.acceleration * res.motion_limits[0], 2)]
    if res.path.n >= 5:  # the curvature of d at waypoints 2..N−3: λ d_{k−1} − d_k + μ d_{k+1}
        lam = h[1:-2] / (h[1:-2] + h[2:-1])
        curve = np.zeros((len(acc) - 2, 5))
        curve[:, :3] += lam[:, None] * acc[:-2]
        curve[:, 1:4] -= acc[1:-1]
        curve[:, 2:] += (1.0 - lam)[:, None] * acc[2:]
        out.append(DifferenceLimit(4, curve, (1.0 - margins.acceleration) * res.motion_limits[0], 2))
    if res.path.n >= 4:
        jerk = np.zeros((len(acc) - 1, 4))
        jerk[:, :3] -= acc[:-1] / h[1:-1, None]
        jerk[:, 1:] += acc[1:] / h[1:-1, None]
        out.append(DifferenceLimit(3, jerk, margins.jerk * res.motion_limits[1], 3))
    return [_off_corners(d, res.path.corners) for d in out]


def _off_corners(d: DifferenceLimit, corners: np.ndarray) -> DifferenceLimit:
    """The difference limit d without its rows whose waypoints lie on both sides of a corner.

    The arm stops at a corner (the controller plays each piece between corners rest to rest),
    so no difference across it is played; such a row is zeroed (it bounds nothing).
    """
    if not corners.size:
        return d
    start = np.arange(len(d.coeff), dtype=float)
    inside = (start[:, None] < corners[None, :] - 1e-6) & (corners[None, :] < start[:, None] + d.order - 1e-6)
    across: np.ndarray = np.asarray(inside.any(axis=1))
    return DifferenceLimit(d.order, np.where(across[:, None], 0.0, d.coeff), d.bound, d.degree)


def difference_matrix(limits: list[DifferenceLimit], n: int) -> tuple[csr_matrix, np.ndarray] | None:
    """The difference bounds as linear rows over the stacked q (N·n): (L (r, N·n) scipy sparse,
    bound (r,)); None without bounds.
    """
    if not limits:
        return None
    from scipy.sparse import coo_matrix, vstack

    mats, bounds = [], []
    for d in limits:
        rows, order = len(d.coeff), d.order
        r, m, j = np.meshgrid(np.arange(rows), np.arange(order + 1), np.arange(n), indexing="ij")
        mats.append(coo_matrix((d.coeff[r, m].ravel(), ((r * n + j).ravel(), ((r + m) * n + j).ravel())),
                               shape=(rows * n, (rows + order) * n)))
        bounds.append(np.tile(d.bound, rows))
    return vstack(mats).tocsr(), np.concatenate(bounds)


def difference_ratio(res: Resolved, q: np.ndarray) -> float:
    """The largest finite-difference acceleration or jerk of q (N, n) over its bound (0 without)."""
    return max((float((np.abs(d.values(q)) / d.bound).max(initial=0.0)) for d in difference_limits(res)),
               default=0.0)


def difference_need(limits: list[DifferenceLimit], q: np.ndarray) -> tuple[float, int, int, int]:
    """The uniform stretch of the path's times that brings every finite difference of q (N, n)
    within its bound: c = max over rows of (|value|/bound)^(1/degree) (≤ 1: it fits as it is),
    and where it is largest: (c, the index into `limits`, the row's first waypoint, the joint);
    (0, −1, −1, −1) without rows.
    """
    best = (0.0, -1, -1, -1)
    for k, d in enumerate(limits):
        ratio = (np.abs(d.values(q)) / d.bound) ** (1.0 / d.degree)
        if ratio.size and float(ratio.max()) > best[0]:
            r, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
            best = (float(ratio[r, j]), k, int(r), int(j))
    return best


def difference_box(limits: list[DifferenceLimit], i: int, q: np.ndarray, known: np.ndarray, lo: np.ndarray,
                   hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """lo, hi (n,) narrowed so that waypoint i keeps every difference bound whose other
    waypoints are `known` (their rows of q (N, n) given); a joint whose box would be empty
    (the known waypoints leave no room, e.g. at a joint limit) keeps lo, hi.
    """
    lo, hi = lo.copy(), hi.copy()
    for d in limits:
        for r in (i - d.order, i):  # the rows that end at i and that start at i
            if not 0 <= r < len(d.coeff):
                continue
            cols = np.arange(r, r + d.order + 1)
            if not known[cols[cols != i]].all():
                continue
            c = d.coeff[r]
            if not c.any():  # a row across a corner (`_off_corners`)
                continue
            rest = sum(c[m] * q[r + m] for m in range(d.order + 1) if r + m != i)
            a, b = (-d.bound - rest) / c[i - r], (d.bound - rest) / c[i - r]
            new_lo, new_hi = np.maximum(lo, np.minimum(a, b)), np.minimum(hi, np.maximum(a, b))
            fits = new_lo <= new_hi
            lo, hi = np.where(fits, new_lo, lo), np.where(fits, new_hi, hi)
    return lo, hi


def waypoint_bounds(res: Resolved, i: int, q_prev: np.ndarray | None,
                    j: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Joint limits ∩ q_prev ± step, q_prev being the solution at the neighbour j (default i−1)."""
    lo, hi = res.arm.lower.copy(), res.arm.upper.copy()
    if q_prev is not None:
        s = step_limit(res, i, j)
        lo = np.maximum(lo, q_prev - s)
        hi = np.minimum(hi, q_prev + s)
    return lo, hi


def solve_slsqp(prob: WaypointProblem, q_init: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                ftol: float, maxiter: int) -> WaypointResult:
    """Scipy's SLSQP on one waypoint, analytic gradients (the paper's solver)."""
    from scipy.optimize import Bounds, minimize

    t0 = time.perf_counter()
    x0 = np.clip(q_init, lo, hi)
    constraints = [{"type": "eq", "fun": prob.constraint, "jac": prob.constraint_jac}]
    if prob.clearance is not None:  # the least clearance of the pairs near the margin, ≥ 0
        def gap(q: np.ndarray) -> np.ndarray:
            c, _ = prob.clearance_rows(q)
            return np.array([c.min() if c.size else prob.activation])

        def gap_jac(q: np.ndarray) -> np.ndarray:
            c, g = prob.clearance_rows(q)
            return g[[int(np.argmin(c))]] if c.size else np.zeros((1, len(q)))

        constraints.append({"type": "ineq", "fun": gap, "jac": gap_jac})
    r = minimize(prob.value_and_grad, x0, jac=True, method="SLSQP", bounds=Bounds(lo, hi, keep_feasible=False),
                 constraints=constraints, options={"ftol": ftol, "maxiter": maxiter})
    q = np.clip(r.x, lo, hi)
    viol = float(np.abs(prob.constraint(q)).max())
    return WaypointResult(q=q, success=bool(r.success), message=str(r.message), iterations=int(r.nit),
                          constraint_violation=viol, time_s=time.perf_counter() - t0)


def solve_waypoint(prob: WaypointProblem, q_init: np.ndarray, lo: np.ndarray, hi: np.ndarray, solver: Solver,
                   zero_residual: bool = False) -> WaypointResult:
    """One waypoint with the task's `solver.method`: gn-sqp (default) or scipy's slsqp.
    `zero_residual`: the previous waypoint met the axis exactly (gn-sqp starts cheaper).
    """
    if solver.method == "slsqp":
        return solve_slsqp(prob, q_init, lo, hi, solver.ftol_for(), solver.maxiter)
    from gcss_cli.core.sqp import GAUSS_NEWTON, solve_gn_sqp

    # gn-sqp reads ftol as a relative decrease (`task.sections.DEFAULT_FTOL` says why its default is
    # 1e-8); where Gauss–Newton stalls nothing takes over (an SLSQP continuation took 3/4 of
    # the sweep's time on an infeasible bolt task and changed its mean axis error by 0.01°)
    return solve_gn_sqp(prob, q_init, lo, hi, tol=solver.ftol_for(), maxiter=solver.maxiter,
                        ctol=min(1e-10, solver.ctol), start_tol=GAUSS_NEWTON.zero_residual_start if zero_residual else None)


def sweep(res: Resolved, kj: np.ndarray, order: Sequence[int], q_first: np.ndarray, out_q: np.ndarray,
          results: dict[int, WaypointResult], q_prev: np.ndarray | None = None, prev_index: int | None = None,
          progress: Progress | None = None, guide: np.ndarray | None = None,
          stop_off_pose: bool = False) -> tuple[int, float] | None:
    """Warm-started solves over the waypoint indices in `order` (forward or backward),
    each bounded by the step limit from the previous one; fills out_q and results. Each
    solve starts from the previous solution extrapolated along the path, or from
    `guide[i]` (N,n) when given (a trajectory whose branch the sweep should follow).
    With `stop_off_pose`, the sweep stops at the first waypoint where its solve does not
    hold the pose (the rest of out_q and results are that waypoint's) and returns
    (waypoint, pose residual [m, rad]); otherwise, or where every waypoint holds it, None.
    """
    s = res.solver
    q_before = None
    exact = False  # the previous waypoint met the axis exactly
    limits = difference_limits(res)
    known = np.zeros(res.path.n, bool)  # waypoints solved by this sweep (and its start)
    if prev_index is not None:
        known[prev_index] = True
    for done, i in enumerate(order, start=1):
        prob = problem_at(res, i, kj)
        step_lo, step_hi = waypoint_bounds(res, i, q_prev, prev_index)
        start = q_first if q_prev is None else q_prev
        if guide is not None:
            start = guide[i]
        elif q_before is not None and q_prev is not None:
            start = 2.0 * q_prev - q_before  # first-order extrapolation along the path
        # within the difference bounds where the pose can be held there, else the step bounds only
        # (the pose first: the controller's checks then name the acceleration)
        boxes = [difference_box(limits, i, out_q, known, step_lo, step_hi)] if limits else []
        for lo, hi in boxes + [(step_lo, step_hi)]:
            x0 = np.clip(start, lo, hi)
            if s.method == "slsqp":  # gn-sqp restores feasibility itself
                x0 = project_to_pose(prob, x0, lo, hi)
            w = solve_waypoint(prob, x0, lo, hi, s, zero_residual=exact)
            if w.constraint_violation <= s.ctol:
                break
        w.success = w.success and w.constraint_violation <= s.ctol
        w.axis_error_deg = prob.axis_error_deg(w.q)  # kinematics at w.q are cached: only the eigen-decomposition
        results[i] = w
        out_q[i] = w.q
        known[i] = True
        q_before, q_prev, prev_index = q_prev, w.q, i
        exact = w.axis_error_deg < 1e-6
        if progress is not None:
            progress(done, len(order))
        if stop_off_pose and w.constraint_violation > s.ctol:
            for j in order[done:]:
                results[j], out_q[j] = replace(w, iterations=0, time_s=0.0), w.q
            return i, w.constraint_violation
    return None


def _as_optimized(q: np.ndarray, results: dict[int, WaypointResult]) -> Optimized:
    return Optimized(q=q, waypoints=[results[i] for i in range(len(q))])


def greedy(res: Resolved, kj: np.ndarray, q_start: np.ndarray, progress: Progress | None = None,
           guide: np.ndarray | None = None, stop_off_pose: bool = False) -> Optimized:
    """The paper's scheme: from the IK solution of the first waypoint, each waypoint
    warm-started from the previous optimum (or from `guide`, see `sweep`). With
    `stop_off_pose` it stops where a waypoint's solve does not hold the pose (`Optimized.off_pose`):
    for a sweep that is only a candidate, which would then not be kept.
    """
    q = np.zeros((res.path.n, res.arm.n))
    results: dict[int, WaypointResult] = {}
    off = sweep(res, kj, range(res.path.n), q_start if guide is None else guide[0], q, results, progress=progress,
                guide=guide, stop_off_pose=stop_off_pose)
    return replace(_as_optimized(q, results), off_pose=off)
