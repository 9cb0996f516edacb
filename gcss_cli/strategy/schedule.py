"""A joint stiffness schedule: Kj chosen at every waypoint, jointly with the configurations.

For arms whose joint stiffness can be set along the motion (variable-stiffness actuators,
joint-impedance control). The constant-Kj result — Eq. 13, then the trajectory method —
is the start: the whole-path problem (`wholepath.solve`) is solved again with Kj_1..Kj_N
as variables, within the task's `joint_bounds` and each joint's change between waypoints
within the schedule's rate limit, keeping every constraint of the constant case (pose
held, joint limits, joint steps) and the objective's priorities (axis error first, β
second); Kj enters Eq. 2 per waypoint. The problem is local: it is solved with the Kj
variables scaled by each of two scales (`kj_scales`), and the better result is kept.

It is sought only where the constant result misses the axis threshold somewhere. The
schedule replaces the constant result only when it is better: its total cost
(`sweep.dp_cost`, which counts misses of the threshold first) is lower, and at no
waypoint is its axis error above both the constant result's and the threshold. Otherwise,
and with a rate limit of zero, the result is the constant one.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcss_cli.core.evaluate import kj_per_waypoint
from gcss_cli.core.setting import Resolved
from gcss_cli.core.sweep import Optimized, dp_cost
from gcss_cli.model import batch
from gcss_cli.strategy import wholepath
from gcss_cli.strategy.candidates import axis_errors, executable, path_nlp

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

    def as_dict(self) -> dict[str, Any]:
        """The stage as report.json's `schedule` entry (the largest axis errors [deg] of both results)."""
        return {"kept": self.kept, "note": self.note, "status": self.status, "iterations": self.iterations,
                "time_s": self.time_s, "max_axis_error_deg": float(self.axis_error_deg.max()),
                "constant_max_axis_error_deg": float(self.constant_axis_error_deg.max())}


def schedule(res: Resolved, kj: np.ndarray, optimized: Optimized,
             tuning: wholepath.IpoptTuning = wholepath.IPOPT) -> Scheduled:
    """Kj per waypoint (and the configurations with it), started from the constant-Kj
    result `optimized` with Kj kj (n,) [N·m/rad], solved by IPOPT with `tuning` (the whole-path
    problem's: `bench/studies/schedule_iterations.py` found the results of 400 iterations
    unchanged with 800 on every task it runs, and those of 200 up to 0.76° worse); the
    constant result where the schedule is not better (see the module's docstring).
    """
    t0 = time.perf_counter()
    n_wp = res.path.n
    constant_kj = np.array(kj_per_waypoint(kj, n_wp))
    constant_err = axis_errors(res, optimized.q, constant_kj)

    def constant(note: str, iterations: int = 0) -> Scheduled:
        return Scheduled(optimized.q, constant_kj, False, note, constant_err, constant_err,
                         iterations=iterations, time_s=time.perf_counter() - t0)

    if res.kj_rate is None or res.kj_bounds is None:
        return constant("no schedule in the task")
    steps = res.kj_steps()
    if n_wp < 2 or not np.any(steps > 0):
        return constant("rate limit zero: Kj stays constant")
    if constant_err.max() <= res.verify.max_axis_error_deg:
        # a schedule is for where one Kj cannot serve the whole path; below the threshold it
        # would trade axis error for β (the objective's second term), which the result refuses
        return constant("constant Kj meets the axis threshold everywhere")
    limit = res.verify.max_axis_error_deg
    constant_cost = dp_cost(constant_err, limit).sum()
    best: Scheduled | None = None
    notes: list[str] = []
    iterations = 0
    for scale in kj_scales(res.kj_bounds):
        found = _solve(res, kj, optimized.q, constant_kj, steps, scale, tuning)
        if isinstance(found, str):
            notes.append(found)
            continue
        q, k, sol = found
        iterations += sol.iterations
        err = axis_errors(res, q, k)
        cost = dp_cost(err, limit).sum()
        worse = err > np.maximum(constant_err, limit) + NOT_WORSE_TOL_DEG
        if cost >= constant_cost:
            notes.append(f"total cost {cost:.6g} ≥ {constant_cost:.6g} of constant Kj")
        elif worse.any():
            notes.append("axis error above the constant Kj's at waypoint(s) "
                         + ", ".join(map(str, np.flatnonzero(worse)[:8])))
        elif best is None or cost < dp_cost(best.axis_error_deg, limit).sum():
            best = Scheduled(q, k, True, f"max axis error {constant_err.max():.3g}° → {err.max():.3g}°", err,
                             constant_err, status=sol.status)
    if best is None:
        return constant("schedule not kept: " + "; ".join(notes), iterations=iterations)
    best.iterations, best.time_s = iterations, time.perf_counter() - t0
    return best


def kj_scales(bounds: np.ndarray) -> list[np.ndarray]:
    """(n,) scales of the Kj variables [N·m/rad] the schedule is solved with, each from the
    constant-Kj result (the best is kept): the bounds' geometric mean and the upper bound.
    The problem is local, and where L-BFGS's steps go depends on the scaling (measured:
    neither scaling alone served every small task of tests/test_schedule.py).
    """
    return [np.sqrt(bounds[:, 0] * bounds[:, 1]), bounds[:, 1].copy()]


def _solve(res: Resolved, kj: np.ndarray, q0: np.ndarray, kj0: np.ndarray, steps: np.ndarray,
           scale: np.ndarray, tuning: wholepath.IpoptTuning) -> tuple[np.ndarray, np.ndarray, wholepath.NLPResult] | str:
    """(q, Kj, IPOPT's result) of the whole-path problem with Kj variables scaled by `scale`,
    projected onto the pose and checked executable, or why not (str).
    """
    assert res.kj_bounds is not None
    p = path_nlp(res, kj)
    p.kj_bounds, p.kj_rate, p.kj_scale = res.kj_bounds, steps, scale
    p.axis_term = "squared"  # with Kj variables, the better-conditioned axis term (pathnlp.PathNLP)
    sol = wholepath.solve(p, q0, kj_start=kj0, tuning=tuning)
    # where IPOPT stopped short of its tolerance, a few Newton steps restore the pose exactly
    q = batch.project_onto_pose(batch.BatchKinematics(res.arm), sol.q, res.path.position, res.path.rotation,
                                res.pose_idx, res.arm.lower, res.arm.upper)
    k = np.clip(sol.kj, res.kj_bounds[:, 0], res.kj_bounds[:, 1])
    ok, why = executable(res, q)
    if not ok:
        return why
    if np.any(np.abs(np.diff(k, axis=0)) > steps * (1.0 + 1e-6) + 1e-9 * res.kj_bounds[:, 1]):
        return "Kj changes faster than the rate limit"
    return q, k, sol


__all__ = ["Scheduled", "schedule"]
