"""Forward kinematics, Jacobians and their derivatives on a Pinocchio model.

All in world-aligned axes (`pin.LOCAL_WORLD_ALIGNED` for the linear part). The
derivative of the linear Jacobian is analytic (Lie brackets of the spatial Jacobian),
so no finite differences are needed.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import pinocchio as pin

from gcss_cli.model.robots import Arm

POSE_INDEX = {"x": 0, "y": 1, "z": 2, "rx": 3, "ry": 4, "rz": 5}


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A × b over the last axis (length 3), broadcasting; np.cross costs ~20× more on small arrays."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


@dataclass
class Kin:
    """The end-effector frame's kinematics at one configuration (`kinematics`).

    Attributes:
        position: (3,) its origin, world [m].
        rotation: (3, 3) world_R_ee.
        jv: (3, n) the linear Jacobian, world-aligned [m/rad].
        jw: (3, n) the angular Jacobian, world [1].
    """

    position: np.ndarray  # (3,) [m] world
    rotation: np.ndarray  # (3,3) world_R_ee
    jv: np.ndarray  # (3,n) linear Jacobian, world-aligned [m/rad]
    jw: np.ndarray  # (3,n) angular Jacobian, world [1]


def kinematics(arm: Arm, q: np.ndarray) -> Kin:
    """FK and Jacobians of the end-effector frame at joint angles q (n,) [rad] (`Kin`); uses arm.data."""
    model, data = arm.model, arm.data
    qp = arm.to_pin(q)
    pin.computeJointJacobians(model, data, qp)  # also runs forward kinematics
    pin.updateFramePlacement(model, data, arm.frame_id)
    # LOCAL_WORLD_ALIGNED: linear rows = velocity of the frame origin, world axes
    j = pin.getFrameJacobian(model, data, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)
    oMf = data.oMf[arm.frame_id]
    return Kin(position=np.array(oMf.translation), rotation=np.array(oMf.rotation), jv=j[:3], jw=j[3:])


def linear_jacobian_derivative(kin: Kin) -> np.ndarray:
    """∂J_v/∂q as (3, n, n): [:, k, j] = ∂(column k)/∂q_j, world-aligned.

    From the spatial Jacobian: for j before k, ∂S_k/∂q_j = ad(S_j)·S_k, and with
    ∂p/∂q_j = J_v[:, j] this reduces to ∂J_v,k/∂q_j = ω_min(j,k) × J_v,max(j,k).
    """
    w = kin.jw.T  # (n, 3)
    jv = kin.jv.T
    c = cross(w[:, None, :], jv[None, :, :])  # c[a, b] = ω_a × J_v,b
    h = np.where(_lower(len(w)), c.transpose(1, 0, 2), c)  # [k, j]; j ≤ k: ω_j × J_v,k
    return h.transpose(2, 0, 1)


@lru_cache(maxsize=8)
def _lower(n: int) -> np.ndarray:
    """(n, n, 1) mask of j ≤ k, made once per joint count."""
    return np.tril(np.ones((n, n), dtype=bool))[:, :, None]


def pose_residual(kin: Kin, target_p: np.ndarray, target_R: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Eq. 12 residual on the held components: position p − p_d [m] (world) and
    log3(R_dᵀ R) [rad] about the target frame's own axes.
    """
    r = np.empty(6)
    r[:3] = kin.position - target_p
    r[3:] = pin.log3(target_R.T @ kin.rotation)
    held: np.ndarray = r[idx]
    return held


def pose_residual_jacobian(kin: Kin, target_R: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """∂(pose residual)/∂q, rows for the held components (len(idx)×n)."""
    jac = np.empty((6, kin.jv.shape[1]))
    jac[:3] = kin.jv
    rel = target_R.T @ kin.rotation
    # d log3(R_dᵀR) = Jlog3 · ω_local, ω_local = Rᵀ ω_world
    jac[3:] = pin.Jlog3(rel) @ (kin.rotation.T @ kin.jw)
    held: np.ndarray = jac[idx]
    return held


def pose_errors(kin: Kin, target_p: np.ndarray, target_R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Full (6) position [m] and rotation [rad] error vectors, for reports."""
    return kin.position - target_p, np.asarray(pin.log3(target_R.T @ kin.rotation))


def free_joints(arm: Arm, pose_idx: np.ndarray, samples: int = 6, seed: int = 0) -> np.ndarray:
    """(n,) mask of joints that move neither the end-effector position nor a held rotation
    component, at every configuration: e.g. a last joint whose axis carries the tool frame
    when the rotation about it is free. Such a joint changes neither the pose residual nor
    the Cartesian stiffness (J_v does not depend on it), so any value of it is as good as
    another. Tested at `samples` random configurations within the limits.
    """
    rng = np.random.default_rng(seed)
    lo, hi = arm.sampling_range
    held_rot = [int(i) - 3 for i in pose_idx if i >= 3]
    free = np.ones(arm.n, dtype=bool)
    for _ in range(samples):
        k = kinematics(arm, rng.uniform(lo, hi))
        local_w = k.rotation.T @ k.jw  # each joint's axis in end-effector axes
        moves = np.linalg.norm(k.jv, axis=0) > 1e-9
        if held_rot:
            moves |= np.abs(local_w[held_rot]).max(axis=0) > 1e-9
        free &= ~moves
    return free
