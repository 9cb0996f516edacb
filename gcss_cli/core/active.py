"""The active-stiffness stage: the least active Cartesian stiffness along a joint trajectory
(per waypoint maths: `model/active.py`; formulation and figures: docs/method.md).

With a task's `stiffness.active`, the stage computes at every waypoint the least positive
semi-definite Cartesian stiffness a controller adds so that the total (passive + active)
meets the task, along the optimised trajectory and along the baseline IK (the saving the
null-space shaping buys), and checks the total independently of how it was found.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcss_cli.core.evaluate import kj_per_waypoint
from gcss_cli.core.setting import Resolved
from gcss_cli.core.verify import Check
from gcss_cli.errors import index_ranges
from gcss_cli.model import active, ellipse
from gcss_cli.model.kinematics import kinematics
from gcss_cli.task.schema import Active

# Relative slack of the checks on PSD (smallest eigenvalue ≥ −PSD_TOL·largest) and on the bound.
PSD_TOL = 1e-9


@dataclass(frozen=True)
class ActiveSettings:
    """What the task's `stiffness.active` asks (see `task.schema.Active`)."""

    kind: str = "cartesian"
    max_eigenvalue: float | None = None  # [N/m] largest eigenvalue the controller may add, per waypoint
    min_ratio: float | None = None  # λmax/λmin the total must reach; None: the task's α
    ratio_margin: float = active.RATIO_MARGIN

    @classmethod
    def of(cls, section: Active) -> ActiveSettings:
        """The settings of a task's `stiffness.active` section."""
        return cls(kind=section.kind, max_eigenvalue=section.max_eigenvalue, min_ratio=section.min_ratio,
                   ratio_margin=section.ratio_margin)

    def ratio(self, alpha: float) -> float:
        """The ratio the total must reach on a task with α."""
        return alpha if self.min_ratio is None else self.min_ratio


@dataclass
class ActiveAlong:
    """The active stiffness along one joint trajectory, one row per waypoint."""

    k_space: np.ndarray  # (N,m,m) in S coordinates [N/m]
    k_world: np.ndarray  # (N,3,3) world axes, acting on the end-effector position [N/m]
    k_joint: np.ndarray  # (N,n,n) its joint-space image J_Sᵀ K_a J_S [N·m/rad]
    effort: np.ndarray  # (N,) largest eigenvalue of the active part [N/m]
    total_axis_error_deg: np.ndarray  # (N,) axis error of the total stiffness [deg]
    total_ratio: np.ndarray  # (N,) λmax/λmin of the total stiffness
    total_axes: np.ndarray  # (N,3,m) the total's ellipse axes, world, unit columns (major first)
    total_stiffness: np.ndarray  # (N,m) the total's stiffness eigenvalues [N/m], major first

    def summary(self) -> dict[str, Any]:
        """Largest and mean effort [N/m], and where the active part is zero."""
        zero = np.flatnonzero(self.effort == 0.0)
        return {"effort_max_N_per_m": float(self.effort.max()), "effort_mean_N_per_m": float(self.effort.mean()),
                "zero_waypoints": int(zero.size), "zero_at": index_ranges(zero) if zero.size else ""}


def along(res: Resolved, q: np.ndarray, kj: np.ndarray, settings: ActiveSettings) -> ActiveAlong:
    """The least active stiffness at every waypoint of q (N,n) [rad] with Kj [N·m/rad], (n,)
    or (N,n), and the total's figures (recomputed from the sum, not from the solve).
    """
    n_wp, m = len(q), res.sel.shape[0]
    kjw = kj_per_waypoint(kj, n_wp)
    thr, ratio = np.deg2rad(res.verify.max_axis_error_deg), settings.ratio(res.alpha)
    out = ActiveAlong(np.zeros((n_wp, m, m)), np.zeros((n_wp, 3, 3)), np.zeros((n_wp, res.arm.n, res.arm.n)),
                      np.zeros(n_wp), np.zeros(n_wp), np.zeros(n_wp), np.zeros((n_wp, 3, m)), np.zeros((n_wp, m)))
    for i in range(n_wp):
        js = res.sel @ kinematics(res.arm, q[i]).jv
        k_a = active.waypoint_active(js, kjw[i], res.desired[i], res.mode, ratio, thr, settings.ratio_margin)
        out.k_space[i], out.k_world[i], out.k_joint[i] = k_a, res.sel.T @ k_a @ res.sel, js.T @ k_a @ js
        out.effort[i] = active.effort(k_a)
        e = active.total_ellipse(active.passive_stiffness(js, kjw[i]) + k_a)
        out.total_axis_error_deg[i] = np.rad2deg(ellipse.axis_error(ellipse.axis_angle(e.major, res.desired[i]),
                                                                    res.mode))
        out.total_ratio[i] = e.ratio
        out.total_axes[i], out.total_stiffness[i] = res.sel.T @ e.vectors, 1.0 / e.sigma
    return out


def checks(res: Resolved, act: ActiveAlong, settings: ActiveSettings, passive_axis: Check | None) -> list[Check]:
    """The total's axis error (replacing the passive `axis_error_deg` check, whose worst value
    the detail keeps), its ratio λmax/λmin ≥ the settings' ratio where the active part acts,
    the active part PSD and within its bound.
    """
    out = []
    i = int(np.argmax(act.total_axis_error_deg))
    val, lim = float(act.total_axis_error_deg[i]), res.verify.max_axis_error_deg
    passive = "" if passive_axis is None else f"; the passive stiffness alone: worst {passive_axis.value:.4g}°"
    out.append(Check("axis_error_deg", val <= lim, val, lim,
                     f"total stiffness (passive + active), worst at waypoint {i}{passive}"))
    ratio = settings.ratio(res.alpha)
    acting = np.flatnonzero(act.effort > 0.0)  # the ratio is asked of the total only where the active part acts
    if acting.size:
        i = int(acting[np.argmin(act.total_ratio[acting])])
        out.append(Check("active_total_ratio", bool(act.total_ratio[i] >= ratio), float(act.total_ratio[i]),
                         ratio, f"smallest λmax/λmin of the total where the active part acts, at waypoint {i}"))
    else:
        out.append(Check("active_total_ratio", True, float(act.total_ratio.min()), ratio,
                         "the active part acts at no waypoint (the passive axis meets the threshold everywhere); "
                         "the value is the passive ratio's smallest"))
    low = np.array([np.linalg.eigvalsh(k)[0] for k in act.k_space])
    i = int(np.argmin(low - (-PSD_TOL * np.maximum(act.effort, 1.0))))
    out.append(Check("active_psd", bool(np.all(low >= -PSD_TOL * np.maximum(act.effort, 1.0))), float(low[i]), 0.0,
                     f"smallest eigenvalue of the active part [N/m], at waypoint {i}"))
    if settings.max_eigenvalue is not None:
        bound = settings.max_eigenvalue
        i = int(np.argmax(act.effort))
        over = np.flatnonzero(act.effort > bound * (1 + PSD_TOL))
        out.append(Check("active_bound", over.size == 0, float(act.effort[i]), bound,
                         f"largest active eigenvalue [N/m] at waypoint {i}" + (
                             f"; {over.size} waypoints need more than the bound, the first {int(over[0])}: "
                             f"stiffness.active.max_eigenvalue ≥ {math.ceil(act.effort[i])} N/m admits them"
                             if over.size else "")))
    return out


@dataclass
class ActiveResult:
    """The stage's result: the active part along the optimised trajectory and the baseline IK."""

    settings: ActiveSettings
    optimized: ActiveAlong
    baseline: ActiveAlong
    checks: list[Check]

    def summary(self) -> dict[str, Any]:
        """report.json's `active`: both trajectories' effort and the saving (1 − optimised/baseline
        mean effort; null when the baseline needs none).
        """
        o, b = self.optimized.summary(), self.baseline.summary()
        base_mean = b["effort_mean_N_per_m"]
        saving = None if base_mean == 0.0 else 1.0 - o["effort_mean_N_per_m"] / base_mean
        return {"kind": self.settings.kind, "norm": "largest eigenvalue [N/m]",
                "max_eigenvalue_bound_N_per_m": self.settings.max_eigenvalue,
                "min_ratio": self.settings.min_ratio,
                "optimized": o, "baseline": b, "mean_effort_saving": saving}


def active_stage(res: Resolved, q: np.ndarray, kj: np.ndarray, baseline_q: np.ndarray, baseline_kj: np.ndarray,
                 settings: ActiveSettings, passive_axis: Check | None) -> ActiveResult:
    """Along the optimised q (N,n) [rad] with kj and the baseline IK with baseline_kj [N·m/rad]."""
    opt = along(res, q, kj, settings)
    base = along(res, baseline_q, baseline_kj, settings)
    return ActiveResult(settings, opt, base, checks(res, opt, settings, passive_axis))


def passive_axis_check(checks: list[Check]) -> Check | None:
    """Verify's `axis_error_deg` check (of the passive stiffness), or None."""
    return next((c for c in checks if c.name == "axis_error_deg"), None)


def with_active_checks(checks: list[Check], active_checks: list[Check]) -> list[Check]:
    """Verify's checks with the passive `axis_error_deg` replaced by the active stage's checks."""
    return active_checks + [c for c in checks if c.name != "axis_error_deg"]
