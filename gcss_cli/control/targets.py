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
    """The samples' errors against the path's target there (on the path itself, `hold.targets`),
    by forward kinematics (the verify stage's `evaluate`).

    Args:
        res: the resolved task.
        task: the task (its path, evaluated between the waypoints).
        s: the samples.
        kj: (n,) the joint stiffness [N·m/rad], or (N, n) a schedule (`sample_kj`).

    Returns:
        (M,) each: the held position error [m], the held rotation error [rad], the axis error [deg].
    """
    from gcss_cli.control.hold import targets
    from gcss_cli.core.evaluate import evaluate

    pos, rot = targets(res, task, s.waypoint)
    _, _, axis = path_targets(s.waypoint, res.path.position, res.path.rotation, res.desired)
    dense = SampledPath(t=s.t, position=pos, rotation=rot, tangent=np.zeros_like(pos), timed=True)
    ev = evaluate(replace(res, path=dense, desired=axis), s.q, sample_kj(s, kj))
    return ev.held_position_error_m, ev.held_rotation_error_rad, ev.axis_error_deg
