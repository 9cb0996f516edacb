"""Kinematics of many configurations at once, in numpy.

Pinocchio evaluates one configuration per call; the global search and the whole-path
problem need thousands at a time (every sample of every self-motion manifold, every
waypoint of the path). This module walks the arm's kinematic tree once per call with
every configuration in a batch dimension: the same placements, axes and frame as the
Pinocchio model (tested against it), for revolute, continuous and prismatic joints.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from gcss_cli.model.kinematics import cross

__all__ = ["Batch", "BatchKinematics", "cross", "linear_jacobian_derivative", "pose_residual", "project_onto_pose"]
from gcss_cli.model.robots import Arm

if TYPE_CHECKING:
    import pinocchio as pin


def joint_axis(joint: pin.JointModel) -> tuple[str, np.ndarray]:
    """('R' revolute or 'P' prismatic, unit axis in the joint frame) of a 1-DoF joint model."""
    name = joint.shortname()
    kind = "P" if name.startswith(("JointModelP", "JointModelPrismatic")) else "R"
    if name[-1] in "XYZ" and "Unaligned" not in name:
        return kind, np.eye(3)["XYZ".index(name[-1])]
    axis = np.asarray(joint.extract().axis, dtype=float)
    return kind, axis / np.linalg.norm(axis)


# per joint i of a model: the joints that move joint i's link, root first, each as
# (joint index, 'R' or 'P', unit axis in its frame, velocity index)
JointChains = dict[int, list[tuple[int, str, np.ndarray, int]]]


def joint_chains(model: pin.Model) -> JointChains:
    """The joints that move each joint's link (joint 0, the world: none), root first, with
    their kind and axis (`joint_axis`) and velocity index.
    """
    chains: JointChains = {0: []}
    for i in range(1, model.njoints):
        kind, axis = joint_axis(model.joints[i])
        chains[i] = chains[model.parents[i]] + [(i, kind, axis, int(model.idx_vs[i]))]
    return chains


@dataclass
class Batch:
    """Kinematics of M configurations: end-effector position (M,3) [m] and rotation
    (M,3,3) in the world, linear and angular frame Jacobians (M,3,n), world-aligned.
    """

    position: np.ndarray
    rotation: np.ndarray
    jv: np.ndarray
    jw: np.ndarray


class BatchKinematics:
    """The end-effector frame's kinematics of `arm` for a batch of joint angles (M,n).

    Every joint frame is re-expressed so that its axis is its z axis (the turn A that
    takes z onto the axis is folded into the joint's placement, Aᵀ into its children's):
    a revolute joint is then a rotation about z, which mixes two columns of the frame
    instead of a Rodrigues product, and a joint's world axis is its frame's third column.
    """

    def __init__(self, arm: Arm):
        model = arm.model
        self.n = arm.n
        unturn = {0: np.eye(3)}  # Aᵀ of each joint: its frame's axes from the model's
        self._joints = []  # (parent, placement rotation · A, translation, kind, angle index)
        for i in range(1, model.njoints):
            kind, axis = joint_axis(model.joints[i])
            pl = model.jointPlacements[i]
            parent = model.parents[i]
            turn = _turn_onto(axis)
            self._joints.append((parent, unturn[parent] @ np.array(pl.rotation) @ turn,
                                 unturn[parent] @ np.array(pl.translation), kind, model.idx_vs[i]))
            unturn[i] = turn.T
        self._unturn = unturn
        frame = model.frames[arm.frame_id]
        self._frame_parent = frame.parentJoint
        self._frame_R = unturn[self._frame_parent] @ np.array(frame.placement.rotation)
        self._frame_p = unturn[self._frame_parent] @ np.array(frame.placement.translation)
        chain, j = [], self._frame_parent
        while j > 0:
            chain.append(j)
            j = model.parents[j]
        self._chain = chain[::-1]  # joints that move the frame, root first

    def __call__(self, q: np.ndarray) -> Batch:
        """The end-effector frame's kinematics at joint angles q (M, n) or (n,) [rad] (`Batch`)."""
        q = np.atleast_2d(q)
        m = len(q)
        rot, pos = self._walk(q)
        fp = self._frame_parent
        r_ee = _times(rot[fp], self._frame_R)
        p_ee = pos[fp] + _apply(rot[fp], self._frame_p)
        jv = np.zeros((m, 3, self.n))
        jw = np.zeros((m, 3, self.n))
        for i in self._chain:
            _, _, _, kind, iv = self._joints[i - 1]
            axis = rot[i][:, :, 2]  # the joint's axis in the world
            if kind == "R":
                jv[:, :, iv] = cross(axis, p_ee - pos[i])
                jw[:, :, iv] = axis
            else:
                jv[:, :, iv] = axis
        return Batch(position=p_ee, rotation=r_ee, jv=jv, jw=jw)

    def joint_placements(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Every joint frame in the world for joint angles q (M,n) [rad]: rotations
        (M, njoints, 3, 3) and origins (M, njoints, 3) [m], as Pinocchio's `data.oMi`
        (index 0 is the world).
        """
        q = np.atleast_2d(q)
        rot, pos = self._walk(q)
        r = np.stack([_times(rot[i], self._unturn[i]) for i in range(len(self._joints) + 1)], axis=1)
        return r, np.stack([pos[i] for i in range(len(self._joints) + 1)], axis=1)

    def _walk(self, q: np.ndarray) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray]]:
        """Each joint's (turned) frame rotation (M,3,3) and origin (M,3), by joint index."""
        m = len(q)
        rot = {0: np.broadcast_to(np.eye(3), (m, 3, 3))}
        pos = {0: np.zeros((m, 3))}
        cos, sin = np.cos(q), np.sin(q)
        for i, (parent, r_pl, p_pl, kind, iv) in enumerate(self._joints, start=1):
            rp = rot[parent]
            r = _times(rp, r_pl)
            p = pos[parent] + _apply(rp, p_pl)
            if kind == "R":  # r · Rz(θ): the x and y columns turn by θ, z (the axis) stays
                c, s = cos[:, iv, None], sin[:, iv, None]
                x, y = r[:, :, 0].copy(), r[:, :, 1].copy()
                r[:, :, 0] = c * x + s * y
                r[:, :, 1] = c * y - s * x
            else:
                p = p + r[:, :, 2] * q[:, iv, None]
            rot[i], pos[i] = r, p
        return rot, pos


def _turn_onto(axis: np.ndarray) -> np.ndarray:
    """A rotation whose third column is the unit vector `axis` (A e_z = axis)."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, axis)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(axis, x), axis], axis=1)


def _apply(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R (M,3,3) @ v (3,) as one (3M×3)·(3,) product (a broadcast matmul costs ~10× more)."""
    out: np.ndarray = (np.ascontiguousarray(r).reshape(-1, 3) @ v).reshape(r.shape[:-1])
    return out


def _times(r: np.ndarray, c: np.ndarray) -> np.ndarray:
    """R (M,3,3) @ c (3,3) as one (3M×3)·(3×3) product (a batched matmul of 3×3s is slower)."""
    out: np.ndarray = (np.ascontiguousarray(r).reshape(-1, 3) @ c).reshape(r.shape)
    return out


def linear_jacobian_derivative(b: Batch) -> np.ndarray:
    """∂J_v/∂q (M,3,n,n): [..., k, j] = ∂(column k)/∂q_j, as `kinematics.linear_jacobian_derivative`
    for each configuration: ∂J_v,k/∂q_j = ω_min(j,k) × J_v,max(j,k).
    """
    w = b.jw.transpose(0, 2, 1)  # (M, n, 3)
    jv = b.jv.transpose(0, 2, 1)
    c = cross(w[:, :, None, :], jv[:, None, :, :])  # c[:, a, b] = ω_a × J_v,b
    n = w.shape[1]
    lower = np.tril(np.ones((n, n), dtype=bool))[None, :, :, None]
    h = np.where(lower, c.transpose(0, 2, 1, 3), c)  # [k, j]; j ≤ k: ω_j × J_v,k
    return h.transpose(0, 3, 1, 2)


def log3(rel: np.ndarray) -> np.ndarray:
    """Rotation logarithm (M,3,3) → (M,3) [rad], as pin.log3 (away from a half turn)."""
    cos = np.clip((np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(cos)
    vee = 0.5 * np.stack([rel[:, 2, 1] - rel[:, 1, 2], rel[:, 0, 2] - rel[:, 2, 0], rel[:, 1, 0] - rel[:, 0, 1]], 1)
    sin = np.sin(theta)
    scale = np.where(sin > 1e-9, theta / np.maximum(sin, 1e-300), 1.0)
    return vee * scale[:, None]


def jlog3(r: np.ndarray) -> np.ndarray:
    """Jacobian of log3 (M,3) → (M,3,3), as pin.Jlog3."""
    theta = np.linalg.norm(r, axis=1)
    k = np.zeros((len(r), 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -r[:, 2], r[:, 1], -r[:, 0]
    k[:, 1, 0], k[:, 2, 0], k[:, 2, 1] = r[:, 2], -r[:, 1], r[:, 0]
    small = theta < 1e-4
    t = np.where(small, 1.0, theta)
    coef = np.where(small, 1.0 / 12.0, 1.0 / t**2 - (1.0 + np.cos(t)) / (2.0 * t * np.sin(t)))
    return np.eye(3) + 0.5 * k + coef[:, None, None] * (k @ k)


def pose_residual(b: Batch, target_p: np.ndarray, target_R: np.ndarray, idx: np.ndarray,
                  jacobian: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """The held pose components' residual (M,k) — position p − p_d [m] and log3(R_dᵀR) [rad]
    about the target's own axes, as `kinematics.pose_residual` — and its Jacobian (M,k,n).
    Targets are (3,), (3,3) or one per configuration (M,3), (M,3,3).
    """
    idx = np.asarray(idx)
    if not np.any(idx >= 3):  # the position alone: the rotation's residual and its Jacobian are not read
        return (b.position - target_p)[:, idx], (b.jv[:, idx] if jacobian else None)
    log = log3(np.swapaxes(target_R, -1, -2) @ b.rotation)
    h = np.concatenate([b.position - target_p, log], axis=1)[:, idx]
    if not jacobian:
        return h, None
    local_w = b.rotation.transpose(0, 2, 1) @ b.jw  # joint axes in end-effector axes
    a = np.concatenate([b.jv, jlog3(log) @ local_w], axis=1)[:, idx]
    return h, a


def project_onto_pose(kin: BatchKinematics, q: np.ndarray, target_p: np.ndarray, target_R: np.ndarray,
                      idx: np.ndarray, lower: np.ndarray, upper: np.ndarray, steps: int = 4,
                      tol: float = 1e-12) -> np.ndarray:
    """Minimum-norm Gauss–Newton steps on the held pose for every configuration (M,n) at once,
    each against its own target ((M,3), (M,3,3)) or one shared target, within the limits: a
    joint the step would push through its limit is held there and the step taken by the
    others (clipping alone converges only linearly at a limit).
    """

    def step(a: np.ndarray, h: np.ndarray) -> np.ndarray:
        aat = a @ a.transpose(0, 2, 1) + 1e-10 * np.eye(a.shape[1])
        return (a.transpose(0, 2, 1) @ np.linalg.solve(aat, h[..., None]))[..., 0]

    for _ in range(steps):
        h, a = pose_residual(kin(q), target_p, target_R, idx)
        assert a is not None  # asked for with jacobian=True
        if np.abs(h).max(initial=0.0) < tol:
            break
        dq = step(a, h)
        blocked = ((q - dq < lower) & (q <= lower + 1e-12)) | ((q - dq > upper) & (q >= upper - 1e-12))
        if blocked.any():
            rows = blocked.any(axis=1)
            dq[rows] = step(a[rows] * ~blocked[rows][:, None, :], h[rows])
        q = np.clip(q - dq, lower, upper)
    return q


def select_rows(sel: np.ndarray) -> np.ndarray:
    """Rows of J_v that the stiffness space S (m×3 rows of the identity) picks."""
    return np.asarray(np.argmax(sel, axis=1))
