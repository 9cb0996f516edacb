"""One waypoint's optimisation problem (Eq. 7–12): objective, pose constraints and
their analytic derivatives at joint angles q, with the kinematics cached per q.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from gcss_cli.model import ellipse
from gcss_cli.model.clearance import Clearance
from gcss_cli.model.kinematics import Kin, kinematics, linear_jacobian_derivative, pose_residual, pose_residual_jacobian
from gcss_cli.model.robots import Arm

# `ellipse.exact_axis_conditions`: the equalities, the margins and their Jacobians (None unasked)
ExactAxis = tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]


def asked(jacobian: np.ndarray | None) -> np.ndarray:
    """A Jacobian of `WaypointProblem.exact_axis` asked for with its derivatives (never None then)."""
    assert jacobian is not None
    return jacobian


class PoseConstraints(Protocol):
    """Anything with the held pose's residual h(q) and its Jacobian ∂h/∂q."""

    def constraint(self, q: np.ndarray) -> np.ndarray:
        """The residual h(q) (k,)."""

    def constraint_jac(self, q: np.ndarray) -> np.ndarray:
        """∂h/∂q (k,n)."""


@dataclass
class WaypointResult:
    """Outcome of one waypoint's solve (a value, not a print)."""

    q: np.ndarray
    success: bool
    message: str
    iterations: int
    constraint_violation: float
    time_s: float
    axis_error_deg: float = float("nan")  # at q, by its definition (filled by `sweep`)


class WaypointProblem:
    """min g(q) s.t. h(q) = 0 at one waypoint; g is the smooth surrogate of Eq. 9/10."""

    def __init__(self, arm: Arm, sel: np.ndarray, kj: np.ndarray, mode: str, alpha: float,
                 target_p: np.ndarray, target_R: np.ndarray, desired: np.ndarray, pose_idx: np.ndarray,
                 clearance: Clearance | None = None, activation: float = 0.05) -> None:
        self.arm, self.sel, self.kj, self.mode, self.alpha = arm, sel, kj, mode, alpha
        # the scene's pairs closer than margin + activation [m] are inequality constraints
        self.clearance, self.activation = clearance, activation
        self._rows_of: tuple[bytes, tuple[np.ndarray, np.ndarray]] | None = None  # (q key, clearance rows) last computed
        self._rows = np.argmax(sel, axis=1)  # S picks rows of J_v: index them instead of multiplying
        self.target_p, self.target_R, self.desired, self.pose_idx = target_p, target_R, desired, pose_idx
        self._q: np.ndarray | None = None
        self._key = b""
        self._h: np.ndarray = np.zeros(0)  # pose residual ...
        self._h_of: Kin | None = None  # ... and the Kin it belongs to
        # (Kin, frame, exact_axis_conditions, (margin, ratio)) last computed
        self._axis: tuple[Kin, ellipse.ExactFrame, ExactAxis, tuple[float, float]] | None = None
        self._ellipse: tuple[Kin, np.ndarray, ellipse.Ellipse] | None = None  # (Kin, kj, Ellipse) last computed
        self._kin: Kin | None = None
        self._grad_kj: np.ndarray | None = None  # kj the cached value and gradient belong to (None: stale)
        self._g = 0.0
        self._grad = np.zeros(arm.n)

    def kin(self, q: np.ndarray) -> Kin:
        """The kinematics at q (n,) [rad], computed once per q."""
        key = np.asarray(q, dtype=float).tobytes()  # cheaper than array_equal on 7 floats
        if key != self._key:
            self._key, self._q = key, np.array(q, dtype=float)
            self._kin = kinematics(self.arm, self._q)
            self._grad_kj = None
        assert self._kin is not None  # set with the key, which starts empty
        return self._kin

    def js(self, q: np.ndarray) -> np.ndarray:
        """Task-space Jacobian J_S = S·J_v (m×n) [m/rad]."""
        js: np.ndarray = self.kin(q).jv[self._rows]
        return js

    def value_and_grad(self, q: np.ndarray) -> tuple[float, np.ndarray]:
        """The surrogate g(q) and ∇g (n,) [1/rad], cached per q and Kj."""
        k = self.kin(q)
        if self._grad_kj is not self.kj:
            g, grad = ellipse.surrogate_and_gradient(
                k.jv[self._rows], self._djs(k), self.kj, self.desired, self.mode, self.alpha
            )
            assert grad is not None  # asked for with ∂J_S/∂q
            self._g, self._grad = float(g), grad
            self._grad_kj = self.kj
        return self._g, self._grad

    def value(self, q: np.ndarray) -> float:
        """The surrogate g(q)."""
        return self.value_and_grad(q)[0]

    def grad(self, q: np.ndarray) -> np.ndarray:
        """∇g(q) (n,) [1/rad]."""
        return self.value_and_grad(q)[1]

    def constraint(self, q: np.ndarray) -> np.ndarray:
        """The held pose components' residual h(q) (k,) [m, rad]."""
        k = self.kin(q)
        if self._h_of is not k:  # solvers ask for h at the same q several times
            self._h, self._h_of = pose_residual(k, self.target_p, self.target_R, self.pose_idx), k
        return self._h

    def constraint_jac(self, q: np.ndarray) -> np.ndarray:
        """∂h/∂q (k,n) [m/rad, 1]."""
        return pose_residual_jacobian(self.kin(q), self.target_R, self.pose_idx)

    def clearance_rows(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The clearance constraints c(q) ≥ 0 of the pairs closer than margin + activation:
        c = d − margin (k,) [m] and ∂c/∂q (k,n) [m/rad]; none without a scene.
        """
        if self.clearance is None:
            return np.zeros(0), np.zeros((0, self.arm.n))
        key = np.asarray(q, dtype=float).tobytes()
        if self._rows_of is None or self._rows_of[0] != key:
            c, g, _ = self.clearance.rows(q, self.activation)
            self._rows_of = (key, (c, g))
        return self._rows_of[1]

    def clearance_step_free(self, q: np.ndarray, dq: np.ndarray) -> bool:
        """Whether every pair is certainly farther than the margin at q and stays so along the
        linearised step dq [rad] (`Clearance.step_free`): then no clearance row can change
        the step (True without a scene).
        """
        return self.clearance is None or self.clearance.step_free(q, dq)

    def clearance_gap(self, q: np.ndarray) -> float:
        """min(d) − margin [m] over the pairs whose bounding spheres come within the margin
        (activation when none does; +inf without a scene): exact wherever some pair is
        closer than the margin, ≥ 0 where none is — what a solver compares with 0 — so coal
        runs only for pairs that could be too close.
        """
        if self.clearance is None:
            return float("inf")
        c = self.clearance
        return min([d.distance - c.margin for d in c.distances(q, c.margin)], default=self.activation)

    def residual(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Gauss–Newton residual r (‖r‖² = surrogate) and ∂r/∂q."""
        k = self.kin(q)
        r, jac = ellipse.residual_and_jacobian(k.jv[self._rows], self._djs(k), self.kj, self.desired, self.mode,
                                               self.alpha, self.decomposition(q))
        assert jac is not None  # asked for with ∂J_S/∂q
        return r, jac

    def residual_value(self, q: np.ndarray) -> np.ndarray:
        """R alone, without its derivative (cheaper: no ∂J/∂q)."""
        k = self.kin(q)
        return ellipse.residual_and_jacobian(k.jv[self._rows], None, self.kj, self.desired, self.mode,
                                             self.alpha, self.decomposition(q))[0]

    def decomposition(self, q: np.ndarray) -> ellipse.Ellipse:
        """The decomposition of the compliance at q (Eq. 3–6), computed once per q and Kj
        (the solver's last residual and the reported axis error share it).
        """
        k = self.kin(q)
        hit = self._ellipse
        if hit is None or hit[0] is not k or hit[1] is not self.kj:
            hit = (k, self.kj, ellipse.decompose(ellipse.compliance(k.jv[self._rows], self.kj)))
            self._ellipse = hit
        return hit[2]

    def exact_axis(self, q: np.ndarray, frame: ellipse.ExactFrame, grad: bool = True,
                   margin: float = ellipse.EXACT_MARGIN, ratio: float = ellipse.MAJOR_RATIO) -> ExactAxis:
        """`ellipse.exact_axis_conditions` at q, for frame = `ellipse.exact_frame(desired, mode)`
        and the margins `margin` (a plane) and `ratio` (3-D).
        Computed once a point and frame: SLSQP asks for the equalities and the margins, then
        for both Jacobians, at the same q (the derivatives are added once they are asked for;
        the values are the same either way).
        """
        k = self.kin(q)
        hit = self._axis
        if (hit is None or hit[0] is not k or hit[1] is not frame or hit[3] != (margin, ratio)
                or (grad and hit[2][2] is None)):
            hit = (k, frame, ellipse.exact_axis_conditions(k.jv[self._rows], self._djs(k) if grad else None, self.kj,
                                                           frame.axis, frame.basis, margin=margin, ratio=ratio,
                                                           in_plane=frame.in_plane), (margin, ratio))
            self._axis = hit
        return hit[2]

    def _djs(self, k: Kin) -> np.ndarray:
        """∂J_S/∂q (m×n×n): the stiffness-space rows of ∂J_v/∂q."""
        djs: np.ndarray = linear_jacobian_derivative(k)[self._rows]
        return djs

    def axis_error_deg(self, q: np.ndarray) -> float:
        """Axis error [deg] by its definition (Eq. 8; θ or 90° − θ), not the surrogate."""
        major = self.decomposition(q).major
        return float(np.rad2deg(ellipse.axis_error(ellipse.axis_angle(major, self.desired), self.mode)))


def project_to_pose(prob: PoseConstraints, q: np.ndarray, lo: np.ndarray, hi: np.ndarray, steps: int = 3,
                    tol: float = 1e-12) -> np.ndarray:
    """Minimum-norm Newton steps on the pose constraints h(q) = 0 alone, clipped to [lo, hi]:
    a feasible point in the same null-space branch, without objective derivatives.
    `prob` is anything with `constraint` and `constraint_jac`.
    """
    for _ in range(steps):
        h = prob.constraint(q)
        if h.size == 0 or np.abs(h).max() <= tol:
            break
        a = prob.constraint_jac(q)
        q = np.clip(q - a.T @ np.linalg.solve(a @ a.T + 1e-14 * np.eye(len(h)), h), lo, hi)
    return q


def stack_blocks(parts: list[np.ndarray], n: int, at: list[int] | None = None, width: int | None = None) -> np.ndarray:
    """Per-waypoint Jacobians (rows_j, n) stacked row-wise, each in its waypoint's n columns:
    block at[j] (default j) of a matrix `width` columns wide (default len(parts)·n).
    """
    at = list(range(len(parts))) if at is None else at
    out = np.zeros((sum(len(p) for p in parts), len(parts) * n if width is None else width))
    r = 0
    for j, p in zip(at, parts):
        out[r:r + len(p), j * n:(j + 1) * n] = p
        r += len(p)
    return out
