"""Stage 5 — verify: recompute every figure from the joint trajectory alone and check
it against the task's thresholds. Used after optimise and by `gcss verify`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gcss_cli.core.evaluate import Evaluation, evaluate, joint_steps, kj_per_waypoint
from gcss_cli.core.setting import Resolved
from gcss_cli.core.sweep import step_ratios
from gcss_cli.errors import index_ranges

LIMIT_TOL = 1e-9  # [rad] slack on joint limits for round-off
STEP_TOL = 1e-6  # relative slack on the velocity bound
KJ_TOL = 1e-6  # relative slack on the joint stiffness bounds and rate limit
CLEAR_TOL = 1e-6  # [m] slack on the clearance margin for round-off
# relative slack on verify.min_major_ratio: where the exact-axis conditions hold λ1/λ2 at the
# task's ratio (their constraint active), a solver meets it only to its tolerance
# (1.01 − 3e-12 on the xArm7 start of tests/test_exact.py)
RATIO_TOL = 1e-6


def axis_distinct(major_ratio: np.ndarray, min_major_ratio: float) -> np.ndarray:
    """Where λ1/λ2 (…,) reaches `verify.min_major_ratio`, less round-off (`RATIO_TOL`)."""
    distinct: np.ndarray = major_ratio >= min_major_ratio * (1.0 - RATIO_TOL)
    return distinct
BIND_TOL = 1e-4  # [m] a pair within this of the margin binds (its constraint is active)


@dataclass
class Check:
    """One verify check: its name, whether it passed, the value found against its limit."""

    name: str
    passed: bool
    value: float
    limit: float
    detail: str = ""
    extra: dict[str, Any] = field(default_factory=dict)  # more of the check's findings, for report.json

    def as_dict(self) -> dict[str, Any]:
        """The check as report.json writes it (its extra findings merged in)."""
        return {"name": self.name, "passed": self.passed, "value": self.value, "limit": self.limit,
                "detail": self.detail, **self.extra}


@dataclass(frozen=True)
class Verification:
    """The verify stage's checks and the evaluation they were made on."""

    checks: list[Check]
    evaluation: Evaluation

    @property
    def passed(self) -> bool:
        """Whether every check passed."""
        return all(c.passed for c in self.checks)


def _worst(values: np.ndarray) -> tuple[float, int]:
    i = int(np.argmax(values))
    return float(values[i]), i


def verify(res: Resolved, q: np.ndarray, kj: np.ndarray) -> Verification:
    """Recompute from q (N,n) and kj [N·m/rad] ((n,) constant, or (N,n) per waypoint) and
    check the task's `verify` thresholds; with a stiffness schedule, also Kj's bounds and
    rate limit.
    """
    v = res.verify
    ev = evaluate(res, q, kj, axis_turn=True)
    checks = []
    if not np.all(np.isfinite(q)):
        bad = np.argwhere(~np.isfinite(q))[0]
        checks.append(Check("finite_joints", False, float("nan"), 0.0, f"waypoint {bad[0]}, joint {bad[1]} not finite"))
        return Verification(checks, ev)
    val, i = _worst(ev.axis_error_deg)
    checks.append(Check("axis_error_deg", val <= v.max_axis_error_deg, val, v.max_axis_error_deg,
                        f"worst at waypoint {i}"))
    if ev.major_ratio is not None and ev.stiffness.shape[1] == 3 and res.mode == "along":
        i = int(np.argmin(ev.major_ratio))
        val = float(ev.major_ratio[i])
        checks.append(Check("major_ratio", bool(axis_distinct(np.array(val), v.min_major_ratio)), val,
                            v.min_major_ratio,
                            f"least λ1/λ2 at waypoint {i}"))
    val, i = _worst(ev.held_position_error_m)
    checks.append(Check("position_error_m", val <= v.max_position_error_m, val, v.max_position_error_m,
                        f"worst at waypoint {i}"))
    val, i = _worst(ev.held_rotation_error_rad)
    checks.append(Check("orientation_error_rad", val <= v.max_orientation_error_rad, val,
                        v.max_orientation_error_rad, f"worst at waypoint {i}"))
    arm = res.arm
    over = np.maximum(arm.lower - q, q - arm.upper)
    over = np.where(np.isfinite(over), over, -np.inf)
    val = float(over.max())
    wp, jn = np.unravel_index(int(np.argmax(over)), over.shape)
    checks.append(Check("joint_limits_rad", val <= LIMIT_TOL, max(val, 0.0), 0.0,
                        f"{arm.joint_names[jn]} at waypoint {wp}" if val > LIMIT_TOL else "all inside"))
    if len(q) > 1:
        steps = joint_steps(q)
        ratio = step_ratios(res, q)
        val = float(ratio.max())
        wp, jn = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
        what = "velocity limit" if res.path.timed else f"jump threshold {res.solver.jump_threshold_rad} rad"
        checks.append(Check("joint_step_ratio", val <= 1.0 + STEP_TOL, val, 1.0,
                            f"largest step {steps.max():.4g} rad; worst {arm.joint_names[jn]} between waypoints "
                            f"{wp} and {wp + 1}, relative to the {what}"))
    if res.scheduled:
        checks += schedule_checks(res, kj_per_waypoint(kj, len(q)))
    if res.clearance is not None:
        checks.append(clearance_check(res, q))
    elif res.clearance_unchecked:
        checks.append(Check("collision_clearance_m", False, float("nan"), 0.0, f"not checked: {res.clearance_unchecked}"))
    sing = np.flatnonzero(ev.singular)
    checks.append(Check("singular_waypoints", sing.size == 0, float(sing.size), 0.0,
                        ", ".join(map(str, sing[:10])) if sing.size else "none"))
    return Verification(checks, ev)


def schedule_checks(res: Resolved, kj: np.ndarray) -> list[Check]:
    """Kj (N,n) [N·m/rad] within the task's joint_bounds at every waypoint, and each joint's
    change between waypoints within the schedule's rate limit (relative slack KJ_TOL).
    """
    names = res.arm.joint_names
    out = []
    if res.kj_bounds is not None:
        lo, hi = res.kj_bounds[:, 0], res.kj_bounds[:, 1]
        over = np.maximum(lo - kj, kj - hi) / hi  # relative to the upper bound
        wp, jn = np.unravel_index(int(np.argmax(over)), over.shape)
        val = float(over.max())
        out.append(Check("kj_bounds", val <= KJ_TOL, max(val, 0.0), 0.0,
                         f"{names[jn]} at waypoint {wp}: {kj[wp, jn]:.6g} N·m/rad, bounds "
                         f"[{lo[jn]:g}, {hi[jn]:g}]" if val > KJ_TOL else "all within the bounds"))
    if len(kj) > 1 and res.kj_rate is not None:
        step, bound = np.abs(np.diff(kj, axis=0)), res.kj_steps()
        scale = np.maximum(bound, KJ_TOL * (1.0 if res.kj_bounds is None else res.kj_bounds[:, 1]))
        ratio = step / scale  # a zero rate limit: any change beyond round-off fails
        wp, jn = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
        val = float(ratio.max())
        unit = "N·m/rad/s" if res.path.timed else "N·m/rad per waypoint"
        out.append(Check("kj_rate_ratio", val <= 1.0 + KJ_TOL, val, 1.0,
                         f"largest change {step[wp, jn]:.4g} N·m/rad of {names[jn]} between waypoints {wp} and "
                         f"{wp + 1}, relative to the rate limit {res.kj_rate[jn]:g} {unit}"))
    return out


def clearance_check(res: Resolved, q: np.ndarray, name: str = "collision_clearance_m", where: str = "waypoint",
                    index: np.ndarray | None = None) -> Check:
    """The least signed distance [m] of the scene's pairs over the configurations q (M,n)
    against the margin: the pair and the configuration (a `where`, numbered by `index`,
    default 0…M−1) where it is least, and the pairs that bind (within BIND_TOL of the
    margin or closer) with where they do. What it reports is exact: a configuration's
    distance is computed exactly where some pair comes within the margin + BIND_TOL, and
    at the least of all (`Clearance.least_along`); elsewhere a lower bound ≥ margin + BIND_TOL
    is enough (profiled on the 1000-waypoint bolt path, exact distances everywhere took a
    quarter as long as the sweep).
    """
    c = res.clearance
    assert c is not None
    dist, pair = c.least_along(q, c.margin + BIND_TOL)
    index = np.arange(len(q)) if index is None else index
    i = int(np.argmin(dist))
    close = np.flatnonzero(dist <= c.margin + BIND_TOL)
    binding: dict[str, list[int]] = {}
    for k in close:
        binding.setdefault(c.names[pair[k]], []).append(int(index[k]))
    closer = int((dist < c.margin - CLEAR_TOL).sum())
    detail = f"least {dist[i]:.4g} m between {c.names[pair[i]]} at {where} {int(index[i])}"
    if closer:
        detail += f"; {closer} {where}(s) closer than the margin"
    if binding:
        detail += "; binds: " + "; ".join(f"{p} at {where}s {index_ranges(np.array(w))}" for p, w in binding.items())
    return Check(name, bool(dist[i] >= c.margin - CLEAR_TOL), float(dist[i]), c.margin, detail,
                 extra={"pair": c.names[pair[i]], where: int(index[i]),
                        "binding": [{"pair": p, f"{where}s": w} for p, w in binding.items()]})
