"""The controller trajectory planned: the optimised waypoints as segments of motion (an
approach from q0, the path) timed within the joint limits, sampled at the controller rate.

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
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from itertools import pairwise

import numpy as np
from scipy.interpolate import CubicSpline

from gcss_cli.control.limits import ControllerSettings
from gcss_cli.control.phases import APPROACH, PATH, RAMP
from gcss_cli.control.timing import Clock, Geometry, Limits, fastest, motion, profile, ramped

# every clock is fitted to this fraction of each limit on a grid (`Limits.grid_step`) fine enough
# that q̈ moves by at most GRID_SLACK·a between its points; the rest covers round-off
PLAN_MARGIN = 0.98
GRID_SLACK = 0.01
# filter widths tried for a time-optimal clock, as multiples of min(a/j) (`_windows`)
WINDOW_FACTORS = (0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0)
# ramp filter widths tried for a timed path: RAMP_MIN_S [s], growing by RAMP_GROWTH
RAMP_MIN_S, RAMP_GROWTH = 1e-3, 1.25
RAMP_MAX_FACTOR = 20.0  # the widest ramp filter tried, as a multiple of the piece's task duration
GRID_PER_WAYPOINT = 8  # toppra grid points per waypoint interval


@dataclass
class Segment:
    """A piece of motion: `evaluate(tau)` at local times tau ∈ [0, duration] [s] gives
    q [rad], q̇ [rad/s], q̈ [rad/s²], q⃛ [rad/s³] (each (M, n)), the fractional waypoint index
    (M,) and the phase code (M,).

    Attributes:
        duration: from its start to its end [s].
        evaluate: the motion at local times (M,) [s], as above.
        waypoint_times: (N,) the local time of each waypoint [s], path segments only; else None.
        method: how it was timed, for the report.
        waypoint_index: which waypoints `waypoint_times` are of (a piece of the path between
            stops); None: 0, 1, ….
    """

    duration: float
    evaluate: Callable[[np.ndarray], tuple[np.ndarray, ...]]
    waypoint_times: np.ndarray | None = None  # (N,) local time of each waypoint [s], path segments only
    method: str = ""
    waypoint_index: np.ndarray | None = None  # which waypoints waypoint_times are of (default 0, 1, …)


def _windows(limits: Limits) -> list[float]:
    """Filter widths [s] tried for a time-optimal clock: multiples of the time the fastest-jerking
    joint needs to build up its acceleration (a/j, where a trapezoid plus one filter is the
    double-S profile).
    """
    base = float(np.min(limits.a / limits.j))
    return [base * f for f in WINDOW_FACTORS]


def _segment(clock: Clock, geometry: Geometry, phase_of: Callable[[np.ndarray], np.ndarray],
             index_of: Callable[[np.ndarray], np.ndarray], waypoint_times: np.ndarray | None,
             method: str, waypoint_index: np.ndarray | None = None) -> Segment:
    """The segment that plays `geometry` under `clock`, with the phase code and the
    fractional waypoint index as functions of the local time and the path parameter.
    """

    def evaluate(tau: np.ndarray) -> tuple[np.ndarray, ...]:
        tau = np.clip(np.asarray(tau, float), 0.0, clock.duration)
        s, q, qd, qdd, qddd = motion(geometry, clock, tau)
        return q, qd, qdd, qddd, index_of(s), phase_of(tau)

    return Segment(clock.duration, evaluate, waypoint_times=waypoint_times, method=method,
                   waypoint_index=waypoint_index)


def approach(q_from: np.ndarray, q_to: np.ndarray, limits: Limits, step: float) -> Segment:
    """Rest-to-rest straight joint-space move q_from → q_to [rad] within the limits: the path
    parameter s ∈ [0, 1] follows the time-optimal trapezoid (ṡ ≤ min_j v_j/|Δq_j|,
    s̈ ≤ min_j a_j/|Δq_j|) filtered to a jerk-limited clock (`timing`).

    Args:
        q_from: (n,) the start [rad].
        q_to: (n,) the end [rad].
        limits: the joint limits planned with.
        step: the grid on which the limits are enforced [s] (`Limits.grid_step`).

    Returns:
        The approach segment (phase APPROACH, waypoint index 0); of zero duration when
        q_from = q_to.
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

    def geometry(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        m = len(s)
        return q_from + s[:, None] * dq, np.tile(dq, (m, 1)), np.zeros((m, len(dq))), np.zeros((m, len(dq)))

    clock = fastest(base, float(breaks[-1]), geometry, limits, _windows(limits), step, PLAN_MARGIN)
    return _segment(clock, geometry, lambda tau: np.full(len(tau), APPROACH), lambda s: np.zeros(len(s)),
                    None, "double-S (filtered trapezoid)")


# A function that moves configurations (M, n) [rad] at fractional waypoint indices (M,) onto the
# task's pose (`control.hold`): the path's geometry is the spline through knots so held
Hold = Callable[[np.ndarray, np.ndarray], np.ndarray]
KNOTS_PER_INTERVAL = 8  # held knots per waypoint interval of the path's geometry


def _held_knots(param: np.ndarray, q: np.ndarray, u: np.ndarray, hold: Hold | None) -> tuple[np.ndarray, np.ndarray]:
    """The knots (parameters (K,), configurations (K, n)) of the path's joint spline: the waypoints
    q at their parameters, and with `hold`, KNOTS_PER_INTERVAL per interval of the spline through
    them moved onto the task's pose, so that the geometry the clock is fitted to is (nearly) the
    held motion itself: its curvature on the pose is in the accelerations the timing sees.
    """
    if hold is None or len(param) < 2:
        return param, q
    dense = np.concatenate([np.linspace(a, b, KNOTS_PER_INTERVAL, endpoint=False) for a, b in pairwise(param)]
                           + [param[-1:]])
    guess = CubicSpline(param, q, bc_type="not-a-knot")(dense)
    held = hold(np.interp(dense, param, u), guess)
    held[::KNOTS_PER_INTERVAL] = q  # the waypoints as they are
    return dense, held


def _whole(u: np.ndarray) -> np.ndarray:
    """Which knots (fractional waypoint indices u) are waypoints: a whole index."""
    return np.asarray(np.abs(u - np.round(u)) < 1e-9)


@dataclass(frozen=True)
class Stop:
    """A point inside the path where the arm comes to rest (a polyline's corner).

    Attributes:
        index: its fractional waypoint index.
        q: (n,) the configuration there [rad] (on the task's pose).
    """

    index: float
    q: np.ndarray


def pieces(t_wp: np.ndarray, q_wp: np.ndarray, stops: list[Stop]) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The path cut at its stops: per piece (times (K,) [s] or knot parameters, configurations
    (K, n) [rad], fractional waypoint indices (K,)) of the waypoints inside it and a stop at each
    inner end. A waypoint within 1e-6 of a stop's index is the stop.
    """
    n_wp = len(q_wp)
    idx = np.arange(n_wp, dtype=float)
    cuts = sorted((float(np.round(c.index)) if abs(c.index - np.round(c.index)) < 1e-6 else c.index, c.q)
                  for c in stops if 0.0 < c.index < n_wp - 1.0)
    bounds = [(0.0, q_wp[0])] + [(u, np.asarray(qc, float)) for u, qc in cuts] + [(n_wp - 1.0, q_wp[-1])]
    out = []
    for (a, qa), (b, qb) in pairwise(bounds):
        inner = idx[(idx > a + 1e-9) & (idx < b - 1e-9)]
        u = np.concatenate([[a], inner, [b]])
        q = np.vstack([qa[None], q_wp[inner.astype(int)], qb[None]])
        out.append((np.interp(u, idx, t_wp), q, u))
    return out


def _hold(q: np.ndarray, tau: np.ndarray, u: float, phase: int) -> tuple[np.ndarray, ...]:
    """`Segment.evaluate` of a segment at rest at q [rad]: waypoint index u, phase code `phase`."""
    tau = np.atleast_1d(np.asarray(tau, float))
    m, n = len(tau), len(q)
    return (np.tile(np.asarray(q, float), (m, 1)), np.zeros((m, n)), np.zeros((m, n)), np.zeros((m, n)),
            np.full(m, float(u)), np.full(m, phase))


def _spline_geometry(spline: CubicSpline, end: float) -> Geometry:
    """The joint spline and its first three derivatives as a `Geometry`, its parameter held in [0, end]."""

    def geometry(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        s = np.clip(s, 0.0, end)
        return spline(s), spline(s, 1), spline(s, 2), spline(s, 3)

    return geometry


def untimed_path(q: np.ndarray, limits: Limits, step: float, index: np.ndarray | None = None,
                 hold: Hold | None = None) -> Segment:
    """Rest-to-rest timing of the C² joint spline through the waypoints q (N, n) [rad] (parameter:
    the waypoint index) within |q̇| ≤ v, |q̈| ≤ a, |q⃛| ≤ j: toppra's time-optimal profile under
    v and a, filtered to a jerk-limited clock and stretched to PLAN_MARGIN of the limits
    (`timing`).

    Args:
        q: (N, n) the waypoints [rad].
        limits: the joint limits planned with.
        step: the grid on which the limits are enforced [s] (`Limits.grid_step`).
        index: (N,) each knot's fractional waypoint index (default 0, 1, …): a piece of the
            path between stops (`plan`).
        hold: moves configurations onto the task's pose (`_held_knots`); None: the spline
            through the waypoints alone.

    Returns:
        The path segment (phase PATH), with the time of each knot at a whole waypoint index.

    Raises:
        ControllerFailure: when toppra finds no parametrisation within the limits.
    """
    import toppra
    import toppra.algorithm as talgo
    import toppra.constraint as tcon

    toppra.setup_logging("WARNING")
    n_wp = len(q)
    idx = np.arange(n_wp, dtype=float)
    u = idx if index is None else np.asarray(index, float)
    knots, q_knots = _held_knots(idx, q, u, hold)
    path = toppra.SplineInterpolator(knots, q_knots)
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
    geometry = _spline_geometry(CubicSpline(knots, q_knots, bc_type="not-a-knot"), n_wp - 1.0)
    clock = fastest(base, float(t_grid[-1]), geometry, limits, _windows(limits), step, PLAN_MARGIN)
    whole = _whole(u)
    return _segment(clock, geometry, lambda tau: np.full(len(tau), PATH), lambda s: np.interp(s, idx, u),
                    clock.time_of(idx[whole], step), "toppra, jerk-limited (filtered)", np.round(u[whole]))


def timed_path(t: np.ndarray, q: np.ndarray, limits: Limits, step: float, rest_to_rest: bool = True,
               index: np.ndarray | None = None, hold: Hold | None = None) -> Segment:
    """The C² joint spline through the waypoints q (N, n) [rad] at their times t (N,) [s].

    With `rest_to_rest`, the path's clock (the task's time) starts and ends at rest through two
    moving averages of width w (`timing.ramped`): ṡ rises from 0 to 1 over 2w with bounded s⃛,
    w the smallest that keeps the ramps within the limits (up to RAMP_MAX_FACTOR times the
    duration); between the ramps the task's timing is kept. A piece too short for two ramps of
    that width is played slower throughout (the ramps meet).

    Args:
        t: (N,) the waypoints' times [s] (shifted to start at 0).
        q: (N, n) the waypoints [rad].
        limits: the joint limits the ramps are fitted to.
        step: the grid on which the limits are enforced [s] (`Limits.grid_step`).
        rest_to_rest: whether the path starts and ends at rest.
        index: (N,) each knot's fractional waypoint index (default 0, 1, …): a piece of the
            path between stops (`plan`).
        hold: moves configurations onto the task's pose (`_held_knots`); None: the spline
            through the waypoints alone.

    Returns:
        The path segment (phase PATH, RAMP on the ramps), with the time of each knot at a whole
        waypoint index.
    """
    t = np.asarray(t, float) - float(t[0])
    n_wp = len(t)
    duration = float(t[-1])
    u = np.arange(n_wp, dtype=float) if index is None else np.asarray(index, float)
    knots, q_knots = _held_knots(t, q, u, hold)
    geometry = _spline_geometry(CubicSpline(knots, q_knots, bc_type="not-a-knot"), duration)
    base = profile(np.array([0.0, duration]), np.array([[1.0], [0.0]]), pad=1.0 + duration)
    if rest_to_rest:
        widest = RAMP_MAX_FACTOR * duration
        windows = [RAMP_MIN_S * RAMP_GROWTH**k for k in range(200) if RAMP_MIN_S * RAMP_GROWTH**k <= widest]
        clock = ramped(base, duration, geometry, limits, windows, step, PLAN_MARGIN)
    else:
        clock = Clock(base, duration, ())
    ramp = sum(clock.windows)

    def phase_of(tau: np.ndarray) -> np.ndarray:
        on_ramp = (tau < ramp) | (tau > clock.duration - ramp) if ramp > 0 else np.zeros(len(tau), bool)
        return np.where(on_ramp, RAMP, PATH)

    return _segment(clock, geometry, phase_of, lambda s: np.interp(s, t, u), clock.time_of(t[_whole(u)], step),
                    "cubic spline at the task's times" + (", jerk-limited ramps from/to rest" if rest_to_rest else ""),
                    np.round(u[_whole(u)]))


class ControllerFailure(Exception):
    """The timing could not be computed (e.g. toppra found no feasible parametrisation)."""


@dataclass
class Samples:
    """The trajectory at the controller rate.

    Attributes:
        t: (M,) sample times [s], every 1/rate_hz from 0.
        q: (M, n) joint positions [rad].
        qd: (M, n) joint velocities [rad/s].
        qdd: (M, n) joint accelerations [rad/s²].
        qddd: (M, n) joint jerks [rad/s³].
        phase: (M,) phase codes (`control.phases`).
        waypoint: (M,) the fractional waypoint index (where on the task's path the sample is).
        waypoint_times: (N,) each waypoint's time [s].
        approach_s: the approach's duration [s] (0 without one).
        method: how the path was timed, for the report.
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
    """Concatenate segments and sample them every 1/rate_hz [s].

    The last sample is at or less than one period after the end, where each segment holds its
    end state.

    Args:
        segments: the motion's pieces in order; one of them a path (with waypoint times).
        rate_hz: the controller rate [Hz].

    Returns:
        The samples (`approach_s` 0: the caller knows which segment is the approach).

    Raises:
        ValueError: when no segment is a path.
    """
    dt = 1.0 / rate_hz
    total = sum(s.duration for s in segments)
    k = np.arange(math.ceil(total * rate_hz - 1e-9) + 1)
    t = k * dt
    parts = []
    start = 0.0
    wp_times: list[np.ndarray] = []
    wp_index: list[np.ndarray] = []
    for i, seg in enumerate(segments):
        end = start + seg.duration
        last = i == len(segments) - 1
        sel = (t >= start) & ((t < end) | last)
        if sel.any():
            parts.append(seg.evaluate(t[sel] - start))
        if seg.waypoint_times is not None:
            wp_times.append(start + seg.waypoint_times)
            wp_index.append(seg.waypoint_index if seg.waypoint_index is not None
                            else np.arange(len(seg.waypoint_times), dtype=float))
        start = end
    q, qd, qdd, qddd, u, phase = (np.concatenate(p) for p in zip(*parts))
    if not wp_times:
        raise ValueError("sample() needs a path segment (one with waypoint times)")
    # a waypoint where two pieces meet is the first's end and the second's start: the first counts
    _, first = np.unique(np.concatenate(wp_index), return_index=True)
    return Samples(t=t, q=q, qd=qd, qdd=qdd, qddd=qddd, phase=phase.astype(int), waypoint=u,
                   waypoint_times=np.concatenate(wp_times)[first], approach_s=0.0, method=segments[-1].method)


def plan(t_wp: np.ndarray, q_wp: np.ndarray, timed: bool, q0: np.ndarray, settings: ControllerSettings,
         stops: list[Stop] | None = None, hold: Hold | None = None) -> Samples:
    """The whole controller trajectory: an approach from q0 when settings.approach, then the path,
    at rest at each of its `stops` (each piece between them timed on its own, rest to rest).

    Args:
        t_wp: (N,) the waypoints' times [s] (used when `timed`).
        q_wp: (N, n) the waypoints [rad].
        timed: whether the path keeps the task's times (`timed_path`) or is timed by toppra
            (`untimed_path`).
        q0: (n,) the arm's start configuration [rad].
        settings: the limits, rate and options.
        stops: where inside the path the arm comes to rest (a polyline's corners).
        hold: moves configurations onto the task's pose: the path's geometry runs through
            knots so held (`_held_knots`).

    Returns:
        The samples at settings.rate_hz.

    Raises:
        ControllerFailure: when toppra finds no timing within the limits.
    """
    limits = settings.limits
    step = limits.grid_step(settings.rate_hz, GRID_SLACK)
    segments = []
    if settings.approach:
        segments.append(approach(q0, q_wp[0], limits, step))
    parts = pieces(np.asarray(t_wp, float), np.asarray(q_wp, float), stops or [])
    for t, q, u in parts:
        # a path with stops is played rest to rest piece by piece, its ends too
        segments.append(timed_path(t, q, limits, step, settings.rest_to_rest or len(parts) > 1, index=u, hold=hold)
                        if timed else untimed_path(q, limits, step, index=u, hold=hold))
    out = sample(segments, settings.rate_hz)
    out.approach_s = segments[0].duration if settings.approach else 0.0
    return out
