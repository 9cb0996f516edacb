"""Stage 4 — optimise (Eq. 7–12): per-waypoint SLSQP in the null space of the pose.

For each waypoint: minimise the surrogate of Eq. 9/10 over q subject to the held pose
components (Eq. 12), with bounds = joint limits ∩ q_prev ± step, where step is
v_max·Δt when the path is timed (so the output is executable) and the jump threshold
otherwise. Warm-started from the previous waypoint's optimum.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .problem import WaypointProblem
from .resolve import Resolved


@dataclass
class WaypointResult:
    """Outcome of one waypoint's solve (a value, not a print)."""

    q: np.ndarray
    success: bool
    message: str
    iterations: int
    constraint_violation: float
    time_s: float


@dataclass
class Optimized:
    q: np.ndarray  # (N,n) [rad]
    waypoints: list[WaypointResult]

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


def step_limit(res: Resolved, i: int) -> np.ndarray:
    """Largest joint change allowed from waypoint i−1 to i [rad]."""
    if res.path.timed:
        return res.arm.velocity_limit * (res.path.t[i] - res.path.t[i - 1])
    return np.full(res.arm.n, res.task.solver.jump_threshold_rad)


def waypoint_bounds(res: Resolved, i: int, q_prev: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = res.arm.lower.copy(), res.arm.upper.copy()
    if q_prev is not None:
        s = step_limit(res, i)
        lo = np.maximum(lo, q_prev - s)
        hi = np.minimum(hi, q_prev + s)
    return lo, hi


def project_to_pose(prob: WaypointProblem, q: np.ndarray, lo: np.ndarray, hi: np.ndarray, steps: int = 3) -> np.ndarray:
    """A few minimum-norm Newton steps onto h(q)=0: a feasible warm start in the same branch."""
    for _ in range(steps):
        h = prob.constraint(q)
        if np.linalg.norm(h) < 1e-12:
            break
        j = prob.constraint_jac(q)
        q = np.clip(q - j.T @ np.linalg.solve(j @ j.T + 1e-12 * np.eye(len(h)), h), lo, hi)
    return q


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


def optimize(res: Resolved, kj: np.ndarray, q_start: np.ndarray,
             progress: Callable[[int, int], None] | None = None) -> Optimized:
    """Greedy per-waypoint optimisation along the path (the paper's scheme)."""
    s = res.task.solver
    q = np.zeros((res.path.n, res.arm.n))
    results = []
    q_prev = None
    for i in range(res.path.n):
        prob = problem_at(res, i, kj)
        lo, hi = waypoint_bounds(res, i, q_prev)
        start = q_start if q_prev is None else q_prev
        start = project_to_pose(prob, np.clip(start, lo, hi), lo, hi)
        w = solve_slsqp(prob, start, lo, hi, s.ftol, s.maxiter)
        w.success = w.success and w.constraint_violation <= s.ctol
        results.append(w)
        q[i] = w.q
        q_prev = w.q
        if progress is not None:
            progress(i + 1, res.path.n)
    return Optimized(q=q, waypoints=results)
