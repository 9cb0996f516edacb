"""Per-waypoint stiffness and pose figures of a joint trajectory (definitions: docs/method.md).

The one place where reported numbers are computed from their definitions (Eq. 2–11),
used alike for the baseline, the optimised result and `verify`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from gcss_cli.core.setting import Resolved
from gcss_cli.model import ellipse
from gcss_cli.model.kinematics import kinematics, pose_errors


@dataclass
class Evaluation:
    """Figures of a joint trajectory, one row per waypoint."""

    theta_deg: np.ndarray  # (N,) Eq. 8
    axis_error_deg: np.ndarray  # (N,) θ (along) or 90° − θ (perpendicular)
    beta: np.ndarray  # (N,) Eq. 11
    ratio: np.ndarray  # (N,) λmax/λmin
    lambda_max: np.ndarray  # (N,) [N/m]
    lambda_min: np.ndarray  # (N,) [N/m]
    objective: np.ndarray  # (N,) Eq. 9/10
    major_axis: np.ndarray  # (N,3) world, unit
    axes: np.ndarray  # (N,3,m) all ellipse axes, world, unit columns (major first)
    stiffness: np.ndarray  # (N,m) stiffness eigenvalues [N/m], major first
    position_error: np.ndarray  # (N,3) [m] world (all components, held or not)
    rotation_error: np.ndarray  # (N,3) [rad] log3(R_dᵀR)
    held_position_error_m: np.ndarray  # (N,) norm over held x,y,z
    held_rotation_error_rad: np.ndarray  # (N,) max |.| over held rx,ry,rz
    ee_position: np.ndarray  # (N,3) [m]
    singular: np.ndarray  # (N,) bool: compliance numerically singular
    # (N,) λ1/λ2, the largest stiffness over the second largest (`ellipse.major_ratio`): near 1
    # the major axis is barely defined, and a small joint error turns it far
    major_ratio: np.ndarray | None = None
    # (N,) [deg] how far the major axis turns, at most, under a joint error of JOINT_ERROR_RAD
    # (first order: the largest singular value of ∂u/∂q times it)
    axis_turn_deg: np.ndarray | None = None

    def summary(self) -> dict[str, Any]:
        """The figures report.json keeps: axis error max/mean/p95 [deg], β, held pose errors."""
        e = self.axis_error_deg
        return {
            "axis_error_deg": {"max": float(e.max()), "mean": float(e.mean()), "p95": float(np.percentile(e, 95))},
            "beta": {"min": float(self.beta.min()), "mean": float(self.beta.mean())},
            "position_error_m_max": float(self.held_position_error_m.max()),
            "orientation_error_rad_max": float(self.held_rotation_error_rad.max()),
            "singular_waypoints": [int(i) for i in np.flatnonzero(self.singular)],
            # in 3-D (in a plane it is λmax/λmin, `beta`): how distinct the major axis is
            **({"major_ratio": {"min": float(self.major_ratio.min()),
                                "per_waypoint": [float(v) for v in self.major_ratio]}}
               if self.major_ratio is not None and self.stiffness.shape[1] == 3 else {}),
            **({"axis_turn_deg_per_joint_error": {"joint_error_rad": JOINT_ERROR_RAD,
                                                  "mean": float(self.axis_turn_deg.mean()),
                                                  "max": float(self.axis_turn_deg.max())}}
               if self.axis_turn_deg is not None and self.stiffness.shape[1] == 3 else {}),
        }


JOINT_ERROR_RAD = 1e-3  # the joint error [rad] whose effect on the major axis the report states


def axis_turn_deg(res: Resolved, q: np.ndarray, kj: np.ndarray, joint_error_rad: float = JOINT_ERROR_RAD
                  ) -> np.ndarray:
    """(N,) [deg] the largest turn of the major axis under a joint error of norm
    `joint_error_rad` [rad] at each waypoint of q (N,n), to first order: ‖∂u/∂q‖₂ times it
    (`ellipse.axis_derivative`; large where the two stiffest directions nearly cross).
    """
    from gcss_cli.model import batch

    b = batch.BatchKinematics(res.arm)(q)
    rows = batch.select_rows(res.sel)
    js, djs = b.jv[:, rows], batch.linear_jacobian_derivative(b)[:, rows]
    kj = kj_per_waypoint(kj, len(q))
    du = ellipse.axis_derivative(ellipse.decompose(ellipse.compliance(js, kj)),
                                 ellipse.compliance_derivative(js, djs, kj))
    turn: np.ndarray = np.rad2deg(np.linalg.norm(du, ord=2, axis=(-2, -1)) * joint_error_rad)
    return turn


def kj_per_waypoint(kj: np.ndarray, n_wp: int) -> np.ndarray:
    """Joint stiffness (N,n) [N·m/rad] from a constant kj (n,) or a schedule (N,n)."""
    kj = np.asarray(kj, dtype=float)
    return np.broadcast_to(kj, (n_wp, kj.shape[-1])) if kj.ndim == 1 else kj


def evaluate(res: Resolved, q: np.ndarray, kj: np.ndarray, axis_turn: bool = False) -> Evaluation:
    """Recompute every figure from joint angles q (N,n) and stiffness kj [N·m/rad], constant
    (n,) or one row per waypoint (N,n); with `axis_turn`, in 3-D also `axis_turn_deg` (it
    needs ∂J/∂q: what verify reports, not every evaluation).
    """
    n_wp = len(q)
    kj = kj_per_waypoint(kj, n_wp)
    js = np.zeros((n_wp, res.sel.shape[0], res.arm.n))
    perr = np.zeros((n_wp, 3))
    rerr = np.zeros((n_wp, 3))
    eep = np.zeros((n_wp, 3))
    for i in range(n_wp):
        k = kinematics(res.arm, q[i])
        js[i] = res.sel @ k.jv
        perr[i], rerr[i] = pose_errors(k, res.path.position[i], res.path.rotation[i])
        eep[i] = k.position
    e = ellipse.decompose(ellipse.compliance(js, kj))
    theta = ellipse.axis_angle(e.major, res.desired)
    beta = np.asarray(ellipse.beta(e.ratio, res.alpha))
    held = res.pose_idx
    pos_held = held[held < 3]
    rot_held = held[held >= 3] - 3
    theta_deg = np.rad2deg(theta)
    return Evaluation(
        theta_deg=theta_deg,
        axis_error_deg=theta_deg if res.mode == "along" else 90.0 - theta_deg,
        beta=beta, ratio=e.ratio, lambda_max=e.lambda_max, lambda_min=e.lambda_min,
        objective=np.asarray(ellipse.objective(theta, beta, res.mode)), major_axis=e.major @ res.sel, axes=res.sel.T @ e.vectors,
        stiffness=1.0 / e.sigma,
        position_error=perr, rotation_error=rerr,
        held_position_error_m=np.linalg.norm(perr[:, pos_held], axis=1) if pos_held.size else np.zeros(n_wp),
        held_rotation_error_rad=np.abs(rerr[:, rot_held]).max(axis=1) if rot_held.size else np.zeros(n_wp),
        ee_position=eep, singular=e.singular, major_ratio=ellipse.major_ratio(e),
        axis_turn_deg=axis_turn_deg(res, q, kj) if axis_turn and js.shape[1] == 3 and np.isfinite(q).all() else None,
    )


def joint_steps(q: np.ndarray) -> np.ndarray:
    """|q_{i+1} − q_i| per joint, (N−1, n) [rad]."""
    return np.abs(np.diff(q, axis=0))
