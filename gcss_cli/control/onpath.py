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

The targets between waypoints (`pose_targets`) are the path's own definition: line, polyline
and circle resampled (`fine_path`), a CSV path's rows joined by a cubic spline in their times.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

from gcss_cli.model.batch import BatchKinematics, project_onto_pose
from gcss_cli.model.robots import Arm

if TYPE_CHECKING:
    from gcss_cli.core.setting import Resolved
    from gcss_cli.task.path import SampledPath
    from gcss_cli.task.schema import Task

# knots per waypoint interval (the waypoints included once): each projected onto the pose
KNOTS_PER_WAYPOINT = 8
# the knots' total is capped at this: a path of very many waypoints gets fewer per interval
MAX_KNOTS = 400_000
PROJECTION_STEPS = 6  # Gauss–Newton steps per knot (quadratic convergence from millimetres)

# the task's target at fractional waypoint indices u (M,): (position (M, 3) [m], rotation (M, 3, 3))
Targets = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


def knot_count(n_waypoints: int, per_waypoint: int = KNOTS_PER_WAYPOINT) -> int:
    """Knots per waypoint interval for a path of `n_waypoints`: `per_waypoint`, fewer when the
    total would pass MAX_KNOTS (at least 1: the waypoints alone).
    """
    return max(1, min(per_waypoint, MAX_KNOTS // max(n_waypoints - 1, 1)))


def knots_on_path(arm: Arm, pose_idx: np.ndarray, t: np.ndarray, q: np.ndarray, targets: Targets,
                  per_waypoint: int = KNOTS_PER_WAYPOINT) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u (K,), t (K,) [s], q (K, n) [rad]): the waypoints q (N, n) at times t (N,) [s] (the
    waypoint index for an untimed path) with `per_waypoint − 1` knots between each two, at
    evenly spaced fractional indices u, on the cubic spline through the waypoints and then
    projected onto the held pose components `pose_idx` of `targets(u)`. Without held
    components, or with `per_waypoint` 1, the waypoints alone.

    The knots are evenly spaced and not refined where the spline through them misses the path:
    there the path turns more sharply than a motion at its speed can follow (a polyline's
    corner), and knots that follow the corner would ask the arm for an acceleration that grows
    without bound as they close in on it; the pose check names such a stretch instead.
    """
    t, q, pose_idx = np.asarray(t, float), np.asarray(q, float), np.asarray(pose_idx)
    n_wp = len(q)
    g = knot_count(n_wp, per_waypoint)
    if g <= 1 or n_wp < 2 or len(pose_idx) == 0:
        return np.arange(n_wp, dtype=float), t, q
    u = np.arange(g * (n_wp - 1) + 1) / g
    tk = np.interp(u, np.arange(n_wp, dtype=float), t)
    qk = CubicSpline(t, q, bc_type="not-a-knot")(tk)
    between = (np.arange(len(u)) % g) != 0
    pos, rot = targets(u[between])
    qk[between] = project_onto_pose(BatchKinematics(arm), qk[between], pos, rot, pose_idx, arm.lower, arm.upper,
                                    steps=PROJECTION_STEPS)
    qk[~between] = q  # the waypoints exactly
    return u, tk, qk


def path_targets(u: np.ndarray, position: np.ndarray, rotation: np.ndarray,
                 axis: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The task's target at fractional waypoint indices u (M,): position (M,3) [m] linear
    between waypoints, rotation (M,3,3) by slerp, desired axis (M,m) linear then unit
    (its sign aligned with the earlier waypoint's: an axis has no sign).
    """
    n_wp = len(position)
    k = np.clip(np.floor(u).astype(int), 0, max(n_wp - 2, 0))
    f = (u - k)[:, None]
    k1 = np.minimum(k + 1, n_wp - 1)
    pos = (1 - f) * position[k] + f * position[k1]
    r0 = Rotation.from_matrix(rotation[k])
    rel = (r0.inv() * Rotation.from_matrix(rotation[k1])).as_rotvec()
    rot = (r0 * Rotation.from_rotvec(f * rel)).as_matrix()
    a1 = axis[k1] * np.sign(np.sum(axis[k] * axis[k1], axis=1, keepdims=True) + 1e-300)
    ax = (1 - f) * axis[k] + f * a1
    ax /= np.linalg.norm(ax, axis=1, keepdims=True)
    return pos, np.asarray(rot, float), ax


FINE_PER_WAYPOINT = 32  # path points per waypoint interval for the targets between waypoints


def fine_path(res: Resolved, task: Task) -> tuple[SampledPath, int]:
    """(the task's path sampled `G` times finer, G): line, polyline and circle paths are
    resampled by the path's own definition, so a target between waypoints lies on the path
    (not on the chord); a CSV path is its own waypoints (G = 1).
    """
    from gcss_cli.model.kinematics import kinematics
    from gcss_cli.task.path import sample_path

    spec, n_wp = task.trajectory, res.path.n
    if spec.type == "csv" or n_wp < 2:
        return res.path, 1
    g = max(1, min(FINE_PER_WAYPOINT, 2_000_000 // n_wp))
    full = spec.type == "circle" and abs(spec.sweep_deg) >= 360.0  # sampled without its repeated end point
    k0 = kinematics(res.arm, res.arm.q0)
    fine = sample_path(spec.model_copy(update={"samples": g * n_wp if full else g * (n_wp - 1) + 1}),
                       k0.position, k0.rotation, res.task_file.parent)
    return fine, g


def pose_targets(res: Resolved, task: Task) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """The task's pose at fractional waypoint indices u (M,) → (position (M, 3) [m], rotation
    (M, 3, 3)), from the path's own definition between waypoints (`fine_path`). A CSV path's
    rows are samples of a motion: between them its position follows the cubic spline through
    the rows at their times (not-a-knot; rows on a line stay on it), its rotation the slerp.
    """
    fine, g = fine_path(res, task)
    ones = np.ones((len(fine.position), 1))
    smooth = None
    if task.trajectory.type == "csv" and len(fine.position) >= 3 and fine.timed:
        smooth = CubicSpline(fine.t, fine.position, bc_type="not-a-knot")

    def targets(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        u = np.asarray(u, float)
        pos, rot, _ = path_targets(u * g, fine.position, fine.rotation, ones)
        if smooth is not None:
            pos = smooth(np.interp(u, np.arange(len(fine.t), dtype=float), fine.t))
        return pos, rot

    return targets
