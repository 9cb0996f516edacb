"""Jerk-limited timing of a joint path q(s): the path clock s(τ) as a filtered profile.

A joint path is a geometry q(s) with derivatives q', q'', q''' in its parameter s. A clock
s(τ) on wall time τ [s] makes it a motion:

    q̇ = q' ṡ,   q̈ = q'' ṡ² + q' s̈,   q⃛ = q''' ṡ³ + 3 q'' ṡ s̈ + q' s⃛.

The clock is a base profile p(t) (toppra's time-optimal profile, a trapezoid, or the task's
own time s = t), held at rest before its start and after its end, passed through two moving
averages of widths w₁, w₂ [s] and stretched uniformly by c ≥ 0:

    s(τ) = (B_{w₂} B_{w₁} p)(τ / c),   (B_w f)(t) = (1/w) ∫_{t−w}^{t} f.

Each moving average raises the smoothness by one order (Biagiotti & Melchiorri's FIR
trajectory filters: a trapezoid through one such filter is the double-S profile), so s is C²
with bounded s⃛ even when p has steps in ṡ (the task's own time at a rest-to-rest start) or in
s̈ (toppra, the trapezoid): the motion starts and ends with q̇ = q̈ = 0 and has no acceleration
step anywhere. The filtered derivatives are exact: s⁽ᵈ⁾ is a signed sum of p⁽ᵈ⁻²⁾ at four
shifted times (p⁽⁻¹⁾, p⁽⁻²⁾ the antiderivatives), so no derivative is taken numerically. The
stretch divides ṡ by c, s̈ by c² and s⃛ by c³, which is how a clock is fitted to the limits.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from itertools import product

import numpy as np
from scipy.interpolate import PPoly

# q, q', q'', q''' of a joint path at parameters s (M,) → four (M, n) arrays
Geometry = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]

NEWTON_STEPS = 4  # refinements of a waypoint's time after interpolating the sampled clock (`Clock.time_of`)
COARSE = 8  # the filter widths of `fastest` are compared on a grid this many times coarser


@dataclass(frozen=True)
class Limits:
    """Per-joint limits: velocity v [rad/s], acceleration a [rad/s²], jerk j [rad/s³] (each (n,))."""

    v: np.ndarray
    a: np.ndarray
    j: np.ndarray

    def grid_step(self, rate_hz: float, slack: float) -> float:
        """Spacing [s] of the grid on which the limits are enforced: at most 1/8 of a controller
        period, and small enough that between two grid points q̈ changes by at most `slack`·a
        (|q⃛| ≤ j moves q̈ by at most j·h/2 away from the nearer grid point).
        """
        return float(min(1.0 / (8.0 * rate_hz), 2.0 * slack * np.min(self.a / self.j)))


def profile(breaks: np.ndarray, coefficients: np.ndarray, pad: float) -> PPoly:
    """A base profile p(t) on [breaks[0] = 0, breaks[-1] = T] (piecewise polynomial, `coefficients`
    as scipy's PPoly: highest power first, (k, m)), extended by `pad` [s] at rest on both sides:
    p = 0 before 0, p = p(T) after T.
    """
    c = np.asarray(coefficients, float)
    k = c.shape[0]
    end = float(np.polyval(c[:, -1], breaks[-1] - breaks[-2]))
    before, after = np.zeros((k, 1)), np.zeros((k, 1))
    after[-1, 0] = end
    return PPoly(np.hstack([before, c, after]), np.concatenate([[breaks[0] - pad], breaks, [breaks[-1] + pad]]))


class Clock:
    """s(τ) = (B_{w₂} B_{w₁} p)(τ/c) for a base profile p on [0, T] (module docstring); no
    windows: s = p(τ/c). Its duration is c·(T + Σw).
    """

    def __init__(self, p: PPoly, base_duration: float, windows: tuple[float, ...], stretch: float = 1.0) -> None:
        self.p, self.base_duration, self.windows, self.stretch = p, float(base_duration), tuple(windows), stretch
        k = len(self.windows)
        # s⁽ᵈ⁾ for d = 0..3 needs p⁽ᵈ⁻ᵏ⁾: antiderivatives of order k − d, then derivatives
        self._parts = [p.antiderivative(k - d) if d < k else (p if d == k else p.derivative(d - k))
                       for d in range(4)]
        self._terms = [(sum(w for w, on in zip(self.windows, pick) if on), (-1.0) ** sum(pick))
                       for pick in product((0, 1), repeat=k)]
        self._scale = 1.0 / math.prod(self.windows) if k else 1.0
        self.end_value = float(p(p.x[-1]))  # p after its end: at rest there

    @property
    def duration(self) -> float:
        """Wall time [s] from rest to rest."""
        return self.stretch * (self.base_duration + sum(self.windows))

    def with_stretch(self, stretch: float) -> Clock:
        """The same clock, stretched by `stretch` instead."""
        return Clock(self.p, self.base_duration, self.windows, stretch)

    def __call__(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(s, ṡ [1/s], s̈ [1/s²], s⃛ [1/s³]) at wall times tau (M,) [s]; at rest outside [0, duration]."""
        t = np.clip(np.asarray(tau, float) / self.stretch, 0.0, self.base_duration + sum(self.windows))
        out = []
        for d, part in enumerate(self._parts):
            v = self._scale * sum(sign * part(t - shift) for shift, sign in self._terms)
            out.append(np.asarray(v, float) / self.stretch**d)
        start, end = t <= 0.0, t >= self.base_duration + sum(self.windows)
        out[0] = np.where(start, 0.0, np.where(end, self.end_value, out[0]))
        for d in (1, 2, 3):
            out[d] = np.where(start | end, 0.0, out[d])
        return out[0], out[1], out[2], out[3]

    def time_of(self, s_target: np.ndarray, step: float) -> np.ndarray:
        """Wall times [s] at which the clock reaches each s_target (nondecreasing clock):
        interpolated on a grid of `step` [s], then refined by Newton steps.
        """
        tau = np.linspace(0.0, self.duration, max(2, math.ceil(self.duration / step) + 1))
        s = self(tau)[0]
        out: np.ndarray = np.asarray(np.interp(s_target, s, tau), float)
        for _ in range(NEWTON_STEPS):
            v, sd, _, _ = self(out)
            moving = sd > 1e-12
            out = np.where(moving, np.clip(out - (v - s_target) / np.where(moving, sd, 1.0), 0.0, self.duration),
                           out)
        return out


def motion(geometry: Geometry, clock: Clock, tau: np.ndarray) -> tuple[np.ndarray, ...]:
    """(s, q [rad], q̇ [rad/s], q̈ [rad/s²], q⃛ [rad/s³]) of the path `geometry` under `clock` at tau (M,) [s]."""
    s, sd, sdd, sddd = clock(tau)
    q, q1, q2, q3 = geometry(s)
    sd, sdd, sddd = sd[:, None], sdd[:, None], sddd[:, None]
    return s, q, q1 * sd, q2 * sd**2 + q1 * sdd, q3 * sd**3 + 3.0 * q2 * sd * sdd + q1 * sddd


def peak_ratios(geometry: Geometry, clock: Clock, limits: Limits, step: float,
                spans: list[tuple[float, float]] | None = None) -> np.ndarray:
    """Largest |q̇|/v, |q̈|/a, |q⃛|/j over a grid of `step` [s] on the clock's duration (or on the
    wall-time `spans` only) → (3,).
    """
    spans = spans if spans is not None else [(0.0, clock.duration)]
    tau = np.concatenate([np.linspace(lo, hi, max(2, math.ceil((hi - lo) / step) + 1)) for lo, hi in spans])
    _, _, qd, qdd, qddd = motion(geometry, clock, tau)
    return np.array([float((np.abs(qd) / limits.v).max()), float((np.abs(qdd) / limits.a).max()),
                     float((np.abs(qddd) / limits.j).max())])


def need(ratios: np.ndarray) -> float:
    """The uniform stretch that brings peak ratios (velocity, acceleration, jerk) to 1: c with
    rv/c, ra/c², rj/c³ ≤ 1.
    """
    return float(max(ratios[0], math.sqrt(ratios[1]), math.cbrt(ratios[2])))


def fastest(p: PPoly, base_duration: float, geometry: Geometry, limits: Limits, windows: list[float],
            step: float, margin: float) -> Clock:
    """Among the filter widths `windows` [s] (w₁ = w₂ = w), the clock of p stretched to `margin`
    of every limit with the shortest duration. The widths are compared on a grid COARSE times
    `step` [s]; the chosen one's stretch is then fitted on the grid of `step`, twice (the second
    time on the grid of the stretched clock).
    """
    best: Clock | None = None
    for w in windows:
        clock = Clock(p, base_duration, (w, w))
        clock = clock.with_stretch(need(peak_ratios(geometry, clock, limits, COARSE * step) / margin))
        if best is None or clock.duration < best.duration:
            best = clock
    assert best is not None
    for _ in range(2):
        best = best.with_stretch(best.stretch * need(peak_ratios(geometry, best, limits, step) / margin))
    return best


def ramped(p: PPoly, base_duration: float, geometry: Geometry, limits: Limits, windows: list[float],
           step: float, margin: float) -> Clock:
    """The task's own clock p (ṡ = 1 between its ends) started and stopped at rest by two filters
    of equal width w: the smallest w in `windows` (ascending) whose ramps (ṡ < 1: the first and last
    2w [s]) stay within `margin` of every limit, else the one whose ramps need the least stretch;
    the task's timing between the ramps is kept (no stretch).

    A ramp's own acceleration q' s̈ falls as 1/w and its jerk as 1/w², and once w exceeds the
    piece's duration T, ṡ ≤ T/w everywhere: a wide enough w fits any piece. Where 2w exceeds
    half the played duration the two ramps meet (the whole piece is checked): the piece never
    reaches the task's speed, it is played slower throughout, still rest to rest (a short piece
    between two stops).
    """
    best, best_need = None, math.inf
    for w in windows:
        clock = Clock(p, base_duration, (w, w))
        ramps = [(0.0, 2 * w), (clock.duration - 2 * w, clock.duration)] if 4 * w < clock.duration \
            else [(0.0, clock.duration)]
        r = peak_ratios(geometry, clock, limits, step, ramps)
        if (r <= margin).all():
            return clock
        if need(r) < best_need:
            best, best_need = clock, need(r)
    return best if best is not None else Clock(p, base_duration, (0.25 * base_duration,) * 2)
