"""One waypoint's optimisation problem (Eq. 7–12): objective, pose constraints and
their analytic derivatives at joint angles q, with the kinematics cached per q."""

from __future__ import annotations

import numpy as np

from . import ellipse
from .kinematics import Kin, kinematics, linear_jacobian_derivative, pose_residual, pose_residual_jacobian
from .robots import Arm


class WaypointProblem:
    """min g(q) s.t. h(q) = 0 at one waypoint; g is the smooth surrogate of Eq. 9/10."""

    def __init__(self, arm: Arm, sel: np.ndarray, kj: np.ndarray, mode: str, alpha: float,
                 target_p: np.ndarray, target_R: np.ndarray, desired: np.ndarray, pose_idx: np.ndarray):
        self.arm, self.sel, self.kj, self.mode, self.alpha = arm, sel, kj, mode, alpha
        self.target_p, self.target_R, self.desired, self.pose_idx = target_p, target_R, desired, pose_idx
        self._q: np.ndarray | None = None
        self._kin: Kin | None = None
        self._grad_q: np.ndarray | None = None
        self._grad_kj: np.ndarray | None = None  # kj the cached gradient belongs to
        self._g = 0.0
        self._grad = None

    def kin(self, q: np.ndarray) -> Kin:
        if self._q is None or not np.array_equal(q, self._q):
            self._q = np.array(q, dtype=float)
            self._kin = kinematics(self.arm, self._q)
            self._grad_q = None
        return self._kin

    def js(self, q: np.ndarray) -> np.ndarray:
        """Task-space Jacobian J_S = S·J_v (m×n) [m/rad]."""
        return self.sel @ self.kin(q).jv

    def value_and_grad(self, q: np.ndarray) -> tuple[float, np.ndarray]:
        k = self.kin(q)
        if self._grad_q is None or self._grad_kj is not self.kj:
            h = linear_jacobian_derivative(k)
            djs = np.einsum("ab,bnp->anp", self.sel, h)
            self._g, self._grad = ellipse.surrogate_and_gradient(
                self.sel @ k.jv, djs, self.kj, self.desired, self.mode, self.alpha
            )
            self._grad_q = self._q
            self._grad_kj = self.kj
        return self._g, self._grad

    def value(self, q: np.ndarray) -> float:
        return self.value_and_grad(q)[0]

    def grad(self, q: np.ndarray) -> np.ndarray:
        return self.value_and_grad(q)[1]

    def constraint(self, q: np.ndarray) -> np.ndarray:
        return pose_residual(self.kin(q), self.target_p, self.target_R, self.pose_idx)

    def constraint_jac(self, q: np.ndarray) -> np.ndarray:
        return pose_residual_jacobian(self.kin(q), self.target_R, self.pose_idx)

    def residual(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Gauss–Newton residual r (‖r‖² = surrogate) and ∂r/∂q."""
        k = self.kin(q)
        djs = np.einsum("ab,bnp->anp", self.sel, linear_jacobian_derivative(k))
        return ellipse.residual_and_jacobian(self.sel @ k.jv, djs, self.kj, self.desired, self.mode, self.alpha)
