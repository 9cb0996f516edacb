"""A joint stiffness schedule: Kj chosen at every waypoint, jointly with the configurations.

For arms whose joint stiffness can be set along the motion (variable-stiffness actuators,
joint-impedance control). The constant-Kj result — Eq. 13, then the trajectory method —
is the start: the whole-path problem (`wholepath.solve`) is solved again with Kj_1..Kj_N
as variables, within the task's `joint_bounds` and each joint's change between waypoints
within the schedule's rate limit, keeping every constraint of the constant case (pose
held, joint limits, joint steps) and the objective's priorities (axis error first, β
second); Kj enters Eq. 2 per waypoint.

The schedule replaces the constant result only when it is better: its total cost
(`sweep.dp_cost`, which counts misses of the threshold first) is lower, and at no
waypoint is its axis error above both the constant result's and the threshold. Otherwise,
and with a rate limit of zero, the result is the constant one.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from gcss_cli.core.evaluate import kj_per_waypoint
from gcss_cli.core.setting import Resolved
from gcss_cli.core.sweep import Optimized, dp_cost
from gcss_cli.model import batch
from gcss_cli.strategy import wholepath
from gcss_cli.strategy.method import executable, path_nlp

# [deg] round-off allowed when comparing the schedule's axis error with the constant one's
NOT_WORSE_TOL_DEG = 1e-6


@dataclass
class Scheduled:
    """The result of the schedule stage."""

    q: np.ndarray  # (N,n) [rad]
    kj: np.ndarray  # (N,n) [N·m/rad]
    kept: bool  # the schedule replaced the constant-Kj result
    note: str  # why (or why not)
    axis_error_deg: np.ndarray  # (N,) of the result
    constant_axis_error_deg: np.ndarray  # (N,) of the constant-Kj result
    status: str = ""  # IPOPT's return status ("" when not solved)
    iterations: int = 0
    time_s: float = 0.0

    def as_dict(self) -> dict:
        return {"kept": self.kept, "note": self.note, "status": self.status, "iterations": self.iterations,
                "time_s": self.time_s, "max_axis_error_deg": float(self.axis_error_deg.max()),
                "constant_max_axis_error_deg": float(self.constant_axis_error_deg.max())}


def axis_errors(res: Resolved, q: np.ndarray, kj: np.ndarray) -> np.ndarray:
    """Axis error [deg] at every waypoint of q (N,n) with Kj (n,) or (N,n) [N·m/rad] (Eq. 8)."""
    rows = batch.select_rows(res.sel)
    js = batch.BatchKinematics(res.arm)(q).jv[:, rows]
    k = kj_per_waypoint(kj, len(q))
    e = np.linalg.eigh((js / k[:, None, :]) @ js.transpose(0, 2, 1))[1][:, :, 0]
    theta = np.rad2deg(np.arccos(np.clip(np.abs(np.einsum("ma,ma->m", e, res.desired)), 0.0, 1.0)))
    return theta if res.mode == "along" else 90.0 - theta


def schedule(res: Resolved, kj: np.ndarray, optimized: Optimized) -> Scheduled:
    """Kj per waypoint (and the configurations with it), started from the constant-Kj
    result `optimized` with Kj kj (n,) [N·m/rad]; the constant result where the schedule
    is not better (see the module's docstring)."""
    t0 = time.perf_counter()
    n_wp = res.path.n
    constant_kj = np.array(kj_per_waypoint(kj, n_wp))
    constant_err = axis_errors(res, optimized.q, constant_kj)

    def constant(note: str, **kw) -> Scheduled:
        return Scheduled(optimized.q, constant_kj, False, note, constant_err, constant_err,
                         time_s=time.perf_counter() - t0, **kw)

    if res.kj_rate is None or res.kj_bounds is None:
        return constant("no schedule in the task")
    steps = res.kj_steps()
    if n_wp < 2 or not np.any(steps > 0):
        return constant("rate limit zero: Kj stays constant")
    p = path_nlp(res, kj)
    p.kj_bounds, p.kj_rate, p.kj_scale = res.kj_bounds, steps, res.kj_bounds[:, 1]
    sol = wholepath.solve(p, optimized.q, kj_start=constant_kj)
    kin = batch.BatchKinematics(res.arm)
    # where IPOPT stopped short of its tolerance, a few Newton steps restore the pose exactly
    q = batch.project_onto_pose(kin, sol.q, res.path.position, res.path.rotation, res.pose_idx,
                                res.arm.lower, res.arm.upper)
    k = np.clip(sol.kj, res.kj_bounds[:, 0], res.kj_bounds[:, 1])
    solved = {"status": sol.status, "iterations": sol.iterations}
    ok, why = executable(res, q)
    if not ok:
        return constant(f"schedule not kept: {why}", **solved)
    change = np.abs(np.diff(k, axis=0))
    if np.any(change > steps * (1.0 + 1e-6) + 1e-9 * res.kj_bounds[:, 1]):
        return constant("schedule not kept: Kj changes faster than the rate limit", **solved)
    err = axis_errors(res, q, k)
    limit = res.verify.max_axis_error_deg
    cost, constant_cost = dp_cost(err, limit).sum(), dp_cost(constant_err, limit).sum()
    worse = err > np.maximum(constant_err, limit) + NOT_WORSE_TOL_DEG
    if cost >= constant_cost:
        return constant(f"schedule not kept: total cost {cost:.6g} ≥ {constant_cost:.6g} of constant Kj", **solved)
    if worse.any():
        return constant(f"schedule not kept: axis error above the constant Kj's at waypoint(s) "
                        f"{', '.join(map(str, np.flatnonzero(worse)[:8]))}", **solved)
    return Scheduled(q, k, True, f"max axis error {constant_err.max():.3g}° → {err.max():.3g}°", err, constant_err,
                     time_s=time.perf_counter() - t0, **solved)


__all__ = ["Scheduled", "axis_errors", "schedule"]
