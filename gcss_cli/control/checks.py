"""Verify-style checks of the controller-rate samples: the joint limits and the held pose
between waypoints, each failure naming where it fails and what would fix it (the duration
that fits, the waypoint density that holds the pose).
"""

from __future__ import annotations

import math

import numpy as np

from gcss_cli.control.limits import ControllerSettings
from gcss_cli.control.phases import APPROACH, PHASE_NAMES
from gcss_cli.control.planning import Samples
from gcss_cli.control.timing import Limits
from gcss_cli.core.sweep import DifferenceLimit
from gcss_cli.core.verify import Check
from gcss_cli.task.path import PathKeys, path_keys

RATIO_TOL = 1e-6  # relative slack of the limit checks for round-off
# a suggested duration gets this much extra over the one that meets the limits exactly: the rerun
# optimises the waypoints again, and the motion held on the pose between them may need a little
# more than the waypoints' bounds say
DURATION_SLACK = 1.05
# the pose error between waypoints is taken to fall with the square of their spacing: the spline
# alone would give the 4th power (cubic interpolation of a smooth curve), but the optimised
# waypoints themselves change with the density
SPLINE_ORDER = 2


def _where(s: Samples, m: int) -> str:
    """'t = 1.234 s (path, between waypoints 3 and 4)' for sample m."""
    if s.phase[m] == APPROACH:
        return f"t = {s.t[m]:.3f} s ({PHASE_NAMES[APPROACH]})"
    k = int(min(np.floor(s.waypoint[m]), len(s.waypoint_times) - 2))
    return f"t = {s.t[m]:.3f} s ({PHASE_NAMES[int(s.phase[m])]}, between waypoints {k} and {k + 1})"


def timing_need(s: Samples, limits: Limits) -> float:
    """How many times longer the task's timing must be for the played path to stay within the
    limits: the largest |q̇|/v, |q̈|/a, |q⃛|/j of the path's samples (not the approach).

    Stretching every time by c divides velocities by c, accelerations by c², jerks by c³; the
    path held on the task's pose (`hold`) is the same curve at any timing, so this holds for it.

    Args:
        s: the samples as played.
        limits: the joint limits.

    Returns:
        The least stretch c that fits (≤ 1: the task's timing fits as it is).
    """
    on = s.phase != APPROACH
    if not on.any():
        return 0.0
    ratios = [float((np.abs(x[on]) / lim).max()) for x, lim in ((s.qd, limits.v), (s.qdd, limits.a),
                                                                  (s.qddd, limits.j))]
    return max(ratios[0], math.sqrt(ratios[1]), math.cbrt(ratios[2]))


def played_derivatives(q: np.ndarray, rate_hz: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Velocity, acceleration and jerk the arm's controller sees: backward differences of the
    commanded positions q (M, n) [rad] at the controller rate, with the rest state (the first
    and the last row) held before and after → (M + 1, n), (M + 2, n), (M + 3, n).
    """
    ext = np.vstack([q[:1], q[:1], q[:1], q, q[-1:], q[-1:], q[-1:]])
    v = np.diff(ext, axis=0) * rate_hz
    a = np.diff(v, axis=0) * rate_hz
    j = np.diff(a, axis=0) * rate_hz
    return v[2:-2], a[1:-1], j


def limit_checks(s: Samples, settings: ControllerSettings, joint_names: list[str],
                 task_duration: float | None = None, need: float | None = None,
                 keys: PathKeys | None = None) -> list[Check]:
    """|q̇| ≤ v_max, |q̈| ≤ a_max and |q⃛| ≤ j_max at every sample (the jerk also as the arm sees
    it, `played_derivatives`). For a timed path of `task_duration` [s] whose spline needs `need`
    times more time (`timing_need`), a failure names the duration that fits (`keys.duration`,
    default a line's), DURATION_SLACK longer.

    Args:
        s: the samples.
        settings: the limits checked (v_max, a_max, j_max) and the controller rate.
        joint_names: the joints' names, for the details.
        task_duration: a timed path's duration [s]; None for an untimed path.
        need: the stretch the task's timing needs (`timing_need`); None for an untimed path.
        keys: the path's task keys the hints name.

    Returns:
        The checks controller_velocity, controller_acceleration and controller_jerk, each on the
        largest |value|/limit over joints and samples (limit 1).
    """
    duration_key = (keys or path_keys(None)).duration
    out = []
    fd_jerk = played_derivatives(s.q, settings.rate_hz)[2]
    # the jerk at sample m: the analytic one there, or the largest third difference using q[m]
    m_all = len(s.q)
    jerk = np.max(np.abs(np.stack([s.qddd] + [fd_jerk[k:k + m_all] for k in range(4)])), axis=0)
    for name, value, limit, unit, sym in (("controller_velocity", s.qd, settings.v_max, "rad/s", "q̇"),
                                          ("controller_acceleration", s.qdd, settings.a_max, "rad/s²", "q̈"),
                                          ("controller_jerk", jerk, settings.j_max, "rad/s³", "q⃛")):
        ratio = np.abs(value) / limit
        m, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
        worst = float(ratio[m, j])
        ok = worst <= 1.0 + RATIO_TOL
        detail = (f"largest |{sym}|/limit: {joint_names[j]} {abs(value[m, j]):.4g} {unit} "
                  f"against {limit[j]:.4g} at {_where(s, int(m))}")
        if not ok:
            over = ratio > 1.0 + RATIO_TOL
            samples = int(over.any(axis=1).sum())
            detail += f"; {samples} samples over"
            if task_duration is not None and need is not None and (s.phase[over.any(axis=1)] != APPROACH).any():
                detail += "; " + _duration_hint(need, task_duration, duration_key)
        out.append(Check(name, ok, worst, 1.0, detail))
    return out


def _duration_hint(need: float, task_duration: float, duration_key: str) -> str:
    """'the waypoints' timing needs 1.3× more time: a duration of 5.2 s fits (now 4 s)'."""
    fits = math.ceil(task_duration * max(need, 1.0) * DURATION_SLACK * 100) / 100
    return (f"the waypoints' timing needs {max(need, 1.0):.3g}× more time: a {duration_key} of {fits:g} s fits "
            f"(now {task_duration:g} s)")


def _row_name(d: DifferenceLimit) -> str:
    """What a finite-difference row bounds, for the detail."""
    return {1: "velocity", 2: "acceleration" if d.order == 2 else "acceleration's curvature", 3: "jerk"}[d.degree]


def waypoint_timing_check(limits: list[DifferenceLimit], at_waypoints: tuple[float, int, int, int],
                          joint_names: list[str], task_duration: float, need: float,
                          keys: PathKeys | None = None) -> Check:
    """The waypoints at the task's times within the trajectory problem's bounds on their finite
    differences (`controller_waypoint_timing`; `core.sweep.difference_limits`: shares of the
    velocity, acceleration and jerk limits, no row across a corner).

    The played motion ramps from and to rest at the path's ends and corners as slowly as the
    limits need (a ramp may take a whole short piece), so its samples alone would pass a path
    whose timing is too fast everywhere by playing it slower. Between the stops the arm keeps
    the task's timing, and these bounds are what keeps the spline there within the limits; a
    longer duration scales them (`difference_need`), which is what the hint relies on.

    Args:
        limits: the difference bounds of the resolved task.
        at_waypoints: `difference_need(limits, q)` of the waypoints q: the stretch they need and
            where.
        joint_names: the joints' names, for the detail.
        task_duration: the path's duration [s].
        need: the stretch the hint names (the largest of this check's and the played samples').
        keys: the path's task keys the hint names.

    Returns:
        The check on the stretch the waypoints need (limit 1).
    """
    value, k, row, j = at_waypoints
    if k < 0:
        return Check("controller_waypoint_timing", True, 0.0, 1.0, "no finite-difference bounds (too few waypoints)")
    d = limits[k]
    detail = (f"largest stretch the waypoints' {_row_name(d)} needs: {value:.3g} ({joint_names[j]}, waypoints "
              f"{row}–{row + d.order})")
    ok = value <= 1.0 + RATIO_TOL
    if not ok:
        detail += "; " + _duration_hint(need, task_duration, (keys or path_keys(None)).duration)
    return Check("controller_waypoint_timing", ok, value, 1.0, detail)


def pose_checks(s: Samples, position_error_m: np.ndarray, rotation_error_rad: np.ndarray,
                max_position_m: float, max_rotation_rad: float, q_waypoints: np.ndarray,
                keys: PathKeys | None = None) -> list[Check]:
    """The held pose between waypoints (samples off the approach) within the verify
    thresholds. A failure names the stretches of waypoint intervals, the largest joint step
    there and an estimate of the waypoint count that holds it (error ∝ spacing²), in
    `keys.samples` (default a line's).

    Args:
        s: the samples.
        position_error_m: (M,) the held position error at each sample [m].
        rotation_error_rad: (M,) the held rotation error at each sample [rad].
        max_position_m: the position threshold [m].
        max_rotation_rad: the rotation threshold [rad].
        q_waypoints: (N, n) the waypoints [rad] (their joint steps are named in the hint).
        keys: the path's task keys the hints name.

    Returns:
        The checks controller_position_error_m and controller_orientation_error_rad.
    """
    samples_key = (keys or path_keys(None)).samples
    n_waypoints = len(q_waypoints)
    steps = np.abs(np.diff(q_waypoints, axis=0)).max(axis=1) if n_waypoints > 1 else np.zeros(0)
    on = s.phase != APPROACH
    out = []
    for name, err, limit, unit in (("controller_position_error_m", position_error_m, max_position_m, "m"),
                                   ("controller_orientation_error_rad", rotation_error_rad, max_rotation_rad,
                                    "rad")):
        e = np.where(on, err, 0.0)
        m = int(np.argmax(e))
        worst = float(e[m])
        ok = worst <= limit
        detail = f"worst {worst:.3g} {unit} at {_where(s, m)}" if on.any() else "no path samples"
        if not ok:
            bad = np.unique(np.minimum(np.floor(s.waypoint[on & (err > limit)]).astype(int), n_waypoints - 2))
            runs = np.split(bad, np.flatnonzero(np.diff(bad) > 1) + 1)
            spans = ", ".join(f"{r[0]}–{r[-1] + 1}" for r in runs[:6]) + (" …" if len(runs) > 6 else "")
            guess = math.ceil((n_waypoints - 1) * (worst / limit) ** (1.0 / SPLINE_ORDER)) + 1
            detail += (f"; not held between waypoints {spans} ({bad.size} of {n_waypoints - 1} intervals; "
                       f"largest joint step there {float(steps[bad].max()):.3g} rad): denser waypoints "
                       f"({samples_key}, about {guess} if the error falls with the square of the spacing; "
                       f"now {n_waypoints}) or smaller joint steps let the interpolation follow the path")
        out.append(Check(name, ok, worst, limit, detail))
    return out


def joint_limit_check(s: Samples, lower: np.ndarray, upper: np.ndarray, joint_names: list[str],
                      tol: float) -> Check:
    """The played positions within the joint limits at every sample (`controller_joint_limits_rad`):
    the spline between two waypoints near a limit can overshoot it by up to a·h²/8.

    Args:
        s: the samples as played.
        lower: (n,) the lower joint limits [rad] (−inf: none).
        upper: (n,) the upper joint limits [rad].
        joint_names: the joints' names, for the detail.
        tol: the excursion tolerated for round-off [rad] (verify's, at the waypoints).

    Returns:
        The check on the largest excursion beyond a limit [rad] (limit 0).
    """
    over = np.maximum(lower - s.q, s.q - upper)
    over = np.where(np.isfinite(over), over, -np.inf)
    m, j = np.unravel_index(int(np.argmax(over)), over.shape)
    worst = float(over[m, j])
    if worst <= tol:
        return Check("controller_joint_limits_rad", True, max(worst, 0.0), 0.0, "all inside")
    return Check("controller_joint_limits_rad", False, worst, 0.0,
                 f"{joint_names[j]} {worst:.3g} rad beyond its limit at {_where(s, int(m))}; "
                 f"{int((over > tol).any(axis=1).sum())} samples beyond")
