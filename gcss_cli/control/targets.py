"""What the task asks at every controller-rate sample: the path's pose and desired axis, the
joint stiffness and the active Cartesian stiffness interpolated between waypoints at each
sample's fractional waypoint index, and the errors of the samples against them.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial.transform import Rotation

from gcss_cli.control.planning import Samples
from gcss_cli.task.path import SampledPath

if TYPE_CHECKING:
    from gcss_cli.core.setting import Resolved
    from gcss_cli.task.schema import Task

FINE_PER_WAYPOINT = 32  # path points per waypoint interval for the targets between waypoints


def path_targets(u: np.ndarray, position: np.ndarray, rotation: np.ndarray,
                 axis: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The task's target at fractional waypoint indices, interpolated between the waypoints.

    Args:
        u: (M,) fractional waypoint indices.
        position: (N, 3) the waypoints' positions [m].
        rotation: (N, 3, 3) the waypoints' rotations.
        axis: (N, m) the waypoints' unit desired axes.

    Returns:
        position (M, 3) [m] linear between waypoints, rotation (M, 3, 3) by slerp, desired axis
        (M, m) linear then unit (its sign aligned with the earlier waypoint's: an axis has no
        sign).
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
    return pos, rot, ax


def fine_path(res: Resolved, task: Task) -> tuple[SampledPath, int]:
    """The task's path sampled G times finer than its waypoints, and G.

    Line, polyline and circle paths are resampled by the path's own definition, so a target
    between waypoints lies on the path (not on the chord); a CSV path is its own waypoints
    (G = 1). G is FINE_PER_WAYPOINT, less for very long paths (at most 2·10⁶ points).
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


def sample_kj(s: Samples, kj: np.ndarray) -> np.ndarray:
    """The joint stiffness at every sample.

    Args:
        s: the samples (their fractional waypoint index).
        kj: (n,) a constant joint stiffness [N·m/rad], or (N, n) a schedule, one row per waypoint.

    Returns:
        kj itself when constant; else (M, n) the schedule interpolated linearly at each sample.
    """
    kj = np.asarray(kj, float)
    if kj.ndim == 1:
        return kj
    idx = np.arange(len(kj), dtype=float)
    return np.stack([np.interp(s.waypoint, idx, kj[:, j]) for j in range(kj.shape[1])], axis=1)


def sample_active(s: Samples, k_world: np.ndarray) -> np.ndarray:
    """The active Cartesian stiffness (N, 3, 3) [N/m, world], one per waypoint, at every sample's
    fractional waypoint index → (M, 3, 3) (a convex combination of PSD matrices: PSD).
    """
    return sample_kj(s, np.asarray(k_world, float).reshape(len(k_world), 9)).reshape(-1, 3, 3)


def evaluate_samples(res: Resolved, task: Task, s: Samples,
                     kj: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The samples' errors against the path's target there, by forward kinematics (the verify
    stage's `evaluate`).

    Args:
        res: the resolved task.
        task: the task (its path is resampled finer, `fine_path`).
        s: the samples.
        kj: (n,) the joint stiffness [N·m/rad], or (N, n) a schedule (`sample_kj`).

    Returns:
        (M,) each: the held position error [m], the held rotation error [rad], the axis error [deg].
    """
    from gcss_cli.core.evaluate import evaluate

    fine, g = fine_path(res, task)
    pos, rot, _ = path_targets(s.waypoint * g, fine.position, fine.rotation, np.ones((len(fine.position), 1)))
    _, _, axis = path_targets(s.waypoint, res.path.position, res.path.rotation, res.desired)
    dense = SampledPath(t=s.t, position=pos, rotation=rot, tangent=np.zeros_like(pos), timed=True)
    ev = evaluate(replace(res, path=dense, desired=axis), s.q, sample_kj(s, kj))
    return ev.held_position_error_m, ev.held_rotation_error_rad, ev.axis_error_deg
