"""Damped-least-squares inverse kinematics on the held pose components."""

from __future__ import annotations

import numpy as np

from gcss_cli.model.kinematics import kinematics, pose_residual, pose_residual_jacobian
from gcss_cli.model.robots import Arm


def solve_ik(arm: Arm, q_init: np.ndarray, target_p: np.ndarray, target_R: np.ndarray, pose_idx: np.ndarray,
             tol: float = 1e-10, maxiter: int = 200, damping: float = 1e-3,
             max_step: float = 0.3) -> tuple[np.ndarray, bool, float]:
    """DLS IK from `q_init`: dq = Jᵀ(JJᵀ + λ²I)⁻¹e, clamped to the joint limits.

    λ = damping·min(1, 10‖e‖) shrinks as the residual does, so the last steps are
    Gauss–Newton and converge fast.

    Args:
        arm: the arm.
        q_init: (n,) the start [rad], clipped to the limits.
        target_p: (3,) the target position, world [m].
        target_R: (3, 3) the target rotation, world.
        pose_idx: the held pose components (indices into x, y, z, rx, ry, rz).
        tol: the residual norm that counts as converged [m, rad].
        maxiter: the most steps taken.
        damping: λ at a residual of 0.1 and above.
        max_step: the longest step ‖dq‖ [rad] (a trust region: large steps jump between IK
            branches).

    Returns:
        (q [rad], converged, final residual norm [m, rad]).
    """
    q = np.clip(np.array(q_init, dtype=float), arm.lower, arm.upper)
    err = np.inf
    for _ in range(maxiter):
        k = kinematics(arm, q)
        e = pose_residual(k, target_p, target_R, pose_idx)
        err = float(np.linalg.norm(e))
        if err < tol:
            return q, True, err
        j = pose_residual_jacobian(k, target_R, pose_idx)
        lam2 = (damping * min(1.0, 10 * err)) ** 2
        dq = -j.T @ np.linalg.solve(j @ j.T + lam2 * np.eye(len(e)), e)
        step = np.linalg.norm(dq)
        if step > max_step:
            dq *= max_step / step
        q = np.clip(q + dq, arm.lower, arm.upper)
    return q, err < tol, err
