"""Knots on the task's path between the waypoints, for the controller's joint spline.

Two optimised waypoints hold the task's pose, but the straight (or cubic) joint-space curve
between them does not: with a null-space reconfiguration of Δq [rad] between them, the held
pose drifts from the path by about ‖∂²x/∂q²‖·Δq²/8 halfway. The joint steps the timing allows
grow with the duration (v·Δt), so a longer duration, as a hint names it, lets the optimiser
take steps whose chord leaves the path by millimetres.

`knots_on_path` puts `per_waypoint − 1` knots between every two waypoints: the waypoint spline
there, moved onto the task's pose at that point of the path by minimum-norm Gauss–Newton steps
on the held components (`model.batch.project_onto_pose`: the null-space position of the
spline point is kept, only the pose is corrected). The controller's spline runs through the
waypoints and these knots, so between waypoints it holds the pose to the interpolation error
of knots `per_waypoint` times denser (a cubic through points of a smooth curve: that spacing
to the fourth power).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.interpolate import CubicSpline

from gcss_cli.model.batch import BatchKinematics, pose_residual, project_onto_pose
from gcss_cli.model.robots import Arm

# knots per waypoint interval (the waypoints included once): each projected onto the pose
KNOTS_PER_WAYPOINT = 8
# the knots' total is capped at this: a path of very many waypoints gets fewer per interval
MAX_KNOTS = 400_000
PROJECTION_STEPS = 6  # Gauss–Newton steps per knot (quadratic convergence from millimetres)
# a knot is added halfway between two knots where the spline misses this fraction of the verify
# thresholds there, at most REFINE_ROUNDS times (each halves the spacing locally)
REFINE_FRACTION, REFINE_ROUNDS = 0.25, 5

# the task's target at fractional waypoint indices u (M,): (position (M, 3) [m], rotation (M, 3, 3))
Targets = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


def knot_count(n_waypoints: int, per_waypoint: int = KNOTS_PER_WAYPOINT) -> int:
    """Knots per waypoint interval for a path of `n_waypoints`: `per_waypoint`, fewer when the
    total would pass MAX_KNOTS (at least 1: the waypoints alone)."""
    return max(1, min(per_waypoint, MAX_KNOTS // max(n_waypoints - 1, 1)))


def _held_errors(kin: BatchKinematics, q: np.ndarray, targets: Targets, u: np.ndarray,
                 pose_idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(held position error [m], held rotation error [rad]) of configurations q (M, n) against
    the targets at u (M,), as the verify stage measures them (norm, largest component)."""
    pos, rot = targets(u)
    h, _ = pose_residual(kin(q), pos, rot, np.arange(6), jacobian=False)
    p_idx, r_idx = pose_idx[pose_idx < 3], pose_idx[pose_idx >= 3]
    return (np.linalg.norm(h[:, p_idx], axis=1) if p_idx.size else np.zeros(len(q)),
            np.abs(h[:, r_idx]).max(axis=1) if r_idx.size else np.zeros(len(q)))


def knots_on_path(arm: Arm, pose_idx: np.ndarray, t: np.ndarray, q: np.ndarray, targets: Targets,
                  tolerance: tuple[float, float], per_waypoint: int = KNOTS_PER_WAYPOINT,
                  rounds: int = REFINE_ROUNDS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u (K,), t (K,) [s], q (K, n) [rad]): the waypoints q (N, n) at times t (N,) [s] (the
    waypoint index for an untimed path) with `per_waypoint − 1` knots between each two, at
    evenly spaced fractional indices u, on the cubic spline through the waypoints and then
    projected onto the held pose components `pose_idx` of `targets(u)`. Then, `rounds` times,
    a projected knot is added halfway between two knots wherever the spline through the knots
    misses REFINE_FRACTION of `tolerance` (position [m], rotation [rad]) there: near a corner
    of the path the knots grow denser, and what turning there costs in acceleration is the
    timing's to meet. Without held components, or with `per_waypoint` 1, the waypoints alone."""
    t, q, pose_idx = np.asarray(t, float), np.asarray(q, float), np.asarray(pose_idx)
    n_wp = len(q)
    g = knot_count(n_wp, per_waypoint)
    if g <= 1 or n_wp < 2 or len(pose_idx) == 0:
        return np.arange(n_wp, dtype=float), t, q
    kin = BatchKinematics(arm)
    wp_index = np.arange(n_wp, dtype=float)

    def project(u: np.ndarray, q_guess: np.ndarray) -> np.ndarray:
        pos, rot = targets(u)
        return project_onto_pose(kin, q_guess, pos, rot, pose_idx, arm.lower, arm.upper, steps=PROJECTION_STEPS)

    u = np.arange(g * (n_wp - 1) + 1) / g
    tk = np.interp(u, wp_index, t)
    qk = CubicSpline(t, q, bc_type="not-a-knot")(tk)
    between = (np.arange(len(u)) % g) != 0
    qk[between] = project(u[between], qk[between])
    qk[~between] = q  # the waypoints exactly
    limit = REFINE_FRACTION * np.asarray(tolerance, float)
    for _ in range(rounds):
        u_mid = 0.5 * (u[1:] + u[:-1])
        t_mid = np.interp(u_mid, wp_index, t)
        q_mid = CubicSpline(tk, qk, bc_type="not-a-knot")(t_mid)
        pe, re = _held_errors(kin, q_mid, targets, u_mid, pose_idx)
        miss = (pe > limit[0]) | (re > limit[1])
        if not miss.any() or len(u) + int(miss.sum()) > MAX_KNOTS:
            break
        order = np.argsort(np.concatenate([u, u_mid[miss]]), kind="stable")
        u = np.concatenate([u, u_mid[miss]])[order]
        tk = np.concatenate([tk, t_mid[miss]])[order]
        qk = np.concatenate([qk, project(u_mid[miss], q_mid[miss])])[order]
    return u, tk, qk
