"""Solving the whole-path problem (`pathnlp`) with IPOPT, through casadi.

The rows and their bounds are laid out by `pathrows`; objective, constraints and their
derivatives are evaluated in numpy and handed to CasADi as callbacks (`casadi_callbacks`),
with the constraint Jacobian block-banded. The Hessian is IPOPT's L-BFGS (measured: a
Gauss–Newton Hessian with the pose constraints' exact curvature converged no faster and,
where ellipses pass through round, failed from starts L-BFGS recovers from).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

import numpy as np

from gcss_cli import host
from gcss_cli.strategy import pathnlp, pathrows
from gcss_cli.strategy.casadi_callbacks import numpy_function, stop_on_interrupt
from gcss_cli.strategy.pathnlp import Frame, PathNLP


@dataclass(frozen=True)
class IpoptTuning:
    """IPOPT's options for the whole-path problem; each default with the rule it follows."""

    # Converged solves here take 12-150 iterations; on hard 10 of `make bench-hard` the
    # whole-path problem needs 357 (44.56° mean, where 200 stop it at 44.77°). Of the 74 tasks
    # of bench/compare.py's four sets no other mean moved by more than 0.04°; the five whose
    # solves reach 200 take 1.5-1.7× as long (the hard rows of `make bench` stop below 60)
    max_iter: int = 400
    tol: float = 1e-8  # IPOPT's convergence tolerance (scaled KKT error)
    constraint_tol: float = 1e-10  # pose residual [m, rad] IPOPT must reach: far below verify's thresholds
    # IPOPT also stops once, for `acceptable_iter` iterations in a row, the objective changes by
    # less than `acceptable_obj_change` (relative) with the scaled KKT error below
    # `acceptable_tol` and the constraints held to `acceptable_constraint_tol`: the axis error no
    # longer moves. Near a solution L-BFGS brings the dual infeasibility down slowly: on the
    # tilted arc of bench/tasks the two solves took 104 and 193 iterations where 40 and 83 reach
    # the same mean axis error to 2e-4 deg.
    acceptable_tol: float = 1e-3
    acceptable_iter: int = 5
    acceptable_obj_change: float = 1e-6
    acceptable_constraint_tol: float = 1e-9
    # The start is kept where it is. By default IPOPT moves a start lying on or near a bound
    # inside it, by min(1e-2·max(1, |bound|), 1e-2·(upper − lower)) — for a joint at its limit
    # 0.01-0.06 rad, against step bounds of 0.01-0.5 rad — and the slacks of the step
    # inequalities by 2 % of their bound. A global search's path has joints at their limits,
    # and the constant Kj of Eq. 13 lies on its bounds. On the UR5 arc of tests/test_method.py
    # (one search) the problem from a path at 0.017° mean ended at 4.1° mean; with its start
    # kept, at 0.018° (keeping only the slacks' start, and μ capped at 1e-4, at 4.9°).
    keep_start: float = 1e-8
    # The clearance rows are the pairs near the start (`pathnlp.CLEARANCE_WITHIN`). Where the
    # solution brings another pair closer than its margin, the problem is solved again from the
    # solution with that pair's rows added (constraint generation, as TrajOpt adds contacts);
    # each round adds a row, so the rounds end. On the Panda corner of bench/tasks a round
    # more makes the first search's axis-exact solution clear (it was dropped).
    clearance_rounds: int = 4
    # With the axis held exactly the problem asks for feasibility (β is its objective), and
    # where its constraints' violation stops falling IPOPT seldom recovers: on stress task 44
    # of bench/stress.py (UR5, position held, 3-D across the motion) solves sat at a violation
    # of 1.2e-2 from their 40th iteration to their limit (10-19 s each). Such a solve stops
    # (`STALLED`) once the least violation over its last `stall_window` iterations is above
    # `stall_factor` times the least before them, the start left out (IPOPT may leave a nearly
    # feasible start before it converges); the exact solves that succeeded on the Panda corner
    # of bench/tasks fell at least sevenfold in every 100 iterations. Below `stall_floor`
    # [m, rad] (`solver.ctol`'s default: the pose as held as the method asks) it is no stall.
    # The violation is the exact-axis conditions', and a solve stops only at an iterate that
    # holds the other rows (pose, steps, clearance; `FeasibilityStall.slack`), so that what it
    # stops at is kept as a trajectory: on bench/tasks/panda_polyline_reversal.yaml one solve
    # stalled with its steps at 1.013× their bound, and run on it ended executable, at 0.036°
    # mean where the other candidates miss the threshold.
    stall_window: int = 100
    stall_factor: float = 0.5
    stall_floor: float = 1e-6


IPOPT = IpoptTuning()
# the status of a solve with the axis held exactly that stopped where its violation stalled
STALLED = "Feasibility_Stalled"


@dataclass
class FeasibilityStall:
    """The stall test of `IpoptTuning.stall_window`: fed the constraint rows' values at every
    iterate; `stalled` once it said stop. The violation followed is that of the rows whose
    `slack` is infinite (the exact-axis conditions); the solve stops only at an iterate whose
    other rows are within their bounds up to their slack (it is then kept as a trajectory).
    """

    lower: np.ndarray  # (n_g,) the rows' bounds
    upper: np.ndarray
    tuning: IpoptTuning
    # (n_g,) how far beyond its bounds a row may be at a stop [m, rad, …]; inf: a followed row
    slack: np.ndarray
    violation: list[float] = field(default_factory=list)  # [m, rad, …] the followed rows' largest at each iterate
    stalled: bool = False

    def __call__(self, g: np.ndarray) -> bool:
        """Record the iterate's rows g (n_g,); whether the solve has stalled (stop it)."""
        over = np.maximum(np.maximum(self.lower - g, g - self.upper), 0.0)
        followed = np.isinf(self.slack)
        self.violation.append(float(over[followed].max(initial=0.0)))
        w, v = self.tuning.stall_window, self.violation
        if len(v) > w + 1:  # v[0] is the start's
            before, recent = min(v[1:-w]), min(v[-w:])
            held = bool(np.all(over[~followed] <= self.slack[~followed]))
            self.stalled = held and recent > self.tuning.stall_floor and recent > self.tuning.stall_factor * before
        return self.stalled

T = TypeVar("T")


@dataclass
class NLPResult:
    """What a solve of the whole-path problem gave, at IPOPT's last point."""

    q: np.ndarray  # (N,n) [rad]
    kj: np.ndarray  # (N,n) [N·m/rad] (constant rows unless scheduled)
    converged: bool
    status: str  # IPOPT's return status
    iterations: int
    constraint_violation: float  # largest pose residual [m, rad]
    stationarity: float  # ‖∇ Lagrangian‖∞ at the solution (first-order optimality)
    time_s: float


class _Last(Generic[T]):
    """compute(x)'s value, computed once for the last x asked (IPOPT asks again at the same x)."""

    def __init__(self, compute: Callable[[np.ndarray], T]) -> None:
        self._compute = compute
        self._last: tuple[bytes, T] | None = None

    def __call__(self, x: np.ndarray) -> T:
        key = x.tobytes()
        if self._last is None or self._last[0] != key:
            self._last = (key, self._compute(x))
        return self._last[1]


def _ipopt_options(tuning: IpoptTuning, time_limit_s: float | None, stop: Any) -> dict[str, Any]:
    """IPOPT's options for the whole-path problem: limited-memory Hessian, `tuning`'s limits and
    tolerances, the start kept, the wall-time limit and the iteration callback `stop`.
    """
    t = tuning
    opts: dict[str, Any] = {
        "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
        "ipopt.hessian_approximation": "limited-memory",
        "ipopt.max_iter": t.max_iter, "ipopt.tol": t.tol, "ipopt.constr_viol_tol": t.constraint_tol,
        "ipopt.acceptable_tol": t.acceptable_tol, "ipopt.acceptable_iter": t.acceptable_iter,
        "ipopt.acceptable_obj_change_tol": t.acceptable_obj_change,
        "ipopt.acceptable_constr_viol_tol": t.acceptable_constraint_tol,
        **{f"ipopt.{o}": t.keep_start for o in ("bound_push", "bound_frac", "slack_bound_push", "slack_bound_frac")}}
    if time_limit_s is not None:
        opts["ipopt.max_wall_time"] = max(time_limit_s, 1e-3)
    opts["iteration_callback"] = stop
    return opts


def _start(p: PathNLP, q_start: np.ndarray, kj_start: np.ndarray | None) -> np.ndarray:
    """The variables x0 of the start: q_start (N,n) [rad] stacked, then when scheduled
    kj_start (N,n) (`p.kj` when None) [N·m/rad] over `kj_scale`.
    """
    x0 = q_start.ravel().copy()
    if p.scheduled:
        kj0 = np.broadcast_to(p.kj if kj_start is None else kj_start, (p.n_wp, p.kin.n)) / pathnlp.kj_scale(p)
        x0 = np.concatenate([x0, kj0.ravel()])
    return x0


def solve(p: PathNLP, q_start: np.ndarray, kj_start: np.ndarray | None = None, tuning: IpoptTuning = IPOPT,
          time_limit_s: float | None = None, exact_axis: list[Frame] | None = None) -> NLPResult:
    """Solve the whole-path problem from q_start (N,n) (and kj_start (N,n) when scheduled).
    With `exact_axis` (a frame per waypoint, `ellipse.exact_frame`), the major axis is held
    exactly at every waypoint as constraints (smooth where the ellipse is round, so it can
    turn the axis through a corner) and β alone is the objective. The clearance constraints
    are those of the pairs near q_start; where the solution brings another pair closer than
    its margin, it is solved again from there with that pair added, up to
    `tuning.clearance_rounds` times (the result's iterations and time are the rounds' sum).

    Args:
        p: the problem.
        q_start: the start's configurations [rad].
        kj_start: the start's joint stiffnesses [N·m/rad] when scheduled (None: `p.kj`).
        tuning: IPOPT's iteration limit and tolerances.
        time_limit_s: IPOPT's wall-time limit [s] (None: none).
        exact_axis: a frame per waypoint to hold the axis exactly, or None.

    Returns:
        The solution at IPOPT's last point (whatever its status).

    Raises:
        KeyboardInterrupt, SystemExit: raised in a callback during the solve.
        host.Interrupted: a signal received during the solve under `host.interrupts_raise`.
    """
    t0 = time.perf_counter()
    rows = pathnlp.clearance_pairs(p, q_start)[0]
    iterations = 0
    for round_ in range(max(0, tuning.clearance_rounds) + 1):
        left = None if time_limit_s is None else time_limit_s - (time.perf_counter() - t0)
        if round_ and left is not None and left <= 0:
            break  # the budget ended with the round before: its point is the result
        sol = _solve_with_rows(p, q_start, kj_start, tuning, left, exact_axis, rows)
        iterations += sol.iterations
        near, gap = pathnlp.clearance_pairs(p, sol.q)
        held = {(int(w), int(k)) for w, k in rows}
        if sol.status in ("Maximum_WallTime_Exceeded", STALLED) or all((int(w), int(k)) in held for w, k in near[gap < 0]):
            break
        rows = np.unique(np.vstack([rows, near]), axis=0)
        q_start, kj_start = sol.q, (sol.kj if p.scheduled else None)
    sol.iterations, sol.time_s = iterations, time.perf_counter() - t0
    return sol


def _solve_with_rows(p: PathNLP, q_start: np.ndarray, kj_start: np.ndarray | None, tuning: IpoptTuning,
                     time_limit_s: float | None, exact_axis: list[Frame] | None,
                     clear_rows: np.ndarray) -> NLPResult:
    """One IPOPT solve of the whole-path problem with the clearance rows `clear_rows` (R,2)."""
    import casadi as ca

    t0 = time.perf_counter()
    n, nw = p.kin.n, p.n_wp
    nq = nw * n
    nx = nq + (nq if p.scheduled else 0)
    x0 = _start(p, q_start, kj_start)
    # each callback's value at the last x it was asked at (IPOPT asks again)
    terms = _Last(lambda x: pathnlp.axis_residuals(p, x))
    obj = _Last(lambda x: pathnlp.objective_and_gradient(p, x, terms(x), axis=exact_axis is None))
    # per waypoint: the pose residuals, then the exact-axis conditions when asked
    cons = _Last(lambda x: pathrows.waypoint_rows(p, x, exact_axis))
    per_wp_lb, per_wp_ub = pathrows.waypoint_row_bounds(p, x0, exact_axis)
    layout = pathrows.jacobian_layout(p, len(per_wp_lb), clear_rows, nx)
    lin = layout.linear
    clear = _Last(lambda x: pathnlp.clearance_constraints(p, x, layout.clear_rows))

    def g_value(x: np.ndarray) -> np.ndarray:
        h, _ = cons(x)
        d = [np.diff(x[:nq].reshape(nw, n), axis=0).ravel()]
        if p.scheduled:
            d.append(np.diff(x[nq:].reshape(nw, n), axis=0).ravel())
        if lin is not None:
            d.append(lin @ x[:nq])
        return np.concatenate([h] + d + [clear(x)[0]])

    def g_jacobian(x: np.ndarray) -> np.ndarray:
        values: np.ndarray = np.concatenate([cons(x)[1].ravel(), layout.constant, clear(x)[1].ravel()])[layout.order]
        return values

    raised: list[BaseException] = []  # a Ctrl-C in a callback: IPOPT only stops, CasADi keeps it from us
    f_fun = numpy_function("f", nx, ca.Sparsity.dense(1, 1), lambda x: np.asarray(obj(x)[0]),
                           ca.Sparsity.dense(1, nx), lambda x: obj(x)[1][None, :], raised)
    g_fun = numpy_function("g", nx, ca.Sparsity.dense(layout.n_g, 1), g_value, layout.sparsity, g_jacobian, raised)
    x = ca.MX.sym("x", nx)  # f_fun, g_fun must outlive the solve: they are locals until it returns
    lbg, ubg, lbx_a, ubx_a = pathrows.bounds(p, per_wp_lb, per_wp_ub, len(layout.clear_rows))
    # the axis held exactly: a solve whose violation stalls stops (`IpoptTuning.stall_window`)
    stall = None if exact_axis is None else FeasibilityStall(np.asarray(lbg, dtype=float), np.asarray(ubg, dtype=float),
                                                             tuning, pathrows.stop_slack(p, len(per_wp_lb),
                                                                                        len(layout.clear_rows),
                                                                                        tuning.stall_floor))
    stop = stop_on_interrupt(nx, layout.n_g, stall)  # IPOPT asks it after every iteration
    opts = _ipopt_options(tuning, time_limit_s, stop)
    x0 = np.clip(x0, lbx_a, ubx_a)
    # an interrupt (Ctrl-C, SIGTERM) is only recorded while CasADi runs (building the solver
    # calls back into Python too), the iteration callback stops IPOPT, and it is raised after:
    # raised in a callback, CasADi would catch it or turn it into a RuntimeError
    with host.interrupts_polled():
        solver = ca.nlpsol("gcss_path", "ipopt", {"x": x, "f": f_fun(x), "g": g_fun(x)}, opts)
        sol = solver(x0=x0, lbx=lbx_a, ubx=ubx_a, lbg=lbg, ubg=ubg)
    if raised:  # Python's own Ctrl-C (a library caller's, without the polled handler) ends the run too
        raise raised[0]
    xs = np.array(sol["x"]).ravel()
    stats = dict(solver.stats())
    if stall is not None and stall.stalled:
        stats["return_status"] = STALLED
    return _result(p, xs, sol, stats, cons(xs), clear(xs)[1], layout.clear_rows, exact_axis is None, t0)


def _result(p: PathNLP, xs: np.ndarray, sol: dict[str, Any], stats: dict[str, Any],
            rows: tuple[np.ndarray, np.ndarray], clear_jac: np.ndarray, clear_rows: np.ndarray, axis: bool,
            t0: float) -> NLPResult:
    """The solve's `NLPResult` at IPOPT's point xs: the pose rows' largest residual, and the
    stationarity with the clearance rows' share J_cᵀ λ_c added to the bound multipliers.
    """
    n, nw, nx = p.kin.n, p.n_wp, len(xs)
    q, kj = pathnlp.split(p, xs)
    h, a = rows
    pose = h.reshape(nw, -1)[:, : len(p.pose_idx)]
    lam_g = np.array(sol["lam_g"]).ravel()
    lam_c = lam_g[len(lam_g) - len(clear_rows):]
    clear_part = np.zeros(nx)  # J_cᵀ λ_c, the clearance rows' share of the stationarity
    np.add.at(clear_part, (clear_rows[:, :1] * n + np.arange(n)).ravel(), (clear_jac * lam_c[:, None]).ravel())
    return NLPResult(q=q.copy(), kj=np.array(kj), converged=bool(stats["success"]),
                     status=str(stats["return_status"]), iterations=int(stats["iter_count"]),
                     constraint_violation=float(np.abs(pose).max(initial=0.0)),
                     stationarity=pathrows.stationarity(p, xs, a, lam_g[: len(lam_g) - len(clear_rows)],
                                                        np.array(sol["lam_x"]).ravel() + clear_part, axis=axis),
                     time_s=time.perf_counter() - t0)
