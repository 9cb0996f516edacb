"""Stage 3 — initial joint stiffness (Sec. 2.3, Eq. 13).

Chooses Kj within the task's bounds minimising f(first) + f(middle) + f(last) (or more
evenly spaced waypoints). The configurations at those waypoints move in their null
space together with Kj (pose constraints kept): holding them at the baseline gives a
poor Kj. Kj is optimised in log space (f depends only on stiffness ratios).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from . import ellipse
from .evaluate import evaluate
from .optimize import problem_at
from .resolve import Resolved


@dataclass
class InitialStiffness:
    kj: np.ndarray  # (n,) chosen joint stiffness [N·m/rad]
    waypoints: np.ndarray  # indices used in Eq. 13
    q: np.ndarray  # (k,n) configurations found at those waypoints [rad]
    objective: float  # Eq. 13 with the exact f of Eq. 9/10
    starts: list[dict]  # per start: kj, objective, success, iterations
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

    from .path import SampledPath

    p = res.path
    path = SampledPath(t=p.t[idx], position=p.position[idx], rotation=p.rotation[idx], tangent=p.tangent[idx],
                       timed=p.timed)
    return replace(res, path=path, desired=res.desired[idx])


def _solve_from(res: Resolved, idx, q_init: np.ndarray, logk0: np.ndarray, logb: np.ndarray, solver) -> tuple:
    from scipy.optimize import minimize

    n = res.arm.n
    k = len(idx)
    probs = [problem_at(res, int(i), np.exp(logk0)) for i in idx]

    def split(x):
        return x[:n], x[n:].reshape(k, n)

    def fun(x):
        logk, qs = split(x)
        kj = np.exp(logk)
        g = 0.0
        grad = np.zeros_like(x)
        for j, pr in enumerate(probs):
            pr.kj = kj
            gj, dq = pr.value_and_grad(qs[j])
            _, dk = ellipse.kj_gradient(pr.js(qs[j]), kj, pr.desired, res.mode, res.alpha)
            g += gj
            grad[:n] += dk
            grad[n + j * n:n + (j + 1) * n] = dq
        return g, grad

    def cons(x):
        _, qs = split(x)
        return np.concatenate([pr.constraint(qs[j]) for j, pr in enumerate(probs)])

    def cons_jac(x):
        _, qs = split(x)
        m = len(res.pose_idx)
        jac = np.zeros((k * m, len(x)))
        for j, pr in enumerate(probs):
            jac[j * m:(j + 1) * m, n + j * n:n + (j + 1) * n] = pr.constraint_jac(qs[j])
        return jac

    lo = np.concatenate([logb[:, 0], np.tile(res.arm.lower, k)])
    hi = np.concatenate([logb[:, 1], np.tile(res.arm.upper, k)])
    x0 = np.clip(np.concatenate([logk0, q_init.ravel()]), lo, hi)
    r = minimize(fun, x0, jac=True, method="SLSQP", bounds=list(zip(lo, hi)),
                 constraints=[{"type": "eq", "fun": cons, "jac": cons_jac}],
                 options={"ftol": solver.ftol, "maxiter": solver.maxiter})
    x = np.clip(r.x, lo, hi)
    logk, qs = split(x)
    viol = float(np.abs(cons(x)).max())
    return np.exp(logk), qs, bool(r.success) and viol <= solver.ctol, int(r.nit), viol


def _kj_only(res: Resolved, idx, q_fixed: np.ndarray, logk0: np.ndarray, logb: np.ndarray) -> tuple[np.ndarray, float]:
    """Eq. 13 over Kj alone, configurations held: cheap, used to seed the joint solve."""
    from scipy.optimize import minimize

    probs = [problem_at(res, int(i), np.exp(logk0)) for i in idx]
    js = [pr.js(q_fixed[j]) for j, pr in enumerate(probs)]

    def fun(logk):
        kj = np.exp(logk)
        g, grad = 0.0, np.zeros_like(logk)
        for j, pr in enumerate(probs):
            gj, dk = ellipse.kj_gradient(js[j], kj, pr.desired, res.mode, res.alpha)
            g += gj
            grad += dk
        return g, grad

    r = minimize(fun, logk0, jac=True, method="SLSQP", bounds=list(map(tuple, logb)), options={"maxiter": 200})
    return np.clip(r.x, logb[:, 0], logb[:, 1]), float(r.fun)


def choose_stiffness(res: Resolved, q_baseline: np.ndarray, seed: int = 0, seeds_kj_only: int = 24) -> InitialStiffness:
    """Eq. 13 in two steps, both multi-start.

    1. Kj alone with the configurations held at the baseline, from the geometric mean of
       the bounds and log-uniform draws (cheap: the Jacobians are fixed).
    2. Kj and the configurations together (pose constraints kept), from the best
       `solver.initial_stiffness_starts` results of step 1. The lowest Eq. 13 wins.
    """
    t0 = time.perf_counter()
    s = res.task.solver
    idx = eq13_waypoints(res.path.n, s.initial_stiffness_waypoints)
    logb = np.log(res.kj_bounds)
    rng = np.random.default_rng(seed)
    seeds = [logb.mean(axis=1)] + [rng.uniform(logb[:, 0], logb[:, 1]) for _ in range(seeds_kj_only - 1)]
    held = sorted((_kj_only(res, idx, q_baseline[idx], x0, logb) for x0 in seeds), key=lambda r: r[1])
    best = None
    starts = []
    for logk0, g_held in held[: s.initial_stiffness_starts]:
        kj, qs, ok, nit, viol = _solve_from(res, idx, q_baseline[idx], logk0, logb, s)
        f = eq13_objective(res, idx, qs, kj) if viol <= s.ctol else np.inf
        starts.append({"kj_held_q": np.exp(logk0).tolist(), "kj": kj.tolist(), "objective": f, "success": ok,
                       "iterations": nit})
        if best is None or f < best[0] - 1e-12:
            best = (f, kj, qs)
    f, kj, qs = best
    kj = np.clip(kj, res.kj_bounds[:, 0], res.kj_bounds[:, 1])  # exp(log) round-off at a bound
    return InitialStiffness(kj=kj, waypoints=idx, q=qs, objective=float(f), starts=starts,
                            time_s=time.perf_counter() - t0)
