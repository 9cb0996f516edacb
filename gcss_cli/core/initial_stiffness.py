"""Stage 3 — initial joint stiffness (Sec. 2.3, Eq. 13).

Chooses Kj within the task's bounds minimising f(first) + f(middle) + f(last) (or more
evenly spaced waypoints). The configurations at those waypoints move in their null
space together with Kj (pose constraints kept): holding them at the baseline gives a
poor Kj. Kj is optimised in log space (f depends only on stiffness ratios).

Fast because of three choices, measured in `make bench`:
- seeds: Eq. 13 at the baseline configurations, vectorised over `Eq13Tuning.seed_samples`
  log-uniform Kj draws (one batched eigen-decomposition, ~1 ms); the best few seed
  the joint solve. Draws near the optimum of the held problem start the joint solve in
  a good basin (the geometric mean of the bounds often starts it at a saddle, θ ≈ 90°).
- the joint solve is the project's Gauss–Newton SQP (`sqp.solve_gn_sqp`) on the
  stacked problem x = (log Kj, q_1..q_k): analytic residual Jacobians in Kj and q.
- where Eq. 13 cannot reach zero (a nonzero residual, where Gauss–Newton is slow),
  scipy's SLSQP with analytic gradients polishes the best results.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcss_cli.core.evaluate import evaluate
from gcss_cli.core.problem import WaypointProblem, project_to_pose
from gcss_cli.core.setting import Resolved
from gcss_cli.core.sqp import solve_gn_sqp
from gcss_cli.core.sweep import problem_at
from gcss_cli.model import ellipse
from gcss_cli.model.clearance import Clearance
from gcss_cli.model.kinematics import kinematics
from gcss_cli.task.sections import Solver


@dataclass
class InitialStiffness:
    """Eq. 13's result: the chosen Kj, the waypoints it was chosen on and their configurations."""

    kj: np.ndarray  # (n,) chosen joint stiffness [N·m/rad]
    waypoints: np.ndarray  # indices used in Eq. 13
    q: np.ndarray  # (k,n) configurations found at those waypoints [rad]
    objective: float  # Eq. 13 with the exact f of Eq. 9/10
    starts: list[dict[str, Any]]  # per start: kj, objective, success, iterations
    time_s: float


def eq13_waypoints(n_waypoints: int, count: int) -> np.ndarray:
    """first, middle, last (count = 3), or `count` evenly spaced indices."""
    return np.unique(np.round(np.linspace(0, n_waypoints - 1, count)).astype(int))


def eq13_objective(res: Resolved, idx: np.ndarray, q: np.ndarray, kj: np.ndarray) -> float:
    """Σ f over the chosen waypoints, f from its definition (Eq. 9/10)."""
    sub = _subset(res, idx)
    return float(evaluate(sub, q, kj).objective.sum())


def _subset(res: Resolved, idx: np.ndarray) -> Resolved:
    from dataclasses import replace

    from gcss_cli.task.path import SampledPath

    p = res.path
    path = SampledPath(t=p.t[idx], position=p.position[idx], rotation=p.rotation[idx], tangent=p.tangent[idx],
                       timed=p.timed)
    return replace(res, path=path, desired=res.desired[idx])


def _slsqp(stacked: StackedProblem, x0: np.ndarray, lo: np.ndarray, hi: np.ndarray,
           solver: Solver) -> tuple[np.ndarray, np.ndarray, bool, int, float]:
    """Scipy SLSQP on the stacked problem: g = ‖r‖², ∇g = 2 Jᵣᵀ r (analytic).
    Returns (Kj, q (k×n), success, iterations, constraint violation).
    """
    from scipy.optimize import minimize

    def fun(x: np.ndarray) -> tuple[float, np.ndarray]:
        r, jac = stacked.residual(x)
        return float(r @ r), 2.0 * jac.T @ r

    res = minimize(fun, np.clip(x0, lo, hi), jac=True, method="SLSQP", bounds=list(zip(lo, hi)),
                   constraints=[{"type": "eq", "fun": stacked.constraint, "jac": stacked.constraint_jac}],
                   options={"ftol": solver.ftol_for("slsqp"), "maxiter": solver.maxiter})
    x = np.clip(res.x, lo, hi)
    viol = float(np.abs(stacked.constraint(x)).max())
    kj, qs = stacked.split(x)
    return kj, qs, bool(res.success) and viol <= solver.ctol, int(res.nit), viol


@dataclass(frozen=True)
class Eq13Tuning:
    """The initial-stiffness stage's knobs; each default with the rule it follows."""

    # log-uniform Kj draws scored at the baseline configurations: one batched
    # eigen-decomposition of 512·k compliances takes about a millisecond
    seed_samples: int = 512
    tie: float = 1e-6  # Eq. 13 values in the same bin of this width [rad] count as equal; the larger mean β wins
    polish_above: float = 1e-6  # a best Eq. 13 above this is polished by SLSQP (a nonzero residual)
    gn_iterations: int = 15  # Gauss–Newton iterations a start: a zero-residual start converges in 3–6


EQ13 = Eq13Tuning()


class StackedProblem:
    """Eq. 13 as one least-squares problem in x = (log Kj, q_1, …, q_k), in the interface
    `sqp.solve_gn_sqp` takes: r(x) stacks the waypoints' residuals (‖r‖² = Σ surrogate),
    h(x) their pose constraints (no Kj columns).
    """

    clearance: Clearance | None = None  # Eq. 13 is solved without the scene

    def __init__(self, problems: list[WaypointProblem], n: int) -> None:
        self.problems, self.n, self.k = problems, n, len(problems)

    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """X → (Kj [N·m/rad], q (k×n) [rad])."""
        return np.exp(x[:self.n]), x[self.n:].reshape(self.k, self.n)

    def residual(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The stacked residual r (Σk_j,) and ∂r/∂x (Σk_j, n + k·n)."""
        kj, qs = self.split(x)
        n, diag = self.n, np.arange(self.n)
        rs, rows = [], []
        for j, pr in enumerate(self.problems):
            js = pr.js(qs[j])
            # ∂J_S/∂log k_i written as a J_S derivative (column i of −½J_S), so that
            # ∂C/∂log k_i = −J_i J_iᵀ / k_i comes out of the same formula as ∂C/∂q
            dlog = np.zeros(js.shape + (n,))
            dlog[:, diag, diag] = -0.5 * js
            r, dr = ellipse.residual_and_jacobian(js, np.concatenate([dlog, pr._djs(pr.kin(qs[j]))], axis=2), kj,
                                                  pr.desired, pr.mode, pr.alpha)
            assert dr is not None  # asked for with the derivatives
            block = np.zeros((len(r), len(x)))
            block[:, :n] = dr[:, :n]
            block[:, n + j * n:n + (j + 1) * n] = dr[:, n:]
            rs.append(r)
            rows.append(block)
        return np.concatenate(rs), np.vstack(rows)

    def residual_value(self, x: np.ndarray) -> np.ndarray:
        """R alone (a trial point), without derivatives."""
        kj, qs = self.split(x)
        return np.concatenate([ellipse.residual_and_jacobian(pr.js(qs[j]), None, kj, pr.desired, pr.mode,
                                                             pr.alpha)[0] for j, pr in enumerate(self.problems)])

    def constraint(self, x: np.ndarray) -> np.ndarray:
        """The waypoints' pose residuals, stacked."""
        _, qs = self.split(x)
        return np.concatenate([pr.constraint(qs[j]) for j, pr in enumerate(self.problems)])

    def constraint_jac(self, x: np.ndarray) -> np.ndarray:
        """Their Jacobian: block j in q_j's columns, none in log Kj's."""
        _, qs = self.split(x)
        n = self.n
        blocks = [pr.constraint_jac(qs[j]) for j, pr in enumerate(self.problems)]
        m = blocks[0].shape[0]
        a = np.zeros((m * self.k, len(x)))
        for j, b in enumerate(blocks):
            a[j * m:(j + 1) * m, n + j * n:n + (j + 1) * n] = b
        return a

    def clearance_rows(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """No clearance rows (no scene in Eq. 13)."""
        return np.zeros(0), np.zeros((0, len(x)))

    def clearance_step_free(self, x: np.ndarray, dx: np.ndarray) -> bool:
        """Always free: no scene."""
        return True

    def clearance_gap(self, x: np.ndarray) -> float:
        """+inf: no scene."""
        return float("inf")


def held_objective(res: Resolved, idx: np.ndarray, q: np.ndarray, logk: np.ndarray) -> np.ndarray:
    """Eq. 13 (exact f, Eq. 8–11) with the configurations held at q (k×n), for many
    log Kj at once (s×n) → (s,). One batched eigen-decomposition of the compliances.
    """
    js = np.stack([res.sel @ kinematics(res.arm, q[j]).jv for j in range(len(idx))])  # k×m×n
    e = ellipse.decompose(ellipse.compliance(js, np.exp(logk)[:, None, :]))  # (s, k) ellipses
    theta = ellipse.theta(e.major, res.desired[idx])
    f: np.ndarray = np.asarray(ellipse.objective(theta, ellipse.beta(e.ratio, res.alpha), res.mode)).sum(axis=1)
    return f


def choose_stiffness(res: Resolved, q_baseline: np.ndarray, seed: int = 0,
                     tuning: Eq13Tuning = EQ13) -> InitialStiffness:
    """Eq. 13, multi-start.

    1. Score `tuning.seed_samples` log-uniform Kj draws with the configurations held at the
       baseline (vectorised); the best `solver.initial_stiffness_starts` seed step 2.
    2. Kj and the configurations together (pose constraints kept): Gauss–Newton SQP
       (`solver.method: gn-sqp`) or scipy SLSQP with analytic gradients (`slsqp`).
       Where the best stays above `tuning.polish_above`, SLSQP polishes the two best.
    3. The lowest Eq. 13 wins; among values in the same `tuning.tie`-wide bin the largest mean β (Eq. 11) —
       with θ = 0 Eq. 13 no longer sees β, but a stiffer major axis is what the task is for.
       A start with θ = 0 and β = α at every waypoint ends the search (nothing ranks higher).
    """
    t0 = time.perf_counter()
    s = res.solver
    n = res.arm.n
    idx = eq13_waypoints(res.path.n, s.initial_stiffness_waypoints)
    q_held = q_baseline[idx]
    assert res.kj_bounds is not None  # resolved before this stage (the task's or the arm's)
    kj_bounds = res.kj_bounds
    logb = np.log(kj_bounds)
    rng = np.random.default_rng(seed)
    draws = np.vstack([logb.mean(axis=1), rng.uniform(logb[:, 0], logb[:, 1], size=(tuning.seed_samples, n))])
    held = held_objective(res, idx, q_held, draws)
    seeds = draws[np.argsort(held, kind="stable")[: s.initial_stiffness_starts]]

    stacked = StackedProblem([problem_at(res, int(i), np.ones(n)) for i in idx], n)
    lo = np.concatenate([logb[:, 0], np.tile(res.arm.lower, len(idx))])
    hi = np.concatenate([logb[:, 1], np.tile(res.arm.upper, len(idx))])
    sub = _subset(res, idx)
    starts = []

    def record(logk0: np.ndarray, kj: np.ndarray, qs: np.ndarray, ok: bool, nit: int, viol: float,
               solver_name: str) -> None:
        kj = np.clip(kj, kj_bounds[:, 0], kj_bounds[:, 1])  # exp(log) round-off at a bound
        if viol > s.ctol:  # a solve stopped short of the pose: Newton steps on the pose alone restore it
            # (the stacked problem's waypoint problems: their pose constraints do not depend on Kj)
            pose = stacked.problems
            qs = np.array([project_to_pose(pr, q, res.arm.lower, res.arm.upper, steps=6, tol=min(s.ctol, 1e-10))
                           for pr, q in zip(pose, qs)])
            viol = max(float(np.abs(pr.constraint(q)).max()) for pr, q in zip(pose, qs))
        ev = evaluate(sub, qs, kj)
        f = float(ev.objective.sum()) if viol <= s.ctol else np.inf
        starts.append({"kj_seed": np.exp(logk0).tolist(), "kj": kj.tolist(), "objective": f,
                       "beta_mean": float(ev.beta.mean()), "success": ok, "iterations": nit, "solver": solver_name,
                       "_q": qs})

    for logk0 in seeds:
        x0 = np.concatenate([logk0, q_held.ravel()])
        if s.method == "slsqp":
            record(logk0, *_slsqp(stacked, x0, lo, hi, s), "slsqp")
        else:
            r = solve_gn_sqp(stacked, x0, lo, hi, maxiter=tuning.gn_iterations, ctol=min(s.ctol, 1e-10))
            kj, qs = stacked.split(r.q)
            record(logk0, kj, qs, r.success, r.iterations, r.constraint_violation, "gn-sqp")
        if starts[-1]["objective"] < tuning.tie and starts[-1]["beta_mean"] >= res.alpha * (1 - 1e-9):
            break  # θ = 0 and β = α everywhere: no other start can rank higher
    ranked = sorted(starts, key=lambda start: _rank(start, tuning.tie))
    if s.method != "slsqp" and ranked[0]["objective"] > tuning.polish_above:
        for start in ranked[:2]:
            if np.isfinite(start["objective"]):
                x0 = np.concatenate([np.log(start["kj"]), start["_q"].ravel()])
                record(x0[:n], *_slsqp(stacked, x0, lo, hi, s), "slsqp polish")
        ranked = sorted(starts, key=lambda start: _rank(start, tuning.tie))
    best = ranked[0]
    qs = best["_q"]
    for start in starts:
        del start["_q"]
    return InitialStiffness(kj=np.asarray(best["kj"]), waypoints=idx, q=qs, objective=float(best["objective"]),
                            starts=starts, time_s=time.perf_counter() - t0)


def task_kj(res: Resolved, q_baseline: np.ndarray) -> np.ndarray:
    """The joint stiffness (n,) [N·m/rad] a run uses: the task's (`stiffness.joint`), else
    Eq. 13's choice (`choose_stiffness`) from the baseline IK q_baseline (N,n) [rad].
    """
    return res.kj if res.kj is not None else choose_stiffness(res, q_baseline).kj


def _rank(start: dict[str, Any], tie: float) -> tuple[float, float]:
    """Lower Eq. 13 first (values in the same `tie`-wide bin equal), then the larger mean β."""
    return (np.floor(start["objective"] / tie) if np.isfinite(start["objective"]) else np.inf, -start["beta_mean"])
