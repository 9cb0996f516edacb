"""A small Gauss–Newton SQP solver for one waypoint (n ≤ ~9 variables, ≤ 6 equality
constraints, bounds) — the default `solver.method: gn-sqp`.

Each iteration solves the equality-constrained least-squares step

    min ½‖r + R·dq‖² + ½μ‖dq‖²   s.t.   h + A·dq = 0,   lo ≤ q + dq ≤ hi

by its KKT system, with bounds handled by fixing violated variables at their bound
(a few active-set passes). Each trial point is projected back onto h = 0 and accepted
when the objective does not rise; a rejected one raises the Levenberg damping μ
(Levenberg–Marquardt on the constraint manifold).
For a reachable axis (zero residual) Gauss–Newton converges quadratically, so a
warm-started waypoint needs one to three iterations. scipy's SLSQP (the paper's
solver) stays available as `solver.method: slsqp`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from gcss_cli.core.problem import WaypointResult, project_to_pose
from gcss_cli.model.clearance import Clearance


class LeastSquaresProblem(Protocol):
    """What `solve_gn_sqp` asks of a problem in x (p,): min ‖r(x)‖² s.t. h(x) = 0, with the
    clearance rows c(x) ≥ 0 where `clearance` is not None (`problem.WaypointProblem`).
    """

    clearance: Clearance | None

    def residual(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The residual r (k,) and ∂r/∂x (k,p)."""

    def residual_value(self, x: np.ndarray) -> np.ndarray:
        """R (k,) alone, for a trial point."""

    def constraint(self, x: np.ndarray) -> np.ndarray:
        """The equality constraints h (c,)."""

    def constraint_jac(self, x: np.ndarray) -> np.ndarray:
        """∂h/∂x (c,p)."""

    def clearance_rows(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The clearance rows c (k,) [m] and ∂c/∂x (k,p) of the pairs near their margin."""

    def clearance_step_free(self, x: np.ndarray, dx: np.ndarray) -> bool:
        """Whether no clearance row can bind along the step dx."""

    def clearance_gap(self, x: np.ndarray) -> float:
        """The least distance over the margin [m] of the pairs near it."""

@dataclass(frozen=True)
class GaussNewtonTuning:
    """The Gauss–Newton SQP's knobs; each default with the rule it follows."""

    # ‖r‖² below this counts as zero: sin²θ/β = 1e-14 is θ < 2e-5 degrees for β ≤ 10,
    # far below any axis-error threshold (the reported θ is always recomputed exactly)
    zero_residual: float = 1e-14
    # stop when the Gauss–Newton model predicts a relative decrease below this
    predicted_decrease: float = 1e-9
    # rejected trials an iteration: the damping rises ×100 per trial, so the last is 1e12 × the
    # first, a gradient-like step
    damping_trials: int = 6
    damping: float = 1e-10  # Levenberg damping relative to 1 + trace(RᵀR) (keeps the KKT matrix regular)
    # on a stretch where the axis is met exactly (zero residual), a warm start this close to
    # its pose [m, rad] is not projected first: the SQP step restores the pose on the way
    zero_residual_start: float = 1e-5
    # stop when `stall_iterations` iterations together lowered ‖r‖² by less than `stall_decrease`
    # of it: far from a zero residual Gauss–Newton converges linearly (on the Kinova circle's
    # sweep four waypoints spent 700 iterations to move their axis error by 0.1°)
    stall_iterations: int = 10
    stall_decrease: float = 1e-3
    clearance_tol: float = 1e-7  # [m] a clearance constraint counts as held to this


GAUSS_NEWTON = GaussNewtonTuning()


def _hmax(h: np.ndarray) -> float:
    """Largest constraint violation (0 without constraints)."""
    return float(np.abs(h).max()) if h.size else 0.0


def _solve_kkt(hmat: np.ndarray, g: np.ndarray, a: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """[[H, Aᵀ], [A, 0]]·[dq, λ] = [g, −h] → (dq, λ) (least squares if singular)."""
    n, c = len(g), len(h)
    kkt = np.zeros((n + c, n + c))
    kkt[:n, :n] = hmat
    kkt[:n, n:] = a.T
    kkt[n:, :n] = a
    rhs = np.concatenate([g, -h])
    try:
        if n < c:
            raise np.linalg.LinAlgError  # more constraints than free variables
        x = np.linalg.solve(kkt, rhs)
    except np.linalg.LinAlgError:
        x = np.linalg.lstsq(kkt, rhs, rcond=None)[0]
    return x[:n], x[n:]


def _kkt_step(rr: np.ndarray, rhs: np.ndarray, a: np.ndarray, h: np.ndarray, free: np.ndarray,
              fixed_dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The equality-constrained LS step over the free variables (the others held at fixed_dq)."""
    if free.all():  # the common case: no bound active
        return _solve_kkt(rr, rhs, a, h)
    dq = fixed_dq.copy()
    f = np.flatnonzero(free)
    if not f.size:
        return dq, np.linalg.lstsq(a.T, rhs - rr @ dq, rcond=None)[0] if len(h) else np.zeros(0)
    fixed = ~free
    dq[f], lam = _solve_kkt(rr[np.ix_(f, f)], rhs[f] - rr[np.ix_(f, fixed)] @ fixed_dq[fixed], a[:, f],
                            h + a[:, fixed] @ fixed_dq[fixed])
    return dq, lam


def cycle_index(first: int, repeat: int, last: int) -> int:
    """In a sequence whose state at index `repeat` is the one at `first` < `repeat` (each state
    a function of the one before, so it repeats with period repeat − first from `first`
    on): the index below `repeat` whose state the sequence has at index `last` ≥ `first`.
    """
    return first + (last - first) % (repeat - first)


def _bounded_step(rr: np.ndarray, rhs: np.ndarray, a: np.ndarray, h: np.ndarray, q: np.ndarray, lo: np.ndarray,
                  hi: np.ndarray) -> np.ndarray:
    """The step of the bound-constrained QP, by a primal active set from dq = 0: move
    towards the equality-constrained step until a bound blocks, fix that variable there;
    release a fixed one whose multiplier says the model would rather move it inside.
    """
    dq, _ = _solve_kkt(rr, rhs, a, h)
    if np.all(q + dq >= lo) and np.all(q + dq <= hi):
        return dq  # the common case: no bound in the way, the equality-constrained step is the QP's
    n = len(q)
    # start with the variables at a bound that the descent direction pushes outwards fixed
    free = ~(((q <= lo) & (rhs < 0)) | ((q >= hi) & (rhs > 0)))
    dq = np.zeros(n)
    scale = 1e-14 * (1.0 + np.abs(rhs).max())
    cap = 3 * n + 3
    seen: dict[bytes, int] = {}  # each iteration's (free, dq) as it starts, and where it was first
    tops: list[np.ndarray] = []
    for it in range(cap):
        key = free.tobytes() + dq.tobytes()
        if key in seen:  # a cycle (inconsistent rows): where the loop would be at its cap
            first = seen[key]
            return tops[cycle_index(first, it, cap)]
        seen[key] = it
        tops.append(dq.copy())
        target, lam = _kkt_step(rr, rhs, a, h, free, dq)
        p = target - dq
        # ratio test: the largest fraction of p that keeps every free variable in bounds
        with np.errstate(divide="ignore", invalid="ignore"):
            room = np.where(p < 0, (lo - q - dq) / p, np.where(p > 0, (hi - q - dq) / p, np.inf))
        room = np.where(free, np.maximum(room, 0.0), np.inf)
        i = int(np.argmin(room))
        if room[i] < 1.0:
            dq = dq + room[i] * p
            dq[i] = (lo[i] if p[i] < 0 else hi[i]) - q[i]
            free[i] = False
            continue
        dq = target
        if free.all():
            break
        # ∂(model Lagrangian)/∂dq on the fixed variables: < 0 at a lower bound (> 0 at an
        # upper one) means the model decreases by moving that variable inside
        grad = rr @ dq - rhs + (a.T @ lam if lam.size else 0.0)
        at_lo = q + dq <= lo + 1e-15
        wrong = np.where(~free, np.where(at_lo, -grad, grad), -np.inf)
        i = int(np.argmax(wrong))
        if wrong[i] <= scale:
            break
        free[i] = True
    return dq


def _clear_step(rr: np.ndarray, rhs: np.ndarray, a: np.ndarray, h: np.ndarray, q: np.ndarray, lo: np.ndarray,
                hi: np.ndarray, c: np.ndarray, g: np.ndarray, tol: float) -> np.ndarray:
    """The step of the QP with the clearance rows c + g·dq ≥ −tol as well (c (k,) [m], g (k,n)):
    a working set of rows held as equalities, starting from those active or violated now;
    a row the step would violate joins it, a row whose multiplier says the model would
    rather leave it leaves (least squares on the free variables: H·dq − rhs = −Aᵀλ + G_Wᵀμ,
    μ ≥ 0).
    """
    work = c <= 0.0
    dq = np.zeros(len(q))
    cap = 2 * len(c) + 2
    # the step is a function of the working set alone: where a set comes back the sets cycle
    # (more rows held than the joints can meet), and the step is the one the loop would end
    # on at its cap, without the iterations up to it (a fifth of them on stress task 0's
    # per-waypoint bound, where 11 rows are near their margin)
    seen: dict[bytes, int] = {}
    steps: list[np.ndarray] = []
    for it in range(cap):
        key = work.tobytes()
        if key in seen:
            first = seen[key]
            return steps[cycle_index(first, it, cap - 1)]
        seen[key] = it
        dq = _bounded_step(rr, rhs, np.vstack([a, g[work]]), np.concatenate([h, c[work]]), q, lo, hi)
        steps.append(dq)
        lin = c + g @ dq
        out = ~work & (lin < -tol)
        if out.any():
            work[int(np.argmin(np.where(out, lin, np.inf)))] = True
            continue
        if not work.any():
            break
        free = (q + dq > lo + 1e-12) & (q + dq < hi - 1e-12)
        m = np.vstack([-a, g[work]]).T[free]
        mu = np.linalg.lstsq(m, (rr @ dq - rhs)[free], rcond=None)[0][len(h):]
        if mu.min() >= -1e-12 * (1.0 + np.abs(rhs).max()):
            break
        work[np.flatnonzero(work)[int(np.argmin(mu))]] = False
    return dq


def _start(prob: LeastSquaresProblem, q_init: np.ndarray, lo: np.ndarray, hi: np.ndarray,
           tol: float) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray, float]:
    """The start projected onto the pose to within tol, clipped to [lo, hi], and there: the
    residual and its Jacobian (None at later trial points until an iteration needs it), the
    constraints, and the least d − margin [m] of the pairs near the margin (+inf without a scene).
    """
    q = project_to_pose(prob, np.clip(np.asarray(q_init, dtype=float), lo, hi), lo, hi, steps=6, tol=tol)
    r, jr = prob.residual(q)
    gap = prob.clearance_gap(q) if prob.clearance is not None else np.inf
    return q, r, jr, prob.constraint(q), gap


def solve_gn_sqp(prob: LeastSquaresProblem, q_init: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                 tol: float = 1e-12, maxiter: int = 50, ctol: float = 1e-10,
                 start_tol: float | None = None, tuning: GaussNewtonTuning = GAUSS_NEWTON) -> WaypointResult:
    """Minimise ‖r(q)‖² s.t. h(q) = 0 and bounds; returns a `WaypointResult`. The start is
    first projected onto the pose to within `start_tol` (default ctol).
    """
    t0 = time.perf_counter()
    f_small, clear_tol = tuning.zero_residual, tuning.clearance_tol
    q, r, jr, h, gap = _start(prob, q_init, lo, hi, ctol if start_tol is None else start_tol)
    f = float(r @ r)
    message, success, it, mu = "iteration limit", False, 0, tuning.damping
    clear = prob.clearance is not None
    if f < f_small and _hmax(h) <= ctol and gap >= -clear_tol:  # warm start already optimal
        return WaypointResult(q=q, success=True, message="converged", iterations=0, constraint_violation=_hmax(h),
                              time_s=time.perf_counter() - t0)
    f_window = f  # ‖r‖² `stall_iterations` iterations ago
    for it in range(1, maxiter + 1):
        if jr is None:
            jr = prob.residual(q)[1]
        a = prob.constraint_jac(q)
        jtj = jr.T @ jr
        scale = 1.0 + np.trace(jtj)
        rhs = -jr.T @ r
        rows: tuple[np.ndarray, np.ndarray] | None = None  # the clearance rows at q, once a step could meet one
        # Levenberg–Marquardt on the constraint manifold: a rejected trial raises the
        # damping (shorter, more gradient-like step), an accepted one lowers it.
        accepted = stationary = False
        for trial in range(tuning.damping_trials):
            rr = jtj.copy()
            rr.flat[::len(rr) + 1] += mu * scale  # the diagonal
            dq = _bounded_step(rr, rhs, a, h, q, lo, hi)
            # where no clearance row can be active or met by dq, the rows leave the step as it is
            if clear and not prob.clearance_step_free(q, dq):
                if rows is None:
                    rows = prob.clearance_rows(q)
                if rows[0].size:
                    dq = _clear_step(rr, rhs, a, h, q, lo, hi, *rows, clear_tol)
            lin = r + jr @ dq
            if trial == 0 and it > 1 and f - float(lin @ lin) <= tuning.predicted_decrease * f and gap >= -clear_tol:
                stationary = True  # the model at the current damping promises nothing more
                break
            q_try = project_to_pose(prob, np.clip(q + dq, lo, hi), lo, hi, steps=6, tol=ctol)
            r_try, jr_try = prob.residual_value(q_try), None  # r first, ∂r only if the solve goes on
            h_try = prob.constraint(q_try)
            f_try = float(r_try @ r_try)
            feasible = _hmax(h_try) <= max(ctol, _hmax(h))
            # clearance: never lost where it holds; where it does not, any step that gains it is taken
            gap_try = prob.clearance_gap(q_try) if clear else np.inf
            restores = gap < -clear_tol and gap_try > gap
            if feasible and gap_try >= min(gap, 0.0) - clear_tol and (f_try <= f or restores):
                accepted = True
                mu = max(tuning.damping, mu * 0.1)
                break
            mu *= 100.0
        if not accepted:
            if stationary:
                message, success = "converged", _hmax(h) <= ctol
                break
            message = "no descent"
            success = _hmax(h) <= ctol and gap >= -clear_tol
            break
        moved = float(np.abs(q_try - q).max())
        improvement = f - f_try
        q, r, jr, h, f, gap = q_try, r_try, jr_try, h_try, f_try, gap_try
        hmax = _hmax(h)
        if hmax <= ctol and gap >= -clear_tol and (moved < 1e-10 or improvement <= tol * f or f < f_small):
            message, success = "converged", True
            break
        if it % tuning.stall_iterations == 0:
            if hmax <= ctol and gap >= -clear_tol and f_window - f < tuning.stall_decrease * f:
                message, success = "stalled", True
                break
            f_window = f
    viol = _hmax(h)
    return WaypointResult(q=q, success=success, message=message, iterations=it, constraint_violation=viol,
                          time_s=time.perf_counter() - t0)
