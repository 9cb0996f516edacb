"""What each waypoint alone can reach: a multi-start bound on the axis error.

Shown next to the trajectory's axis error when a task fails, so the user sees
whether the limit is the robot and Kj (the bound itself is high) or the trajectory
(continuity and velocity limits keep it above a low bound).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .optimize import problem_at, solve_waypoint
from .problem import project_to_pose
from .resolve import Resolved


@dataclass
class WaypointBound:
    best_axis_error_deg: np.ndarray  # (N,) lowest axis error found for each waypoint alone
    q: np.ndarray  # (N,n) where it was found


def waypoint_bound(res: Resolved, kj: np.ndarray, guesses: list[np.ndarray], starts: int = 8,
                   seed: int = 0) -> WaypointBound:
    """Per waypoint: solve from the given trajectories' q_i, the previous waypoint's best,
    and `starts` random null-space seeds, within the joint limits only (no step bounds)."""
    arm, s = res.arm, res.task.solver
    rng = np.random.default_rng(seed)
    lo_f = np.where(np.isfinite(arm.lower), arm.lower, -np.pi)
    hi_f = np.where(np.isfinite(arm.upper), arm.upper, np.pi)
    n_wp = res.path.n
    best = np.full(n_wp, np.inf)
    best_q = np.zeros((n_wp, arm.n))
    for i in range(n_wp):
        prob = problem_at(res, i, kj)
        seeds = [g[i] for g in guesses]
        for q_given in seeds:  # the given trajectories count as found: the bound never exceeds them
            if np.abs(prob.constraint(q_given)).max() <= s.ctol:
                e = prob.axis_error_deg(q_given)
                if e < best[i]:
                    best[i], best_q[i] = e, q_given
        if i > 0:
            seeds.append(best_q[i - 1])
        seeds += [rng.uniform(lo_f, hi_f) if k % 2 else np.clip(seeds[0] + 0.7 * rng.standard_normal(arm.n), lo_f, hi_f)
                  for k in range(starts)]
        for q0 in seeds:
            q0 = project_to_pose(prob, np.clip(q0, arm.lower, arm.upper), arm.lower, arm.upper, steps=20)
            w = solve_waypoint(prob, q0, arm.lower, arm.upper, s)
            if w.constraint_violation > s.ctol:
                continue
            e = prob.axis_error_deg(w.q)
            if e < best[i]:
                best[i], best_q[i] = e, w.q
            if best[i] < 1e-6:
                break
    return WaypointBound(best_axis_error_deg=best, q=best_q)
