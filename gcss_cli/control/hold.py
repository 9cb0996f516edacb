"""The played trajectory held on the task's pose between the waypoints.

The joint spline through the waypoints meets the task's pose at the waypoints only: between
them it leaves the pose by about the spline's curvature in the task's space times the spacing
squared, millimetres where the null-space motion takes large steps. Two things keep the arm on
the pose at every controller sample, whatever the spacing or the duration:

- `corner_stops`: a polyline's corner can be followed with the pose held only at rest there
  (the velocity along the path turns there), so the arm stops at each corner; the joint
  configuration at the corner is the spline's, moved onto the corner's pose.
- `hold_pose`: every path sample is moved onto the held pose at its point of the path by
  minimum-norm Gauss–Newton steps (joints outside the held components are left as the spline
  has them); the velocity, acceleration and jerk get the correction's derivatives by central
  differences at the controller rate, so the limit checks see the motion that is played.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from gcss_cli.control.phases import APPROACH
from gcss_cli.control.planning import Samples, Stop
from gcss_cli.model import batch

if TYPE_CHECKING:
    from gcss_cli.core.setting import Resolved
    from gcss_cli.task.schema import Task

# Gauss–Newton steps onto the pose: the spline is within millimetres of it, where the
# steps converge quadratically; a sample still off the pose after them is reported by the
# pose check, not hidden
PROJECTION_STEPS = 6


def targets(res: Resolved, task: Task, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The task's pose at fractional waypoint indices u (M,): position (M, 3) [m] and rotation
    (M, 3, 3), on the path itself (`task.path.pose_at`).
    """
    from gcss_cli.model.kinematics import kinematics
    from gcss_cli.task.path import pose_at

    start = kinematics(res.arm, res.arm.q0).position
    return pose_at(task.trajectory, res.path, u, start)


def _onto_pose(res: Resolved, q: np.ndarray, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """The configurations q (M, n) [rad] moved onto the held pose components at their targets.

    The joint limits do not stop the steps: a joint held at its limit mid-motion would stop
    dead (an acceleration step); the controller's joint-limit check reports where the played
    motion leaves the limits.
    """
    free = np.full(res.arm.n, np.inf)
    return batch.project_onto_pose(batch.BatchKinematics(res.arm), q, position, rotation, res.pose_idx, -free, free,
                                   steps=PROJECTION_STEPS)


def holder(res: Resolved, task: Task) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """The function that moves configurations q (M, n) [rad] at fractional waypoint indices
    u (M,) onto the held pose there (`planning.Hold`).
    """

    def hold(u: np.ndarray, q: np.ndarray) -> np.ndarray:
        position, rotation = targets(res, task, u)
        return _onto_pose(res, q, position, rotation)

    return hold


def corner_stops(res: Resolved, task: Task, q: np.ndarray) -> list[Stop]:
    """A stop at each corner of the path (`SampledPath.corners`; none for lines, circles and CSV
    paths): its fractional waypoint index and the configuration there, the joint spline through
    the waypoints q (N, n) [rad] at that point moved onto the corner's pose.
    """
    from scipy.interpolate import CubicSpline

    u = res.path.corners
    if not u.size:
        return []
    index = np.arange(res.path.n, dtype=float)
    param = res.path.t if res.path.timed else index
    guess = CubicSpline(param, q, bc_type="not-a-knot")(np.interp(u, index, param))
    position, rotation = targets(res, task, u)
    at = _onto_pose(res, np.atleast_2d(guess), position, rotation)
    return [Stop(float(k), qk) for k, qk in zip(u, at)]


def hold_pose(res: Resolved, task: Task, s: Samples, rate_hz: float) -> Samples:
    """The samples with every path sample (not the approach from q0) on the held pose at its
    point of the path, and the correction's velocity, acceleration and jerk added.

    Args:
        res: the resolved task (its arm, held components and sampled path).
        task: the task (its path, evaluated between the waypoints).
        s: the samples as planned (the joint spline).
        rate_hz: the controller rate [Hz] (the correction's derivatives).

    Returns:
        The samples as played.
    """
    on = s.phase != APPROACH
    if not on.any():
        return s
    position, rotation = targets(res, task, s.waypoint[on])
    q = s.q.copy()
    q[on] = _onto_pose(res, s.q[on], position, rotation)
    # the correction is a function of the planned state and of the target, both at rest where
    # the plan is: its derivatives vanish there (the differences would show the stencil's error)
    rest: np.ndarray = np.asarray(~(s.qd.any(axis=1) | s.qdd.any(axis=1) | s.qddd.any(axis=1)))
    derivatives, d = [], q - s.q
    for _ in range(3):
        d = np.gradient(d, 1.0 / rate_hz, axis=0) if len(d) > 1 else np.zeros_like(d)
        derivatives.append(np.where(rest[:, None], 0.0, d))
    return replace(s, q=q, qd=s.qd + derivatives[0], qdd=s.qdd + derivatives[1], qddd=s.qddd + derivatives[2])
