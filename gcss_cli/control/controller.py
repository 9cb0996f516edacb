"""Stage 6 — controller: the optimised waypoints as a trajectory a joint controller can play.

Pure functions on arrays (no task schema inside the math):

- `approach`: a rest-to-rest move from q0 to the first waypoint along the straight joint-space
  line, time-optimal under the velocity and acceleration limits (trapezoidal profile).
- `untimed_path`: a C² cubic spline through the waypoints (parameter: the waypoint index),
  timed by toppra (time-optimal path parametrisation, rest to rest).
- `timed_path`: a C² cubic spline through the waypoints at the task's times; with
  `rest_to_rest`, the path parameter ramps up from rest at the start and down to rest at the
  end with the acceleration that the limits leave free (the geometry is kept, the timing is
  slower there than the task's, and the samples say so in `phase`).
- `sample`: everything at the controller rate: t, q, q̇, q̈, the phase and the fractional
  waypoint index (where on the task's path the sample is).
- `path_targets`: the task's pose and desired axis at a fractional waypoint index (position
  interpolated linearly, rotation by slerp, axis linearly then normalised, between waypoints).
- `limit_checks`, `pose_checks`: verify-style checks on the samples, naming where they fail
  and what would fix it (the duration that fits, the waypoint density that holds the pose).

`run_controller(res, task, q, kj)` is the adapter the pipeline calls.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

from gcss_cli.control.phases import APPROACH, PATH, PHASE_NAMES, RAMP
from gcss_cli.control.timing import Clock, Geometry, Limits, fastest, motion, profile, ramped
from gcss_cli.core.verify import Check
from gcss_cli.task.path import PathKeys, path_keys

# every clock is fitted to this fraction of each limit on a grid (`Limits.grid_step`) fine enough
# that q̈ moves by at most GRID_SLACK·a between its points; the rest covers round-off
PLAN_MARGIN = 0.98
GRID_SLACK = 0.01
# filter widths tried for a time-optimal clock, as multiples of min(a/j) (`_windows`)
WINDOW_FACTORS = (0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0)
# ramp filter widths tried for a timed path: RAMP_MIN_S [s], growing by RAMP_GROWTH
RAMP_MIN_S, RAMP_GROWTH = 1e-3, 1.25
GRID_PER_WAYPOINT = 8  # toppra grid points per waypoint interval
RATIO_TOL = 1e-6  # relative slack of the limit checks for round-off
# a suggested duration gets this much extra over the one that meets the limits exactly, so the
# rest-to-rest ramps have acceleration left
DURATION_SLACK = 1.05
# the pose error between waypoints is taken to fall with the square of their spacing: the spline
# alone would give the 4th power (cubic interpolation of a smooth curve), but the optimised
# waypoints themselves change with the density
SPLINE_ORDER = 2

# Vendor-published per-joint acceleration limits [rad/s²], by example-robot-data name.
# panda: libfranka include/franka/rate_limiting.h, kMaxJointAcceleration (Franka Emika).
ACCELERATION_LIMITS = {"panda": (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0)}
# Vendor-published per-joint jerk limits [rad/s³]; panda: the same header, kMaxJointJerk.
JERK_LIMITS = {"panda": (7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0)}


@dataclass(frozen=True)
class ControllerSettings:
    """What the controller stage needs; limits per joint.

    velocity_limit [rad/s], acceleration_limit [rad/s²] and jerk_limit [rad/s³] are the arm's;
    the scales in (0, 1] multiply them for planning and checking (the jerk by
    acceleration_scale: a slower arm changes its acceleration more slowly too).
    """

    rate_hz: float
    velocity_limit: np.ndarray
    acceleration_limit: np.ndarray
    jerk_limit: np.ndarray
    velocity_scale: float = 1.0
    acceleration_scale: float = 1.0
    approach: bool = True
    rest_to_rest: bool = True

    @property
    def v_max(self) -> np.ndarray:
        """(n,) velocity limit used [rad/s]."""
        return self.velocity_scale * np.asarray(self.velocity_limit, dtype=float)

    @property
    def a_max(self) -> np.ndarray:
        """(n,) acceleration limit used [rad/s²]."""
        return self.acceleration_scale * np.asarray(self.acceleration_limit, dtype=float)

    @property
    def j_max(self) -> np.ndarray:
        """(n,) jerk limit used [rad/s³]."""
        return self.acceleration_scale * np.asarray(self.jerk_limit, dtype=float)

    @property
    def limits(self) -> Limits:
        """The three limits used, for the timing."""
        return Limits(self.v_max, self.a_max, self.j_max)


@dataclass
class Segment:
    """A piece of motion: `evaluate(tau)` at local times tau ∈ [0, duration] [s] gives
    q [rad], q̇ [rad/s], q̈ [rad/s²], q⃛ [rad/s³] (each (M, n)), the fractional waypoint index
    (M,) and the phase code (M,).
    """

    duration: float
    evaluate: Callable[[np.ndarray], tuple[np.ndarray, ...]]
    waypoint_times: np.ndarray | None = None  # (N,) local time of each waypoint [s], path segments only
    method: str = ""


def _windows(limits: Limits) -> list[float]:
    """Filter widths [s] tried for a time-optimal clock: multiples of the time the fastest-jerking
    joint needs to build up its acceleration (a/j, where a trapezoid plus one filter is the
    double-S profile).
    """
    base = float(np.min(limits.a / limits.j))
    return [base * f for f in WINDOW_FACTORS]


def _segment(clock: Clock, geometry: Geometry, phase_of: Callable[[np.ndarray], np.ndarray],
             index_of: Callable[[np.ndarray], np.ndarray], waypoint_times: np.ndarray | None,
             method: str) -> Segment:
    def evaluate(tau: np.ndarray) -> tuple[np.ndarray, ...]:
        tau = np.clip(np.asarray(tau, float), 0.0, clock.duration)
        s, q, qd, qdd, qddd = motion(geometry, clock, tau)
        return q, qd, qdd, qddd, index_of(s), phase_of(tau)

    return Segment(clock.duration, evaluate, waypoint_times=waypoint_times, method=method)


def approach(q_from: np.ndarray, q_to: np.ndarray, limits: Limits, step: float) -> Segment:
    """Rest-to-rest straight joint-space move q_from → q_to [rad] within the limits: the path
    parameter s ∈ [0, 1] follows the time-optimal trapezoid (ṡ ≤ min_j v_j/|Δq_j|,
    s̈ ≤ min_j a_j/|Δq_j|) filtered to a jerk-limited clock (`timing`), on a grid of `step` [s].
    """
    dq = np.asarray(q_to, float) - np.asarray(q_from, float)
    span = np.abs(dq)
    moving = span > 0
    if not moving.any():
        return Segment(0.0, lambda tau: _hold(q_to, tau, 0.0, APPROACH), method="none")
    sd_max = float(np.min(limits.v[moving] / span[moving]))
    sdd_max = float(np.min(limits.a[moving] / span[moving]))
    t_acc = sd_max / sdd_max
    if sdd_max * t_acc**2 >= 1.0:  # never reaches sd_max: triangle
        t_acc, t_coast = math.sqrt(1.0 / sdd_max), 0.0
    else:
        t_coast = (1.0 - sdd_max * t_acc**2) / sd_max
    peak, s_acc = sdd_max * t_acc, 0.5 * sdd_max * t_acc**2
    pieces = [(t_acc, [0.5 * sdd_max, 0.0, 0.0])] + ([(t_coast, [0.0, peak, s_acc])] if t_coast > 0 else []) \
        + [(t_acc, [-0.5 * sdd_max, peak, s_acc + peak * t_coast])]
    breaks = np.concatenate([[0.0], np.cumsum([h for h, _ in pieces])])
    base = profile(breaks, np.array([c for _, c in pieces]).T, pad=1.0 + breaks[-1])
    q_from = np.asarray(q_from, float)

    def geometry(s: np.ndarray) -> tuple[np.ndarray, ...]:
        m = len(s)
        return q_from + s[:, None] * dq, np.tile(dq, (m, 1)), np.zeros((m, len(dq))), np.zeros((m, len(dq)))

    clock = fastest(base, float(breaks[-1]), geometry, limits, _windows(limits), step, PLAN_MARGIN)
    return _segment(clock, geometry, lambda tau: np.full(len(tau), APPROACH), lambda s: np.zeros(len(s)),
                    None, "double-S (filtered trapezoid)")


def _hold(q, tau, u, phase):
    tau = np.atleast_1d(np.asarray(tau, float))
    m, n = len(tau), len(q)
    return (np.tile(np.asarray(q, float), (m, 1)), np.zeros((m, n)), np.zeros((m, n)), np.zeros((m, n)),
            np.full(m, float(u)), np.full(m, phase))


def _spline_geometry(spline: CubicSpline, end: float) -> Geometry:
    def geometry(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        s = np.clip(s, 0.0, end)
        return spline(s), spline(s, 1), spline(s, 2), spline(s, 3)

    return geometry


def untimed_path(q: np.ndarray, limits: Limits, step: float) -> Segment:
    """Rest-to-rest timing of the C² joint spline through the waypoints q (N, n) [rad] (parameter:
    the waypoint index) within |q̇| ≤ v, |q̈| ≤ a, |q⃛| ≤ j: toppra's time-optimal profile under
    v and a, filtered to a jerk-limited clock and stretched to PLAN_MARGIN of the limits on a
    grid of `step` [s] (`timing`).
    """
    import toppra
    import toppra.algorithm as talgo
    import toppra.constraint as tcon

    toppra.setup_logging("WARNING")
    n_wp = len(q)
    idx = np.arange(n_wp, dtype=float)
    path = toppra.SplineInterpolator(idx, q)
    grid = np.linspace(0.0, n_wp - 1.0, GRID_PER_WAYPOINT * (n_wp - 1) + 1)
    v, a = limits.v, limits.a
    constraints = [tcon.JointVelocityConstraint(np.c_[-v, v]),
                   tcon.JointAccelerationConstraint(np.c_[-a, a],
                                                    discretization_scheme=tcon.DiscretizationType.Interpolation)]
    inst = talgo.TOPPRA(constraints, path, gridpoints=grid, parametrizer="ParametrizeConstAccel")
    inst.compute_parameterization(0.0, 0.0)
    data = inst.problem_data
    if data.return_code != talgo.ParameterizationReturnCode.Ok or data.sd_vec is None:
        raise ControllerFailure(f"toppra found no timing within the limits ({data.return_code.value})")
    sd = np.maximum(np.asarray(data.sd_vec, float).ravel(), 0.0)
    ds = np.diff(grid)
    sdd = (sd[1:] ** 2 - sd[:-1] ** 2) / (2 * ds)
    dt = 2 * ds / (sd[1:] + sd[:-1])
    t_grid = np.concatenate([[0.0], np.cumsum(dt)])
    base = profile(t_grid, np.vstack([0.5 * sdd, sd[:-1], grid[:-1]]), pad=1.0 + t_grid[-1])
    geometry = _spline_geometry(CubicSpline(idx, q, bc_type="not-a-knot"), n_wp - 1.0)
    clock = fastest(base, float(t_grid[-1]), geometry, limits, _windows(limits), step, PLAN_MARGIN)
    return _segment(clock, geometry, lambda tau: np.full(len(tau), PATH), lambda s: s,
                    clock.time_of(idx, step), "toppra, jerk-limited (filtered)")


def timed_path(t: np.ndarray, q: np.ndarray, limits: Limits, step: float, rest_to_rest: bool = True) -> Segment:
    """The C² joint spline through the waypoints q (N, n) [rad] at their times t (N,) [s].

    With `rest_to_rest`, the path's clock (the task's time) starts and ends at rest through two
    moving averages of width w (`timing.ramped`): ṡ rises from 0 to 1 over 2w with bounded s⃛,
    w the smallest that keeps the ramps within the limits; between the ramps the task's timing
    is kept.
    """
    t = np.asarray(t, float) - float(t[0])
    n_wp = len(t)
    duration = float(t[-1])
    geometry = _spline_geometry(CubicSpline(t, q, bc_type="not-a-knot"), duration)
    base = profile(np.array([0.0, duration]), np.array([[1.0], [0.0]]), pad=1.0 + duration)
    if rest_to_rest:
        windows = [RAMP_MIN_S * RAMP_GROWTH**k for k in range(200) if RAMP_MIN_S * RAMP_GROWTH**k <= duration]
        clock = ramped(base, duration, geometry, limits, windows, step, PLAN_MARGIN)
    else:
        clock = Clock(base, duration, ())
    ramp = sum(clock.windows)

    def phase_of(tau: np.ndarray) -> np.ndarray:
        on_ramp = (tau < ramp) | (tau > clock.duration - ramp) if ramp > 0 else np.zeros(len(tau), bool)
        return np.where(on_ramp, RAMP, PATH)

    idx = np.arange(n_wp, dtype=float)
    return _segment(clock, geometry, phase_of, lambda s: np.interp(s, t, idx), clock.time_of(t, step),
                    "cubic spline at the task's times" + (", jerk-limited ramps from/to rest" if rest_to_rest else ""))


class ControllerFailure(Exception):
    """The timing could not be computed (e.g. toppra found no feasible parametrisation)."""


@dataclass
class Samples:
    """The trajectory at the controller rate: t (M,) [s], q (M,n) [rad], qd (M,n) [rad/s],
    qdd (M,n) [rad/s²], qddd (M,n) [rad/s³], phase (M,) codes, waypoint (M,) fractional
    waypoint index, and each waypoint's time (N,) [s].
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    qddd: np.ndarray
    phase: np.ndarray
    waypoint: np.ndarray
    waypoint_times: np.ndarray
    approach_s: float
    method: str


def sample(segments: list[Segment], rate_hz: float) -> Samples:
    """Concatenate segments and sample them every 1/rate_hz [s]. The last sample is at or less
    than one period after the end, where each segment holds its end state.
    """
    dt = 1.0 / rate_hz
    total = sum(s.duration for s in segments)
    k = np.arange(math.ceil(total * rate_hz - 1e-9) + 1)
    t = k * dt
    parts = []
    start = 0.0
    wp_times = None
    for i, seg in enumerate(segments):
        end = start + seg.duration
        last = i == len(segments) - 1
        sel = (t >= start) & ((t < end) | last)
        if sel.any():
            parts.append(seg.evaluate(t[sel] - start))
        if seg.waypoint_times is not None:
            wp_times = start + seg.waypoint_times
        start = end
    q, qd, qdd, qddd, u, phase = (np.concatenate(p) for p in zip(*parts))
    if wp_times is None:
        raise ValueError("sample() needs a path segment (one with waypoint times)")
    return Samples(t=t, q=q, qd=qd, qdd=qdd, qddd=qddd, phase=phase.astype(int), waypoint=u,
                   waypoint_times=wp_times, approach_s=0.0, method=segments[-1].method)


def plan(t_wp: np.ndarray, q_wp: np.ndarray, timed: bool, q0: np.ndarray, settings: ControllerSettings) -> Samples:
    """The whole controller trajectory of waypoints q_wp (N, n) [rad] (times t_wp [s] when
    `timed`): an approach from q0 [rad] when settings.approach, then the path.
    """
    limits = settings.limits
    step = limits.grid_step(settings.rate_hz, GRID_SLACK)
    segments = []
    if settings.approach:
        segments.append(approach(q0, q_wp[0], limits, step))
    if timed:
        segments.append(timed_path(t_wp, q_wp, limits, step, settings.rest_to_rest))
    else:
        segments.append(untimed_path(q_wp, limits, step))
    out = sample(segments, settings.rate_hz)
    out.approach_s = segments[0].duration if settings.approach else 0.0
    return out


def path_targets(u: np.ndarray, position: np.ndarray, rotation: np.ndarray, axis: np.ndarray):
    """The task's target at fractional waypoint indices u (M,): position (M,3) [m] linear
    between waypoints, rotation (M,3,3) by slerp, desired axis (M,m) linear then unit
    (its sign aligned with the earlier waypoint's: an axis has no sign).
    """
    n_wp = len(position)
    k = np.clip(np.floor(u).astype(int), 0, max(n_wp - 2, 0))
    f = (u - k)[:, None]
    k1 = np.minimum(k + 1, n_wp - 1)
    pos = (1 - f) * position[k] + f * position[k1]
    r0 = Rotation.from_matrix(rotation[k])
    rel = (r0.inv() * Rotation.from_matrix(rotation[k1])).as_rotvec()
    rot = (r0 * Rotation.from_rotvec(f * rel)).as_matrix()
    a1 = axis[k1] * np.sign(np.sum(axis[k] * axis[k1], axis=1, keepdims=True) + 1e-300)
    ax = (1 - f) * axis[k] + f * a1
    ax /= np.linalg.norm(ax, axis=1, keepdims=True)
    return pos, rot, ax


def _where(s: Samples, m: int) -> str:
    """'t = 1.234 s (path, between waypoints 3 and 4)' for sample m."""
    if s.phase[m] == APPROACH:
        return f"t = {s.t[m]:.3f} s ({PHASE_NAMES[APPROACH]})"
    k = int(min(np.floor(s.waypoint[m]), len(s.waypoint_times) - 2))
    return f"t = {s.t[m]:.3f} s ({PHASE_NAMES[int(s.phase[m])]}, between waypoints {k} and {k + 1})"


def timing_need(t: np.ndarray, q: np.ndarray, limits: Limits) -> float:
    """How many times longer the task's timing must be for the joint spline through the
    waypoints q (N, n) [rad] at times t [s] to stay within the limits (≤ 1: it fits).
    Stretching every time by c divides velocities by c, accelerations by c², jerks by c³.
    """
    t = np.asarray(t, float) - float(t[0])
    spline = CubicSpline(t, q, bc_type="not-a-knot")
    tt = np.linspace(0.0, t[-1], max(2001, 20 * len(t)))
    ratios = [float((np.abs(spline(tt, d)) / lim).max()) for d, lim in ((1, limits.v), (2, limits.a), (3, limits.j))]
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
    default a line's), with DURATION_SLACK left for the ramps from/to rest.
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
                fits = math.ceil(task_duration * max(need, 1.0) * DURATION_SLACK * 100) / 100
                detail += (f"; the waypoints' timing needs {max(need, 1.0):.3g}× more time: a {duration_key} "
                           f"of {fits:g} s fits (now {task_duration:g} s)")
        out.append(Check(name, ok, worst, 1.0, detail))
    return out


def pose_checks(s: Samples, position_error_m: np.ndarray, rotation_error_rad: np.ndarray,
                max_position_m: float, max_rotation_rad: float, q_waypoints: np.ndarray,
                keys: PathKeys | None = None) -> list[Check]:
    """The held pose between waypoints (samples off the approach) within the verify
    thresholds. A failure names the stretches of waypoint intervals, the largest joint step
    there and an estimate of the waypoint count that holds it (error ∝ spacing²), in
    `keys.samples` (default a line's).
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


@dataclass
class ControllerResult:
    """The controller-rate trajectory, what the task asks of it at every sample, and its checks."""

    settings: ControllerSettings
    samples: Samples
    position_error_m: np.ndarray  # (M,) held position components, norm [m]
    rotation_error_rad: np.ndarray  # (M,) held rotation components, max |.| [rad]
    axis_error_deg: np.ndarray  # (M,) [deg] against the desired axis at that point of the path
    checks: list[Check]
    max_position_error_m: float = math.nan  # verify's threshold the pose between waypoints is checked on
    kj: np.ndarray | None = None  # (M, n) Kj at every sample [N·m/rad], with a stiffness schedule
    active: np.ndarray | None = None  # (M, 3, 3) active Cartesian stiffness [N/m, world], with stiffness.active

    def summary(self) -> dict:
        s, st = self.samples, self.settings
        on = s.phase != APPROACH
        return {"rate_hz": st.rate_hz, "samples": len(s.t), "duration_s": float(s.t[-1]),
                "approach_s": float(s.approach_s), "timing": s.method,
                "velocity_limit_rad_s": st.v_max.tolist(), "acceleration_limit_rad_s2": st.a_max.tolist(),
                "jerk_limit_rad_s3": st.j_max.tolist(),
                "velocity_scale": st.velocity_scale, "acceleration_scale": st.acceleration_scale,
                "rest_to_rest": st.rest_to_rest, "waypoint_times_s": s.waypoint_times.tolist(),
                "max_velocity_ratio": float((np.abs(s.qd) / st.v_max).max()),
                "max_acceleration_ratio": float((np.abs(s.qdd) / st.a_max).max()),
                "max_jerk_ratio": float((np.abs(s.qddd) / st.j_max).max()),
                "path_max_velocity_ratio": float((np.abs(s.qd[on]) / st.v_max).max()) if on.any() else 0.0,
                "path_max_acceleration_ratio": float((np.abs(s.qdd[on]) / st.a_max).max()) if on.any() else 0.0,
                "path_position_error_m_max": float(self.position_error_m[on].max()) if on.any() else 0.0,
                "path_orientation_error_rad_max": float(self.rotation_error_rad[on].max()) if on.any() else 0.0,
                "path_axis_error_deg_max": float(self.axis_error_deg[on].max()) if on.any() else 0.0,
                "path_axis_error_deg_mean": float(self.axis_error_deg[on].mean()) if on.any() else 0.0}


def settings_for(res, task) -> ControllerSettings:
    """ControllerSettings from a resolved task's `controller:` section and its arm."""
    c = task.controller
    return ControllerSettings(rate_hz=c.rate_hz, velocity_limit=np.asarray(res.arm.velocity_limit, float),
                              acceleration_limit=np.asarray(arm_limit(res.arm, task, "acceleration"), float),
                              jerk_limit=np.asarray(arm_limit(res.arm, task, "jerk"), float),
                              velocity_scale=c.velocity_scale, acceleration_scale=c.acceleration_scale,
                              approach=c.approach, rest_to_rest=c.rest_to_rest)


def limit_problems(arm, task) -> list:
    """The controller's acceleration and jerk limits that a task with a `controller:` section
    lacks for its arm (no vendor default known) or gives with the wrong count, as `Problem`s
    naming `controller.<kind>_limit`; [] without a controller section or when all is given.
    """
    from gcss_cli.errors import TaskError

    out = []
    for kind in ("acceleration", "jerk") if task.controller is not None else ():
        try:
            arm_limit(arm, task, kind)
        except TaskError as e:
            out += list(e.problems)
    return out


def arm_limit(arm, task, kind: str) -> list[float]:
    """The task's controller.<kind>_limit (kind "acceleration" [rad/s²] or "jerk" [rad/s³]),
    else the vendor's for the arm; `TaskError` naming the field when neither exists or the
    count is wrong.
    """
    from gcss_cli.errors import TaskError

    field, unit = f"controller.{kind}_limit", {"acceleration": "rad/s²", "jerk": "rad/s³"}[kind]
    given = getattr(task.controller, f"{kind}_limit")
    if given is None:
        given = {"acceleration": ACCELERATION_LIMITS, "jerk": JERK_LIMITS}[kind].get(task.robot.name or "")
        if given is None:
            raise TaskError(f"no vendor-published {kind} limits are known for '{arm.name}'; give one value "
                            f"per joint [{unit}] ({', '.join(arm.joint_names)}), e.g. from the arm's datasheet "
                            "or its controller configuration", field=field)
    if len(given) != arm.n:
        raise TaskError(f"has {len(given)} values; '{arm.name}' has {arm.n} actuated joints "
                        f"({', '.join(arm.joint_names)})", field=field)
    return list(given)


FINE_PER_WAYPOINT = 32  # path points per waypoint interval for the targets between waypoints


def fine_path(res, task):
    """(the task's path sampled `G` times finer, G): line, polyline and circle paths are
    resampled by the path's own definition, so a target between waypoints lies on the path
    (not on the chord); a CSV path is its own waypoints (G = 1).
    """
    from gcss_cli.model.kinematics import kinematics
    from gcss_cli.task.path import sample_path

    spec, n_wp = task.trajectory, res.path.n
    if spec.type == "csv" or n_wp < 2:
        return res.path, 1
    g = max(1, min(FINE_PER_WAYPOINT, 2_000_000 // n_wp))
    full = spec.type == "circle" and abs(spec.sweep_deg) >= 360.0  # sampled without its repeated end point
    k0 = kinematics(res.arm, res.arm.q0)
    fine = sample_path(spec.model_copy(update={"samples": g * n_wp if full else g * (n_wp - 1) + 1}),
                       k0.position, k0.rotation, res.task_file.parent)
    return fine, g


def sample_kj(s: Samples, kj: np.ndarray) -> np.ndarray:
    """Kj [N·m/rad] at every sample: constant (n,) as given; a schedule (N, n), one row per
    waypoint, interpolated at each sample's fractional waypoint index → (M, n).
    """
    kj = np.asarray(kj, float)
    if kj.ndim == 1:
        return kj
    idx = np.arange(len(kj), dtype=float)
    return np.stack([np.interp(s.waypoint, idx, kj[:, j]) for j in range(kj.shape[1])], axis=1)


def sample_active(s: Samples, k_world: np.ndarray) -> np.ndarray:
    """The active Cartesian stiffness (N, 3, 3) [N/m, world], one per waypoint, at every sample's
    fractional waypoint index → (M, 3, 3) (a convex combination of PSD matrices: PSD).
    """
    return sample_kj(s, np.asarray(k_world, float).reshape(len(k_world), 9)).reshape(-1, 3, 3)


def evaluate_samples(res, task, s: Samples, kj: np.ndarray):
    """(held position error [m], held rotation error [rad], axis error [deg]) at every sample,
    by forward kinematics (the verify stage's `evaluate`) against the path's target there;
    kj (n,) or a schedule (N, n) (`sample_kj`).
    """
    from gcss_cli.core.evaluate import evaluate
    from gcss_cli.task.path import SampledPath

    fine, g = fine_path(res, task)
    pos, rot, _ = path_targets(s.waypoint * g, fine.position, fine.rotation, np.ones((len(fine.position), 1)))
    _, _, axis = path_targets(s.waypoint, res.path.position, res.path.rotation, res.desired)
    dense = SampledPath(t=s.t, position=pos, rotation=rot, tangent=np.zeros_like(pos), timed=True)
    ev = evaluate(replace(res, path=dense, desired=axis), s.q, sample_kj(s, kj))
    return ev.held_position_error_m, ev.held_rotation_error_rad, ev.axis_error_deg


def run_controller(res, task, q: np.ndarray, kj: np.ndarray) -> ControllerResult:
    """The controller stage on a resolved task with a `controller:` section and the optimised
    waypoints q (N, n) [rad].
    """
    from gcss_cli.errors import GcssError

    settings = settings_for(res, task)
    try:
        s = plan(res.path.t, q, res.path.timed, res.arm.q0, settings)
    except ControllerFailure as e:
        raise GcssError(str(e), field="controller") from None
    perr, rerr, axis = evaluate_samples(res, task, s, kj)
    v = res.verify
    timed = res.path.timed
    checks = limit_checks(s, settings, list(res.arm.joint_names),
                          float(res.path.t[-1] - res.path.t[0]) if timed else None,
                          timing_need(res.path.t, q, settings.limits) if timed else None,
                          keys=path_keys(task.trajectory))
    checks += pose_checks(s, perr, rerr, v.max_position_error_m, v.max_orientation_error_rad, q,
                          keys=path_keys(task.trajectory))
    kj_samples = sample_kj(s, kj) if np.ndim(kj) == 2 else None
    return ControllerResult(settings, s, perr, rerr, axis, checks, v.max_position_error_m, kj_samples)


CSV_FIXED = ["t", "phase", "waypoint"]
CSV_TAIL = ["position_error_m", "orientation_error_rad", "axis_error_deg"]
# with stiffness.active: the upper triangle of the active Cartesian stiffness [N/m, world]
ACTIVE_ENTRIES = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
CSV_ACTIVE = [f"ka_{'xyz'[i]}{'xyz'[j]}" for i, j in ACTIVE_ENTRIES]


def csv_header(joint_names: list[str], active: bool = False) -> list[str]:
    """controller.csv's columns: t [s], phase (0 approach, 1 path, 2 ramp), waypoint
    (fractional index), q_<joint> [rad], qd_<joint> [rad/s], qdd_<joint> [rad/s²], and the
    held position [m], orientation [rad] and axis [deg] errors; with `active`, then the active
    Cartesian stiffness's upper triangle ka_xx … ka_zz [N/m, world].
    """
    return (CSV_FIXED + [f"q_{j}" for j in joint_names] + [f"qd_{j}" for j in joint_names]
            + [f"qdd_{j}" for j in joint_names] + CSV_TAIL + (CSV_ACTIVE if active else []))


def csv_rows(r: ControllerResult) -> np.ndarray:
    s = r.samples
    active = [] if r.active is None else [np.stack([r.active[:, i, j] for i, j in ACTIVE_ENTRIES], axis=1)]
    return np.hstack([s.t[:, None], s.phase[:, None], s.waypoint[:, None], s.q, s.qd, s.qdd,
                      r.position_error_m[:, None], r.rotation_error_rad[:, None], r.axis_error_deg[:, None],
                      *active])


def npz_arrays(r: ControllerResult) -> dict[str, np.ndarray]:
    """The controller's arrays for result.npz, under controller_* keys."""
    s = r.samples
    return {"controller_t": s.t, "controller_q": s.q, "controller_qd": s.qd, "controller_qdd": s.qdd,
            "controller_phase": s.phase, "controller_waypoint": s.waypoint,
            "controller_waypoint_times": s.waypoint_times,
            "controller_position_error_m": r.position_error_m,
            "controller_orientation_error_rad": r.rotation_error_rad,
            "controller_axis_error_deg": r.axis_error_deg,
            "controller_velocity_limit": r.settings.v_max, "controller_acceleration_limit": r.settings.a_max,
            "controller_jerk_limit": r.settings.j_max,
            "controller_max_position_error_m": np.array(r.max_position_error_m),
            **({"controller_kj": r.kj} if r.kj is not None else {}),
            **({"controller_active_k_world": r.active} if r.active is not None else {})}


def read_csv(path, joint_names: list[str]) -> np.ndarray:
    """controller.csv → (M, columns) array; `OutputError` naming the file and what is wrong."""
    import csv
    from pathlib import Path

    from gcss_cli.errors import OutputError

    path = Path(path)
    if not path.is_file():
        raise OutputError("file not found (add a `controller:` section to the task and run `gcss optimize`)",
                          file=path)
    try:
        rows = list(csv.reader(path.read_text(encoding="utf-8").splitlines()))
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise OutputError(f"cannot read: {e}", file=path) from e
    expected = csv_header(joint_names)
    if rows and [h.strip() for h in rows[0]] == csv_header(joint_names, active=True):
        expected = csv_header(joint_names, active=True)  # with the active stiffness's columns
    if not rows or [h.strip() for h in rows[0]] != expected:
        raise OutputError(f"header is not {','.join(expected)}", file=path, field="header")
    try:
        data = np.array([[float(c) for c in row] for row in rows[1:]], dtype=float)
    except ValueError:
        raise OutputError("a value is not a number", file=path) from None
    if data.ndim != 2 or data.shape[1] != len(expected) or len(data) < 2:
        raise OutputError(f"expected at least 2 rows of {len(expected)} columns (truncated?)", file=path)
    return data


def verify_csv(res, task, q: np.ndarray, kj: np.ndarray, path, k_active: np.ndarray | None = None) -> list[Check]:
    """`gcss verify`: the controller stage recomputed from the waypoints q (joints.csv), its
    checks, and whether controller.csv equals the recomputation (with the active stiffness
    k_active (N, 3, 3) [N/m, world] per waypoint, when the task has one).
    """
    from pathlib import Path

    path = Path(path)
    if not path.is_file():
        return [Check("controller_csv_matches", False, 1.0, 0.0, f"{path} is missing; the task has a controller: "
                      "section")]
    r = run_controller(res, task, q, kj)
    if k_active is not None:
        r.active = sample_active(r.samples, k_active)
    recorded = read_csv(path, list(res.arm.joint_names))
    expected = csv_rows(r)
    if recorded.shape != expected.shape:
        return r.checks + [Check("controller_csv_matches", False, float(len(recorded)), float(len(expected)),
                                 f"controller.csv has {len(recorded)} rows; recomputed from joints.csv: "
                                 f"{len(expected)}")]
    scale = np.maximum(1.0, np.abs(expected))
    diff = np.abs(recorded - expected) / scale
    worst = float(diff.max())
    row, col = np.unravel_index(int(np.argmax(diff)), diff.shape)
    return r.checks + [Check("controller_csv_matches", worst <= 1e-9, worst, 1e-9,
                             "controller.csv vs. recomputed from joints.csv" + (
                                 "" if worst <= 1e-9 else
                                 f" (worst row {row + 2}, column "
                                 f"{csv_header(list(res.arm.joint_names), r.active is not None)[col]})"))]
