"""The per-waypoint problem (Eq. 7–12) and the sweep along the path.

For each waypoint: minimise the surrogate of Eq. 9/10 over q subject to the held pose
components (Eq. 12), with bounds = joint limits ∩ q_prev ± step, where step is
v_max·Δt when the path is timed (so the output is executable) and the jump threshold
otherwise. Warm-started from the previous waypoint's optimum.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from gcss_cli.core.problem import WaypointProblem, WaypointResult, project_to_pose
from gcss_cli.core.setting import Resolved


@dataclass
class Optimized:
    q: np.ndarray  # (N,n) [rad]
    waypoints: list[WaypointResult]
    # the global searches' lowest-error sample at each waypoint [rad], when they ran: seeds
    # for the diagnose stage's per-waypoint bound (each solved alone there)
    sampled_q: np.ndarray | None = None  # (N,n)
    chosen: str = "sweep"  # the stage of the method whose trajectory is the result
    chosen_search: int | None = None  # and the global search it belongs to (1, 2, …), if any
    stages: list[dict] = field(default_factory=list)  # what each stage of the method produced
    budget_ended: bool = False  # solver.time_limit_s stopped the search

    @property
    def iterations(self) -> np.ndarray:
        return np.array([w.iterations for w in self.waypoints])

    @property
    def failures(self) -> list[int]:
        return [i for i, w in enumerate(self.waypoints) if not w.success]


def problem_at(res: Resolved, i: int, kj: np.ndarray) -> WaypointProblem:
    p = res.path
    return WaypointProblem(res.arm, res.sel, kj, res.mode, res.alpha, p.position[i], p.rotation[i],
                           res.desired[i], res.pose_idx)


def step_limit(res: Resolved, i: int, j: int | None = None) -> np.ndarray:
    """Largest joint change allowed between waypoints j (default i−1) and i [rad]."""
    j = i - 1 if j is None else j
    if res.path.timed:
        return res.arm.velocity_limit * abs(res.path.t[i] - res.path.t[j])
    return np.full(res.arm.n, res.solver.jump_threshold_rad)


EXCESS_WEIGHT = 10.0  # cost per degree above the task's threshold, on top of the degree itself
MOTION_WEIGHT_DEG_PER_RAD = 0.1  # the global search's tie-break: 0.1° of axis error per rad of joint motion


def dp_cost(axis_error_deg: np.ndarray, limit_deg: float) -> np.ndarray:
    """What a waypoint's axis error costs in the trajectory method [deg]: the error, plus
    EXCESS_WEIGHT times its excess over the threshold, so a path that meets the threshold
    everywhere beats one that is better on average but misses it somewhere; where
    every path misses, it still minimises the mean."""
    return axis_error_deg + EXCESS_WEIGHT * np.maximum(axis_error_deg - limit_deg, 0.0)


def step_ratios(res: Resolved, q: np.ndarray) -> np.ndarray:
    """Each joint step of the trajectory q (N×n) over its step limit, (N−1, n); a joint
    without a velocity limit in the URDF counts 0."""
    limits = np.stack([step_limit(res, i) for i in range(1, len(q))])
    ratio = np.abs(np.diff(q, axis=0)) / limits
    return np.where(np.isfinite(ratio), ratio, 0.0)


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
    """scipy's SLSQP on one waypoint, analytic gradients (the paper's solver)."""
    from scipy.optimize import Bounds, minimize

    t0 = time.perf_counter()
    x0 = np.clip(q_init, lo, hi)
    r = minimize(prob.value_and_grad, x0, jac=True, method="SLSQP", bounds=Bounds(lo, hi, keep_feasible=False),
                 constraints=[{"type": "eq", "fun": prob.constraint, "jac": prob.constraint_jac}],
                 options={"ftol": ftol, "maxiter": maxiter})
    q = np.clip(r.x, lo, hi)
    viol = float(np.abs(prob.constraint(q)).max())
    return WaypointResult(q=q, success=bool(r.success), message=str(r.message), iterations=int(r.nit),
                          constraint_violation=viol, time_s=time.perf_counter() - t0)


def solve_waypoint(prob: WaypointProblem, q_init: np.ndarray, lo: np.ndarray, hi: np.ndarray, solver,
                   zero_residual: bool = False) -> WaypointResult:
    """One waypoint with the task's `solver.method`: gn-sqp (default) or scipy's slsqp.
    `zero_residual`: the previous waypoint met the axis exactly (gn-sqp starts cheaper)."""
    if solver.method == "slsqp":
        return solve_slsqp(prob, q_init, lo, hi, solver.ftol_for(), solver.maxiter)
    from gcss_cli.core.sqp import ZERO_RESIDUAL_START_TOL, solve_gn_sqp

    # gn-sqp reads ftol as a relative decrease (`setting.DEFAULT_FTOL` says why its default is
    # 1e-8); where Gauss–Newton stalls nothing takes over (an SLSQP continuation took 3/4 of
    # the sweep's time on an infeasible bolt task and changed its mean axis error by 0.01°)
    return solve_gn_sqp(prob, q_init, lo, hi, tol=solver.ftol_for(), maxiter=solver.maxiter,
                        ctol=min(1e-10, solver.ctol), start_tol=ZERO_RESIDUAL_START_TOL if zero_residual else None)


def sweep(res: Resolved, kj: np.ndarray, order, q_first: np.ndarray, out_q: np.ndarray,
          results: dict[int, WaypointResult], q_prev: np.ndarray | None = None, prev_index: int | None = None,
          progress=None, guide: np.ndarray | None = None) -> None:
    """Warm-started solves over the waypoint indices in `order` (forward or backward),
    each bounded by the step limit from the previous one; fills out_q and results. Each
    solve starts from the previous solution extrapolated along the path, or from
    `guide[i]` (N,n) when given (a trajectory whose branch the sweep should follow)."""
    s = res.solver
    q_before = None
    exact = False  # the previous waypoint met the axis exactly
    for done, i in enumerate(order, start=1):
        prob = problem_at(res, i, kj)
        lo, hi = waypoint_bounds(res, i, q_prev, prev_index)
        start = q_first if q_prev is None else q_prev
        if guide is not None:
            start = guide[i]
        elif q_before is not None:
            start = 2.0 * q_prev - q_before  # first-order extrapolation along the path
        start = np.clip(start, lo, hi)
        if s.method == "slsqp":  # gn-sqp restores feasibility itself
            start = project_to_pose(prob, start, lo, hi)
        w = solve_waypoint(prob, start, lo, hi, s, zero_residual=exact)
        w.success = w.success and w.constraint_violation <= s.ctol
        w.axis_error_deg = prob.axis_error_deg(w.q)  # kinematics at w.q are cached: only the eigen-decomposition
        results[i] = w
        out_q[i] = w.q
        q_before, q_prev, prev_index = q_prev, w.q, i
        exact = w.axis_error_deg < 1e-6
        if progress is not None:
            progress(done, len(order))


def _as_optimized(q: np.ndarray, results: dict[int, WaypointResult]) -> Optimized:
    return Optimized(q=q, waypoints=[results[i] for i in range(len(q))])


def greedy(res: Resolved, kj: np.ndarray, q_start: np.ndarray, progress=None,
           guide: np.ndarray | None = None) -> Optimized:
    """The paper's scheme: from the IK solution of the first waypoint, each waypoint
    warm-started from the previous optimum (or from `guide`, see `sweep`)."""
    q = np.zeros((res.path.n, res.arm.n))
    results: dict[int, WaypointResult] = {}
    sweep(res, kj, range(res.path.n), q_start if guide is None else guide[0], q, results, progress=progress,
          guide=guide)
    return _as_optimized(q, results)
